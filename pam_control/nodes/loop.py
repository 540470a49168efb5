"""loop: plant_sim, adaptive_controller and reference (and optionally the recorder) composed in
one process, on one events executor, in one thread.

    ros2 run pam_control loop --ros-args --params-file config/case1_sin.yaml
    ros2 run pam_control loop --ros-args --params-file config/case1_sin.yaml \\
        -p node.mode:=lockstep -p node.duration:=20.0
    ros2 run pam_control loop --record bags/run1 --ros-args --params-file ...

The same node classes as the separate executables, so the same node names, topics, types, QoS,
parameters and /diagnostics: an outside ``ros2 topic echo``, recorder or second controller sees
what it sees with separate processes. Parameters come as for any node (params file sections by
node name, ``/**`` for all, ``-p`` for all); remapping applies to every node. The plant's
``node.mode`` decides the others': in lockstep the controller synchronises per step
(``node.sync: lockstep``) and the controller, reference and recorder run on /clock
(``use_sim_time``); in wall mode none of them does.

In lockstep the plant's step is driven by the arrival of the command, in its callback, so one
step is a chain of callbacks on one thread: /clock, valve_applied and joint_states out, the
controller's step, the command back, the next period integrated. The run ends with the plant's
``node.duration``, on Ctrl-C or SIGTERM, or when a callback raises (exit 1, traceback logged);
every node is closed in order (plant, controller, reference, recorder last) either way.
"""

from __future__ import annotations

import argparse
from typing import Any

from rclpy.node import Node
from rclpy.parameter import Parameter

from pam_control.nodes.adaptive_controller import AdaptiveController
from pam_control.nodes.common import spin_nodes, split_ros_args
from pam_control.nodes.plant_sim import PlantSim
from pam_control.nodes.recorder import Recorder
from pam_control.nodes.reference import Reference


def main(args: list[str] | None = None) -> int:
    """Entry point: ``ros2 run pam_control loop [--record [DIR]] --ros-args ...``."""
    own, ros = split_ros_args(args)
    ap = argparse.ArgumentParser(prog='loop', description=__doc__,
                                 formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument('--record', nargs='?', const='', default=None, metavar='DIR',
                    help='a recorder node joins the loop (DIR: its output parameter; without '
                         'DIR, the params file must give recorder: output)')
    opts = ap.parse_args(own)
    mode: dict[str, str] = {}

    def plant() -> Node:
        node = PlantSim()
        mode['mode'] = node.settings.mode
        return node

    def follow(cls: type[Node], *extra: Parameter) -> Any:
        def make() -> Node:
            lock = mode['mode'] == 'lockstep'
            return cls(parameter_overrides=[Parameter('use_sim_time', value=lock), *extra])
        return make

    def controller() -> Node:
        sync = 'lockstep' if mode['mode'] == 'lockstep' else 'latest'
        return follow(AdaptiveController, Parameter('node.sync', value=sync))()

    factories = [plant, controller, follow(Reference)]
    if opts.record is not None:
        factories.append(follow(Recorder, *([Parameter('output', value=opts.record)]
                                            if opts.record else [])))
    return spin_nodes(factories, ['loop', *ros], composed=share_sim_clock)


def share_sim_clock(nodes: list[Node]) -> None:
    """Lockstep: one /clock subscription for the whole process instead of one per node. The
    reference's (reliable, every tick) drives its own sim clock through its ``time_source``;
    the sim clocks of the other nodes are attached to it (but the lockstep controller's, which
    follows the joint states' stamps), and their own TimeSource lets go of its subscription.
    Every node still has use_sim_time true and reads the same sim time; each /clock delivery
    saved is a deserialisation and a callback at every step."""
    ref = next((n for n in nodes if isinstance(n, Reference)), None)
    if ref is None or ref.time_source is None:
        return
    for node in nodes:
        if node is not ref and node.get_parameter('use_sim_time').value \
                and not getattr(node, 'drives_own_clock', False):
            node._time_source.detach_node()       # rclpy keeps a node's TimeSource here
            ref.time_source.attach_clock(node.get_clock())

if __name__ == '__main__':
    raise SystemExit(main())
