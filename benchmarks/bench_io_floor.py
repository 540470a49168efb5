"""The CPU floor of the controller's message pattern at 1 kHz, with no control law at all.

    python benchmarks/bench_io_floor.py --duration 20

Runs plant_sim (wall mode, 1 kHz) against a bare rclpy node (EventsExecutor, the loop QoS) that
does only the controller's I/O, in three steps: (a) receive joint_states; (b) also publish a
Float64 per joint state; (c) also receive valve_applied. Prints the bare node's CPU for each: what
any Python controller with this interface pays before computing anything. Compare with the
adaptive_controller's figure from bench_loop.py. Then the round trip of a Float64 ping-pong
between two bare Python processes: the least a lockstep step costs.
"""

from __future__ import annotations

import argparse
import os
import subprocess
import sys
import tempfile
import textwrap
import time
from pathlib import Path

import yaml

from pam_control.cli.run import child_env, node_params, start_node, stop_all

BARE = textwrap.dedent("""
    import sys, time, rclpy
    from rclpy.node import Node
    from rclpy.signals import SignalHandlerOptions
    from rclpy.experimental import EventsExecutor
    from sensor_msgs.msg import JointState
    from std_msgs.msg import Float64
    from pam_control.nodes.common.lifecycle import install_stop_handlers
    from pam_control.nodes.common.messages import LOOP_QOS
    mode, seconds = sys.argv[1], float(sys.argv[2])
    stop = install_stop_handlers()
    rclpy.init(signal_handler_options=SignalHandlerOptions.NO)
    node = Node('bare_io')
    pub = node.create_publisher(Float64, 'valve_command', LOOP_QOS)
    n = [0]
    def on_js(m):
        n[0] += 1
        if mode != 'receive':
            pub.publish(Float64(data=0.0))
    node.create_subscription(JointState, 'joint_states', on_js, LOOP_QOS)
    if mode == 'receive_publish_applied':
        node.create_subscription(Float64, 'valve_applied', lambda m: None, LOOP_QOS)
    ex = EventsExecutor()
    ex.add_node(node)
    start = None
    while not stop.is_set():
        ex.spin_once(timeout_sec=0.1)
        if start is None and n[0] >= 2000:          # steady state
            start = (time.process_time(), time.monotonic(), n[0])
        if start is not None and time.monotonic() - start[1] >= seconds:
            break
    c0, w0, k0 = start
    w = time.monotonic() - w0
    print(f'{100 * (time.process_time() - c0) / w:.1f} {(n[0] - k0) / w:.0f}', flush=True)
    node.destroy_node()
    rclpy.try_shutdown()
""")

PING = textwrap.dedent("""
    import sys, time, rclpy
    from rclpy.node import Node
    from rclpy.signals import SignalHandlerOptions
    from rclpy.experimental import EventsExecutor
    from std_msgs.msg import Float64
    from pam_control.nodes.common.messages import LOOP_QOS
    role, n = sys.argv[1], int(sys.argv[2])
    rclpy.init(signal_handler_options=SignalHandlerOptions.NO)
    node = Node('ping_' + role)
    ex = EventsExecutor()
    ex.add_node(node)
    if role == 'echo':
        pub = node.create_publisher(Float64, 'pong', LOOP_QOS)
        node.create_subscription(Float64, 'ping', lambda m: pub.publish(m), LOOP_QOS)
        end = time.monotonic() + 120
        while time.monotonic() < end:
            ex.spin_once(timeout_sec=0.1)
    else:
        pub = node.create_publisher(Float64, 'ping', LOOP_QOS)
        got = []
        node.create_subscription(Float64, 'pong', lambda m: got.append(time.perf_counter()),
                                 LOOP_QOS)
        while pub.get_subscription_count() < 1 or node.count_publishers('pong') < 1:
            ex.spin_once(timeout_sec=0.05)
        time.sleep(1.0)
        rtt = []
        for k in range(n + 200):
            t0 = time.perf_counter()
            pub.publish(Float64(data=float(k)))
            while len(got) <= k:
                ex.spin_once(timeout_sec=1.0)
            if k >= 200:
                rtt.append(got[k] - t0)
        rtt.sort()
        print(f'{1e3 * rtt[len(rtt) // 2]:.3f} {1e3 * rtt[int(0.99 * len(rtt))]:.3f}', flush=True)
""")

