"""pam-sim end to end: files, metrics keys, clear errors."""

import json
import signal
import subprocess
import sys


def run(*args):
    return subprocess.run([sys.executable, '-m', 'pam_control.cli.sim', *args],
                          capture_output=True, text=True, timeout=300)


def test_pam_sim_writes_series_figures_and_metrics(tmp_path):
    out = tmp_path / 'c1'
    r = run('case1_sin', '--set', 'sim.duration=12.0', '--out', str(out))
    assert r.returncode == 0, r.stderr
    names = {p.name for p in out.iterdir()}
    assert {'timeseries.csv', 'metrics.json', 'fig_tracking.png', 'fig_x2.png', 'fig_v.png',
            'fig_u_v.png', 'fig_r1_r2.png', 'fig_estimates.png'} <= names
    m = json.loads((out / 'metrics.json').read_text())
    for key in ('rms_error', 'max_abs_error', 'saturation_fraction', 'total_variation_u',
                'bounded', 't_unbounded', 'parameters'):
        assert key in m
    assert m['parameters']['controller']['gains']['c1'] == 1.0
    header = (out / 'timeseries.csv').read_text().splitlines()[0].split(',')
    assert header[:3] == ['t', 'x1', 'x2'] and 'r2' in header and 'D_hat' in header


def test_pam_sim_divergence_is_reported_without_nan(tmp_path):
    r = run('case1_exp', '--no-plots', '--out', str(tmp_path / 'd'))
    assert r.returncode == 0 and 'DIVERGED' in r.stdout
    text = (tmp_path / 'd' / 'timeseries.csv').read_text().lower()
    assert 'nan' not in text and 'inf' not in text
    assert json.loads((tmp_path / 'd' / 'metrics.json').read_text())['bounded'] is False


def test_pam_sim_config_error(tmp_path):
    r = run('case1_sin', '--set', 'controller.gains.c2=-3.0', '--out', str(tmp_path / 'x'))
    assert r.returncode == 2
    assert 'controller.gains.c2' in r.stderr and 'Traceback' not in r.stderr
    assert not (tmp_path / 'x').exists()


def test_ctrl_c_inside_a_finalizer_is_not_swallowed():
    # a SIGINT that lands in a weakref callback (matplotlib has many) would be reported as
    # "Exception ignored" and lost; the batch commands deliver it again: exit 130, one line.
    # The child is started with SIGINT ignored, as a background job or a CI runner may start
    # this test, and gives itself Python's handler: the test does not depend on what it inherits
    code = """
import signal, sys, time, weakref
signal.signal(signal.SIGINT, signal.default_int_handler)
from pam_control.cli import interruptible

@interruptible('t')
def main():
    class A:
        pass
    def callback(ref):
        raise KeyboardInterrupt          # what a Ctrl-C inside a finalizer looks like
    a = A()
    r = weakref.ref(a, callback)
    del a
    for _ in range(2000):
        time.sleep(0.001)
    print('not interrupted')
    return 0

sys.exit(main())
"""
    r = subprocess.run([sys.executable, '-c', code], capture_output=True, text=True,
                       timeout=60, preexec_fn=lambda: signal.signal(signal.SIGINT, signal.SIG_IGN))
    assert r.returncode == 130, r
    assert 'not interrupted' not in r.stdout and 'Exception ignored' not in r.stderr, r
    assert r.stderr.strip() == 't: interrupted', r.stderr


def test_an_interrupted_command_ends_its_process_without_finalization():
    # run as its console script (argv[0] is the command), an interrupted command exits 130 at
    # once: the interpreter's finalization, which a Ctrl-C inside an extension's import can
    # make abort (-6), does not run (no atexit handler either); what it printed is flushed
    code = """
import atexit, sys
sys.argv[0] = '/somewhere/bin/t'
from pam_control.cli import interruptible
atexit.register(lambda: print('finalized'))

@interruptible('t')
def main():
    print('working')
    raise KeyboardInterrupt

sys.exit(main())
"""
    r = subprocess.run([sys.executable, '-c', code], capture_output=True, text=True, timeout=60)
    assert r.returncode == 130, r
    assert r.stdout.strip() == 'working' and r.stderr.strip() == 't: interrupted', r


def test_ctrl_c_during_an_extension_import_is_an_interrupt(capsys):
    # seen in CI: SIGINT while scipy's extension modules initialised (pam-identify, 8 s after
    # its start on a loaded machine) came out as "ImportError: initialization failed" caused
    # by the KeyboardInterrupt, a traceback and exit 1; matplotlib's import in pam-reproduce
    # as a RuntimeError. It is a Ctrl-C: one line, exit 130. Any other error still propagates
    import pytest

    from pam_control.cli import interruptible

    @interruptible('t')
    def interrupted() -> int:
        try:
            raise KeyboardInterrupt
        except KeyboardInterrupt as exc:
            raise ImportError('initialization failed') from exc

    @interruptible('t')
    def interrupted_class_body() -> int:
        # matplotlib's import, seen in CI the same way (pam-reproduce)
        try:
            raise KeyboardInterrupt
        except KeyboardInterrupt as exc:
            raise RuntimeError("Error calling __set_name__ on '_axis_method_wrapper'") from exc

    @interruptible('t')
    def broken() -> int:
        raise ImportError('no module named x')

    @interruptible('t')
    def failing() -> int:
        raise RuntimeError('a real error')

    assert interrupted() == 130
    assert capsys.readouterr().err.strip() == 't: interrupted'
    assert interrupted_class_body() == 130
    assert capsys.readouterr().err.strip() == 't: interrupted'
    with pytest.raises(ImportError, match='no module named x'):
        broken()
    with pytest.raises(RuntimeError, match='a real error'):
        failing()


