"""replay: publish a bag's messages with their original timing, CDR bytes untouched.

    replay BAG [--rate 2.0] [--start 5.0] [--duration 3.0] [--topics joint_states valve_applied]
               [--remap joint_states:=/replayed/joint_states] [--loop] [--clock]

Publishes each message at t0 + (t_msg - t_first) / rate on the wall clock (absolute deadlines, so
timing errors do not accumulate), from --start seconds into the bag, for --duration seconds of
the bag's time (ros2 bag play's --playback-duration; default: to the end). --clock also publishes
/clock with the bag's time before each message, so nodes with use_sim_time follow the bag.
Uses: re-driving adaptive_controller open loop with a recorded plant (replay joint_states,
valve_applied and reference), or feeding any recorded topic to other nodes. QoS: the offered
profile recorded in the bag when there is one, else reliable keep-last 1000.
"""

from __future__ import annotations

import argparse
import gc
import math
import sys
import time
from pathlib import Path
from typing import Any

import rclpy
from rclpy.node import Node
from rclpy.qos import DurabilityPolicy, QoSProfile, ReliabilityPolicy
from rclpy.signals import SignalHandlerOptions
from rosgraph_msgs.msg import Clock

from pam_control.bag_io import BagError, topic_matches
from pam_control.core.base import set_stamp
from pam_control.nodes.common.lifecycle import install_stop_handlers, split_ros_args
from pam_control.nodes.common.messages import msg_class
from pam_control.process import pipe_safe


def read_raw(bag: Path, topics: list[str] | None) -> tuple[list[tuple[str, str, int, bytes]],
                                                              dict[str, Any]]:
    """Raw messages (topic, type, t_ns, bytes) of a closed bag, and each topic's offered QoS."""
    from rosbags.highlevel import AnyReader
    if not (bag / 'metadata.yaml').exists():
        raise BagError(f'{bag}: not a closed rosbag2 bag (no metadata.yaml)')
    try:
        with AnyReader([bag]) as reader:
            conns = [c for c in reader.connections
                     if not topics or any(topic_matches(c.topic, t) for t in topics)]
            if topics:
                missing = {t for t in topics if not any(topic_matches(c.topic, t) for c in conns)}
                if missing:
                    raise BagError(f'{bag}: no topic {", ".join(sorted(missing))}')
            qos = {c.topic: (c.ext.offered_qos_profiles[0] if getattr(c.ext,
                   'offered_qos_profiles', None) else None) for c in conns}
            msgs = [(c.topic, c.msgtype, t, bytes(raw))
                    for c, t, raw in reader.messages(connections=conns)]
    except BagError:
        raise
    except Exception as exc:
        raise BagError(f'{bag}: cannot read the bag: {type(exc).__name__}: {exc}') from exc
    return msgs, qos


def window(msgs: list[tuple[str, str, int, bytes]], start: float, duration: float | None
           ) -> list[tuple[str, str, int, bytes]]:
    """The messages from ``start`` seconds after the first one, for ``duration`` seconds of
    the bag's time (None: to the end): [t_first + start, t_first + start + duration)."""
    if not msgs:
        return []
    t_from = msgs[0][2] + int(start * 1e9)
    t_to = math.inf if duration is None else t_from + int(duration * 1e9)
    return [m for m in msgs if t_from <= m[2] < t_to]


def _qos(profile: Any) -> QoSProfile:
    if profile is None:
        return QoSProfile(depth=1000, reliability=ReliabilityPolicy.RELIABLE)
    reliable = getattr(profile.reliability, 'name', '') == 'RELIABLE'
    transient = getattr(profile.durability, 'name', '') == 'TRANSIENT_LOCAL'
    return QoSProfile(depth=max(1, int(profile.depth) or 1000),
                      reliability=ReliabilityPolicy.RELIABLE if reliable
                      else ReliabilityPolicy.BEST_EFFORT,
                      durability=DurabilityPolicy.TRANSIENT_LOCAL if transient
                      else DurabilityPolicy.VOLATILE)


