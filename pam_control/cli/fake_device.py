"""pam-fake-device: a valve board, emulated on a pseudo-terminal, for valve_driver.

    pam-fake-device rig_sin --link /tmp/pam_valve &
    ros2 run pam_control valve_driver --ros-args -p scenario:=rig_sin -p node.port:=/tmp/pam_valve

Speaks docs/protocol.md on a pseudo-terminal whose path the symlink ``--link`` names (moved to
the new terminal after a disconnect, as a udev rule names a board). Behind it runs the plant of
the scenario, the real-rig effects included (core.device.ValveBoard): the board's saturation and
watchdog, its encoder's counts. ``--step``: one control period per SET_VOLTAGE, for a lockstep
valve_driver (the loop then equals the offline run). Wall mode integrates at ``--rate`` against
the clock.

Faults, on command: a line on stdin ``KIND [N]`` injects N of a kind (crc, drop, late, garbage,
crc_in, reset, disconnect); ``stats`` prints the board's counts as JSON; ``quit`` ends. At random:
``--faults crc=0.01,drop=0.005`` injects each kind with that probability per request.

Exit 0 at SIGINT, SIGTERM, ``quit`` or the end of ``--duration``; 2 on a bad option.
"""

from __future__ import annotations

import argparse
import json
import os
import random
import select
import signal
import sys
import time
from pathlib import Path
from typing import Any

from pam_control.cli import interruptible
from pam_control.core.device import FAULTS, PtyLink, ValveBoard
from pam_control.core.errors import ConfigError
from pam_control.core.scenario import load_scenario


def _faults(spec: str) -> dict[str, float]:
    out: dict[str, float] = {}
    for part in filter(None, (p.strip() for p in spec.split(','))):
        kind, sep, p = part.partition('=')
        if not sep or kind not in FAULTS:
            raise ConfigError(f'--faults {part!r}: KIND=PROBABILITY with KIND one of '
                              f'{", ".join(FAULTS)}')
        try:
            prob = float(p)
        except ValueError:
            prob = -1.0
        if not 0.0 <= prob <= 1.0:
            raise ConfigError(f'--faults {part!r}: a probability in [0, 1]')
        out[kind] = prob
    return out


