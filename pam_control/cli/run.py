"""pam-run: start plant_sim, adaptive_controller and reference as separate processes, no ROS CLI.

    pam-run case1_sin --duration 20 --out results/run
    pam-run physical_sin --mode wall --duration 20 --out results/wall
    pam-run case1_sin --set controller.gains.c1=2.0 --out results/c1

Writes ``params.yaml`` (ROS params-file form) and one log per node into --out, runs the loop
until the plant has simulated --duration seconds, then stops every node with SIGINT (SIGTERM,
then SIGKILL, if one hangs). Ctrl-C, SIGTERM, an error or a node that dies stops them all too;
the nodes also get SIGTERM from the kernel if pam-run itself is killed (PR_SET_PDEATHSIG), so no
process is left behind. Each run gets its own ROS_DOMAIN_ID unless one is set.
"""

from __future__ import annotations

import argparse
import ctypes
import json
import os
import signal
import subprocess
import sys
import time
from pathlib import Path
from typing import Any

import yaml

from pam_control.bag_io import BagError, role, stored_counts
from pam_control.core.errors import ConfigError
from pam_control.core.config.registry import float_parameter_names, mode_parameters
from pam_control.core.control.limits import check_position_limits
from pam_control.core.config.scenario import (limit_warning, load_scenario, params_file_overrides,
                                              parse_override)
from pam_control.process import pipe_safe
from pam_control.cli import add_out, add_params_file, add_set

NODES = ('plant_sim', 'adaptive_controller', 'reference', 'recorder')
#: ROS_DOMAIN_IDs that are safe on Linux: the DDS ports of the others reach into the kernel's
#: ephemeral port range (ROS 2 docs, "The ROS_DOMAIN_ID"). pam-run picks from the first 60
#: (1-60), the DDS tests from the rest (61-101, 215-232), so the two never meet.
SAFE_DOMAIN_IDS = tuple(range(0, 102)) + tuple(range(215, 233))
LAUNCHER_DOMAINS = SAFE_DOMAIN_IDS[1:61]
TEST_DOMAINS = SAFE_DOMAIN_IDS[61:]
#: a topic each node of the loop always publishes in lockstep: the recorder of pam-run --record
#: waits until it has matched them (and what the graph then shows of the nodes' others)
_NODE_TOPICS = {'plant_sim': ('valve_applied', '/clock'), 'adaptive_controller':
                ('controller_state',), 'reference': ('reference',),
                'excitation': ('valve_command_stamped',)}


def node_params(scenario: str, mode: str, duration: float, overrides: list[str],
                extra: dict[str, dict[str, Any]] | None = None) -> dict[str, Any]:
    """The params file of one run: the scenario for all nodes, mode-specific settings each."""
    common: dict[str, Any] = {'scenario': scenario}
    floats = _float_keys(scenario)
    for text in overrides:
        key, value = parse_override(text)
        if key in floats and isinstance(value, int) and not isinstance(value, bool):
            value = float(value)        # ROS takes a parameter's type from its default
        common[key] = value
    follow = mode_parameters(mode)
    out: dict[str, Any] = {
        '/**': {'ros__parameters': common},
        'plant_sim': {'ros__parameters': {'node.mode': mode, 'node.duration': float(duration)}},
        **{n: {'ros__parameters': dict(follow[n])}
           for n in ('adaptive_controller', 'reference', 'excitation')},
    }
    # reference windows of 12 samples, one per control period, sent every 10 periods: each
    # step's exact y_r is there before the step (off the lockstep critical path)
    rate = float((extra or {}).get('plant_sim', {}).get(
        'node.control_rate', common.get('node.control_rate', 1000.0)))
    out['reference']['ros__parameters'].update({'node.point_period': 1.0 / rate,
                                                'node.rate': rate / 10.0, 'node.points': 12})
    for node, params in (extra or {}).items():
        out.setdefault(node, {'ros__parameters': {}})['ros__parameters'].update(params)
    return out


def _float_keys(scenario: str) -> set[str]:
    """Dotted names of every float parameter the nodes declare for this scenario."""
    return float_parameter_names(load_scenario(scenario))


def child_env(domain_id: int | None = None) -> dict[str, str]:
    """Environment of a node process: the wheels' bootstrap marker removed (so the child sets its
    own library path), discovery on localhost only, a domain id of its own."""
    env = dict(os.environ)
    env.pop('_ROS_WHEELS_BOOTSTRAP_COMPLETE', None)
    env.setdefault('ROS_AUTOMATIC_DISCOVERY_RANGE', 'LOCALHOST')
    if domain_id is not None:
        env['ROS_DOMAIN_ID'] = str(domain_id)
    elif 'ROS_DOMAIN_ID' not in env:
        env['ROS_DOMAIN_ID'] = str(LAUNCHER_DOMAINS[os.getpid() % len(LAUNCHER_DOMAINS)])
    env.setdefault('PYTHONUNBUFFERED', '1')
    return env


