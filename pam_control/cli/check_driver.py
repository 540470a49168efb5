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

Every sample is read with the DDS layer's own figures (sequence numbers, reception times), so a
sample the checker did not hear, or its own process running late, is not counted against the
driver; a timing check failed by no more than the checker's own losses or lag explain is
INCONCLUSIVE, and so is the run when the checker's own lag (the ``checker`` line) is beyond
``--max-checker-lag-periods``. A check that depends on a failed one (no command reached the
driver) is SKIP, not a second failure. Every timing figure is given as p50, p99 and max, with
its margin to the limit.

Exit 0 only when every check passes; 1 names the failed ones; 4 inconclusive (none failed, but
the checker could not judge: this machine was too busy); 3 a refusal (the joint not still, no
driver, no --max-voltage); 2 a bad option.
"""

from __future__ import annotations

import argparse
import json
import math
import sys
import time
from pathlib import Path
from typing import Any

from pam_control.core.base import set_stamp, stamp_ns
from pam_control.cli import interruptible
from pam_control.core.wire.contract import (FAIL, INCONCLUSIVE, NOT_APPLICABLE, PASS, Check, Heard,
                                            Sent, applied_check, checker_check, delay_check, pair,
                                            rate_check, rejected_check, settle, verdict_of,
                                            watchdog_check)
from pam_control.core.errors import ConfigError

JOINT = 'pam_joint'
EXIT = {PASS: 0, FAIL: 1, INCONCLUSIVE: 4}
#: the depth of the checker's readers: a burst its process was descheduled through is kept (a
#: best-effort reader of depth 5 dropped them: 62-75 % of the commands came out answered;
#: docs/protocol.md)
READ_DEPTH = 1000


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
    ap.add_argument('--max-jitter-periods', type=float, default=3.0,
                    help="p99 of the stamps' deviation from their periods (default %(default)s: "
                         "99 %% of the intervals short of the controller's input gap, "
                         'node.gap_periods 5)')
    ap.add_argument('--max-delay-periods', type=float, default=5.0,
                    help="p99 of the driver's part of the loop delay, a command sent to its "
                         "answer (default %(default)s: the contract's command age)")
    ap.add_argument('--min-answered', type=float, default=0.6,
                    help='the fraction of the commands sent in time that the driver must '
                         'answer (default %(default)s: a driver applying every other one, '
                         '50 %%, fails; the Python reference drivers answered 75-98 %% on a '
                         '2-core machine, docs/protocol.md)')
    ap.add_argument('--max-checker-lag-periods', type=float, default=3.0,
                    help="p99 of the checker's own lag beyond which it cannot judge timing "
                         '(inconclusive, exit 4; default %(default)s)')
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
    for name in ('max_jitter_periods', 'max_delay_periods', 'max_checker_lag_periods',
                 'old_age', 'max_watchdog'):
        x = getattr(args, name)
        if not (math.isfinite(x) and x > 0.0):
            raise ConfigError(f'--{name.replace("_", "-")}', f'{x}: a positive number')
    if not 0.0 < args.min_answered <= 1.0:
        raise ConfigError('--min-answered', f'{args.min_answered}: a fraction in (0, 1]')
    import rclpy
    rclpy.init(args=None)
    try:
        return _run(args)
    finally:
        rclpy.try_shutdown()


class Listener:
    """The checker's ROS side: every sample heard with its DDS figures, every command sent with
    its time; ``level`` set, each joint state heard is answered with it at once."""

    def __init__(self, args: argparse.Namespace) -> None:
        import rclpy
        from rclpy.executors import SingleThreadedExecutor
        from rclpy.qos import HistoryPolicy, QoSProfile, ReliabilityPolicy
        from sensor_msgs.msg import JointState
        from std_msgs.msg import Float64
        self._JointState = JointState
        self.node = rclpy.create_node('pam_check_driver')
        self.ex = SingleThreadedExecutor()      # (the events executor gives no message info)
        self.ex.add_node(self.node)
        ns, self.joint = args.namespace, args.joint
        self.r2c = args.contract == 'ros2_control'
        self.t_js = _topic(ns, 'joint_states')
        self.t_cmd = args.command_topic if self.r2c else _topic(ns, 'valve_command_stamped')
        self.js: list[Heard] = []
        self.applied: list[Heard] = []
        self.applied_st: list[Heard] = []
        self.sent: list[Sent] = []
        self.level: float | None = None
        send = QoSProfile(depth=5, reliability=ReliabilityPolicy.BEST_EFFORT,
                          history=HistoryPolicy.KEEP_LAST)     # the controller's
        read = QoSProfile(depth=READ_DEPTH, reliability=ReliabilityPolicy.BEST_EFFORT,
                          history=HistoryPolicy.KEEP_LAST)
        self.pub = self.node.create_publisher(JointState, self.t_cmd, send)
        n = self.node
        self.subs = [
            n.create_subscription(JointState, self.t_js, self._on_js, read),
            n.create_subscription(Float64, _topic(ns, 'valve_applied'), self._on_applied, read),
            n.create_subscription(JointState, _topic(ns, 'valve_applied_stamped'),
                                  self._on_applied_st, read)]

    @staticmethod
    def _heard(info: dict[str, Any], stamp: int, value: float, extra: float = 0.0) -> Heard:
        rx = time.time()
        recv = info.get('received_timestamp') or 0
        src = info.get('source_timestamp') or 0
        return Heard(rx, 1e-9 * recv if recv else rx, info.get('publication_sequence_number'),
                     stamp, value, extra, 1e-9 * src if src else math.nan)

    def command(self, stamp: int, v: float, heard: float) -> None:
        m = self._JointState()
        set_stamp(m.header.stamp, stamp)
        m.name = [self.joint]
        m.effort = [v]
        at = time.time()
        self.pub.publish(m)
        self.sent.append(Sent(stamp, v, at, heard))

    def _on_js(self, m: Any, info: dict[str, Any]) -> None:
        try:
            i = list(m.name).index(self.joint)
        except ValueError:
            return
        x1 = m.position[i] if i < len(m.position) else math.nan
        x2 = m.velocity[i] if i < len(m.velocity) else 0.0
        h = self._heard(info, stamp_ns(m.header.stamp), x1, x2)
        self.js.append(h)
        if self.level is not None:
            self.command(h.stamp, self.level, h.recv)

    def _on_applied(self, m: Any, info: dict[str, Any]) -> None:
        self.applied.append(self._heard(info, 0, m.data))

    def _on_applied_st(self, m: Any, info: dict[str, Any]) -> None:
        if m.effort:
            self.applied_st.append(self._heard(info, stamp_ns(m.header.stamp), m.effort[0]))

    def spin(self, seconds: float, until: Any = None) -> None:
        """Hear for ``seconds`` (or until ``until()``): one wait on the subscriptions, then every
        sample each holds taken at once. The executor's spin_once took 340-380 us a sample and
        took 2.2-2.7 k of plant_sim's 3 k samples a second, falling behind; this takes 140-150 us
        and all of them (benchmarks/check_driver_cost.py)."""
        from contextlib import ExitStack

        from rclpy.impl.implementation_singleton import rclpy_implementation as _rclpy
        end = time.monotonic() + seconds
        context = self.node.context
        with ExitStack() as stack:
            for sub in self.subs:
                stack.enter_context(sub.handle)
            stack.enter_context(context.handle)
            ws = _rclpy.WaitSet(len(self.subs), 0, 0, 0, 0, 0, context.handle)
            while time.monotonic() < end and not (until and until()):
                ws.clear_entities()
                for sub in self.subs:
                    ws.add_subscription(sub.handle)
                ws.wait(5_000_000)
                if not context.ok():
                    raise KeyboardInterrupt     # rclpy's signal handler shut the context down
                for sub in self.subs:
                    while (taken := sub.handle.take_message(sub.msg_type, False)) is not None:
                        sub.callback(*taken)

    def close(self) -> None:
        self.node.destroy_node()


def _run(args: argparse.Namespace) -> int:
    ls = Listener(args)
    try:
        return _check(args, ls)
    finally:
        ls.close()


def _check(args: argparse.Namespace, ls: Listener) -> int:
    print(f'pam-check-driver: waiting for {ls.t_js} with {ls.joint!r} (at most {args.timeout} '
          's)', flush=True)
    ls.spin(args.timeout, lambda: len(ls.js) >= 20)
    if len(ls.js) < 20:
        print(f'pam-check-driver: refusing to run: no joint_states with {ls.joint!r} on '
              f'{ls.t_js} within {args.timeout} s', file=sys.stderr)
        return 3
    window = _still_window(args, ls)
    if window is None:
        return 3
    checks = [rate_check(window, args.max_jitter_periods)]
    period = checks[0].figures.get('period_s', 0.01)
    qos, driver = _qos_check(ls)
    checks.append(qos)
    if ls.r2c:
        # ros2_control's topics carry no stamp and no applied voltage: what the hardware
        # interface does with an old command, or when commands stop, cannot be seen from them
        why = ('n/a: the ros2_control contract has no stamps and no applied voltage; the '
               'hardware interface must check them itself')
        for name in ('applied', 'delay', 'old command', 'out of order', 'watchdog'):
            checks.append(Check(name, NOT_APPLICABLE, why))
        checks.append(_lifecycle(ls, driver))
        return _report(args, checks)
    checks += _commanded(args, ls, period, qos)
    checks.append(_lifecycle(ls, driver))
    return _report(args, checks)


def _still_window(args: argparse.Namespace, ls: Listener) -> list[Heard] | None:
    """1 s windows until one is still (or --settle is over): that window, or None (refused)."""
    settle_end = time.monotonic() + args.settle
    while True:
        n0 = len(ls.js)
        ls.spin(1.0)
        window = ls.js[n0:] or ls.js[-1:]
        x1s = [h.value for h in window]
        vmax = max(abs(h.extra) for h in window)
        span = max(x1s) - min(x1s)
        still = all(map(math.isfinite, x1s)) and vmax <= args.still_velocity and \
            span <= args.still_position
        if still:
            return window
        if time.monotonic() >= settle_end:
            print(f'pam-check-driver: refusing to run: the joint is not still (|x2| up to '
                  f'{vmax:.4f} rad/s, x1 moved {span:.4f} rad in 1 s; limits '
                  f'{args.still_velocity} rad/s, {args.still_position} rad)', file=sys.stderr)
            return None


def _qos_check(ls: Listener) -> tuple[Check, Any]:
    """What the graph says of the driver's endpoints; and the driver's joint_states publisher."""
    from rclpy.qos import ReliabilityPolicy
    node = ls.node
    pubs = [i for i in node.get_publishers_info_by_topic(node.resolve_topic_name(ls.t_js))
            if i.node_name != 'pam_check_driver']
    subs = [i for i in node.get_subscriptions_info_by_topic(node.resolve_topic_name(ls.t_cmd))
            if i.node_name != 'pam_check_driver']
    problems = []
    if len(pubs) != 1:
        problems.append(f'{len(pubs)} joint_states publishers, not 1')
    if not subs:
        problems.append(f'no subscription on {ls.t_cmd}')
    for s in subs:
        if not ls.r2c and s.qos_profile.reliability != ReliabilityPolicy.BEST_EFFORT:
            problems.append(f'{s.node_name} subscribes {ls.t_cmd} reliable: a best-effort '
                            'controller never reaches it')
    how = (f'{ls.t_cmd} subscribed by {", ".join(sorted({x.node_name for x in subs}))}'
           if ls.r2c else 'commands subscribed best effort')
    check = Check('qos', FAIL if problems else PASS, '; '.join(problems) or (
        f'joint_states from {pubs[0].node_name} '
        f'({pubs[0].qos_profile.reliability.name.lower()}); {how}'),
        {'driver_node': pubs[0].node_name if pubs else ''})
    return check, (pubs[0] if pubs else None)


def _commanded(args: argparse.Namespace, ls: Listener, period: float,
               qos: Check) -> list[Check]:
    """The checks that command the valve: the pattern (applied, delay), an old and an
    out-of-order command, the watchdog, and the checker's own lag over all of it."""
    m = args.max_voltage
    n_js, n_st, n_ap = len(ls.js), len(ls.applied_st), len(ls.applied)
    for level in (0.25 * m, -0.25 * m, 0.5 * m, -0.5 * m, m, -m, 0.25 * m):
        ls.level = level            # each level held 0.25 s, every joint state answered
        ls.spin(0.25)
    p = pair(ls.sent, ls.applied_st[n_st:], period)
    heard = ls.js[n_js:] + ls.applied_st[n_st:]
    mine = checker_check(heard, period, ls.sent, args.max_checker_lag_periods)
    levels = {c.v for c in ls.sent}
    applied = applied_check(p, ls.applied[n_ap:], levels, args.min_answered)
    delay = delay_check(p, period, args.max_delay_periods)
    rest = _rejections_and_watchdog(args, ls, period)
    cause = _cause(ls, p, n_ap, levels, qos)
    if cause is not None and not qos.ok:
        applied = applied.unless(cause)       # the qos failure is the one reported
    return [applied, delay.unless(cause)] + [c.unless(cause) for c in rest] + [mine]


