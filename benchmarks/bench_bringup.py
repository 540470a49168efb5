"""Bring-up from data, offline, on both shipped muscles: what the identification finds against
the truth, and the closed loop configured from it against the shipped controller (which is told
the plant's own b0 and leakage centres) and a PID tuned on the sine (compare.tune_pid).

    python benchmarks/bench_bringup.py            # prints Markdown (docs/benchmarks.md)

Every number comes from the offline simulator (deterministic): the excitation of the muscle's
scenario file (1 V multisine, 0.2-5 Hz, 40 s), core.bringup.identify.fit, its gain rule,
then physical_sin / physical_step (and dmsp10_*) with the scenario's controller section dropped
and the identified parameters only. The DDS lockstep chain gives the same figures to within its
rounding (test_bringup_dds.py).
"""

from __future__ import annotations

import math
import sys
import time
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

from pam_control import compare  # noqa: E402
from pam_control.core.control.baselines import PIDController  # noqa: E402
from pam_control.core.bringup.excitation import Excitation  # noqa: E402
from pam_control.core.bringup.identify import controller_parameters, fit  # noqa: E402
from pam_control.core.plant.model import derived_coefficients  # noqa: E402
from pam_control.core.config.scenario import load_dict, load_scenario  # noqa: E402
from pam_control.core.sim.simulator import simulate  # noqa: E402

MUSCLES = {'default (DMSP-20-300)': ('physical_sin', 'physical_step'),
           'second (DMSP-10-250)': ('dmsp10_sin', 'dmsp10_step')}


def identify(sin: str) -> tuple[object, object, dict]:
    sc = load_scenario(sin, [f'sim.duration={load_scenario(sin).excitation.duration}'])
    ex = Excitation(sc.excitation)
    r = simulate(sc, ex)
    d = r.data
    p = fit(d['t'], d['x1'], d['x2'], d['u_applied'], d['v_cmd'])
    return sc, p, controller_parameters(p, sc.sim.control_rate)


def closed(name: str, params: dict) -> dict:
    data = load_dict(name)
    data.pop('controller')
    return simulate(load_scenario(data, [f'{k}={v}' for k, v in params.items()])).metrics


def adapt_time(sin: str, p: object, params: dict, true: object, centres: bool
               ) -> list[tuple[float, float, float]]:
    """Start d1_hat, d2_hat at twice the fit (a stiffness wrong by 2x), and with ``centres``
    centre the leakage there too: the time for |d1_hat - d1| and |d2_hat - d2| to halve, and
    the rms error; with the time constants, and with the paper's rates (eta = 1)."""
    wrong = {'controller.initial.d1_hat': 2 * p.d1, 'controller.initial.d2_hat': 2 * p.d2}
    if centres:
        wrong.update({'controller.adaptation.d10': 2 * p.d1,
                      'controller.adaptation.d20': 2 * p.d2})
    out = []
    for extra in ({}, {'controller.adaptation.tau_d1': 0.0, 'controller.adaptation.tau_d2': 0.0,
                       'controller.adaptation.tau_leak': 0.0}):
        ov = [f'{k}={v}' for k, v in {**params, **wrong, **extra}.items()]
        r = simulate(load_scenario(sin, ov))
        halves = []
        for name, target in (('d1_hat', true.d1), ('d2_hat', true.d2)):
            err = np.abs(r[name] - target)
            below = np.nonzero(err < 0.5 * err[0])[0]
            halves.append(r['t'][below[0]] if len(below) else math.inf)
        out.append((*halves, r.metrics['rms_error']))
    return out


def _t(x: float) -> str:
    return 'never' if x == math.inf else f'{x:.2f} s'


