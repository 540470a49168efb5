"""pam-fake-device: a valve board, emulated on a pseudo-terminal, for valve_driver.

    pam-fake-device rig_sin --link /tmp/pam_valve &
    ros2 run pam_control valve_driver --ros-args -p scenario:=rig_sin -p node.port:=/tmp/pam_valve

Speaks docs/protocol.md on a pseudo-terminal whose path the symlink ``--link`` names (moved to the
new terminal after a disconnect, as a udev rule names a board). Behind it runs the plant of the
scenario, the real-rig effects included (core.wire.device.ValveBoard): the board's saturation and
watchdog, its encoder's counts. ``--step``: one control period per SET_VOLTAGE, for a lockstep
valve_driver (the loop then equals the offline run). Wall mode integrates at ``--rate`` against the
clock.

Faults, on command: a line on stdin ``KIND [N]`` injects N of a kind (crc, drop, late, garbage,
crc_in, reset, disconnect); ``stats`` prints the board's counts as JSON; ``quit`` ends. At random:
``--faults crc=0.01,drop=0.005`` injects each kind with that probability per request.

Exit 0 at SIGINT, SIGTERM, ``quit`` or the end of ``--duration`` (the link removed); 2 on a
bad option.
"""

from __future__ import annotations

import argparse
import json
import os
import signal
import sys
import time
from pathlib import Path
from typing import Any

from pam_control.cli import add_set, interruptible
from pam_control.core.wire.device import FAULTS, DeviceServer, PtyLink, ValveBoard
from pam_control.core.errors import ConfigError
from pam_control.core.config.scenario import load_scenario


def _faults(spec: str) -> dict[str, float]:
    out: dict[str, float] = {}
    for part in filter(None, (p.strip() for p in spec.split(','))):
        kind, sep, p = part.partition('=')
        if not sep or kind not in FAULTS:
            raise ConfigError('--faults', f'{part!r}: KIND=PROBABILITY with KIND one of '
                              f'{", ".join(FAULTS)}')
        try:
            prob = float(p)
        except ValueError:
            prob = -1.0
        if not 0.0 <= prob <= 1.0:
            raise ConfigError('--faults', f'{part!r}: a probability in [0, 1]')
        out[kind] = prob
    return out


def parser() -> argparse.ArgumentParser:
    ap = argparse.ArgumentParser(prog='pam-fake-device', description=__doc__,
                                 formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument('scenario', help='a shipped scenario or a YAML file (its plant is emulated)')
    add_set(ap, 'override a scenario key (dotted)')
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


@interruptible('pam-fake-device')
def main(argv: list[str] | None = None) -> int:
    args = parser().parse_args(argv)
    faults = _faults(args.faults)
    if args.rate <= 0.0 or args.late_s < 0.0 or args.disconnect_s < 0.0:
        raise ConfigError('', '--rate must be > 0, --late-s and --disconnect-s >= 0')
    sc = load_scenario(args.scenario, args.overrides)
    try:
        board = ValveBoard(sc.plant, control_rate=sc.sim.control_rate,
                           substeps=sc.sim.substeps, physics_rate=args.rate,
                           step_mode=args.step, counts_per_rev=args.counts_per_rev,
                           late_s=args.late_s, seed=args.seed)
    except ValueError as e:
        raise ConfigError('', str(e)) from None
    link = PtyLink(args.link)
    server = DeviceServer(board, link, faults=faults, seed=args.seed,
                          disconnect_s=args.disconnect_s)
    stop = {'now': False}

    def on_term(_sig: int, _frame: Any) -> None:
        stop['now'] = True
    old_term = signal.signal(signal.SIGTERM, on_term)
    old_int = signal.signal(signal.SIGINT, on_term)       # a server's normal stop: exit 0
    try:
        try:
            path = link.open()
        except OSError as e:
            raise ConfigError('--link', f'{args.link}: {e.strerror or e}') from None
        cpr = board.plant_cfg.sensor.counts_per_rev
        print(f'pam-fake-device: {args.link} -> {path} (scenario {sc.name}, '
              f'{"step" if args.step else "wall"} mode, {cpr} counts/rev)', flush=True)
        stdin_fd = -1 if sys.stdin is None or sys.stdin.closed or sys.stdin.isatty() \
            else sys.stdin.fileno()
        end = time.monotonic() + args.duration if args.duration > 0.0 else None
        while not stop['now'] and (end is None or time.monotonic() < end):
            ready = server.step((stdin_fd,) if stdin_fd >= 0 else ())
            if not ready:
                continue
            text = os.read(stdin_fd, 4096).decode(errors='replace')
            if not text:            # stdin closed: no more commands
                stdin_fd = -1
            for cmd in text.splitlines():
                word = cmd.split()[:1]
                if word == ['quit']:
                    stop['now'] = True
                elif word == ['stats']:
                    server.run_commands()       # the commands before it, first
                    print(json.dumps(server.stats()), flush=True)
                elif word:
                    try:
                        server.command(cmd)
                    except ValueError as e:
                        print(f'pam-fake-device: {e}', file=sys.stderr, flush=True)
    finally:
        signal.signal(signal.SIGTERM, old_term)
        signal.signal(signal.SIGINT, old_int)
        link.remove()
        server.close()
        if args.stats is not None:
            args.stats.write_text(json.dumps(server.stats(), indent=2))
    return 0


if __name__ == '__main__':
    raise SystemExit(main())