def _cause(ls: Listener, p: Any, n_ap: int, levels: set[float], qos: Check) -> str | None:
    """Why the checks after ``applied`` cannot be judged, if they cannot: no valve_applied at
    all, or no command of the checker's seen applied (one cause, reported once)."""
    if not ls.applied and not ls.applied_st:
        return 'no valve_applied: what the driver applies cannot be seen'
    if p.pairs or any(h.value in levels for h in ls.applied[n_ap:]):   # a command answered
        return None
    return 'no command of the checker reached the driver' + (' (see qos)' if not qos.ok else '')


def _rejections_and_watchdog(args: argparse.Namespace, ls: Listener,
                             period: float) -> list[Check]:
    """An old command (a joint state's stamp answered --old-age later, in order: newer than any
    sent, with a voltage of its own), an out-of-order one, then the watchdog."""
    m = args.max_voltage
    level = 0.25 * m
    hold = max(0.05, 5 * period)        # no newer command for a while: one applied would show
    ls.level = None
    ls.spin(0.02)
    mark = len(ls.js)
    ls.spin(1.0, lambda: len(ls.js) > mark)
    old = ls.js[-1]
    ls.spin(args.old_age)
    v_old = -0.625 * m
    t_old = time.time()
    ls.command(old.stamp, v_old, old.recv)
    ls.spin(hold)
    ls.level = level
    ls.spin(0.3)
    checks = [rejected_check('old command', f'a command {args.old_age} s old', ls.applied,
                             ls.applied_st, v_old, old.stamp, t_old)]
    # out of order: the latest joint state answered, then the one before it
    mark = len(ls.js)
    ls.level = None
    ls.spin(1.0, lambda: len(ls.js) >= mark + 2)
    prev, new = ls.js[-2], ls.js[-1]
    ls.command(new.stamp, level, new.recv)
    v_ooo = 0.375 * m
    t_ooo = time.time()
    ls.spin(0.0005)
    ls.command(prev.stamp, v_ooo, prev.recv)
    ls.spin(hold)
    ls.level = level
    ls.spin(0.3)
    checks.append(rejected_check('out of order', 'a command older than one already sent',
                                 ls.applied, ls.applied_st, v_ooo, prev.stamp, t_ooo))
    # the watchdog: commands stop; the applied voltage must leave the last command
    ls.level = None
    stopped = ls.sent[-1].at
    last = ls.applied[-1].value if ls.applied else level   # the last command as applied
    waited = args.max_watchdog + 0.5
    ls.spin(waited, lambda: any(h.sent > stopped and h.value != last
                                for h in ls.applied[-50:]))
    checks.append(watchdog_check(ls.applied, stopped, last, waited, args.max_watchdog))
    return checks


