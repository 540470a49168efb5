"""Intra-process delivery for the nodes of one process (``loop``, ``pam-run --composed``).

rclpy has no intra-process path: two nodes of one process exchange a message through DDS, each
delivery a serialisation, a copy through the middleware and the construction of a new Python
message (most of a composed lockstep step's cost). rclcpp solves this with intra-process
communication; this module does the same for the nodes of a composed process:

- The participant ignores its own endpoints (Fast DDS's participant property
  ``fastdds.ignore_local_endpoints``, set by :func:`ignore_local_endpoints_profile` before
  rclpy starts), so DDS delivers nothing between the process's own publishers and
  subscriptions. Outside processes are unaffected: they see the same nodes, topics, types and
  QoS and get every message (``ros2 topic echo``, a recorder, a second controller), and what
  they publish reaches the process's subscriptions through DDS as before.
- :class:`IntraProcess` wires every publisher of the process to every subscription of the
  process that DDS would have matched (same resolved topic and type, compatible reliability
  and durability) and hands each message to those subscriptions' callbacks directly: the very
  object for a message subscription (as rclcpp's ``publish(std::unique_ptr)``: a publisher
  hands its message over and must not change it afterwards; the nodes of this package build a
  new one each time, or say they reuse theirs and get a copy delivered), the bytes serialised
  once at publish time for a raw subscription (the recorder), byte for byte what DDS would
  have delivered (:mod:`pam_control.cdr`).
- Delivery goes through one first-in-first-out queue drained on the executor's thread: a
  callback that publishes does not recurse into the next callback, so a lockstep loop (the
  plant's joint state -> the controller's step -> the command -> the plant's next period ->
  ...) runs as a loop, not as an ever deeper stack. The drain hands back to the executor every
  ``budget`` seconds (a timer brings it back), so timers, parameter services and
  signals are served while the loop runs. Once the stop event is set, only a node that must
  not lose what is queued (the recorder, which closes last) still gets messages.
  A message published from another thread (the wall-mode plant's physics thread) is queued
  and the timer wakes the executor's thread to deliver it.
- A subscription with a keep-last history keeps its last ``depth`` messages, as in DDS: an
  older one still queued when ``depth`` newer ones have arrived is dropped (counted).
- DDS still gets every message that has a subscriber outside (or a transient-local history).

Not wired: services (a client of the process calling a server of the same process finds none
once local endpoints are ignored; no node here does that), and a subscription of a type or QoS
DDS would not match. With another middleware than Fast DDS, or a user profile file that does
not set the property, the process falls back to DDS delivery between its nodes (said in the
log), since direct delivery on top of DDS's own would deliver every message twice.
"""

from __future__ import annotations

import os
import tempfile
import threading
import time
from collections import deque
from dataclasses import dataclass
from typing import Any

from rclpy.clock import Clock, ClockType
from rclpy.node import Node
from rclpy.qos import DurabilityPolicy, HistoryPolicy, ReliabilityPolicy
from rclpy.serialization import deserialize_message, serialize_message
from rclpy.subscription import Subscription

from pam_control import cdr

#: the Fast DDS participant property that stops a participant matching its own endpoints
IGNORE_LOCAL = 'fastdds.ignore_local_endpoints'
_PROFILE_ENV = ('FASTRTPS_DEFAULT_PROFILES_FILE', 'FASTDDS_DEFAULT_PROFILES_FILE')
_PROFILE = f"""<?xml version="1.0" encoding="UTF-8" ?>
<!-- written by pam_control's composed loop: the default participant of this process ignores its
     own endpoints; its nodes hand their messages to each other directly (intra-process) -->
<dds xmlns="http://www.eprosima.com/XMLSchemas/fastRTPS_Profiles">
  <profiles>
    <participant profile_name="pam_control_intra_process" is_default_profile="true">
      <rtps>
        <propertiesPolicy>
          <properties>
            <property><name>{IGNORE_LOCAL}</name><value>true</value></property>
          </properties>
        </propertiesPolicy>
      </rtps>
    </participant>
  </profiles>
</dds>
"""


def ignore_local_endpoints_profile() -> tuple[str | None, str]:
    """Before rclpy.init: make the process's participant ignore its own endpoints, when that is
    possible. Returns (the profile file written, to delete after init, or None; why not, or '').

    Fast DDS only (the default middleware of Jazzy): RMW_IMPLEMENTATION unset or one of
    rmw_fastrtps_*. A profile file the user has set is left alone (it may set the property
    itself; :meth:`IntraProcess.wire` checks what the participant really does).
    """
    rmw = os.environ.get('RMW_IMPLEMENTATION', '') or 'rmw_fastrtps_cpp'
    if not rmw.startswith('rmw_fastrtps'):
        return None, f'{rmw} has no way to ignore local endpoints here'
    if any(os.environ.get(k) for k in _PROFILE_ENV):
        return None, ''
    fd, path = tempfile.mkstemp(prefix='pam_control_intra_', suffix='.xml')
    with os.fdopen(fd, 'w') as fh:
        fh.write(_PROFILE)
    os.environ['FASTRTPS_DEFAULT_PROFILES_FILE'] = path
    return path, ''


