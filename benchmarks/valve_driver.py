"""valve_driver over the emulated serial line (docs/protocol.md): the loop at 1 kHz, the faults,
and no bad frame applied.

    python benchmarks/valve_driver.py                  # all three parts, about 3 min
    python benchmarks/valve_driver.py --part loop --duration 60

1. ``loop``: adaptive_controller, reference and valve_driver at 1 kHz in wall mode, the board
   (pam-fake-device, rig_sin) behind a pseudo-terminal, for ``--duration`` s of board time:
   joint states published, commands lost, the loop delay (a command's stamp to the period whose
   request carried it), the line's faults, and the CPU of each process (from /proc, % of one
   core), valve_driver plus the emulator being the plant side.
2. ``faults``: the same loop with the board on a thread of this process, so each fault's effect
   is timed at the board: a burst of each kind (long enough to stop the loop: 100 periods), a
   reset and a 0.5 s disconnect; from the injection to the safe voltage at the board (the
   driver's SET of it, or the board's own watchdog), and from the end of the fault to the
   first command applied again.
3. ``frames``: the driver's loop object and the board on a pty, random faults of every kind in
   one request of two, until 10 000 are injected: voltages the board applied that the driver
   never sent, and readings the driver accepted that the board never sent (both must be 0).

Before and after, the machine's load (quiet.LoadWatch).
"""

from __future__ import annotations

import argparse
import json
import math
import os
import subprocess
import sys
import tempfile
import threading
import time
from pathlib import Path

import yaml

from quiet import LoadWatch

from pam_control.cli.run import child_env, start_node, stop_all

SAFE = 0.0


def cpu_seconds(pid: int) -> float:
    fields = Path(f'/proc/{pid}/stat').read_text().rsplit(')', 1)[1].split()
    return (int(fields[11]) + int(fields[12])) / os.sysconf('SC_CLK_TCK')


def write_params(tmp: Path, link: str, duration: float, rate: float) -> Path:
    p = tmp / 'params.yaml'
    p.write_text(yaml.safe_dump({
        '/**': {'ros__parameters': {'scenario': 'rig_sin'}},
        'valve_driver': {'ros__parameters': {
            'node.port': link, 'node.publish_rate': rate, 'node.duration': duration,
            'node.stats_file': str(tmp / 'stats.json'), 'node.safe_voltage': SAFE}},
        'reference': {'ros__parameters': {'node.start': 'now'}}}))
    return p


def part_loop(duration: float, rate: float) -> None:
    tmp = Path(tempfile.mkdtemp(prefix='pam_driver_'))
    link = str(tmp / 'valve')
    env = child_env()
    dev = subprocess.Popen([sys.executable, '-m', 'pam_control.cli.fake_device', 'rig_sin',
                            '--link', link, '--rate', str(rate)], stdout=subprocess.PIPE,
                           stderr=subprocess.STDOUT, text=True, env=env,
                           start_new_session=True)
    dev.stdout.readline()
    params = write_params(tmp, link, duration, rate)
    procs = {'pam-fake-device': dev}
    c0: dict[str, float] = {}
    c1: dict[str, float] = {}
    try:
        for name in ('adaptive_controller', 'reference', 'valve_driver'):
            procs[name] = start_node(name, params, tmp / f'{name}.log', env)
        time.sleep(5.0)
        c0 = {n: cpu_seconds(p.pid) for n, p in procs.items()}
        w0 = time.monotonic()
        procs['valve_driver'].wait(timeout=120 + 3 * duration)
        w1 = time.monotonic()
        for n, p in procs.items():
            if n != 'valve_driver':
                c1[n] = cpu_seconds(p.pid)
    finally:
        stop_all(procs)
    s = json.loads((tmp / 'stats.json').read_text())
    cpu = {n: 100 * (c1[n] - c0[n]) / (w1 - w0) for n in c1}
    cpu['valve_driver'] = 100 * s['cpu_fraction']
    print(f'loop: {rate:g} Hz, {duration:g} s of board time, rig_sin, wall mode')
    print(f'  joint_states published {s["joint_states_published"]}, commands received '
          f'{s["commands_received"]}, lost {s["commands_lost"]}, rejected stale '
          f'{s["rejected_stale"]}, out of order {s["rejected_out_of_order"]}, watchdog trips '
          f'{s["watchdog_trips"]}')
    period_ms = 1e3 / rate
    print(f'  loop delay (stamp -> applied): p50 {s["loop_delay_p50_ms"]:.3f} ms, p99 '
          f'{s["loop_delay_p99_ms"]:.3f} ms ({s["loop_delay_p99_ms"] / period_ms:.2f} periods), '
          f'max {s["loop_delay_max_ms"]:.3f} ms')
    print(f'  line faults: bad frames {s["bad_frames"]}, missed replies {s["missed_replies"]}, '
          f'stale replies {s["stale_replies"]}, disconnects {s["disconnects"]}')
    for n in ('valve_driver', 'pam-fake-device', 'adaptive_controller', 'reference'):
        print(f'  CPU {n}: {cpu[n]:.1f} % of one core')
    print(f'  CPU plant side (valve_driver + emulator): '
          f'{cpu["valve_driver"] + cpu["pam-fake-device"]:.1f} % of one core')


