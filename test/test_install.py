"""The package as users install it, tested from outside the source tree.

A fresh venv gets the pinned ROS 2 wheels and the package's dependencies (constraints.txt), but
not the package. Then:

- wheel: ``pip wheel`` of a copy of the repository, ``pip install`` of that wheel; every console
  script runs from a working directory outside the tree, and the loop closes;
- colcon: a throwaway workspace with the copy in ``src/``, built plainly and with
  ``--symlink-install``; after ``source install/setup.bash``: the ament index and
  ``share/pam_control/{package.xml,config,launch}`` are installed, every executable under
  ``install/pam_control/lib/pam_control/`` (what ``ros2 run`` executes) starts and stops
  cleanly on SIGINT, the installed nodes with the installed ``config/case1_sin.yaml`` close the
  lockstep loop, and (plain build) the installed controller is armed and disarmed by hand
  through its lifecycle services, and ``colcon test`` + ``colcon test-result`` report tests and no
  failure.

The copy is what a clean clone holds (git's tracked and not-ignored files), never a stale
``build/``. Slow (a venv, two builds): a few minutes.
"""

from __future__ import annotations

import json
import os
import re
import shutil
import signal
import subprocess
import sys
import time
from pathlib import Path

import pytest

import dds

pytestmark = [pytest.mark.install, pytest.mark.dds, pytest.mark.xdist_group('install')]

REPO = Path(__file__).resolve().parents[1]
NODES = ('plant_sim', 'adaptive_controller', 'reference', 'recorder')
EXECUTABLES = {'adaptive_controller', 'excitation', 'loop', 'pam-identify', 'pam-montecarlo',
               'pam-report', 'pam-reproduce',
               'pam-run', 'pam-sim', 'plant_sim', 'recorder', 'reference', 'replay',
               'valve_driver', 'pam-fake-device', 'pam-check-driver', 'pam-tune'}


def sh(cmd: list[str], *, env: dict[str, str], cwd: Path, timeout: float = 600.0
       ) -> subprocess.CompletedProcess:
    r = subprocess.run(cmd, env=env, cwd=cwd, capture_output=True, text=True, timeout=timeout)
    assert r.returncode == 0, dds.explain(r)
    return r


def copy_of_repo(dest: Path) -> Path:
    """What a clean clone holds: git's tracked and untracked-but-not-ignored files. Outside a
    git checkout (a source tarball, a copied tree) only git knows that: the test skips."""
    try:
        r = subprocess.run(['git', 'ls-files', '-z', '--cached', '--others',
                            '--exclude-standard'], cwd=REPO, capture_output=True)
    except FileNotFoundError:
        pytest.skip('git is not installed: the install tests copy what a clean clone holds')
    if r.returncode != 0:
        pytest.skip(f'{REPO} is not a git checkout (git ls-files: '
                    f'{r.stderr.decode(errors="replace").strip()}): the install tests copy '
                    'what a clean clone holds, which only git knows')
    files = r.stdout.decode().split('\0')
    for f in filter(None, files):
        src = REPO / f
        if src.is_file():
            (dest / f).parent.mkdir(parents=True, exist_ok=True)
            shutil.copy2(src, dest / f)
    return dest


@pytest.fixture(scope='module')
def venv(tmp_path_factory) -> Path:
    """A fresh venv with the pinned ROS 2 wheels, the package's dependencies and its test tools
    (colcon among them), but not the package itself."""
    root = tmp_path_factory.mktemp('venv')
    src = copy_of_repo(root / 'src')
    env = dds.env()
    sh([sys.executable, '-m', 'venv', str(root / 'venv')], env=env, cwd=root)
    pip = [str(root / 'venv' / 'bin' / 'python'), '-m', 'pip', 'install', '-q', '-c',
           str(src / 'constraints.txt')]
    sh(pip + ['-r', str(src / 'requirements-ros.txt')], env=env, cwd=root, timeout=1200)
    sh(pip + [f'{src}[test]'], env=env, cwd=root, timeout=1200)
    sh([str(root / 'venv' / 'bin' / 'python'), '-m', 'pip', 'uninstall', '-y', '-q',
        'pam_control'], env=env, cwd=root)
    return root / 'venv'