def parser() -> argparse.ArgumentParser:
    ap = argparse.ArgumentParser(prog='pam-fake-device', description=__doc__,
                                 formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument('scenario', help='a shipped scenario or a YAML file (its plant is emulated)')
    ap.add_argument('--set', action='append', default=[], metavar='KEY=VALUE',
                    help='override a scenario key (dotted)')
    ap.add_argument('--link', default='/tmp/pam_valve',
                    help='the symlink to the terminal the driver opens (default %(default)s)')
    ap.add_argument('--step', action='store_true',
                    help='step mode: one control period per SET_VOLTAGE (lockstep)')
    ap.add_argument('--rate', type=float, default=1000.0,
                    help='wall mode: the integration rate [Hz] (default %(default)s)')
    ap.add_argument('--counts-per-rev', type=int, default=0,
                    help="the encoder (default: the scenario's plant.sensor.counts_per_rev)")
    ap.add_argument('--faults', default='', help='random faults: KIND=P,... per request')
    ap.add_argument('--seed', type=int, default=0, help="the random faults' seed")
    ap.add_argument('--late-s', type=float, default=0.005,
                    help='how late a late reply is [s] (default %(default)s)')
    ap.add_argument('--disconnect-s', type=float, default=0.5,
                    help='how long a disconnect lasts [s] (default %(default)s)')
    ap.add_argument('--duration', type=float, default=0.0,
                    help='end after this many seconds of wall time (0: run until stopped)')
    ap.add_argument('--stats', type=Path, help='write the counts as JSON here at exit')
    return ap


def _stats(board: ValveBoard, link: PtyLink, disconnects: int) -> dict[str, Any]:
    st = board.stats
    return {'requests': st.requests, 'bad_frames': st.bad_frames, 'applied': st.applied,
            'watchdog_trips': st.watchdog_trips, 'resets': st.resets,
            'disconnects': disconnects, 'injected': dict(st.injected),
            'time_s': board.time_s, 'x1': board.plant.x1, 'applied_voltage': board.plant.u,
            'path': link.path}


@interruptible('pam-fake-device')
def main(argv: list[str] | None = None) -> int:
    args = parser().parse_args(argv)
    faults = _faults(args.faults)
    if args.rate <= 0.0 or args.late_s < 0.0 or args.disconnect_s < 0.0:
        raise ConfigError('--rate must be > 0, --late-s and --disconnect-s >= 0')
    sc = load_scenario(args.scenario, args.set)
    try:
        board = ValveBoard(sc.plant, control_rate=sc.sim.control_rate,
                           substeps=sc.sim.substeps, physics_rate=args.rate,
                           step_mode=args.step, counts_per_rev=args.counts_per_rev,
                           late_s=args.late_s, seed=args.seed)
    except ValueError as e:
        raise ConfigError(str(e)) from None
    rng = random.Random(args.seed + 1)
    link = PtyLink(args.link)
    stop = {'now': False}

    def on_term(_sig: int, _frame: Any) -> None:
        stop['now'] = True
    old_term = signal.signal(signal.SIGTERM, on_term)
    disconnects = 0
    try:
        path = link.open()
        cpr = board.plant_cfg.sensor.counts_per_rev
        print(f'pam-fake-device: {args.link} -> {path} (scenario {sc.name}, '
              f'{"step" if args.step else "wall"} mode, {cpr} counts/rev)', flush=True)
        stdin = sys.stdin if not sys.stdin.closed and not sys.stdin.isatty() else None
        stdin_fd = stdin.fileno() if stdin is not None else -1
        reopen_at: float | None = None
        end = time.monotonic() + args.duration if args.duration > 0.0 else None
        while not stop['now']:
            now = time.monotonic()
            if end is not None and now >= end:
                break
            if reopen_at is not None and now >= reopen_at:
                link.open()
                board.reader.reset()
                reopen_at = None
            waits = [0.1]
            if not args.step:
                waits.append(board.next_tick() - now)
            due = board.next_due()
            if due is not None:
                waits.append(due - now)
            if reopen_at is not None:
                waits.append(reopen_at - now)
            fds = [fd for fd in (link.master, stdin_fd) if fd is not None and fd >= 0]
            try:
                ready, _, _ = select.select(fds, [], [], max(0.0, min(waits)))
            except InterruptedError:
                continue
            if link.master is not None and link.master in ready:
                data = link.read()
                if data:
                    out = board.receive(data)
                    link.write(out)
                    for kind, p in faults.items():
                        if rng.random() < p:
                            if kind == 'disconnect':
                                link.close()
                                disconnects += 1
                                reopen_at = time.monotonic() + args.disconnect_s
                            else:
                                board.inject(kind)
            if stdin_fd >= 0 and stdin_fd in ready:
                line = os.read(stdin_fd, 4096).decode(errors='replace')
                if not line:            # stdin closed: no more commands
                    stdin_fd = -1
                for cmd in line.splitlines():
                    words = cmd.split()
                    if not words:
                        continue
                    if words[0] == 'quit':
                        stop['now'] = True
                    elif words[0] == 'stats':
                        print(json.dumps(_stats(board, link, disconnects)), flush=True)
                    elif words[0] == 'disconnect':
                        link.close()
                        disconnects += 1
                        board.stats.injected['disconnect'] = \
                            board.stats.injected.get('disconnect', 0) + 1
                        reopen_at = time.monotonic() + (float(words[1]) if len(words) > 1
                                                        else args.disconnect_s)
                    else:
                        try:
                            board.inject(words[0], int(words[1]) if len(words) > 1 else 1)
                        except ValueError as e:
                            print(f'pam-fake-device: {e}', file=sys.stderr, flush=True)
            board.tick(time.monotonic())
            if link.master is not None:
                link.write(board.due())
    finally:
        signal.signal(signal.SIGTERM, old_term)
        link.remove()
        if args.stats is not None:
            args.stats.write_text(json.dumps(_stats(board, link, disconnects), indent=2))
    return 0


if __name__ == '__main__':
    raise SystemExit(main())
