"""loop: plant_sim, adaptive_controller and reference (and optionally the recorder) composed in
one process, on one events executor, in one thread; with ``--excite``, plant_sim and the
excitation node (a bring-up experiment).

    ros2 run pam_control loop --ros-args --params-file config/case1_sin.yaml
    ros2 run pam_control loop --ros-args --params-file config/case1_sin.yaml \\
        -p node.mode:=lockstep -p node.duration:=20.0
    ros2 run pam_control loop --record bags/run1 --ros-args --params-file ...
    ros2 run pam_control loop --excite --record bags/excite --ros-args --params-file ...

The same node classes as the separate executables, so the same node names, topics, types, QoS,
parameters and /diagnostics: an outside ``ros2 topic echo``, recorder or second controller sees
what it sees with separate processes. Parameters come as for any node (params file sections by
node name, ``/**`` for all, ``-p`` for all); remapping applies to every node. The plant's
``node.mode`` decides the others': in lockstep the controller synchronises per step
(``node.sync: lockstep``) and the controller, reference and recorder run on /clock
(``use_sim_time``); in wall mode none of them does.

Between its own nodes the process delivers intra-process (``pam_control.nodes.common.intra``): the
participant ignores its own endpoints (Fast DDS), each message is handed to the other nodes'
callbacks directly, and DDS carries only what outside processes subscribe. ``--dds-delivery``
keeps delivery through DDS between the nodes too (the way to compare; also the fallback, said
in the log, with another middleware or a profile file of your own that does not ignore local
endpoints).

In lockstep the plant's step is driven by the arrival of the command, in its callback, so one
step is a chain of callbacks on one thread: /clock, valve_applied and joint_states out, the
controller's step, the command back, the next period integrated; delivered intra-process it
runs as a loop over the delivery queue, which hands back to the executor every 5 ms. The run
ends with the plant's ``node.duration``, on Ctrl-C or SIGTERM, or when a callback raises (exit
1, traceback logged); every node is closed in order (plant, controller, reference, recorder
last) either way.
"""

from __future__ import annotations

import argparse
import os
from typing import Any, Callable

from rclpy.node import Node
from rclpy.parameter import Parameter

from pam_control.core.config.registry import mode_parameters
from pam_control.nodes.common import intra
from pam_control.nodes.adaptive_controller import AdaptiveController
from pam_control.nodes.common.lifecycle import spin_nodes, split_ros_args
from pam_control.nodes.excitation import ExcitationNode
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
    ap.add_argument('--excite', action='store_true',
                    help="the excitation node takes the controller's and the reference's "
                         'place (a bring-up experiment, pam-run --excite --composed)')
    ap.add_argument('--dds-delivery', action='store_true',
                    help='deliver between the nodes of the process through DDS, not '
                         'intra-process (slower; for comparison)')
    opts = ap.parse_args(own)
    mode: dict[str, str] = {}
    profile, why = (None, 'asked (--dds-delivery)') if opts.dds_delivery else \
        intra.ignore_local_endpoints_profile()

    def plant() -> Node:
        node = PlantSim()
        mode['mode'] = node.settings.mode
        return node

    def follow(cls: type[Node], name: str, *extra: Parameter) -> Any:
        def make() -> Node:
            # what the plant's mode implies (the registry): use_sim_time, the controller's sync
            implied = mode_parameters(mode['mode'])[name]
            return cls(parameter_overrides=[*(Parameter(k, value=v) for k, v in implied.items()),
                                            *extra])
        return make

    factories = ([plant, follow(ExcitationNode, 'excitation')] if opts.excite else
                 [plant, follow(AdaptiveController, 'adaptive_controller'),
                  follow(Reference, 'reference')])
    if opts.record is not None:
        factories.append(follow(Recorder, 'recorder', *([Parameter('output', value=opts.record)]
                                                        if opts.record else [])))

    def compose(nodes: list[Node]) -> Callable[[], None] | None:
        if profile is not None:
            os.unlink(profile)            # read when the participant was made, at init
        share_sim_clock(nodes)
        return wire(nodes, why)
    try:
        return spin_nodes(factories, ['loop', *ros], composed=compose)
    finally:
        if profile is not None and os.path.exists(profile):
            os.unlink(profile)


def wire(nodes: list[Node], why: str) -> Callable[[], None] | None:
    """Intra-process delivery between ``nodes`` when their participant ignores its own
    endpoints; else DDS's, said in the log with the reason. Returns what to run at the end (the
    drops of keep-last histories, if any, are logged)."""
    log = nodes[0].get_logger()
    plant = next((n for n in nodes if isinstance(n, PlantSim)), None)
    if not intra.local_endpoints_ignored(nodes[0]):
        log.info('loop: delivery between the nodes through DDS'
                 + (f' ({why})' if why else ' (the participant does not ignore its own '
                    f'endpoints: a profile file that does not set {intra.IGNORE_LOCAL})'))
        if plant is not None:
            plant.delivery = 'dds'
        return None
    ip = intra.IntraProcess(nodes, nodes[0].stop_event)
    topics = ip.wire()
    log.info('loop: intra-process delivery on ' + ', '.join(
        f'{t} ({"+".join(p)} -> {"+".join(s)})' for t, (p, s) in sorted(topics.items())))
    if plant is not None:
        plant.delivery = 'intra-process'

    def done() -> None:
        lost = ip.dropped()
        if lost:
            log.warn('loop: dropped by keep-last histories (intra-process): ' + ', '.join(
                f'{t} {n}' for t, n in sorted(lost.items())))
    return done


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