@pipe_safe
def main(argv: list[str] | None = None) -> int:
    """Entry point: ``ros2 run pam_control replay BAG ...``."""
    argv, ros_args = split_ros_args(argv)
    ap = argparse.ArgumentParser(prog='replay', description=__doc__,
                                 formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument('bag', type=Path)
    ap.add_argument('--rate', type=float, default=1.0, help='time factor (2.0: twice as fast)')
    ap.add_argument('--start', type=float, default=0.0, help='seconds into the bag')
    ap.add_argument('--duration', type=float, default=None,
                    help="seconds of the bag's time from --start (default: to the end)")
    ap.add_argument('--topics', nargs='*', help='only these topics')
    ap.add_argument('--remap', action='append', default=[], metavar='FROM:=TO')
    ap.add_argument('--loop', action='store_true', help='start again at the end')
    ap.add_argument('--clock', action='store_true', help='publish /clock from the bag time')
    ap.add_argument('--wait-subscribers', type=int, default=0,
                    help='wait (at most 30 s) for this many subscribers on each topic '
                         '(/clock included, with --clock)')
    args = ap.parse_args(argv)
    if not args.rate > 0.0:
        ap.error('--rate must be > 0')
    if not (args.start >= 0.0 and math.isfinite(args.start)):
        ap.error('--start must be finite and >= 0')
    if args.duration is not None and not (args.duration > 0.0 and math.isfinite(args.duration)):
        ap.error('--duration must be finite and > 0')
    remap = {}
    for r in args.remap:
        if ':=' not in r:
            ap.error(f'--remap {r!r}: expected FROM:=TO')
        a, b = r.split(':=', 1)
        remap[a] = b
    # before the bag is read (it can take seconds): a Ctrl-C meanwhile is a clean stop
    stop = install_stop_handlers()
    try:
        return _replay(args, ros_args, remap, stop)
    finally:
        gc.collect()            # no rclpy object left when the handlers go back
        stop.restore()


def _replay(args: argparse.Namespace, ros_args: list[str], remap: dict[str, str],
            stop: Any) -> int:
    try:
        msgs, qos = read_raw(args.bag, args.topics)
    except BagError as exc:
        print(f'replay: {exc}', file=sys.stderr)
        return 2
    if stop.is_set():
        return 0
    if not msgs:
        print(f'replay: {args.bag}: no messages', file=sys.stderr)
        return 2
    msgs = window(msgs, args.start, args.duration)
    if not msgs:
        print(f'replay: {args.bag}: no messages from --start {args.start} s'
              + (f' for {args.duration} s' if args.duration is not None else ''),
              file=sys.stderr)
        return 2
    rclpy.init(args=['--ros-args', *ros_args[1:]] if ros_args else None,
               signal_handler_options=SignalHandlerOptions.NO)
    node = Node('replay')
    pubs = {}
    for topic, msgtype, _, _ in msgs:
        if topic not in pubs:
            to = next((b for a, b in remap.items() if topic_matches(topic, a)), topic)
            pubs[topic] = node.create_publisher(msg_class(msgtype), to, _qos(qos.get(topic)))
    clock_pub = node.create_publisher(Clock, '/clock', 10) if args.clock else None
    end = time.monotonic() + 30.0
    waited = [*pubs.values(), *([clock_pub] if clock_pub else [])]
    while args.wait_subscribers and time.monotonic() < end and not stop.is_set() and any(
            p.get_subscription_count() < args.wait_subscribers for p in waited):
        time.sleep(0.05)
    short = [f'{p.topic_name} ({p.get_subscription_count()})' for p in waited
             if p.get_subscription_count() < args.wait_subscribers]
    if short and not stop.is_set():
        node.get_logger().warning(f'--wait-subscribers {args.wait_subscribers}: still fewer '
                                  f'after 30 s on {", ".join(short)}; replaying anyway')
    n = 0
    late: list[float] = []          # how long after its due time each message went out [s]
    try:
        while not stop.is_set():
            t0_bag = msgs[0][2]
            t0 = time.monotonic()
            clock = Clock()
            for topic, _, t_ns, data in msgs:
                due = t0 + (t_ns - t0_bag) * 1e-9 / args.rate
                while not stop.is_set():
                    delay = due - time.monotonic()
                    if delay <= 0.0:
                        break
                    time.sleep(min(delay, 0.1))
                if stop.is_set():
                    break
                late.append(time.monotonic() - due)
                if clock_pub is not None:
                    set_stamp(clock.clock, t_ns)
                    clock_pub.publish(clock)
                pubs[topic].publish(data)
                n += 1
            if not args.loop:
                break
    finally:
        node.get_logger().info(f'replayed {n} messages' + _lateness(late))
        node.destroy_node()
        rclpy.try_shutdown()
    return 0


def _lateness(late: list[float]) -> str:
    """'; late by p50 ... ms, p95 ..., max ...' of the publications (empty without any)."""
    if not late:
        return ''
    q = sorted(late)
    def at(p: float) -> float:
        return 1e3 * q[min(len(q) - 1, int(p * len(q)))]
    return f'; late by p50 {at(0.5):.3f} ms, p95 {at(0.95):.3f} ms, max {1e3 * q[-1]:.3f} ms'


if __name__ == '__main__':
    raise SystemExit(main())
