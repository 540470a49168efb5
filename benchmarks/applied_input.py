"""What a driver without valve_applied costs (docs/ros2_control.md): the offline run with the
u of delta_u (14) measured (``sim.applied_input: valve_applied``, what plant_sim and a
driver of this package's contract report) against the last command clipped at the u_M the
controller knows (``command``, what a ros2_control forward_command_controller leaves it).

    python benchmarks/applied_input.py

Prints per scenario: RMS error (t >= t_start), saturation, the largest |x1| difference between
the two runs, and whether each stayed bounded. The u_M the controller knows is the scenario's
``controller.saturation.u_M``, and the rows marked so set it to inf (unknown: delta_u = 0) or
to 20 % above the valve's.
"""

from __future__ import annotations

import math

import numpy as np

from pam_control.core.config.scenario import load_scenario
from pam_control.core.sim.simulator import simulate

CASES = [
    ('case1_sin', []), ('case1_sin', ['controller.saturation.u_M=.inf']),
    ('case1_sin', ['controller.saturation.u_M=0.9']), ('case2_sin', []),
    ('physical_sin', []), ('physical_step', []), ('rig_sin', []), ('rig_step', []),
]


def fmt(x: float | None) -> str:
    return 'n/a' if x is None or not math.isfinite(x) else f'{x:.4g}'


def main() -> int:
    print(f'{"scenario":13s} {"u_M known":10s} {"rms applied":>12s} {"rms command":>12s} '
          f'{"sat applied":>11s} {"sat command":>11s} {"max |dx1|":>10s}  bounded')
    for name, extra in CASES:
        runs = [simulate(load_scenario(name, [*extra, f'sim.applied_input={a}']))
                for a in ('valve_applied', 'command')]
        (a, b) = runs
        ma, mb = a.metrics, b.metrics
        n = min(len(a['x1']), len(b['x1']))
        d = float(np.max(np.abs(a['x1'][:n] - b['x1'][:n])))
        sc = load_scenario(name, extra)
        known = sc.controller.saturation.u_M
        print(f'{name:13s} {fmt(known):10s} {fmt(ma["rms_error"]):>12s} '
              f'{fmt(mb["rms_error"]):>12s} {100 * ma["saturation_fraction"]:>10.1f}% '
              f'{100 * mb["saturation_fraction"]:>10.1f}% {d:>10.3g}  '
              f'{ma["bounded"]}/{mb["bounded"]}')
    return 0


if __name__ == '__main__':
    raise SystemExit(main())
