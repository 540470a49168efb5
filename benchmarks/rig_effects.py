"""The rig's effects (docs/rig.md), each alone and together, against the paper's law with the
shipped gains, offline: RMS (t >= 10 s), max |e|, saturation, TV(u), and the speed of the
plant's extra states.

    python benchmarks/rig_effects.py            # a markdown table on stdout

TV(u) is the total variation of the applied voltage over the run [V]: a limit cycle or
chattering shows as a TV(u) many times that of the same scenario without the effect.
"""

from __future__ import annotations

import time

from pam_control.core.config.scenario import load_scenario
from pam_control.core.sim.simulator import simulate

RIG = ['plant.valve.tau=0.04', 'plant.valve.delay=0.0075', 'plant.valve.deadband=0.05',
       'plant.physical.hysteresis=0.07', 'plant.friction.coulomb=0.45',
       'plant.friction.static=0.6', 'plant.sensor.counts_per_rev=4096']

ROWS = [
    ('physical_sin', 'none', []),
    ('physical_sin', 'valve tau 40 ms', ['plant.valve.tau=0.04']),
    ('physical_sin', 'valve tau 80 ms (doubled)', ['plant.valve.tau=0.08']),
    ('physical_sin', 'valve delay 7.5 ms', ['plant.valve.delay=0.0075']),
    ('physical_sin', 'valve delay 40 ms', ['plant.valve.delay=0.04']),
    ('physical_sin', 'valve deadband 0.05 V', ['plant.valve.deadband=0.05']),
    ('physical_sin', 'hysteresis 7 %', ['plant.physical.hysteresis=0.07']),
    ('physical_sin', 'hysteresis 14 % (doubled)', ['plant.physical.hysteresis=0.14']),
    ('physical_sin', 'Coulomb 0.45 N m, breakaway 0.6', ['plant.friction.coulomb=0.45',
                                                         'plant.friction.static=0.6']),
    ('physical_sin', 'encoder 4096 counts', ['plant.sensor.counts_per_rev=4096']),
    ('physical_sin', 'all of params/rig.yaml (= rig_sin)', RIG),
    ('rig_sin', 'rig_sin (shipped)', []),
    ('rig_step', 'rig_step (shipped)', []),
    ('physical_step', 'physical_step, no effect (0.8 rad step)', []),
]


def main() -> None:
    print('| scenario | effect | RMS t>=10 s [rad] | max abs e [rad] | saturation | TV(u) [V] '
          '| run time [s] |')
    print('|---|---|---|---|---|---|---|')
    for name, label, sets in ROWS:
        sc = load_scenario(name, sets)
        t0 = time.perf_counter()
        m = simulate(sc).metrics
        dt = time.perf_counter() - t0
        print(f"| {name} | {label} | {m['rms_error']:.4f} | {m['max_abs_error']:.4f} | "
              f"{100 * m['saturation_fraction']:.1f} % | {m['total_variation_u']:.1f} | "
              f'{dt:.2f} |')


if __name__ == '__main__':
    main()