def _die_with_parent() -> None:
    os.setpgrp()                       # our own group: a terminal's Ctrl-C reaches pam-run only
    # pam-run stops its nodes with SIGINT: a pam-run started with it ignored (nohup, `&` in a
    # script) must not pass that on, or no node would ever shut down cleanly
    signal.signal(signal.SIGINT, signal.SIG_DFL)
    try:
        libc = ctypes.CDLL('libc.so.6', use_errno=True)
        libc.prctl(1, signal.SIGTERM)  # PR_SET_PDEATHSIG
    except OSError:
        pass


def start_node(name: str, params_file: Path, log: Path, env: dict[str, str],
               remaps: list[str] | None = None, args: list[str] | None = None,
               more_params: tuple[Path, ...] = ()) -> subprocess.Popen[bytes]:
    """Start one node executable (or ``loop``, the composed one) as its own process, output to
    ``log``; ``more_params`` are params files read after ``params_file`` (later ones win)."""
    cmd = [sys.executable, '-m', f'pam_control.nodes.{name}', *(args or []), '--ros-args',
           '--params-file', str(params_file)]
    for extra in more_params:
        cmd += ['--params-file', str(extra)]
    for r in remaps or []:
        cmd += ['-r', r]
    fh = log.open('wb')
    return subprocess.Popen(cmd, stdout=fh, stderr=subprocess.STDOUT, env=env,
                            preexec_fn=_die_with_parent)


def stop_all(procs: dict[str, subprocess.Popen[bytes]], grace: float = 5.0) -> None:
    """SIGINT every node, then SIGTERM, then SIGKILL whatever is still alive."""
    for sig, wait in ((signal.SIGINT, grace), (signal.SIGTERM, 2.0), (signal.SIGKILL, 2.0)):
        alive = [p for p in procs.values() if p.poll() is None]
        if not alive:
            return
        for p in alive:
            try:
                os.killpg(p.pid, sig)
            except ProcessLookupError:
                pass
        end = time.monotonic() + wait
        for p in alive:
            try:
                p.wait(timeout=max(0.0, end - time.monotonic()))
            except subprocess.TimeoutExpired:
                pass


class _Stop(Exception):
    pass


def _node_limits(overrides: list[str]) -> tuple[tuple[float, float] | None, float | None]:
    """node.position_limits and node.velocity_limit among ``key=value`` overrides (the last
    one wins; None: not given)."""
    position: tuple[float, float] | None = None
    velocity: float | None = None
    for text in overrides:
        key, value = parse_override(text)
        if key == 'node.position_limits':
            if not (isinstance(value, list) and len(value) == 2):
                raise ConfigError(key, f'expected [lower, upper], got {value!r}')
            position = (float(value[0]), float(value[1]))
            check_position_limits(position, key)
        elif key == 'node.velocity_limit':
            velocity = float(value)
    return position, velocity


def _recorder_params(bag: Path, scenario: str, mode: str, overrides: list[str],
                     params_files: tuple[Path, ...], storage: str, excite: bool,
                     composed: bool) -> dict[str, Any]:
    """The recorder's parameters for a run: where, how (its QoS, the hold) and what the run
    was (custom_data)."""
    # lockstep, a process a node: the plant waits for the recorder's joint_states
    # subscription, which the recorder makes once it has matched every other node's
    # publishers, so the bag holds the run from step 0 (a recorder that matched the
    # controller 0.9 s late lost 882 commands). Composed, the process's own delivery
    # (intra-process) is wired once, to the subscriptions that exist at the start
    hold = ({'hold': 'joint_states', 'hold_until': list(_NODE_TOPICS['plant_sim']) + [
        t for n in (('excitation',) if excite else ('adaptive_controller', 'reference'))
        for t in _NODE_TOPICS[n]]} if mode == 'lockstep' and not composed else {})
    # wall mode's control QoS is best effort: a reliable subscription would match nothing
    best_effort = mode == 'wall' and 'node.loop_qos=reliable' not in overrides
    return {'output': str(bag.resolve()), 'storage': storage,
            **mode_parameters(mode)['recorder'],
            'qos': 'best_effort' if best_effort else 'reliable', **hold,
            'custom_data': json.dumps({
                'scenario': scenario, 'mode': mode, 'overrides': json.dumps(overrides),
                'params_files': json.dumps([str(p) for p in params_files]),
                'excite': str(excite).lower()})}