def _report(args: argparse.Namespace, checks: list[Check]) -> int:
    checks = settle(checks)
    verdict = verdict_of(checks)
    for c in checks:
        print(f'{c.verdict:<4}  {c.name}: {c.detail}')
    judged = [c for c in checks if c.applicable and c.name != 'checker']
    failed = [c.name for c in judged if not c.ok]
    na = sum(not c.applicable for c in checks)
    print(f'pam-check-driver: {verdict}: {len(judged) - len(failed)} of {len(judged)} checks '
          'passed' + (f' ({na} not applicable to the {args.contract} contract)' if na else '')
          + (f'; not passed: {", ".join(failed)}' if failed else '')
          + ('; the checker could not judge: this machine was too busy (exit 4)'
             if verdict == INCONCLUSIVE else ''), flush=True)
    if args.json is not None:
        args.json.write_text(json.dumps(
            {'verdict': verdict, 'ok': verdict == PASS,
             'checks': [{**c.__dict__, 'ok': c.ok, 'applicable': c.applicable}
                        for c in checks]}, indent=2, default=str))
    return EXIT[verdict]


def _lifecycle(ls: Listener, driver: Any) -> Check:
    """Where the driver's node offers ~/get_state: it is active."""
    if driver is None:
        return Check('lifecycle', FAIL, 'no driver node found')
    node = ls.node
    name = f'{driver.node_namespace.rstrip("/")}/{driver.node_name}'
    services = dict(node.get_service_names_and_types())
    if f'{name}/get_state' not in services:
        return Check('lifecycle', PASS, f'{name} is not a managed node (not offered)')
    from lifecycle_msgs.srv import GetState
    cli = node.create_client(GetState, f'{name}/get_state')
    if not cli.wait_for_service(timeout_sec=5.0):
        return Check('lifecycle', FAIL, f'{name}/get_state does not answer')
    fut = cli.call_async(GetState.Request())
    end = time.monotonic() + 5.0
    while not fut.done() and time.monotonic() < end:
        ls.ex.spin_once(timeout_sec=0.05)
    if not fut.done():
        return Check('lifecycle', FAIL, f'{name}/get_state did not answer in 5 s')
    label = fut.result().current_state.label
    return Check('lifecycle', PASS if label == 'active' else FAIL, f'{name} is {label}')


if __name__ == '__main__':
    raise SystemExit(main())
