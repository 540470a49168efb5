"""Messages, QoS and time for the nodes: the loop's QoS profiles, the joint's name, stamps."""

from __future__ import annotations

import importlib
import time
from collections.abc import Iterable
from typing import Any

from rclpy.duration import Duration
from rclpy.qos import HistoryPolicy, QoSProfile, ReliabilityPolicy

from pam_control.core.base import s_to_ns, set_stamp
from pam_control.core.control.control_loop import JOINT

__all__ = ['CONTROL_QOS', 'FORWARD_QOS', 'JOINT', 'LOOP_QOS', 'msg_class', 's_to_stamp',
           'stamp_to_s', 'stream_qos']

#: The loop's topics: reliable, keep-last 1000. The depth is also the writer's history: a reader
#: (a recorder) that falls more than `depth` samples behind loses the oldest, so 1000 lets it
#: lag a full second at 1 kHz without losing anything.
LOOP_QOS = QoSProfile(depth=1000, reliability=ReliabilityPolicy.RELIABLE,
                      history=HistoryPolicy.KEEP_LAST)
#: Wall mode's measurement and command streams (``node.loop_qos: control``, the default): the
#: ROS 2 sensor-data convention, rclpy's qos_profile_sensor_data: best effort, keep last 5,
#: volatile. A lost sample is not resent and nothing queues behind it: a control loop wants the
#: newest sample, and a late one is worse than none (docs/networking.md). The reader's 5
#: absorb a few ms of scheduling jitter (depth 1 lost 1.8 % of the steps at 1 kHz on 2 busy
#: cores). A best-effort subscription also matches a reliable publisher.
CONTROL_QOS = QoSProfile(depth=5, reliability=ReliabilityPolicy.BEST_EFFORT,
                         history=HistoryPolicy.KEEP_LAST)

#: The command to ros2_control's forward_command_controller: reliable, keep last 10. The
#: controller subscribes ``~/commands`` with rclcpp::SystemDefaultsQoS, whose reliability is
#: the RMW's default for a reader; a reliable writer matches a reader of either reliability
#: on any RMW, a best-effort one only a best-effort reader.
FORWARD_QOS = QoSProfile(depth=10, reliability=ReliabilityPolicy.RELIABLE,
                         history=HistoryPolicy.KEEP_LAST)


def stream_qos(lockstep: bool, loop_qos: str) -> QoSProfile:
    """The QoS of joint_states, valve_applied and the commands: lockstep delivers every sample
    (reliable, LOOP_QOS) whatever ``loop_qos`` says; wall mode takes ``loop_qos``."""
    return LOOP_QOS if lockstep or loop_qos == 'reliable' else CONTROL_QOS

def msg_class(msgtype: str) -> Any:
    """The Python class of a message type named 'pkg/msg/Type'."""
    pkg, _, name = msgtype.split('/')
    return getattr(importlib.import_module(f'{pkg}.msg'), name)


def stamp_to_s(stamp: Any) -> float:
    """builtin_interfaces/Time to seconds."""
    return stamp.sec + stamp.nanosec * 1e-9


def s_to_stamp(t: float, msg_stamp: Any) -> None:
    """Write t [s] into a builtin_interfaces/Time, rounding to the nanosecond."""
    set_stamp(msg_stamp, s_to_ns(t))


def diagnostics(node: Any, task: str, hardware_id: str, level: int, message: str,
                values: Iterable[tuple[str, Any]], stamp: Any = None) -> Any:
    """A diagnostic_msgs/DiagnosticArray of one status of ``node``, named as
    diagnostic_updater names them: ``<the node's fully qualified name>: <task>``, so that loops
    in two namespaces (``/left/adaptive_controller: loop``, ``/right/...``) are told apart;
    ``hardware_id`` the joint or the device. Stamped ``stamp`` (a builtin_interfaces/Time: the
    loop's time in lockstep, the time the other nodes stamp with), else the node's clock."""
    from diagnostic_msgs.msg import DiagnosticArray, DiagnosticStatus, KeyValue
    st = DiagnosticStatus(name=f'{node.get_fully_qualified_name()}: {task}',
                          hardware_id=hardware_id, level=bytes([level]), message=message,
                          values=[KeyValue(key=k, value=str(v)) for k, v in values])
    arr = DiagnosticArray(status=[st])
    arr.header.stamp = node.get_clock().now().to_msg() if stamp is None else stamp
    return arr


#: how long a node that stops waits for its reliable subscribers to acknowledge what it sent [s]
ACK_TIMEOUT = 2.0


def delivered(node: Any, *pubs: Any, timeout: float = ACK_TIMEOUT) -> bool:
    """Wait until every reliable subscriber has acknowledged what ``pubs`` sent, ``timeout``
    at most (best-effort publishers return at once). A node calls it as it stops: reliable data
    not yet acknowledged dies with its writer, and a recorder or a monitor on a loaded machine
    then misses the last messages (seen: a lockstep bag one controller_state short, 1200 of
    1201). False, said in the log, when some were not acknowledged in time."""
    end = time.monotonic() + timeout          # one deadline for them all
    late = []
    for pub in pubs:
        if pub is None:
            continue
        left = max(end - time.monotonic(), 0.0)
        if not pub.wait_for_all_acked(Duration(nanoseconds=int(left * 1e9))):
            late.append(pub.topic_name)
    if late:
        node.get_logger().warn(f'{", ".join(late)}: not every subscriber acknowledged the last '
                               f'messages within {timeout} s')
    return not late
