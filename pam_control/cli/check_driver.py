"""pam-check-driver: does a valve driver meet the contract the controller assumes?

    pam-check-driver --max-voltage 0.5
    pam-check-driver --max-voltage 0.5 --namespace /rig --json report.json

Runs against any driver that claims plant_sim's contract (docs/nodes.md: ``joint_states``,
``valve_command_stamped``, ``valve_applied``, ``valve_applied_stamped``): plant_sim, valve_driver,
or a lab's own. It refuses to run, with the reason (exit 3), unless the joint is still; it never
commands more than ``--max-voltage`` in magnitude, in a short pattern (steps of 1/4, 1/2 and all
of it, both signs, 0.25 s each), and ends by letting the driver's watchdog take the valve to its
safe voltage. Checks, each PASS or FAIL with its figures:

- rate: joint_states' rate and the jitter of their stamps;
- qos: one joint_states publisher; a command subscription a best-effort publisher (the
  controller's) reaches;
- applied: valve_applied present, and each voltage applied the command it answers or its
  saturation;
- delay: the loop delay, a command's stamp to the valve_applied_stamped that answers it;
- old command: a command answering a joint state older than ``--old-age`` is not applied;
- out of order: a command older than one already sent is not applied;
- watchdog: when commands stop, the applied voltage leaves the last command within
  ``--max-watchdog``;
- lifecycle: where the driver's node offers lifecycle services, it reports itself active.

``--contract ros2_control``: joint_state_broadcaster's ``/joint_states`` and a
forward_command_controller's ``--command-topic``; rate, qos and lifecycle only (that contract has
no stamps and no applied voltage: the other checks are not applicable, and nothing is commanded).

Exit 0 only when every check passes; 1 names the failed ones; 3 a refusal (the joint not
still, no driver, no --max-voltage); 2 a bad option.
"""

from __future__ import annotations

import argparse
import json
import math
import sys
import time
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from pam_control.cli import interruptible
from pam_control.core.errors import ConfigError

JOINT = 'pam_joint'


@dataclass
class Check:
    name: str
    ok: bool
    detail: str
    figures: dict[str, Any] = field(default_factory=dict)
    applicable: bool = True      # false: not part of the contract checked (not a failure)