COMPOSED = textwrap.dedent("""
    import sys, time, rclpy
    from rclpy.node import Node
    from rclpy.signals import SignalHandlerOptions
    from rclpy.experimental import EventsExecutor
    from rosgraph_msgs.msg import Clock
    from sensor_msgs.msg import JointState
    from std_msgs.msg import Float64
    from trajectory_msgs.msg import JointTrajectory, JointTrajectoryPoint
    from pam_control.nodes.common.messages import LOOP_QOS
    pattern, steps = sys.argv[1], int(sys.argv[2])
    rclpy.init(signal_handler_options=SignalHandlerOptions.NO)
    plant, ctrl, ref = Node('floor_plant'), Node('floor_controller'), Node('floor_reference')
    p_clock = plant.create_publisher(Clock, '/clock', LOOP_QOS)
    p_applied = plant.create_publisher(Float64, 'valve_applied', LOOP_QOS)
    p_js = plant.create_publisher(JointState, 'joint_states', LOOP_QOS)
    p_cmd = ctrl.create_publisher(Float64, 'valve_command', LOOP_QOS)
    p_ref = ref.create_publisher(JointTrajectory, 'reference', LOOP_QOS)
    js = JointState(name=['pam_joint'], position=[0.0], velocity=[0.0], effort=[0.0])
    clock, applied, cmd = Clock(), Float64(), Float64()
    window = JointTrajectory(joint_names=['pam_joint'], points=[
        JointTrajectoryPoint(positions=[0.0], velocities=[0.0], accelerations=[0.0])
        for _ in range(12)])
    k = [0]
    x = [0.1, 0.0]
    def step():
        t = k[0]
        clock.clock.sec, clock.clock.nanosec = divmod(t * 1_000_000, 1_000_000_000)
        p_clock.publish(clock)
        p_applied.publish(applied)
        js.header.stamp = clock.clock
        js.position, js.velocity = [x[0]], [x[1]]
        p_js.publish(js)
    def on_cmd(m):
        h, (x1, x2) = 1e-3, x                  # one Euler step stands in for RK4
        x[0], x[1] = x1 + h * x2, x2 + h * (0.1 * x1 + 0.65 * x2 + 2.0 * m.data)
        k[0] += 1
        if k[0] < steps:
            step()
    plant.create_subscription(Float64, 'valve_command', on_cmd, LOOP_QOS)
    def on_js(m):
        cmd.data = -m.position[0]
        p_cmd.publish(cmd)
    ctrl.create_subscription(JointState, 'joint_states', on_js, LOOP_QOS)
    if pattern == 'loop':                       # what the package's loop delivers
        ctrl.create_subscription(Float64, 'valve_applied', lambda m: None, LOOP_QOS)
        ctrl.create_subscription(JointTrajectory, 'reference', lambda m: None, LOOP_QOS)
        n = [0]
        def on_clock(m):
            n[0] += 1
            if n[0] % 10 == 1:
                p_ref.publish(window)
        ref.create_subscription(Clock, '/clock', on_clock, LOOP_QOS)
    ex = EventsExecutor()
    for node in (plant, ctrl, ref):
        ex.add_node(node)
    t_end = time.monotonic() + 2.0
    while time.monotonic() < t_end:
        ex.spin_once(timeout_sec=0.05)
    t0 = time.perf_counter()
    step()
    while k[0] < steps:
        ex.spin_once(timeout_sec=1.0)
    print(f'{steps / (time.perf_counter() - t0):.0f}', flush=True)
""")

MODES = {'receive': 'receive joint_states',
         'receive_publish': '+ publish a Float64 per joint state',
         'receive_publish_applied': '+ receive valve_applied'}


def main() -> None:
    ap = argparse.ArgumentParser()
    ap.add_argument('--duration', type=float, default=20.0)
    args = ap.parse_args()
    tmp = Path(tempfile.mkdtemp(prefix='pam_floor_'))
    params = tmp / 'params.yaml'
    params.write_text(yaml.safe_dump(node_params('physical_sin', 'wall',
                                                 args.duration + 10.0, [], {})))
    env = child_env()
    print(f'bare rclpy node at 1 kHz against plant_sim (wall), {args.duration:g} s each; '
          f'{os.cpu_count()} cores, Python {sys.version.split()[0]}')
    for mode, label in MODES.items():
        bare = subprocess.Popen([sys.executable, '-c', BARE, mode, str(args.duration)],
                                env=env, stdout=subprocess.PIPE, text=True)
        time.sleep(1.0)
        plant = {'plant_sim': start_node('plant_sim', params, tmp / 'plant_sim.log', env)}
        try:
            out, _ = bare.communicate(timeout=args.duration + 60)
        finally:
            bare.kill()
            stop_all(plant)
        cpu, rate = out.split()
        print(f'  {label:40s} {cpu:>6s} % of one core at {rate} joint_states/s')
    echo = subprocess.Popen([sys.executable, '-c', PING, 'echo', '0'], env=env)
    try:
        out = subprocess.run([sys.executable, '-c', PING, 'ping', '5000'], env=env,
                             capture_output=True, text=True, timeout=120).stdout
    finally:
        echo.kill()
        echo.wait()
    p50, p99 = out.split()
    print(f'  Float64 ping-pong between two Python processes: round trip p50 {p50} ms, p99 '
          f'{p99} ms -> a lockstep step (one round trip at least) caps the real-time factor at '
          f'{1.0 / float(p50):.1f}x for a 1 ms control period')
    print('one process, three bare nodes on one EventsExecutor, lockstep, no control law '
          '(steps/s = the real-time factor cap at 1 kHz; best of 3 runs of 20 000 steps):')
    for pattern, label in (('prototype', 'publish /clock, valve_applied, joint_states; only '
                                         'joint_states and the command delivered'),
                           ('loop', "the loop's deliveries: also /clock to the reference, "
                                    'valve_applied to the controller, a reference window '
                                    'every 10 steps')):
        rates = [int(subprocess.run([sys.executable, '-c', COMPOSED, pattern, '20000'], env=env,
                                    capture_output=True, text=True, timeout=300).stdout)
                 for _ in range(3)]
        print(f'  {label}: {max(rates)} steps/s (runs: {", ".join(map(str, rates))})')


if __name__ == '__main__':
    main()