def venv_env(venv: Path, extra: dict[str, str] | None = None) -> dict[str, str]:
    env = dds.env()
    env['PATH'] = f'{venv / "bin"}{os.pathsep}{env["PATH"]}'
    env['VIRTUAL_ENV'] = str(venv)
    for k in ('PYTHONPATH', 'AMENT_PREFIX_PATH', 'COLCON_PREFIX_PATH'):
        env.pop(k, None)
    env.update(extra or {})
    return env


def start(cmd: list[str], env: dict[str, str], cwd: Path, log: Path) -> subprocess.Popen:
    return subprocess.Popen(cmd, env=env, cwd=cwd, stdout=log.open('wb'),
                            stderr=subprocess.STDOUT, start_new_session=True)


def sigint_all(procs: dict[str, subprocess.Popen], logs: Path, after: float) -> None:
    """Let every process run ``after`` seconds, SIGINT it, and require a clean stop: exit 0
    (130 for a batch command that was interrupted), no traceback, nothing left running."""
    try:
        time.sleep(after)
        running = {n: p.poll() is None for n, p in procs.items()}
        for p in procs.values():
            if p.poll() is None:
                os.killpg(p.pid, signal.SIGINT)
        codes = {n: p.wait(timeout=60) for n, p in procs.items()}
    finally:
        dds.stop(*procs.values())
    for name, code in codes.items():
        log = logs / f'{name}.log'
        text = log.read_text(errors='replace')
        assert code in (0, 130), (name, code, dds.explain(log))
        assert 'Traceback' not in text, dds.explain(log)
        assert running[name] or code == 0, (name, dds.explain(log))


def loop_commands(bindir: Path, share: Path, out: Path) -> dict[str, list[str]]:
    """plant_sim, adaptive_controller, reference and a recorder in lockstep for 3 s, each with
    the installed config/case1_sin.yaml, as a user types them after ``ros2 run``."""
    params = ['--ros-args', '--params-file', str(share / 'config' / 'case1_sin.yaml')]
    return {
        'plant_sim': [str(bindir / 'plant_sim'), *params, '-p', 'node.mode:=lockstep',
                      '-p', 'node.duration:=3.0', '-p', 'node.wait_for_subscribers:=2',
                      '-p', 'node.lockstep_timeout:=10.0',
                      '-p', f'node.stats_file:={out / "loop_stats.json"}'],
        'adaptive_controller': [str(bindir / 'adaptive_controller'), *params,
                                '-p', 'node.sync:=lockstep', '-p', 'use_sim_time:=true'],
        'reference': [str(bindir / 'reference'), *params, '-p', 'use_sim_time:=true'],
        'recorder': [str(bindir / 'recorder'), '--ros-args', '-p', 'use_sim_time:=true',
                     '-p', f'output:={out / "bag"}'],
    }


def close_the_loop(bindir: Path, share: Path, env: dict[str, str], out: Path) -> None:
    """Run :func:`loop_commands` until the plant ends its 3 s, check the plant's own counts and
    the bag, then stop the rest with SIGINT."""
    out.mkdir(parents=True, exist_ok=True)
    procs = {n: start(c, env, out, out / f'{n}.log')
             for n, c in loop_commands(bindir, share, out).items()}
    try:
        assert procs['plant_sim'].wait(timeout=240) == 0, dds.explain(out)
        for n in ('adaptive_controller', 'reference', 'recorder'):
            assert procs[n].poll() is None, dds.explain(out)
            os.killpg(procs[n].pid, signal.SIGINT)
        for n in ('adaptive_controller', 'reference', 'recorder'):
            assert procs[n].wait(timeout=60) == 0, dds.explain(out)
    finally:
        dds.stop(*procs.values())
    stats = json.loads((out / 'loop_stats.json').read_text())
    assert stats['joint_states_published'] == 3001, stats
    assert stats['commands_received'] == 3001 and stats['lockstep_timeouts'] == 0, stats
    assert 'Traceback' not in dds.explain(out)


