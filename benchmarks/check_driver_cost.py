"""What taking a sample costs pam-check-driver: rclpy's executor against the checker's drain.

    python benchmarks/check_driver_cost.py          # about 30 s

plant_sim (case1_sin, 1 kHz) publishes joint_states, valve_applied and valve_applied_stamped,
3 kHz in all. For 5 s each (after 1 s of the same, not counted), a subscriber of the three
(best effort, 1000 deep, with the message info the checker reads) takes them:

- ``executor``: rclpy's SingleThreadedExecutor, ``spin_once`` in a loop (the checker before);
- ``drain``: :meth:`pam_control.cli.check_driver.Listener.spin`'s way, one wait on the
  subscriptions and every sample each holds taken at once.

Prints the samples taken a second, the CPU (of one core) and per sample, and the lag from the
reader's reception to the callback (p50, p99).
"""

from __future__ import annotations

import subprocess
import sys
import tempfile
import textwrap
import time
from pathlib import Path

import yaml

from pam_control.cli.run import TEST_DOMAINS, child_env, start_node, stop_all

PROBE = textwrap.dedent("""
    import sys, time
    from contextlib import ExitStack
    import rclpy
    from rclpy.executors import SingleThreadedExecutor
    from rclpy.impl.implementation_singleton import rclpy_implementation as _rclpy
    from rclpy.qos import QoSProfile, ReliabilityPolicy, HistoryPolicy
    from sensor_msgs.msg import JointState
    from std_msgs.msg import Float64
    rclpy.init()
    n = rclpy.create_node('cost_probe')
    q = QoSProfile(depth=1000, reliability=ReliabilityPolicy.BEST_EFFORT,
                   history=HistoryPolicy.KEEP_LAST)
    lag = []
    def cb(m, info):
        lag.append(time.time() - 1e-9 * info['received_timestamp'])
    subs = [n.create_subscription(T, t, cb, q) for T, t in (
        (JointState, 'joint_states'), (JointState, 'valve_applied_stamped'),
        (Float64, 'valve_applied'))]
    way = sys.argv[1]
    ex = SingleThreadedExecutor()
    ex.add_node(n)
    end = time.monotonic() + 3.0
    while time.monotonic() < end:        # discovery, and the readers matched
        ex.spin_once(timeout_sec=0.01)
    mark = {}

    def measuring(now):
        # spin 6 s; the figures count from 1 s in (the warm-up's backlog taken by then)
        if not mark and now - start >= 1.0:
            lag.clear()
            mark['t0'], mark['c0'] = now, time.process_time()
        return now - start < 6.0
    start = time.monotonic()
    if way == 'executor':
        while measuring(time.monotonic()):
            ex.spin_once(timeout_sec=0.005)
    else:
        ctx = n.context
        with ExitStack() as st:
            for s in subs:
                st.enter_context(s.handle)
            st.enter_context(ctx.handle)
            ws = _rclpy.WaitSet(len(subs), 0, 0, 0, 0, 0, ctx.handle)
            while measuring(time.monotonic()):
                ws.clear_entities()
                for s in subs:
                    ws.add_subscription(s.handle)
                ws.wait(5_000_000)
                for s in subs:
                    while (r := s.handle.take_message(s.msg_type, False)) is not None:
                        s.callback(*r)
    t0, c0 = mark['t0'], mark['c0']
    dt, dc = time.monotonic() - t0, time.process_time() - c0
    lag.sort()
    q50, q99 = lag[len(lag) // 2], lag[int(0.99 * len(lag))]
    print(f'| {way} | {len(lag) / dt:.0f} | {100 * dc / dt:.0f} % | {1e6 * dc / len(lag):.0f} us'
          f' | {1e3 * q50:.2f} / {1e3 * q99:.2f} ms |', flush=True)
""")


def main() -> None:
    tmp = Path(tempfile.mkdtemp(prefix='pam_check_cost_'))
    env = child_env(TEST_DOMAINS[7])
    params = tmp / 'params.yaml'
    params.write_text(yaml.safe_dump({'plant_sim': {'ros__parameters': {'scenario':
                                                                        'case1_sin'}}}))
    procs = {'plant_sim': start_node('plant_sim', params, tmp / 'plant_sim.log', env)}
    try:
        time.sleep(2.0)
        print('| way | samples/s | CPU of one core | per sample | lag p50 / p99 |')
        print('|---|---|---|---|---|')
        for way in ('executor', 'drain'):
            subprocess.run([sys.executable, '-c', PROBE, way], env=env, timeout=60)
    finally:
        stop_all(procs)


if __name__ == '__main__':
    main()
