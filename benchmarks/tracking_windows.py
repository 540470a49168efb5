"""The tracking error a healthy loop shows on /diagnostics: where node.tracking_warn's default
comes from (docs/nodes.md).

    python benchmarks/tracking_windows.py          # every shipped scenario offline, ~1 min

adaptive_controller reports ``tracking_rms`` and ``tracking_max`` over each report window (1 s
of steps) and WARNs when the RMS exceeds ``node.tracking_warn``. For each shipped scenario, run
offline with its own gains (the same ControllerLoop the node runs), this prints the largest
window RMS (the first second, with its start-up transient, apart from the rest) and whether the
run stayed bounded; then the same for ``controller.gains.c1=2`` on physical_sin, the untuned
loop the issue saw at 1.67 rad.
"""

from __future__ import annotations

import numpy as np

from pam_control.core.config.scenario import load_scenario, scenario_names
from pam_control.core.sim.simulator import simulate


def windows(t: np.ndarray, e: np.ndarray) -> tuple[float, float]:
    """The largest 1 s window RMS of e: over the first second, and over the rest."""
    k = np.floor(t + 1e-9).astype(int)
    rms = [float(np.sqrt(np.mean(e[k == i] ** 2))) for i in range(k.max() + 1) if
           np.any(k == i)]
    return rms[0], max(rms[1:]) if len(rms) > 1 else float('nan')


def main() -> None:
    print('| scenario | bounded | first second [rad] | largest window after it [rad] |')
    print('|---|---|---|---|')
    runs = [(name, []) for name in scenario_names()]
    runs.append(('physical_sin', ['controller.gains.c1=2.0']))
    for name, sets in runs:
        r = simulate(load_scenario(name, sets))
        d = r.data
        e = d['x1'] - d['y_r']
        first, rest = windows(d['t'], e)
        label = name + (f' ({", ".join(sets)})' if sets else '')
        print(f'| {label} | {r.metrics["bounded"]} | {first:.4f} | {rest:.4f} |', flush=True)


if __name__ == '__main__':
    main()