def drive_a_board(bindir: Path, env: dict[str, str], out: Path) -> None:
    """The installed valve_driver on the installed pam-fake-device (rig_step, its joint at
    rest under a constant load), checked by the installed pam-check-driver; SIGINT ends both
    cleanly and the emulator removes its link."""
    out.mkdir(parents=True, exist_ok=True)
    link = out / 'valve'
    procs = {'pam-fake-device': start([str(bindir / 'pam-fake-device'), 'rig_step', '--link',
                                       str(link)], env, out, out / 'pam-fake-device.log')}
    try:
        assert dds.wait_for(link.is_symlink, 60), dds.explain(out)
        procs['valve_driver'] = start([str(bindir / 'valve_driver'), '--ros-args', '-p',
                                       'scenario:=rig_step', '-p', f'node.port:={link}', '-p',
                                       'node.publish_rate:=200.0'], env, out,
                                      out / 'valve_driver.log')
        time.sleep(2.0)
        # the installed tools run the whole contract; its timing limits are a lab machine's,
        # tested in test_valve_driver_dds. Here, beside the other worker's suite, the driver's
        # stamps once jittered 6.4 periods at p99 (2 of 205 samples, one stall): 20 periods
        # (100 ms) still fails a driver that stalls, not one the suite's load holds off
        r = sh([str(bindir / 'pam-check-driver'), '--max-voltage', '0.5', '--timeout', '60',
                '--settle', '10', '--max-jitter-periods', '20'], env=env, cwd=out, timeout=300)
        assert '8 of 8 checks passed' in r.stdout, r.stdout
        for p in procs.values():
            assert p.poll() is None, dds.explain(out)
            os.killpg(p.pid, signal.SIGINT)
        for n, p in procs.items():
            assert p.wait(timeout=60) == 0, (n, dds.explain(out))
    finally:
        dds.stop(*procs.values())
    assert 'board configured' in (out / 'valve_driver.log').read_text()
    assert not link.is_symlink()
    assert 'Traceback' not in dds.explain(out)


def arm_by_hand(bindir: Path, env: dict[str, str], out: Path) -> None:
    """The installed controller as a managed node: started with node.autostart false it waits
    unconfigured; configure, activate and deactivate through the lifecycle services (what ros2
    lifecycle set calls), a bogus transition refused; SIGINT ends it cleanly."""
    out.mkdir(parents=True, exist_ok=True)
    proc = start([str(bindir / 'adaptive_controller'), '--ros-args', '-p',
                  'node.autostart:=false'], env, out, out / 'adaptive_controller.log')
    try:
        r = sh([str(Path(env['VIRTUAL_ENV']) / 'bin' / 'python'),
                str(REPO / 'test' / 'helpers' / 'lifecycle_call.py'), 'adaptive_controller',
                'get', 'configure', 'activate', 'bogus', 'deactivate', 'get'], env=env, cwd=out,
               timeout=240)
        got = [json.loads(line) for line in r.stdout.splitlines()]
        assert [g.get('state', g.get('success')) for g in got] == [
            'unconfigured', True, True, False, True, 'inactive'], got
        assert proc.poll() is None, dds.explain(out)
        os.killpg(proc.pid, signal.SIGINT)
        assert proc.wait(timeout=60) == 0, dds.explain(out)
    finally:
        dds.stop(proc)
    assert 'Traceback' not in dds.explain(out)