def part_faults(rate: float) -> None:
    from pam_control.core.wire.device import DeviceServer, PtyLink, ValveBoard
    from pam_control.core.config.scenario import load_scenario
    tmp = Path(tempfile.mkdtemp(prefix='pam_faults_'))
    sc = load_scenario('rig_sin')
    board = ValveBoard(sc.plant, control_rate=rate, physics_rate=rate, record=True)
    link = PtyLink(tmp / 'valve')
    server = DeviceServer(board, link, disconnect_s=0.5)
    link.open()
    run = {'on': True}
    th = threading.Thread(target=server.serve, args=(lambda: run['on'],), daemon=True)
    th.start()
    env = child_env()
    params = write_params(tmp, str(link.link), 0.0, rate)
    procs = {n: start_node(n, params, tmp / f'{n}.log', env)
             for n in ('adaptive_controller', 'reference', 'valve_driver')}
    rows = []
    try:
        end = time.monotonic() + 60
        while time.monotonic() < end and board.stats.applied < 3000:
            time.sleep(0.1)
        for cmd, lasts in (('drop 100', 0.1), ('crc 100', 0.1), ('late 100', 0.1),
                           ('crc_in 100', 0.1), ('garbage 100', 0.1), ('reset', 0.0),
                           ('disconnect 0.5', 0.5)):
            time.sleep(1.5)
            n0 = len(board.applied_log)
            t0 = time.monotonic()
            server.command(cmd)
            time.sleep(2.5)
            log = board.applied_log[n0:]
            safe = next((t for t, why, v in log if t >= t0 and (why != 'set' or v == SAFE)),
                        None)
            # the end of the fault: the burst's last period (at the rate), the reopen
            t_end = t0 + lasts
            resumed = next((t for t, why, v in log if t > t_end and why == 'set'
                            and v != SAFE), None)
            rows.append((cmd, None if safe is None else safe - t0,
                         None if resumed is None else resumed - t_end))
        alive = all(p.poll() is None for p in procs.values())
    finally:
        stop_all(procs)
        run['on'] = False
        th.join(5)
        link.remove()
        server.close()
    print(f'faults: the loop at {rate:g} Hz through the board (its watchdog '
          f"0.05 s, the driver's reply_timeout 0.02 s); all processes alive: {alive}")
    print(f'  {"fault":16s} {"to safe voltage":>16s} {"resumed after":>15s}')
    for cmd, to_safe, back in rows:
        f = (lambda x: 'never' if x is None else f'{1e3 * x:.1f} ms')
        print(f'  {cmd:16s} {f(to_safe):>16s} {f(back):>15s}')
    print(f'  board: {board.stats.watchdog_trips} watchdog trips, {board.stats.resets} resets, '
          f'{board.stats.bad_frames} bad frames dropped')


