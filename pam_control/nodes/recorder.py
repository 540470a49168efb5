"""recorder: writes the loop's topics to a rosbag2 bag through ``rosbags``, CDR bytes untouched.

    ros2 run pam_control recorder --ros-args -p output:=bags/run1
    ros2 run pam_control recorder --ros-args -p output:=bags/run1 -p storage:=sqlite3 \\
        -p "topics:=[joint_states, valve_command]"

Subscribes with ``raw=True`` and hands the serialized bytes to the writer (no conversion). Each
topic is subscribed with its publishers' QoS when they are known (``qos: auto``; best effort when
none is yet, which matches a publisher of either kind), and enters the bag with its first
message, with the QoS its matched publishers offer (reliable only if all are): that is what
metadata.yaml stores, so ``ros2 bag play`` replays with it. Time stamps are receive times on the
node's clock (sim time with use_sim_time). The bag is flushed every ``flush_period`` seconds (a
SIGKILL loses at most that much) and closed on SIGINT/SIGTERM.
"""

from __future__ import annotations

import time
from pathlib import Path
from typing import Any

from rclpy.clock import Clock, ClockType
from rclpy.node import Node
from rclpy.qos import DurabilityPolicy, QoSProfile, ReliabilityPolicy

from pam_control.bag_io import LOOP_TYPES, BagError, BagWriter, QosSpec, role
from pam_control.core.config.settings import RecorderSettings
from pam_control.nodes.common.lifecycle import spin
from pam_control.nodes.common.messages import LOOP_QOS, msg_class
from pam_control.nodes.common.parameters import declare_node, usage