def test_wheel(venv, tmp_path):
    src = copy_of_repo(tmp_path / 'src')
    env = venv_env(venv)
    py = str(venv / 'bin' / 'python')
    work = tmp_path / 'elsewhere'            # outside the tree: nothing imports from a checkout
    work.mkdir()
    sh([py, '-m', 'pip', 'wheel', '-q', '--no-deps', '-w', str(tmp_path / 'dist'), str(src)],
       env=env, cwd=work)
    wheel = next((tmp_path / 'dist').glob('pam_control-*.whl'))
    sh([py, '-m', 'pip', 'install', '-q', '--no-deps', str(wheel)], env=env, cwd=work)
    try:
        where = sh([py, '-c',
                    'import pam_control.core.control.controller as m; print(m.__file__)'],
                   env=env, cwd=work).stdout.strip()
        assert where.startswith(str(venv)), where
        b = venv / 'bin'
        assert 'case1_sin' in sh([str(b / 'pam-sim'), '--list'], env=env, cwd=work).stdout
        sh([str(b / 'pam-sim'), 'case1_sin', '--set', 'sim.duration=2.0', '--out', 'sim'],
           env=env, cwd=work)
        assert json.loads((work / 'sim' / 'metrics.json').read_text())['bounded'] is True
        sh([str(b / 'pam-reproduce'), '--no-plots', '--set', 'sim.duration=2.0', '--out',
            'paper', 'case1_sin', 'case2_sin'], env=env, cwd=work)
        assert (work / 'paper' / 'summary.md').exists()
        sh([str(b / 'pam-montecarlo'), 'case1_exp', '--n', '2', '--controllers', 'paper_remedy',
            '--out', 'mc'], env=env, cwd=work)
        assert (work / 'mc' / 'fig_montecarlo_case1_exp.png').exists()
        sh([str(b / 'pam-run'), 'case1_sin', '--duration', '2', '--record', '--report',
            '--set', 'node.lockstep_timeout=10.0', '--out', 'run'], env=env, cwd=work)
        assert json.loads((work / 'run' / 'loop_stats.json').read_text()
                          )['commands_received'] == 2001
        # the bring-up, offline: excite, identify, close the loop from the file
        sh([str(b / 'pam-sim'), 'physical_sin', '--excite', '--no-plots', '--set',
            'excitation.duration=10.0', '--out', 'excite'], env=env, cwd=work)
        sh([str(b / 'pam-identify'), 'excite', '--out', 'identified.yaml', '--report', 'fit'],
           env=env, cwd=work)
        assert (work / 'fit' / 'validation.png').exists()
        sh([str(b / 'pam-sim'), 'physical_sin', '--params-file', 'identified.yaml', '--set',
            'sim.duration=2.0', '--out', 'closed'], env=env, cwd=work)
        assert json.loads((work / 'closed' / 'metrics.json').read_text())['bounded'] is True
        sh([str(b / 'pam-report'), 'run/bag', '--out', 'report2'], env=env, cwd=work)
        assert (work / 'report2' / 'metrics.json').exists()
        sh([str(b / 'replay'), 'run/bag', '--rate', '20', '--topics', 'joint_states'],
           env=env, cwd=work)
        for name in (*NODES, 'excitation', 'valve_driver'):
            text = sh([str(b / name), '--help'], env=env, cwd=work).stdout
            assert 'Parameters' in text and 'usage: ros2 run pam_control' in text, text
        assert 'one process' in sh([str(b / 'loop'), '--help'], env=env, cwd=work).stdout
        procs = {n: start([str(b / n)] + (['--ros-args', '-p', 'output:=bag2']
                                          if n == 'recorder' else []),
                          env, work, work / f'{n}.log') for n in NODES}
        sigint_all(procs, work, after=6.0)
    finally:
        sh([py, '-m', 'pip', 'uninstall', '-y', '-q', 'pam_control'], env=env, cwd=work)


def sourced(ws: Path, venv: Path) -> dict[str, str]:
    """The environment after ``source install/setup.bash`` (colcon's scripts break under set -u,
    so plain bash)."""
    r = sh(['bash', '-c', f'source {ws / "install" / "setup.bash"} && env -0'],
           env=venv_env(venv), cwd=ws)
    return dict(line.split('=', 1) for line in r.stdout.split('\0') if '=' in line)