def local_endpoints_ignored(node: Node) -> bool:
    """Whether the participant of ``node`` ignores its own endpoints: Fast DDS matches two
    endpoints of one participant as they are created, so a probe publisher that has no
    subscription matched right after its subscription was made says it does."""
    from std_msgs.msg import Empty
    topic = f'/_pam_control/intra_probe_{os.getpid()}_{id(node):x}'
    pub = node.create_publisher(Empty, topic, 1)
    sub = node.create_subscription(Empty, topic, lambda _msg: None, 1)
    try:
        return pub.get_subscription_count() == 0
    finally:
        node.destroy_subscription(sub)
        node.destroy_publisher(pub)


def subscription_count(pub: Any) -> int:
    """Subscriptions matched to ``pub``: DDS's, plus the process's own when delivered here."""
    return pub.get_subscription_count() + getattr(pub, '_pam_intra_subs', 0)


def publisher_count(sub: Any) -> int:
    """Publishers matched to ``sub``: DDS's, plus the process's own when delivered here."""
    return sub.get_publisher_count() + getattr(sub, '_pam_intra_pubs', 0)


def reuses_message(pub: Any) -> Any:
    """Mark a publisher whose node fills one message in place for every publish: its local
    message subscriptions get a copy (serialised and deserialised), not the object."""
    pub._pam_reuses = True
    return pub


def _serialize(msg: Any) -> bytes:
    """What DDS would deliver to a raw subscription (``pam_control.cdr``; rclpy's
    serialize_message pads with stray bytes, and only a type cdr cannot write falls back to it)."""
    try:
        return cdr.serialize(msg)
    except NotImplementedError:
        return serialize_message(msg)


def _matches(pub: Any, sub: Subscription) -> bool:
    """What DDS would match: topic and type, reliability (best effort offered, reliable asked
    does not match) and durability (volatile offered, transient local asked does not)."""
    if sub.topic_name != pub.topic_name or sub.msg_type is not pub.msg_type:
        return False
    po, so = pub.qos_profile, sub.qos_profile
    if po.reliability == ReliabilityPolicy.BEST_EFFORT and \
            so.reliability == ReliabilityPolicy.RELIABLE:
        return False
    return not (po.durability == DurabilityPolicy.VOLATILE
                and so.durability == DurabilityPolicy.TRANSIENT_LOCAL)


@dataclass
class _Sink:
    """One local subscription as a receiver."""
    sub: Subscription
    topic: str
    depth: int                      # keep last depth (0: keep all)
    with_info: bool
    keeper: bool                    # its node must not lose what is queued (the recorder)
    seq: int = 0                    # messages queued for it so far
    dropped: int = 0
    gone: bool = False              # its node destroyed it: nothing more is delivered