def part_frames(n_faults: int) -> None:
    from pam_control.core.wire.device import DeviceServer, PtyLink, ValveBoard
    from pam_control.core.wire.driver import DriverLoop, SerialBackend
    from pam_control.core.config.settings import DriverSettings
    from pam_control.core.config.scenario import load_scenario
    tmp = Path(tempfile.mkdtemp(prefix='pam_frames_'))
    sc = load_scenario('rig_sin')
    board = ValveBoard(sc.plant, record=True, late_s=0.005, seed=11)
    link = PtyLink(tmp / 'valve')
    server = DeviceServer(board, link, faults={'crc': 0.12, 'drop': 0.1, 'late': 0.1,
                                               'garbage': 0.1, 'crc_in': 0.1}, seed=11)
    link.open()
    run = {'on': True}
    th = threading.Thread(target=server.serve, args=(lambda: run['on'],), daemon=True)
    th.start()
    sent: set[float] = set()
    accepted = []

    class Recording(SerialBackend):
        def exchange(self, voltage, timeout):
            if voltage is not None:
                sent.add(voltage)
            r = super().exchange(voltage, timeout)
            if r is not None:
                accepted.append(r)
            return r
    path = str(link.link)
    lp = DriverLoop(sc.plant, DriverSettings(port=path, command_input='plain',
                                             reply_timeout=10.0), Recording(path))
    t0 = time.monotonic()
    try:
        assert lp.initial_reading(5.0)
        n = 0
        while sum(board.stats.injected.values()) < n_faults:
            lp.command_plain(0.37 * math.sin(0.01 * n))
            lp.tick(time.monotonic(), 0, 0.001)
            lp._exchange(lp.request_voltage(), 0.003)
            n += 1
    finally:
        run['on'] = False
        th.join(5)
        link.remove()
        server.close()
    wall = time.monotonic() - t0
    not_sent = sum(1 for _, why, v in board.applied_log if why == 'set' and v not in sent)
    invented = sum(1 for r in accepted if (r.count, r.applied, r.status) != (
        board.sent[r.seq].count, board.sent[r.seq].applied, board.sent[r.seq].status))
    print(f'frames: {n} requests in {wall:.1f} s, {sum(board.stats.injected.values())} faults '
          f'injected {dict(board.stats.injected)}')
    print(f'  applied by the board: {len(board.applied_log)}, of them never sent by the '
          f'driver: {not_sent}')
    print(f'  readings accepted by the driver: {len(accepted)}, of them never sent by the '
          f'board: {invented}')
    f = lp.faults()
    print(f'  counted by the driver: bad frames {f["bad_frames"]}, missed replies '
          f'{f["missed_replies"]}, stale replies {f["stale_replies"]}; by the board: bad '
          f'frames {board.stats.bad_frames}')


def main() -> None:
    ap = argparse.ArgumentParser()
    ap.add_argument('--part', choices=('loop', 'faults', 'frames', 'all'), default='all')
    ap.add_argument('--duration', type=float, default=60.0)
    ap.add_argument('--rate', type=float, default=1000.0)
    ap.add_argument('--faults', type=int, default=10_000)
    args = ap.parse_args()
    print(f'machine: {os.cpu_count()} cores, Python {sys.version.split()[0]}')
    with LoadWatch() as watch:
        if args.part in ('loop', 'all'):
            part_loop(args.duration, args.rate)
        if args.part in ('faults', 'all'):
            part_faults(args.rate)
        if args.part in ('frames', 'all'):
            part_frames(args.faults)
    print(watch.line())


if __name__ == '__main__':
    main()