@pytest.mark.parametrize('symlink', [False, True], ids=['plain', 'symlink-install'])
def test_colcon_workspace(venv, tmp_path, symlink):
    ws = tmp_path / 'ws'
    copy_of_repo(ws / 'src' / 'pam_control')
    env = venv_env(venv)
    colcon = str(venv / 'bin' / 'colcon')
    sh([colcon, 'build'] + (['--symlink-install'] if symlink else []), env=env, cwd=ws)
    prefix = ws / 'install' / 'pam_control'
    share = prefix / 'share' / 'pam_control'
    assert (prefix / 'share' / 'ament_index' / 'resource_index' / 'packages' /
            'pam_control').exists()
    assert (share / 'package.xml').exists() and (share / 'launch' / 'pam_loop.launch.py').exists()
    assert {p.name for p in (share / 'config').glob('*.yaml')} >= {
        'case1_sin.yaml', 'case1_exp.yaml', 'case2_sin.yaml', 'case2_exp.yaml',
        'physical_sin.yaml', 'physical_step.yaml', 'dmsp10_sin.yaml', 'dmsp10_step.yaml',
        'rig_sin.yaml', 'rig_step.yaml'}
    bindir = prefix / 'lib' / 'pam_control'
    assert {p.name for p in bindir.iterdir()} == EXECUTABLES
    senv = sourced(ws, venv)             # with this test's domain, localhost only (dds.env)
    out = tmp_path / 'elsewhere'
    out.mkdir()
    # what ros2 run and ros2 launch look up, and where the package is imported from
    r = sh([str(venv / 'bin' / 'python'), '-c',
            'import pam_control.core.control.controller as m\n'
            'from ament_index_python.packages import get_package_share_directory as g\n'
            'print(g("pam_control")); print(m.__file__)'], env=senv, cwd=out)
    found_share, module = r.stdout.split()
    assert Path(found_share) == share
    assert str(ws) in str(Path(module).resolve()) and str(venv) not in module, module

    close_the_loop(bindir, share, senv, out / 'loop')
    if not symlink:
        arm_by_hand(bindir, senv, out / 'armed')
    drive_a_board(bindir, senv, out / 'board')

    # every executable, as ros2 run starts it, then SIGINT
    runs = out / 'each'
    runs.mkdir()
    cmds = {n: [str(bindir / n)] for n in (*NODES, 'excitation')}   # no arguments: defaults
    cmds['recorder'] += ['--ros-args', '-p', 'output:=bag']
    sh([str(bindir / 'pam-sim'), 'dmsp10_sin', '--excite', '--no-plots', '--set',
        'excitation.duration=8.0', '--out', str(runs / 'excite')], env=senv, cwd=runs)
    cmds.update({
        'replay': [str(bindir / 'replay'), str(out / 'loop' / 'bag'), '--rate', '0.2'],
        'pam-sim': [str(bindir / 'pam-sim'), 'physical_sin', '--out', 'sim'],
        'pam-reproduce': [str(bindir / 'pam-reproduce'), '--out', 'paper'],
        'pam-montecarlo': [str(bindir / 'pam-montecarlo'), '--n', '50', '--controllers',
                           'paper_sign,paper_remedy', '--out', 'mc'],
        'pam-report': [str(bindir / 'pam-report'), str(out / 'loop' / 'bag'), '--out', 'rep'],
        'pam-identify': [str(bindir / 'pam-identify'), str(runs / 'excite'), '--out',
                         'identified.yaml'],
        'pam-tune': [str(bindir / 'pam-tune'), 'dmsp10_sin', '--budget', '100000', '--out',
                     'tuned.yaml'],
    })
    procs = {n: start(c, senv, runs, runs / f'{n}.log') for n, c in cmds.items()}
    # pam-run and loop start their own three nodes: each on a domain of its own
    procs['pam-run'] = start([str(bindir / 'pam-run'), 'case1_sin', '--duration', '60',
                              '--out', 'run'], senv | {'ROS_DOMAIN_ID': str(dds.new_domain())},
                             runs, runs / 'pam-run.log')
    procs['loop'] = start([str(bindir / 'loop')], senv | {'ROS_DOMAIN_ID': str(dds.new_domain())},
                          runs, runs / 'loop.log')
    sigint_all(procs, runs, after=8.0)
    assert (runs / 'run' / 'plant_sim.log').exists()
    if symlink:
        return
    # colcon test runs the package's tests and colcon test-result counts them: what this checks
    # is that both work on the built package, so a fast subset of the unit tests (the whole
    # suite again took 226 s of every suite run; it runs in the main suite)
    sh([colcon, 'test', '--pytest-args', '-m', 'not dds and not install', '-k',
        'test_contract or test_params or test_protocol or test_settings or test_integrators '
        'or test_model or test_package_xml'], env=senv, cwd=ws, timeout=1200)
    res = subprocess.run([colcon, 'test-result', '--verbose'], env=senv, cwd=ws,
                         capture_output=True, text=True, timeout=120)
    m = re.search(r'Summary: (\d+) tests?, (\d+) errors?, (\d+) failures?, (\d+) skipped',
                  res.stdout)
    assert res.returncode == 0 and m, dds.explain(res)
    tests, errors, failures, _ = map(int, m.groups())
    assert tests > 50 and errors == 0 and failures == 0, res.stdout