def test_a_missing_optional_dependency_is_one_line_and_exit_2(tmp_path):
    # without the [dask] extra (distributed made unimportable), --workers names the extra
    code = f"""
import sys
sys.modules['distributed'] = None
from pam_control.cli import montecarlo
sys.exit(montecarlo.main(['case1_sin', '--workers', '2', '--n', '1', '--no-plots',
                          '--controllers', 'paper_sign', '--out', {str(tmp_path / 'mc')!r}]))
"""
    r = subprocess.run([sys.executable, '-c', code], capture_output=True, text=True, timeout=120)
    assert r.returncode == 2, r
    assert 'Traceback' not in r.stderr, r.stderr
    assert r.stderr.strip().splitlines() == [
        'pam-montecarlo: configuration error: scheduler: a Dask cluster needs dask.distributed: '
        'pip install "pam_control[dask]"'], r.stderr


def test_the_install_tests_skip_outside_a_git_checkout(tmp_path, monkeypatch):
    # seen: colcon test in a source tree that is not a git checkout errored in test_install
    # (git ls-files exits 128)
    import pytest

    import test_install
    monkeypatch.setattr(test_install, 'REPO', tmp_path)
    with pytest.raises(pytest.skip.Exception, match='not a git checkout'):
        test_install.copy_of_repo(tmp_path / 'copy')


def test_the_nodes_pam_run_starts_get_sigint_back_when_it_was_ignored():
    # pam-run stops its nodes with SIGINT; started with SIGINT ignored (nohup, `&` in a script)
    # it used to pass that on, and no node could shut down cleanly (SIGKILL after the grace)
    from pam_control.cli import run as run_mod
    old = signal.signal(signal.SIGINT, signal.SIG_IGN)
    try:
        r = subprocess.run([sys.executable, '-c', 'import signal; print(signal.getsignal(2))'],
                           preexec_fn=run_mod._die_with_parent, capture_output=True, text=True,
                           timeout=60)
    finally:
        signal.signal(signal.SIGINT, old)
    assert 'default_int_handler' in r.stdout, r


def test_pam_sim_warns_before_a_run_whose_reference_leaves_the_joint_limits(tmp_path):
    r = subprocess.run([sys.executable, '-m', 'pam_control.cli.sim', 'physical_step', '--set',
                        'limits.position=[-0.42,0.42]', '--set', 'sim.duration=2.0',
                        '--no-plots', '--out', str(tmp_path / 'x')], capture_output=True,
                       text=True, timeout=120)
    assert r.returncode == 0, r.stderr
    assert r.stderr.startswith('pam-sim: warning: physical_step: y_r leaves the position limits '
                               '[-0.42, 0.42] rad at t = 1.257 s'), r.stderr
    r = subprocess.run([sys.executable, '-m', 'pam_control.cli.sim', 'physical_step',
                        '--set', 'sim.duration=2.0', '--no-plots', '--out', str(tmp_path / 'y')],
                       capture_output=True, text=True, timeout=120)
    assert r.returncode == 0 and 'warning' not in r.stderr, r.stderr


def test_pam_run_takes_the_node_limits_from_set_and_params_files():
    import pytest

    from pam_control.cli.run import _node_limits
    from pam_control.core.errors import ConfigError
    assert _node_limits(['node.position_limits=[-0.4, 0.3]', 'node.velocity_limit=2',
                         'controller.gains.c1=2.0']) == ((-0.4, 0.3), 2.0)
    assert _node_limits([]) == (None, None)
    with pytest.raises(ConfigError, match='lower 1.0 must be below upper 0.0'):
        _node_limits(['node.position_limits=[1, 0]'])
    with pytest.raises(ConfigError, match=r'expected \[lower, upper\]'):
        _node_limits(['node.position_limits=0.4'])


def test_help_into_a_closed_pipe_ends_quietly():
    # `ros2 run pam_control plant_sim --help | head -2`: the reader gone before the help is
    # written; seen as a BrokenPipeError traceback from every executable. The read end is
    # closed before the child starts, so the first write fails (whatever the text's length)
    import os
    for module in ('pam_control.nodes.plant_sim', 'pam_control.nodes.adaptive_controller',
                   'pam_control.nodes.recorder', 'pam_control.nodes.replay',
                   'pam_control.cli.sim', 'pam_control.cli.run', 'pam_control.cli.check_driver'):
        r, w = os.pipe()
        os.close(r)
        try:
            p = subprocess.run([sys.executable, '-m', module, '--help'], stdout=w,
                               stderr=subprocess.PIPE, text=True, timeout=120)
        finally:
            os.close(w)
        assert 'Traceback' not in p.stderr and 'BrokenPipe' not in p.stderr, (module, p.stderr)
        # 141 (128 + SIGPIPE); argparse's own --help swallows the write's error and exits 0
        assert p.returncode in (0, 141), (module, p.returncode, p.stderr)
