"""A test helper process: subscribe to loop topics and dump what arrived to a JSON file.

    python test/collector.py OUT.json [--quiet-exit SECONDS]

Runs until SIGINT/SIGTERM, or until no message has arrived for --quiet-exit seconds after the
first one. Each record: [receive time (s, monotonic), stamp (s) or null, values...].

While it runs, OUT.json.progress holds what arrived so far ({topic: count}, and for /diagnostics
{"diagnostics:<status name>": count}), rewritten at most every 0.2 s: a test waits on it instead
of sleeping for a time a loaded host may not keep.
"""

import argparse
import json
import os
import time

import rclpy
from diagnostic_msgs.msg import DiagnosticArray
from rclpy.node import Node
from sensor_msgs.msg import JointState
from std_msgs.msg import Float64
from trajectory_msgs.msg import JointTrajectory

from rclpy.signals import SignalHandlerOptions

from rclpy.qos import QoSProfile, ReliabilityPolicy

from pam_control.nodes.common.lifecycle import install_stop_handlers

# a deep reader queue: the collector must lose nothing while it is busy
LOOP_QOS = QoSProfile(depth=10000, reliability=ReliabilityPolicy.RELIABLE)
# the measurement and command streams are best effort in wall mode: a best-effort reader
# matches either kind of publisher
STREAM_QOS = QoSProfile(depth=10000, reliability=ReliabilityPolicy.BEST_EFFORT)


def main():
    ap = argparse.ArgumentParser()
    ap.add_argument('out')
    ap.add_argument('--quiet-exit', type=float, default=0.0)
    ap.add_argument('--topics', nargs='*', help='only these (default: all)')
    ap.add_argument('--reliable', action='store_true',
                    help='the streams reliable too: hears every message of a reliable writer '
                         '(a lockstep loop), and matches no best-effort one')
    args = ap.parse_args()
    stop = install_stop_handlers()
    rclpy.init(signal_handler_options=SignalHandlerOptions.NO)
    node = Node('test_collector')
    data = {'joint_states': [], 'controller_state': [], 'valve_command': [],
            'valve_command_stamped': [], 'valve_applied': [], 'diagnostics': []}
    last = [None]
    by_status: dict[str, int] = {}
    progress = args.out + '.progress'
    written = [None, 0.0]

    def write_progress(force=False):
        now = time.monotonic()
        if not force and now - written[1] < 0.2:
            return
        counts = {k: len(v) for k, v in data.items()}
        counts.update(by_status)
        # the writers matched, a topic each: what a test waits on instead of a fixed sleep
        counts.update({f'matched:{k}': sub.get_publisher_count() for k, sub in matched.items()})
        if counts != written[0]:
            with open(progress + '.tmp', 'w') as fh:
                json.dump(counts, fh)
            os.replace(progress + '.tmp', progress)      # a reader never sees half a file
            written[0] = counts
        written[1] = now

    def stamp(m):
        return m.header.stamp.sec + m.header.stamp.nanosec * 1e-9

    def on_js(m):
        last[0] = time.monotonic()
        data['joint_states'].append([last[0], stamp(m), list(m.position), list(m.velocity)])

    def on_state(m):
        last[0] = time.monotonic()
        names = list(m.joint_names)
        for p in m.points:     # one point per control step, at stamp + time_from_start
            t = stamp(m) + p.time_from_start.sec + p.time_from_start.nanosec * 1e-9
            data['controller_state'].append([last[0], t, names, list(p.positions)])

    def on_f(name):
        def f(m):
            last[0] = time.monotonic()
            data[name].append([last[0], None, m.data])
        return f

    def on_cmd_stamped(m):
        last[0] = time.monotonic()
        data['valve_command_stamped'].append([last[0], stamp(m), list(m.effort)])

    def on_diag(m):
        for s in m.status:
            key = 'diagnostics:' + s.name
            by_status[key] = by_status.get(key, 0) + 1
            data['diagnostics'].append([time.monotonic(), stamp(m), s.name, int.from_bytes(
                s.level, 'little') if isinstance(s.level, bytes) else int(s.level), s.message,
                {kv.key: kv.value for kv in s.values}])

    subs = {'joint_states': (JointState, on_js, STREAM_QOS),
            'controller_state': (JointTrajectory, on_state, LOOP_QOS),
            'valve_command': (Float64, on_f('valve_command'), STREAM_QOS),
            'valve_command_stamped': (JointState, on_cmd_stamped, STREAM_QOS),
            'valve_applied': (Float64, on_f('valve_applied'), STREAM_QOS),
            'diagnostics': (DiagnosticArray, on_diag, 10)}
    matched = {}
    for name, (typ, cb, qos) in subs.items():
        if args.reliable and qos is STREAM_QOS:
            qos = LOOP_QOS
        if not args.topics or name in args.topics:
            matched[name] = node.create_subscription(
                typ, '/diagnostics' if name == 'diagnostics' else name, cb, qos)
    from rclpy.experimental import EventsExecutor
    ex = EventsExecutor()
    ex.add_node(node)
    write_progress(force=True)
    print('collector ready', flush=True)
    try:
        while not stop.is_set() and rclpy.ok():
            ex.spin_once(timeout_sec=0.05)
            write_progress()
            if args.quiet_exit and last[0] and time.monotonic() - last[0] > args.quiet_exit:
                break
        # asked to stop: drain what is still queued, until 0.5 s of quiet (10 s at most). A
        # loop that still runs never goes quiet: after 2 s the drain ends at the first moment
        # nothing is waiting, what comes then came after the stop (waiting for quiet alone
        # made every stop of a live loop cost the whole 10 s; a backlog is still read whole)
        t0 = time.monotonic()
        while rclpy.ok() and time.monotonic() < t0 + 10.0 and (
                last[0] is None or time.monotonic() - last[0] < 0.5):
            if time.monotonic() > t0 + 2.0:
                before = last[0]
                ex.spin_once(timeout_sec=0.0)
                if last[0] == before:
                    break
            else:
                ex.spin_once(timeout_sec=0.05)
            if last[0] is None:
                break
    except KeyboardInterrupt:
        pass
    with open(args.out, 'w') as fh:
        json.dump(data, fh)
    node.destroy_node()
    rclpy.try_shutdown()


if __name__ == '__main__':
    main()