def _watch(procs: dict[str, subprocess.Popen[bytes]], log_of: dict[str, Path], limit: float,
           stopped: list[str], composed: bool) -> int:
    """Until the plant (or the composed loop) ends: 0 when it ended well; 1 when it failed, a
    node died or the run overran ``limit`` (monotonic); _Stop on a signal."""
    while True:
        if stopped:
            raise _Stop(stopped[0])
        rc = procs['plant_sim'].poll()
        if rc is not None:
            if rc != 0:
                print(f'pam-run: {"loop" if composed else "plant_sim"} exited with {rc}; '
                      f'see {log_of["plant_sim"]}', file=sys.stderr)
                return 1
            return 0
        # the plant (or the composed loop) ending is the normal end, seen above on the next
        # pass: it may exit between the two polls, and then it has not died
        dead = [n for n, p in procs.items() if n != 'plant_sim' and p.poll() is not None]
        if dead:
            print(f'pam-run: {dead[0]} died (exit {procs[dead[0]].returncode}); stopping; '
                  f'see {log_of[dead[0]]}', file=sys.stderr)
            return 1
        if time.monotonic() > limit:
            print('pam-run: the run did not finish in time; stopping', file=sys.stderr)
            return 1
        time.sleep(0.05)


def _stop_recorder_last(procs: dict[str, subprocess.Popen[bytes]], out: Path) -> bool:
    """Every node stopped, the recorder last, once nothing publishes any more. False when the
    recorder did not exit cleanly."""
    rec = procs.pop('recorder', None)
    stop_all(procs)
    if rec is None:
        return True
    stop_all({'recorder': rec}, grace=15.0)
    if rec.returncode not in (0, None):
        print(f'pam-run: recorder exited with {rec.returncode}; see {out}/recorder.log',
              file=sys.stderr)
        return False
    return True


def run(scenario: str, out: Path, duration: float, mode: str, overrides: list[str],
        timeout: float | None = None, extra: dict[str, dict[str, Any]] | None = None,
        domain_id: int | None = None, record: bool = False, storage: str = 'mcap',
        composed: bool = False, excite: bool = False, params_files: tuple[Path, ...] = (),
        dds_delivery: bool = False
        ) -> int:
    """Run the loop; return 0 when the plant finished its duration, non-zero otherwise.

    With ``record`` a recorder writes every loop topic to ``out/bag`` (the plant waits for it
    in lockstep), and is stopped last, so the bag holds the whole run. With ``composed`` the
    nodes (recorder included) are one process, ``loop`` (log: ``out/loop.log``), on one
    executor; otherwise each is its own process. With ``excite`` the excitation node takes
    the controller's place (no controller, no reference), composed too. ``params_files``
    (ROS params files, e.g. pam-identify's) are given to every node after the run's own
    params.yaml.
    """
    params_files = tuple(Path(p).resolve() for p in params_files)
    from_files = [o for f in params_files for o in params_file_overrides(f)]
    sc = load_scenario(scenario, [o for o in [*overrides, *from_files]
                                  if o.split('=', 1)[0].split('.')[0] in
                                  ('plant', 'controller', 'reference', 'excitation')])  # early
    if not excite:
        warn = limit_warning(sc, duration, *_node_limits([*from_files, *overrides]))
        if warn is not None:
            print(f'pam-run: warning: {sc.name}: {warn}', file=sys.stderr)
    out.mkdir(parents=True, exist_ok=True)
    params_file = out / 'params.yaml'
    extra = dict(extra or {})
    extra['plant_sim'] = {'node.stats_file': str((out / 'loop_stats.json').resolve()),
                          **extra.get('plant_sim', {})}
    if record:
        if (out / 'bag').exists():
            raise ConfigError('--record', f'{out / "bag"} exists; a bag is never overwritten')
        extra['plant_sim'].setdefault('node.wait_for_subscribers', 2)
        extra['recorder'] = _recorder_params(out / 'bag', scenario, mode, overrides,
                                             params_files, storage, excite, composed)
    params_file.write_text(yaml.safe_dump(node_params(scenario, mode, duration, overrides,
                                                      extra), sort_keys=False))
    env = child_env(domain_id)
    procs: dict[str, subprocess.Popen[bytes]] = {}

    stopped: list[str] = []

    def on_signal(signum: int, frame: Any) -> None:
        # a flag, not an exception: raised inside a finalizer, an exception would be swallowed
        stopped.append(signal.Signals(signum).name)

    old = {s: signal.signal(s, on_signal) for s in (signal.SIGINT, signal.SIGTERM)}
    code = 0
    try:
        if composed:        # one process; it ends itself with the plant's duration
            procs['plant_sim'] = start_node(
                'loop', params_file, out / 'loop.log', env, more_params=params_files,
                args=(['--record'] if record else []) + (['--excite'] if excite else [])
                + (['--dds-delivery'] if dds_delivery else []))
            record = False
        else:
            # controller and reference first, so the plant's first sample finds them listening
            loop = ('excitation',) if excite else ('adaptive_controller', 'reference')
            names = (('recorder',) if record else ()) + loop + ('plant_sim',)
            for name in names:
                procs[name] = start_node(name, params_file, out / f'{name}.log', env,
                                         more_params=params_files)
        log_of = {n: out / ('loop.log' if composed else f'{n}.log') for n in procs}
        code = _watch(procs, log_of, time.monotonic() + (
            timeout if timeout is not None else 60.0 + 3.0 * duration), stopped, composed)
    except _Stop as exc:
        print(f'pam-run: {exc}; stopping the nodes', file=sys.stderr)
        code = 130
    finally:
        if not _stop_recorder_last(procs, out):
            code = code or 1
        for s, h in old.items():
            signal.signal(s, h)
    if record and code == 0:
        short = bag_shortfall(out / 'bag', out / 'loop_stats.json')
        if short:
            print(f'pam-run: warning: the bag lacks {short} (the recorder matched them late; '
                  'see docs/bags.md)', file=sys.stderr)
    return code