def bringup_md() -> list[str]:
    """The section of docs/benchmarks.md, as Markdown lines."""
    t0 = time.time()
    md = ['## Bring-up from data: identified against true, and the loop from the fit', '',
          "`python benchmarks/bench_bringup.py`, offline: the excitation of each muscle's "
          "scenario (1 V multisine 0.2-5 Hz, 40 s, ramps of 1 s), `pam-identify`'s fit, its "
          'gain rule, then the loop with the scenario\'s controller section dropped. "True" is '
          '(9) with ku at the bias point (`derived_eq3` in metrics.json).', '',
          '| muscle | | d1 [1/s^2] | d2 [1/s] | b0 [rad/(s^2 V)] | R^2 | held-out fit |',
          '|---|---|---|---|---|---|---|']
    results = {}
    for muscle, (sin, _) in MUSCLES.items():
        sc, p, params = identify(sin)
        true = derived_coefficients(sc.plant.physical)
        results[muscle] = (sc, p, params, true)
        md.append(f'| {muscle} | true | {true.d1:.1f} | {true.d2:.2f} | {true.b0:.2f} | | |')
        cells = [f'{getattr(p, k):.{n}f} ± {p.se[k]:.{n}f} '
                 f'({100 * (getattr(p, k) / getattr(true, k) - 1):+.1f} %)'
                 for k, n in (('d1', 1), ('d2', 2), ('b0', 2))]
        md.append(f'| | identified | {" | ".join(cells)} | {p.r2:.4f} | '
                  f'{p.validation_fit:.1f} % |')
    md += ['', 'Gains by the rule: ' + '; '.join(
        f'{m}: c1 = c2 = {r[2]["controller.gains.c1"]}, ck1 = ck2 = '
        f'{r[2]["controller.gains.ck1"]}' for m, r in results.items()), '',
        '| muscle | scenario | controller | rms e (t ≥ 10 s) [rad] | saturated | longest '
        'pinned |', '|---|---|---|---|---|---|']
    for muscle, (sin, step) in MUSCLES.items():
        sc, p, params, true = results[muscle]
        pid, _ = compare.tune_pid(sin)
        for name in (sin, step):
            rows = {"shipped (told the plant's b0, d1, d2)": simulate(load_scenario(name)).metrics,
                    'bring-up (identified file only)': closed(name, params),
                    f'PID tuned on {sin}': simulate(load_scenario(name),
                                                    PIDController(pid)).metrics}
            for label, m in rows.items():
                rms = (f'{m["rms_error"]:.4f}' if m['bounded'] and m['rms_error'] is not None
                       else 'diverged')
                md.append(f'| {muscle} | {name} | {label} | {rms} | '
                          f'{100 * m["saturation_fraction"]:.1f} % | '
                          f'{m["longest_pinned_s"]:.2f} s |')
    md += ['', 'Adaptation on a physical scale: the controller from the fit, but d1_hat, d2_hat '
           'started at twice the fit (a stiffness wrong by 2x), and in the second row of each '
           'muscle centred there too (the leakage pulls toward the wrong values); 20 s of the '
           'sine. Time for |d1_hat - d1| and |d2_hat - d2| to halve (d1, d2 of (9)), and the rms '
           'error:', '',
           '| muscle | wrong | time constants (tau 2 s, leak 30 s): d1, d2, rms | paper rates '
           '(eta = 1, l = 0.1): d1, d2, rms |', '|---|---|---|---|']
    for muscle, (sin, _) in MUSCLES.items():
        sc, p, params, true = results[muscle]
        for centres in (False, True):
            (a1, a2, ra), (b1, b2, rb) = adapt_time(sin, p, params, true, centres)
            md.append(f'| {muscle} | {"start and centres" if centres else "start"} | '
                      f'{_t(a1)}, {_t(a2)}, {ra:.4f} rad | {_t(b1)}, {_t(b2)}, {rb:.4f} rad |')
    md += ['', f'({time.time() - t0:.0f} s)', '']
    return md


def main() -> None:
    print('\n'.join(bringup_md()))


if __name__ == '__main__':
    main()