# -- the analyses (no ROS) -------------------------------------------------------------------
def rate_check(stamps: list[float], max_jitter_periods: float) -> Check:
    """joint_states' rate and the jitter of their stamps (p99 of |interval - median|)."""
    if len(stamps) < 20:
        return Check('rate', False, f'only {len(stamps)} joint states in the window')
    d = sorted(b - a for a, b in zip(stamps, stamps[1:]))
    period = d[len(d) // 2]
    if period <= 0.0:
        return Check('rate', False, 'joint_states stamps do not advance')
    dev = sorted(abs(x - period) for x in d)
    p99 = dev[min(len(dev) - 1, int(0.99 * len(dev)))]
    rate = (len(stamps) - 1) / (stamps[-1] - stamps[0])
    ok = p99 <= max_jitter_periods * period
    return Check('rate', ok, f'{rate:.1f} Hz, stamp jitter p99 {1e3 * p99:.3f} ms '
                 f'({p99 / period:.2f} periods; at most {max_jitter_periods})',
                 {'rate_hz': rate, 'period_s': period, 'jitter_p99_s': p99})


def applied_check(pairs: list[tuple[float, float]], answered: float, plain: list[float],
                  sent: set[float]) -> Check:
    """valve_applied: each (command, applied) pair equal, or the command saturated (the same
    sign, smaller, one level per sign); at least 80 % of the commands answered."""
    if not plain and not pairs:
        return Check('applied', False, 'no valve_applied (nor valve_applied_stamped) received')
    if not pairs:
        bad = [a for a in plain if a not in sent]
        return Check('applied', False, 'no valve_applied_stamped: the applied voltage cannot be '
                     f'paired with its command ({len(bad)} of {len(plain)} values sent by no '
                     'command)')
    levels: dict[bool, set[float]] = {True: set(), False: set()}
    bad = 0
    for v, a in pairs:
        if a == v:
            continue
        if a != 0.0 and (a > 0) == (v > 0) and abs(a) < abs(v):
            levels[a > 0].add(a)
        else:
            bad += 1
    sat = [x for s in levels.values() for x in s]
    ok = bad == 0 and all(len(s) <= 1 for s in levels.values()) and answered >= 0.8
    return Check('applied', ok, f'{len(pairs)} commands answered ({100 * answered:.0f} %), '
                 f'{bad} applied neither as sent nor saturated'
                 + (f', saturated at {sorted(sat)} V' if sat else ''),
                 {'answered_fraction': answered, 'mismatched': bad, 'saturation': sat})


def delay_check(delays: list[float], period: float, max_periods: float) -> Check:
    if not delays:
        return Check('delay', False, 'no valve_applied_stamped answered a command')
    d = sorted(delays)
    p50, p99 = d[len(d) // 2], d[min(len(d) - 1, int(0.99 * len(d)))]
    ok = p99 <= max_periods * period
    return Check('delay', ok, f'command stamp to applied: p50 {1e3 * p50:.2f} ms, p99 '
                 f'{1e3 * p99:.2f} ms ({p99 / period:.1f} periods; at most {max_periods})',
                 {'p50_s': p50, 'p99_s': p99})


# -- the run over ROS ------------------------------------------------------------------------
def parser() -> argparse.ArgumentParser:
    ap = argparse.ArgumentParser(prog='pam-check-driver', description=__doc__,
                                 formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument('--max-voltage', type=float,
                    help='the largest |voltage| the test pattern may command [V] (required)')
    ap.add_argument('--namespace', default='', help="the driver's namespace (default: none)")
    ap.add_argument('--joint', default=JOINT, help='the joint (default %(default)s)')
    ap.add_argument('--timeout', type=float, default=15.0,
                    help="the longest wait for the driver's joint_states [s]")
    ap.add_argument('--still-velocity', type=float, default=0.05,
                    help='the joint is still when |x2| stays below this [rad/s]')
    ap.add_argument('--still-position', type=float, default=0.01,
                    help='... and x1 moves less than this over 1 s [rad]')
    ap.add_argument('--settle', type=float, default=0.0,
                    help='wait up to this long for the joint to be still before refusing [s]')
    ap.add_argument('--max-jitter-periods', type=float, default=2.0)
    ap.add_argument('--max-delay-periods', type=float, default=5.0)
    ap.add_argument('--old-age', type=float, default=0.2,
                    help='the age of the old command that must be rejected [s]')
    ap.add_argument('--max-watchdog', type=float, default=1.0,
                    help='the longest time from the last command to the safe voltage [s]')
    ap.add_argument('--contract', choices=('topics', 'ros2_control'), default='topics',
                    help="topics: plant_sim's (docs/nodes.md); ros2_control: joint_state_"
                         'broadcaster and a forward_command_controller (docs/ros2_control.md)')
    ap.add_argument('--command-topic', default='/valve_controller/commands',
                    help="ros2_control: the forward_command_controller's commands")
    ap.add_argument('--json', type=Path, help='write the report here as JSON')
    return ap


def _topic(ns: str, name: str) -> str:
    return f'{ns.rstrip("/")}/{name}' if ns else name


@interruptible('pam-check-driver')
def main(argv: list[str] | None = None) -> int:
    args = parser().parse_args(argv)
    if args.max_voltage is None:
        print('pam-check-driver: refusing to run: --max-voltage is missing (the largest '
              '|voltage| the rig may take while the checks command it)', file=sys.stderr)
        return 3
    if not (math.isfinite(args.max_voltage) and args.max_voltage > 0.0):
        raise ConfigError('--max-voltage', f'{args.max_voltage}: a positive voltage')
    import rclpy
    from rclpy.executors import SingleThreadedExecutor
    rclpy.init(args=None)
    try:
        return _run(args, rclpy, SingleThreadedExecutor)
    finally:
        rclpy.try_shutdown()


def _run(args: argparse.Namespace, rclpy: Any, executor_cls: Any) -> int:
    from rclpy.qos import QoSProfile, ReliabilityPolicy, HistoryPolicy
    from sensor_msgs.msg import JointState
    from std_msgs.msg import Float64

    from pam_control.bag_io import stamp_ns

    qos = QoSProfile(depth=5, reliability=ReliabilityPolicy.BEST_EFFORT,
                     history=HistoryPolicy.KEEP_LAST)
    node = rclpy.create_node('pam_check_driver')
    ex = executor_cls()
    ex.add_node(node)
    ns, joint = args.namespace, args.joint
    r2c = args.contract == 'ros2_control'
    t_js = _topic(ns, 'joint_states')
    t_cmd = args.command_topic if r2c else _topic(ns, 'valve_command_stamped')
    t_app, t_apps = _topic(ns, 'valve_applied'), _topic(ns, 'valve_applied_stamped')
    js: list[tuple[float, int, float, float]] = []          # rx, stamp ns, x1, x2
    applied: list[tuple[float, float]] = []                  # rx, u
    applied_st: list[tuple[float, int, float]] = []          # rx, stamp ns, u
    state = {'level': None}
    sent: dict[int, float] = {}                              # stamp ns -> v
    sent_at: dict[int, float] = {}
    pub = node.create_publisher(JointState, t_cmd, qos)

    def command(stamp: int, v: float) -> None:
        m = JointState()
        m.header.stamp.sec, m.header.stamp.nanosec = divmod(stamp, 1_000_000_000)
        m.name = [joint]
        m.effort = [v]
        pub.publish(m)
        sent.setdefault(stamp, v)
        sent_at.setdefault(stamp, time.time())

    def on_js(m: JointState) -> None:
        try:
            i = list(m.name).index(joint)
        except ValueError:
            return
        x1 = m.position[i] if i < len(m.position) else math.nan
        x2 = m.velocity[i] if i < len(m.velocity) else 0.0
        s = stamp_ns(m.header.stamp)
        js.append((time.time(), s, x1, x2))
        if state['level'] is not None:
            command(s, state['level'])

    def on_applied(m: Float64) -> None:
        applied.append((time.time(), m.data))

    def on_applied_st(m: JointState) -> None:
        if m.effort:
            applied_st.append((time.time(), stamp_ns(m.header.stamp), m.effort[0]))

    node.create_subscription(JointState, t_js, on_js, qos)
    node.create_subscription(Float64, t_app, on_applied, qos)
    node.create_subscription(JointState, t_apps, on_applied_st, qos)

    def spin(seconds: float, until: Any = None) -> None:
        end = time.monotonic() + seconds
        while time.monotonic() < end and not (until and until()):
            ex.spin_once(timeout_sec=0.005)

    print(f'pam-check-driver: waiting for {t_js} with {joint!r} (at most {args.timeout} s)',
          flush=True)
    spin(args.timeout, lambda: len(js) >= 20)
    if len(js) < 20:
        print(f'pam-check-driver: refusing to run: no joint_states with {joint!r} on {t_js} '
              f'within {args.timeout} s', file=sys.stderr)
        return 3
    settle_end = time.monotonic() + args.settle
    while True:                 # 1 s windows until one is still, or --settle is over
        n0 = len(js)
        spin(1.0)
        window = js[n0:] or js[-1:]
        x1s = [r[2] for r in window]
        vmax = max(abs(r[3]) for r in window)
        span = max(x1s) - min(x1s)
        still = all(map(math.isfinite, x1s)) and vmax <= args.still_velocity and \
            span <= args.still_position
        if still or time.monotonic() >= settle_end:
            break
    if not still:
        print(f'pam-check-driver: refusing to run: the joint is not still (|x2| up to '
              f'{vmax:.4f} rad/s, x1 moved {span:.4f} rad in 1 s; limits '
              f'{args.still_velocity} rad/s, {args.still_position} rad)', file=sys.stderr)
        return 3
    checks: list[Check] = []
    checks.append(rate_check([1e-9 * r[1] for r in window], args.max_jitter_periods))
    period = checks[0].figures.get('period_s', 0.01)

    # QoS: what the graph says of the driver's endpoints
    pubs = [i for i in node.get_publishers_info_by_topic(_absolute(node, t_js))
            if i.node_name != 'pam_check_driver']
    subs = [i for i in node.get_subscriptions_info_by_topic(_absolute(node, t_cmd))
            if i.node_name != 'pam_check_driver']
    problems = []
    if len(pubs) != 1:
        problems.append(f'{len(pubs)} joint_states publishers, not 1')
    if not subs:
        problems.append(f'no subscription on {t_cmd}')
    for s in subs:
        if not r2c and s.qos_profile.reliability != ReliabilityPolicy.BEST_EFFORT:
            problems.append(f'{s.node_name} subscribes {t_cmd} reliable: a best-effort '
                            'controller never reaches it')
    how = (f'{t_cmd} subscribed by {", ".join(sorted({x.node_name for x in subs}))}'
           if r2c else 'commands subscribed best effort')
    checks.append(Check('qos', not problems, '; '.join(problems) or (
        f'joint_states from {pubs[0].node_name} '
        f'({pubs[0].qos_profile.reliability.name.lower()}); {how}'),
        {'driver_node': pubs[0].node_name if pubs else ''}))
    if r2c:
        # ros2_control's topics carry no stamp and no applied voltage: what the hardware
        # interface does with an old command, or when commands stop, cannot be seen from them
        why = ('n/a: the ros2_control contract has no stamps and no applied voltage; the '
               'hardware interface must check them itself')
        for name in ('applied', 'delay', 'old command', 'out of order', 'watchdog'):
            checks.append(Check(name, True, why, applicable=False))
        checks.append(_lifecycle(node, ex, pubs[0] if pubs else None))
        return _report(args, node, checks)

    # the pattern: each level held 0.25 s, every joint state answered
    m = args.max_voltage
    for level in (0.25 * m, -0.25 * m, 0.5 * m, -0.5 * m, m, -m, 0.25 * m):
        state['level'] = level
        spin(0.25)
    pairs: list[tuple[float, float]] = []
    delays: list[float] = []
    seen: set[int] = set()
    for rx, s, a in applied_st:
        if s in sent and s not in seen:
            seen.add(s)
            pairs.append((sent[s], a))
            delays.append(rx - 1e-9 * s)
    answered = len(seen) / max(1, len(sent))
    checks.append(applied_check(pairs, answered, [a for _, a in applied], set(sent.values())))
    checks.append(delay_check(delays, period, args.max_delay_periods))

    # an old command: a joint state's stamp, answered --old-age later (in order: newer than any
    # command sent), with a voltage of its own; then an out-of-order one
    level = 0.25 * m
    state['level'] = None
    spin(0.02)
    mark = len(js)
    spin(1.0, lambda: len(js) > mark)
    old = js[-1][1]
    spin(args.old_age)
    v_old = -0.625 * m
    t_old = time.time()
    command(old, v_old)
    hold = max(0.05, 5 * period)       # no newer command for a while: one applied would show
    spin(hold)
    state['level'] = level
    spin(0.3)
    checks.append(_rejected('old command', f'a command {args.old_age} s old', applied,
                            applied_st, v_old, old, t_old))
    # out of order: the latest joint state answered, then the one before it
    mark = len(js)
    state['level'] = None
    spin(1.0, lambda: len(js) >= mark + 2)
    s_prev, s_new = js[-2][1], js[-1][1]
    command(s_new, level)
    v_ooo = 0.375 * m
    t_ooo = time.time()
    spin(0.0005)
    command(s_prev, v_ooo)
    spin(hold)
    state['level'] = level
    spin(0.3)
    checks.append(_rejected('out of order', 'a command older than one already sent', applied,
                            applied_st, v_ooo, s_prev, t_ooo))

    # the watchdog: commands stop; the applied voltage must leave the last command
    state['level'] = None
    t_stop = time.time()
    last = applied[-1][1] if applied else level     # the last command as applied (saturated)
    spin(args.max_watchdog + 0.5, lambda: any(rx > t_stop and a != last
                                              for rx, a in applied[-50:]))
    after = [(rx, a) for rx, a in applied if rx > t_stop]
    left = next(((rx, a) for rx, a in after if a != last), None)
    if not applied:
        checks.append(Check('watchdog', False, 'no valve_applied: the safe voltage cannot be '
                            'seen'))
    elif left is None:
        checks.append(Check('watchdog', False, f'commands stopped; {len(after)} valve_applied '
                            f'later, still the last command {last} V after '
                            f'{args.max_watchdog + 0.5} s'))
    else:
        dt = left[0] - t_stop
        checks.append(Check('watchdog', dt <= args.max_watchdog,
                            f'the safe voltage {left[1]} V {dt:.3f} s after the last command '
                            f'(at most {args.max_watchdog} s)', {'time_s': dt,
                                                                 'safe_voltage': left[1]}))
    checks.append(_lifecycle(node, ex, pubs[0] if pubs else None))
    return _report(args, node, checks)


def _report(args: argparse.Namespace, node: Any, checks: list[Check]) -> int:
    ok = all(c.ok for c in checks)
    for c in checks:
        print(f'{"N/A " if not c.applicable else "PASS" if c.ok else "FAIL"}  {c.name}: '
              f'{c.detail}')
    failed = [c.name for c in checks if not c.ok]
    done = [c for c in checks if c.applicable]
    na = len(checks) - len(done)
    print(f'pam-check-driver: {len(done) - len(failed)} of {len(done)} checks passed'
          + (f' ({na} not applicable to the {args.contract} contract)' if na else '')
          + (f'; FAILED: {", ".join(failed)}' if failed else ''), flush=True)
    if args.json is not None:
        args.json.write_text(json.dumps({'ok': ok, 'checks': [c.__dict__ for c in checks]},
                                        indent=2, default=str))
    node.destroy_node()
    return 0 if ok else 1


def _absolute(node: Any, topic: str) -> str:
    return node.resolve_topic_name(topic)


def _rejected(name: str, what: str, applied: list[tuple[float, float]],
              applied_st: list[tuple[float, int, float]], v: float, stamp: int,
              since: float) -> Check:
    """The check that a command was not applied, as valve_applied shows it."""
    if not applied and not applied_st:
        return Check(name, False, f'no valve_applied: whether {what} is rejected cannot be seen')
    took = _took(applied, applied_st, v, stamp, since)
    return Check(name, took is None, f'{what} was rejected' if took is None else
                 f'{what} was applied ({took})')


def _took(applied: list[tuple[float, float]], applied_st: list[tuple[float, int, float]],
          v: float, stamp: int, since: float) -> str | None:
    """How a command of voltage v answering stamp shows as applied, if it does."""
    if any(s == stamp and a == v for _, s, a in applied_st):
        return 'valve_applied_stamped answered it'
    n = sum(1 for rx, a in applied if rx >= since and a == v)
    return f'valve_applied showed {v} V {n} times' if n else None


def _lifecycle(node: Any, ex: Any, driver: Any) -> Check:
    """Where the driver's node offers ~/get_state: it is active."""
    if driver is None:
        return Check('lifecycle', False, 'no driver node found')
    name = f'{driver.node_namespace.rstrip("/")}/{driver.node_name}'
    services = dict(node.get_service_names_and_types())
    if f'{name}/get_state' not in services:
        return Check('lifecycle', True, f'{name} is not a managed node (not offered)')
    from lifecycle_msgs.srv import GetState
    cli = node.create_client(GetState, f'{name}/get_state')
    if not cli.wait_for_service(timeout_sec=5.0):
        return Check('lifecycle', False, f'{name}/get_state does not answer')
    fut = cli.call_async(GetState.Request())
    end = time.monotonic() + 5.0
    while not fut.done() and time.monotonic() < end:
        ex.spin_once(timeout_sec=0.05)
    if not fut.done():
        return Check('lifecycle', False, f'{name}/get_state did not answer in 5 s')
    label = fut.result().current_state.label
    return Check('lifecycle', label == 'active', f'{name} is {label}')


if __name__ == '__main__':
    raise SystemExit(main())