def bag_shortfall(bag: Path, stats_file: Path) -> str:
    """What a recorded run's bag lacks of what the plant published and received ('' when
    nothing, or when either file cannot be read: the run has said why already)."""
    try:
        counts = stored_counts(bag)
        st = json.loads(stats_file.read_text())
    except (BagError, OSError, ValueError):
        return ''
    have = {role(t): n for t, n in counts.items()}
    commands = max(have.get('valve_command', 0), have.get('valve_command_stamped', 0))
    gaps = [f'{want - got} of {want} {what}' for what, got, want in (
        ('joint states', have.get('joint_states', 0), st['joint_states_published']),
        ('commands', commands, st['commands_received'])) if got < want]
    return ' and '.join(gaps)


@pipe_safe
def main(argv: list[str] | None = None) -> int:
    """Entry point of pam-run."""
    ap = argparse.ArgumentParser(prog='pam-run', description=__doc__,
                                 formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument('scenario', nargs='?', default='case1_sin')
    ap.add_argument('--duration', type=float, default=None,
                    help="simulated seconds (default 20; with --excite the experiment's "
                         'excitation.duration plus 1 s)')
    ap.add_argument('--mode', choices=('lockstep', 'wall'), default='lockstep')
    add_out(ap)
    add_set(ap, 'parameter for every node, e.g. controller.gains.c1=2.0')
    ap.add_argument('--record', action='store_true', help='record every loop topic to OUT/bag')
    ap.add_argument('--storage', choices=('mcap', 'sqlite3'), default='mcap')
    ap.add_argument('--report', action='store_true',
                    help='with --record: render figures and metrics from the bag to OUT/report')
    ap.add_argument('--composed', action='store_true',
                    help='every node in one process (the loop executable), on one executor')
    ap.add_argument('--dds-delivery', action='store_true',
                    help='with --composed: the nodes deliver to each other through DDS, not '
                         'intra-process (slower; for comparison)')
    ap.add_argument('--excite', action='store_true',
                    help='the excitation experiment (excitation.*) instead of the controller: '
                         'record it with --record, then pam-identify OUT/bag')
    add_params_file(ap, 'a ROS params file for the nodes, after the scenario (e.g. the '
                        'controller file pam-identify writes); repeatable')
    args = ap.parse_args(argv)
    if args.dds_delivery and not args.composed:
        ap.error('--dds-delivery is an option of --composed')
    if args.excite and args.report:
        ap.error('--report renders a controller run; for an excitation run use pam-identify')
    try:
        duration = args.duration
        if duration is None:
            duration = (load_scenario(args.scenario).excitation.duration + 1.0 if args.excite
                        else 20.0)
        if duration <= 0:
            ap.error('--duration must be > 0')
        code = run(args.scenario, args.out, duration, args.mode, args.overrides,
                   record=args.record or args.report, storage=args.storage,
                   composed=args.composed, excite=args.excite,
                   params_files=tuple(args.params_files), dds_delivery=args.dds_delivery)
    except ConfigError as exc:
        print(f'pam-run: configuration error: {exc}', file=sys.stderr)
        return 2
    stats = args.out / 'loop_stats.json'
    if stats.exists():
        st = json.loads(stats.read_text())
        print(f'pam-run: {st["sim_time_s"]:.3f} s simulated, {st["joint_states_published"]} '
              f'joint states, {st["commands_received"]} commands, {st["commands_lost"]} lost, '
              f'latency p50 {st["latency_p50_ms"] or float("nan"):.3f} ms')
    print(f'pam-run: {"done" if code == 0 else "stopped"}; params, logs and loop_stats.json '
          f'in {args.out}' + (f', bag in {args.out / "bag"}' if args.record or args.report
                              else ''))
    if code == 0 and args.report:
        from pam_control.cli.report import main as report
        code = report([str(args.out / 'bag'), '--out', str(args.out / 'report')])
    return code


if __name__ == '__main__':
    sys.exit(main())