class Recorder(Node):
    """Raw subscriptions to a bag writer."""

    def __init__(self, **kwargs: Any) -> None:
        super().__init__('recorder', **kwargs)     # kwargs: rclpy Node's
        s: RecorderSettings = declare_node(self, 'recorder').records['']
        topics, hold, until = list(s.topics), s.hold, list(s.hold_until)
        held = self.resolve_topic_name(hold) if hold else None
        # namespace and remapping applied
        resolved = [self.resolve_topic_name(t) for t in topics]
        if held is not None and held not in resolved:
            raise BagError(f'hold: {hold!r} is not one of topics ({", ".join(topics)})')
        self._until = [self.resolve_topic_name(t) for t in until or []]
        if not set(self._until) <= set(resolved) - {held}:
            raise BagError(f'hold_until: {", ".join(until)} must be among topics, '
                           f'{hold!r} excluded')
        self.writer = BagWriter(Path(s.output), s.storage, s.custom())
        #: qos: reliable / best_effort force the subscriptions' reliability; auto takes the
        #: publishers' (the bag stores what the publishers offered in every case)
        self._forced = None if s.qos == 'auto' else s.qos == 'reliable'
        #: topics subscribed to that have no message yet: (type, the QoS known at start)
        self._unadded: dict[str, tuple[str, QosSpec]] = {}
        self._closed = False
        self._last = time.monotonic()
        #: the subscriptions, by the resolved name; the held one is made last (see _hold)
        self._subs: dict[str, Any] = {}
        self._held: tuple[str, Any, QoSProfile] | None = None
        for topic, name in zip(topics, resolved):
            msgtype = LOOP_TYPES.get(topic) or LOOP_TYPES.get(role(name)) \
                or self._discover(name)
            if msgtype is None:
                self.get_logger().warn(f'{name}: type unknown (no publisher yet); skipped')
                continue
            # best effort, while no publisher is known, matches a publisher of either kind
            qos = self._offered_qos(name) or QosSpec(reliable=False, depth=LOOP_QOS.depth)
            reliable = qos.reliable if self._forced is None else self._forced
            sub_qos = QoSProfile(depth=10000, reliability=ReliabilityPolicy.RELIABLE
                                 if reliable else ReliabilityPolicy.BEST_EFFORT,
                                 durability=DurabilityPolicy.TRANSIENT_LOCAL
                                 if qos.transient_local else DurabilityPolicy.VOLATILE)
            # stored as rosbag2 stores it: the fully qualified name subscribed to; added to the
            # bag with its first message, when the publishers it came from are matched
            self._unadded[name] = (msgtype, qos)
            if name == held:
                self._held = (name, msg_class(msgtype), sub_qos)
            else:
                self._subs[name] = self.create_subscription(
                    msg_class(msgtype), name, self._writer_for(name), sub_qos, raw=True)
        # on the steady clock: the flush protects data against a crash in wall time (and a
        # sim-time timer misfires under rclpy's events executor in a composed lockstep run)
        steady = Clock(clock_type=ClockType.STEADY_TIME)
        self.create_timer(s.flush_period, self.writer.flush, clock=steady)
        self.get_logger().info(f'recording {", ".join(self._unadded)} to {s.output} '
                               f'({s.storage})' + (f'; {held} once the others are matched'
                                                 if self._held else ''))
        if self._held is not None:
            self._hold_end = time.monotonic() + s.hold_timeout
            self._hold_timer = self.create_timer(0.05, self._hold, clock=steady)

    def unmatched(self) -> list[str]:
        """The topics the held one waits for, each as 'name (matched of wanted)': one of
        hold_until with no matched publisher, or one with fewer matched than the ROS graph
        knows of. The graph (ros_discovery_info) and the DDS matching travel apart: a publisher
        the graph shows and DDS has not matched yet would lose its first samples here."""
        out = []
        for name, sub in self._subs.items():
            matched = sub.get_publisher_count()
            known = len(self._graph_publishers(name))
            wanted = max(known, 1) if name in self._until else known
            if matched < wanted:
                out.append(f'{name} ({matched} of {wanted})')
        return out

    def _hold(self) -> None:
        """Every 50 ms while a topic is held: subscribe to it once nothing is unmatched (or at
        hold_timeout, with a warning naming what is not)."""
        assert self._held is not None
        missing = self.unmatched()
        late = time.monotonic() > self._hold_end
        if missing and not late:
            return
        self._hold_timer.cancel()
        name, cls, sub_qos = self._held
        self._held = None
        self._subs[name] = self.create_subscription(cls, name, self._writer_for(name), sub_qos,
                                                    raw=True)
        if missing:
            self.get_logger().warn(f'{name}: subscribed after hold_timeout with publishers '
                                   f'not matched (matched of wanted): {", ".join(missing)}; '
                                   'their first messages may be missing from the bag')
        else:
            self.get_logger().info(f'{name}: subscribed; every other topic is matched')

    def _discover(self, topic: str) -> str | None:
        for name, types in self.get_topic_names_and_types():
            if name == topic and types:
                return types[0]
        return None

    def _graph_publishers(self, topic: str) -> list[Any]:
        """The topic's publishers the ROS graph knows of, but this node's own."""
        return [i for i in self.get_publishers_info_by_topic(topic)
                if i.node_name != self.get_name()]

    def _offered_qos(self, topic: str) -> QosSpec | None:
        """What the topic's publishers offer (None: none is known): reliable (transient local)
        only if all of them do, as ros2 bag play's subscribers must match every one."""
        infos = [i.qos_profile for i in self._graph_publishers(topic)]
        if not infos:
            return None
        # discovery does not carry the history depth (it reads 0): keep the loop's
        depth = max(q.depth for q in infos)
        return QosSpec(reliable=all(q.reliability == ReliabilityPolicy.RELIABLE for q in infos),
                       depth=depth if depth > 0 else LOOP_QOS.depth,
                       transient_local=all(q.durability == DurabilityPolicy.TRANSIENT_LOCAL
                                           for q in infos))

    def _add(self, topic: str) -> None:
        """Add a topic to the bag, with the QoS its publishers offer now that they are matched
        (looked up at start, before discovery, a reliable publisher read as best effort and
        ros2 bag play then offered best effort to reliable subscribers)."""
        msgtype, known = self._unadded.pop(topic)
        # what was offered, whatever the subscription asked for (qos: best_effort)
        self.writer.add_topic(topic, msgtype, self._offered_qos(topic) or known)

    def _writer_for(self, topic: str) -> Any:
        write = self.writer.write
        if self.get_parameter('use_sim_time').value:
            clock = self.get_clock()

            def now_ns() -> int:
                return clock.now().nanoseconds
        else:
            now_ns = time.time_ns     # the system clock, as the ROS clock; a fifth of the cost

        def on_message(data: bytes) -> None:
            self._last = time.monotonic()
            if topic in self._unadded:
                self._add(topic)
            write(topic, now_ns(), data)
        return on_message

    def idle_for(self) -> float:
        """Seconds since the last message (the spin loop drains until it is quiet)."""
        return time.monotonic() - self._last

    def close(self) -> None:
        """Flush and close the bag (called once the spin loop ends)."""
        if not self._closed:
            self._closed = True
            for topic in list(self._unadded):      # no message: stored all the same, empty
                self._add(topic)
            self.writer.close()
            counts = ', '.join(f'{t}: {n}' for t, n in self.writer.counts.items())
            self.get_logger().info(f'bag closed: {counts}')


def main(args: list[str] | None = None) -> int:
    """Entry point: ``ros2 run pam_control recorder --ros-args -p output:=DIR``."""
    return spin(Recorder, args, lambda: usage('recorder', __doc__ or ''))


if __name__ == '__main__':
    raise SystemExit(main())
