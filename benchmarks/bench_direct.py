"""A feasibility measurement for #10, not a mode of the package: how fast could a composed
lockstep loop run if the three nodes of one process handed their messages to each other by a
direct call (what rclcpp's intra-process communication does), while still publishing every
topic to DDS for outside subscribers?

    python benchmarks/bench_direct.py [--scenario case1_sin] [--duration 20]

It makes today's node classes (plant_sim, adaptive_controller, reference) in one process, as
``loop`` does, then rewires them: the subscriptions between them are destroyed, and each
publisher also calls its peers' callbacks (joint_states, valve_applied -> controller; /clock ->
reference; reference -> controller; the stamped command -> plant). The plant's lockstep step,
which calls itself through the command, is run as a loop (a trampoline) instead of a recursion.
Every message is still published (to no subscriber here). It prints the real-time factor and
compares every joint state with the offline simulator's (equal: the same RK4, ZOH and code).

rclpy has no intra-process path and no ``ignore_local_publications`` option, so the real mode
would need the participant to ignore its own endpoints (Fast DDS's
``fastdds.ignore_local_endpoints``) to keep outside subscribers and drop the duplicate local
deliveries; that is not tried here.
"""

from __future__ import annotations

import argparse
import sys
import time
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

import rclpy  # noqa: E402
from rclpy.parameter import Parameter  # noqa: E402
from rclpy.signals import SignalHandlerOptions  # noqa: E402

from pam_control.core.scenario import load_scenario  # noqa: E402
from pam_control.core.simulator import simulate  # noqa: E402
from pam_control.nodes.adaptive_controller import AdaptiveController  # noqa: E402
from pam_control.nodes.common import make_executor  # noqa: E402
from pam_control.nodes.plant_sim import PlantSim  # noqa: E402
from pam_control.nodes.reference import Reference  # noqa: E402


def tee(pub, *callbacks):
    """The publisher publishes, then calls ``callbacks`` with the message."""
    publish = pub.publish

    def both(msg):
        publish(msg)
        for cb in callbacks:
            cb(msg)
    pub.publish = both


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__,
                                 formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument('--scenario', default='case1_sin')
    ap.add_argument('--duration', type=float, default=20.0)
    a = ap.parse_args()
    rclpy.init(args=['bench_direct', '--ros-args', '-p', f'scenario:={a.scenario}'],
               signal_handler_options=SignalHandlerOptions.NO)
    rate = 1000.0
    plant = PlantSim(parameter_overrides=[
        Parameter('node.mode', value='lockstep'), Parameter('node.duration', value=a.duration)])
    ctrl = AdaptiveController(parameter_overrides=[
        Parameter('use_sim_time', value=True), Parameter('node.sync', value='lockstep')])
    ref = Reference(parameter_overrides=[
        Parameter('use_sim_time', value=True), Parameter('node.point_period', value=1 / rate),
        Parameter('node.rate', value=rate / 10), Parameter('node.points', value=12)])
    for node in (ctrl, ref):
        for sub in list(node.subscriptions):
            node.destroy_subscription(sub)
    plant.destroy_subscription(plant._sub_cmd)
    tee(plant.pub_clock, ref._on_clock)
    tee(ref.pub, ctrl._on_reference)
    tee(plant.pub_applied, ctrl._on_applied)
    xs = []
    tee(plant.pub_js, ctrl._on_joint_state, lambda m: xs.append(m.position[0]))
    tee(ctrl.pub_cmd_stamped, plant._on_command_stamped)

    # the trampoline: advancing does not publish the next step; the loop does
    advance, publish_step = plant._lockstep_advance, plant._lockstep_publish
    state = {'again': False, 'looping': False}

    def publish_next():
        state['again'] = True
        if not state['looping']:
            loop()
    plant._lockstep_publish = publish_next

    def loop():
        state['looping'] = True
        try:
            while state['again'] and plant._running:
                state['again'] = False
                publish_step()
        finally:
            state['looping'] = False
    plant._lockstep_advance = advance          # unchanged; it calls publish_next at its end

    def start():
        plant._start_timer.cancel()
        publish_next()
    plant._lockstep_start = start
    plant._start_timer.cancel()
    plant._start_timer = plant.create_timer(0.2, start)

    ex = make_executor()
    for n in (plant, ctrl, ref):
        ex.add_node(n)
    from pam_control.nodes.common import StopEvent
    stop = StopEvent()
    plant.stop_event = stop
    c0 = time.process_time()
    first = None
    first_step = plant._lockstep_publish

    def timed_first():
        nonlocal first
        if first is None:
            first = (time.monotonic(), plant._k)
        first_step()
    plant._lockstep_publish = timed_first
    while not stop.is_set():           # as spin_nodes does (spin_once misbehaves here)
        ex.spin_until_future_complete(stop.future, timeout_sec=0.1)
    end = time.monotonic()
    cpu = time.process_time() - c0
    wall = end - first[0]          # from the first step, as bench_loop measures the loop
    off = simulate(load_scenario(a.scenario, [f'sim.duration={a.duration}']))
    k = plant._k
    print(f'direct delivery, composed lockstep, {a.scenario}, {k} steps in {wall:.2f} s '
          f'(CPU {cpu:.2f} s): real-time factor {a.duration / wall:.2f}')
    import numpy as np
    d = np.abs(np.array(xs[:len(off['x1'])]) - off['x1'][:len(xs)])
    bad = np.nonzero(d > 1e-9)[0]
    print(f'{len(xs)} joint states against the offline run: max |x1 - x1_offline| = '
          f'{d.max():.3g}' + (f', first off at step {bad[0]}' if len(bad) else ' (equal)')
          + f'; controller steps {ctrl._n_steps}, inputs rejected {ctrl._rejected}')
    for n in (plant, ctrl, ref):
        n.destroy_node()
    rclpy.try_shutdown()


if __name__ == '__main__':
    main()