class IntraProcess:
    """Direct delivery between the nodes of one process; see the module's docstring.

    Args:
        nodes: the nodes of the process, all made (their publishers and subscriptions exist).
        stop: the process's stop event; once set, only the nodes that keep what is queued (the
            recorder) get messages.
        budget: longest run of deliveries before the executor gets its turn [s].
    """

    def __init__(self, nodes: list[Node], stop: threading.Event, budget: float = 0.005) -> None:
        self._nodes = nodes
        self._stop = stop
        self._budget = budget
        self._queue: deque[tuple[_Sink, Any]] = deque()
        self._lock = threading.Lock()
        self._owner = threading.get_ident()   # the executor's thread (the one that spins)
        self._draining = False
        self._sinks: list[_Sink] = []
        # the executor's wake-up: a timer, cancelled but when reset (from any thread), on the
        # steady clock (a node on sim time would never fire it); the events executor has no
        # guard conditions
        self._wake = nodes[0].create_timer(1e-6, self._on_wake,
                                           clock=Clock(clock_type=ClockType.STEADY_TIME))
        self._wake.cancel()

    def wire(self) -> dict[str, tuple[list[str], list[str]]]:
        """Hand every publisher's messages to the process's matching subscriptions. Returns
        what was wired: topic -> (publishing nodes, subscribing nodes)."""
        topics: dict[str, tuple[list[str], list[str]]] = {}
        subs = [(node, sub) for node in self._nodes for sub in node.subscriptions]
        for node in self._nodes:
            for pub in node.publishers:
                peers = [(n, s) for n, s in subs if _matches(pub, s)]
                if not peers:
                    continue
                sinks = [self._sink(s) for _, s in peers]
                for _, s in peers:
                    s._pam_intra_pubs = getattr(s, '_pam_intra_pubs', 0) + 1
                pub._pam_intra_subs = len(sinks)
                pub.publish = self._publisher(pub, sinks)
                names = topics.setdefault(pub.topic_name, ([], []))
                names[0].append(node.get_name())
                names[1].extend(n.get_name() for n, _ in peers if n.get_name() not in names[1])
        return topics

    def _sink(self, sub: Subscription) -> _Sink:
        for k in self._sinks:
            if k.sub is sub:
                return k
        q = sub.qos_profile
        depth = q.depth if q.history == HistoryPolicy.KEEP_LAST else 0
        node = next(n for n in self._nodes if sub in n.subscriptions)
        k = _Sink(sub, sub.topic_name, depth,
                  sub._callback_type == Subscription.CallbackType.WithMessageInfo,
                  hasattr(node, 'idle_for'))
        self._sinks.append(k)
        if not hasattr(node, '_pam_destroy_subscription'):
            # a node may drop a subscription while the loop runs (the reference, once it has
            # the loop's first command): its sink must stop receiving then
            node._pam_destroy_subscription = node.destroy_subscription

            def destroy_subscription(s: Subscription, node: Node = node) -> bool:
                for sink in self._sinks:
                    if sink.sub is s:
                        sink.gone = True
                return node._pam_destroy_subscription(s)
            node.destroy_subscription = destroy_subscription
        return k

    def _publisher(self, pub: Any, sinks: list[_Sink]) -> Any:
        """publish() of ``pub``: to DDS when someone outside listens, then to the sinks."""
        dds_publish = pub.publish
        keep = pub.qos_profile.durability == DurabilityPolicy.TRANSIENT_LOCAL
        any_raw = any(k.sub.raw for k in sinks)
        reused = getattr(pub, '_pam_reuses', False)
        queue, lock, owner, wake = self._queue, self._lock, self._owner, self._wake

        def publish(msg: Any) -> None:
            if keep or pub.get_subscription_count():      # DDS's matches: outside the process
                dds_publish(msg)
            copy = reused or isinstance(msg, bytes)     # a message subscription gets a copy
            data = None
            if any_raw or copy:
                data = msg if isinstance(msg, bytes) else _serialize(msg)
            with lock:
                for k in sinks:                 # in the order of the subscriptions
                    if k.gone:
                        continue
                    k.seq += 1
                    if k.sub.raw:
                        queue.append((k, data, k.seq))
                    else:
                        queue.append((k, deserialize_message(data, k.sub.msg_type)
                                      if copy else msg, k.seq))
            if threading.get_ident() != owner:
                wake.reset()                 # the executor's thread delivers it
            elif not self._draining:
                self._drain()
        return publish

    def _drain(self) -> None:
        """Deliver what is queued, first in first out, for at most ``budget`` seconds. Once the
        stop event is set, only to the nodes that must not lose what is queued (a recorder: it
        closes last, and gets what the others publish as they close); the others are closing."""
        if self._draining:
            return
        self._draining = True
        queue, stop = self._queue, self._stop
        end = time.monotonic() + self._budget
        try:
            while queue:
                k, msg, seq = queue.popleft()
                if k.depth and seq <= k.seq - k.depth:
                    k.dropped += 1           # depth newer ones have come: keep last depth
                    continue
                if (not k.keeper and stop.is_set()) or k.gone:
                    continue
                if k.with_info:
                    now = time.time_ns()
                    k.sub.callback(msg, {'source_timestamp': now, 'received_timestamp': now,
                                         'publication_sequence_number': seq,
                                         'reception_sequence_number': seq})
                else:
                    k.sub.callback(msg)
                if queue and time.monotonic() > end:
                    self._wake.reset()       # the executor's turn; it comes back here
                    return
        finally:
            self._draining = False

    def _on_wake(self) -> None:
        # cancelled first: a message queued after the drain has looked resets it again
        self._wake.cancel()
        self._drain()

    def dropped(self) -> dict[str, int]:
        """Messages dropped by keep-last histories, per topic (only those with drops)."""
        out: dict[str, int] = {}
        for k in self._sinks:
            if k.dropped:
                out[k.topic] = out.get(k.topic, 0) + k.dropped
        return out
