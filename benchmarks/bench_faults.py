"""The two-host fault matrix (test/netns.py) as a table: plant_sim and the controller in two
network namespaces joined by a veth pair; a baseline, a 3 s link cut, 10 s of 5 % random loss
each way, a SIGKILL and restart of the controller; at each control rate asked for.

    sudo .venv/bin/python benchmarks/bench_faults.py [--rates 200 1000]

Needs root, iproute2 and iptables (apt-get install iptables); says why and exits 0 otherwise.
"""

from __future__ import annotations

import argparse
import sys
import tempfile
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parent.parent / 'test' / 'helpers'))

import netns  # noqa: E402


def _f(x: float | None, fmt: str) -> str:
    return '—' if x is None else format(x, fmt)


def table(results: list[dict]) -> list[str]:
    md = ['| rate | rms baseline [rad] | after 3 s cut | under 5 % loss | after restart | '
          'watchdog engaged after [s] | loop commands again after cut [s] | restarted '
          'controller commands after [s] | loop delay p50 / max [ms] (max age [ms]) | '
          'rejected stale | NaN |',
          '|---|---|---|---|---|---|---|---|---|---|---|']
    for m in results:
        r = m['rms']
        md.append(f'| {m["rate_hz"]:g} Hz | {_f(r["baseline"], ".4f")} | '
                  f'{_f(r["after cut"], ".4f")} | {_f(r["5 % loss"], ".4f")} | '
                  f'{_f(r["after restart"], ".4f")} | '
                  f'{", ".join(f"{x:.3f}" for x in m["watchdog_engaged_after_s"]) or "—"} | '
                  f'{_f(m["recovery_after_cut_s"], ".3f")} | '
                  f'{_f(m["restart_commands_after_s"], ".2f")} | '
                  f'{_f(m["loop_delay_p50_ms"], ".2f")} / {_f(m["loop_delay_max_ms"], ".2f")} '
                  f'({m["max_command_age_ms"]:g}) | {m["rejected_stale"]} | {m["nan"]} |')
    return md


def run(rates: list[float]) -> list[str]:
    why = netns.unavailable()
    if why is not None:
        return [f'Two-host fault matrix not run: {why}.']
    results = []
    for rate in rates:
        with tempfile.TemporaryDirectory() as tmp:
            results.append(netns.run_matrix(Path(tmp), rate=rate))
    return table(results)


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__,
                                 formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument('--rates', type=float, nargs='+', default=[200.0, 1000.0])
    args = ap.parse_args()
    print('\n'.join(run(args.rates)))


if __name__ == '__main__':
    main()
