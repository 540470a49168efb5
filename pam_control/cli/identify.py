"""pam-identify: fit the linear model (48) to a recorded loop and write a controller for it.

    pam-identify results/excite/bag --out identified.yaml --report results/identify
    pam-run physical_sin --params-file identified.yaml --out results/first

Also reads a pam-sim output directory (the offline bring-up: ``pam-sim SCENARIO --excite``).
Reads ``joint_states`` (the angle and velocity of ``pam_joint`` at each stamp) and
``valve_applied`` (the voltage applied over the period that ends at the next joint state) from
any bag of the loop: an excitation run (``pam-run SCENARIO --excite --record``) or a closed-loop
run. ``valve_command_stamped`` (or ``valve_command``), when recorded, measures how often the
valve saturated. Fits x2' = d1 x1 + d2 x2 + b0 u + c by filtered derivatives and least squares
(core.bringup.identify), validates on the last 30 % of the data, and writes an adaptive_controller
params file (section ``/**/adaptive_controller``: any namespace) with controller.b0, the leakage
centres and initial estimates at the fit, the adaptation as time constants, the valve bound
u_M from the recorded valve range (only when the valve saturated), and gains by the rule of
docs/bringup.md. ``--report DIR`` writes
fit.json and validation.png.

On a real rig (docs/rig.md) ``--valve`` also fits the valve's pressure lag and a transport delay
of any length, with their standard errors, and bounds the gains by them; ``--friction`` fits
Coulomb friction and writes its compensation; ``--hysteresis`` fits a Prandtl-Ishlinskii
hysteresis of x1. What the model cannot explain is reported as the residual's split by the
direction of motion.

A bag that cannot identify the model gets a refusal that names what is missing (exit 3);
missing topics or an unreadable bag exit 2.
"""

from __future__ import annotations

import argparse
import json
import sys
import time
from pathlib import Path
from typing import Any

import numpy as np
import yaml

from pam_control.bag_io import BagError, read_bag, role
from pam_control.core.base import stamp_ns
from pam_control.cli import add_out, interruptible
from pam_control.core.bringup.spread import Spread, bands, spread
from pam_control.core.bringup.noise import (NoiseLevels, encoder_step, noise_levels,
                                            observer_model, observer_parameters)
from pam_control.core.bringup.identify import (Fit, FitOptions, GainRule, IdentificationError,
                                               controller_parameters, fit)

JOINT = 'pam_joint'


def bag_series(path: Path) -> tuple[dict[str, np.ndarray], dict[str, Any]]:
    """t, x1, x2, u (applied over [t_k, t_k+1)) and v (the command, NaN where not recorded)
    from a bag, and the bag's custom data.

    Raises:
        BagError: unreadable, or joint_states / valve_applied missing or empty.
    """
    info, msgs = read_bag(path)
    js = [m for m in msgs if role(m.topic) == 'joint_states']
    applied = [m for m in msgs if role(m.topic) == 'valve_applied']
    missing = [n for n, lst in (('joint_states', js), ('valve_applied', applied)) if not lst]
    if missing:
        raise BagError(f'{path}: no {" and no ".join(missing)} messages (recorded topics: '
                       f'{", ".join(sorted(info.topics)) or "none"}); pam-identify needs '
                       'joint_states and valve_applied (the voltage the valve really applied)')
    rows = []
    for m in js:
        names = list(m.msg.name)
        if JOINT not in names:
            continue
        i = names.index(JOINT)
        if i >= len(m.msg.position) or i >= len(m.msg.velocity):
            continue
        rows.append((stamp_ns(m.msg.header.stamp), m.t_ns, m.msg.position[i],
                     m.msg.velocity[i]))
    if len(rows) < 3:
        raise BagError(f'{path}: joint_states has {len(rows)} usable samples of {JOINT!r}')
    st = np.array([r[0] for r in rows], dtype=np.int64)
    log = np.array([r[1] for r in rows], dtype=np.int64)
    x1 = np.array([r[2] for r in rows], dtype=float)
    x2 = np.array([r[3] for r in rows], dtype=float)
    a_val = np.array([m.msg.data for m in applied], dtype=float)
    v = np.full(len(rows) - 1, np.nan)
    by_stamp = {}
    for m in msgs:
        if role(m.topic) == 'valve_command_stamped' and len(m.msg.effort):
            by_stamp[stamp_ns(m.msg.header.stamp)] = float(m.msg.effort[0])
    if by_stamp:
        v = np.array([by_stamp.get(int(s), np.nan) for s in st[:-1]])
    u = _pair_applied(a_val, np.array([m.t_ns for m in applied], dtype=np.int64), log, v)
    order = np.argsort(st[:-1], kind='stable')
    data = {'t': st[:-1][order] * 1e-9, 'x1': x1[:-1][order], 'x2': x2[:-1][order],
            'u': u[order], 'v': v[order]}
    keep = np.isfinite(data['u'])
    if not np.all(keep):
        data = {k: a[keep] for k, a in data.items()}
    return data, dict(info.custom_data)


def sim_series(path: Path) -> tuple[dict[str, np.ndarray], dict[str, Any]]:
    """The same series from a pam-sim output directory (timeseries.csv or .npz, metrics.json):
    the offline bring-up. x1, x2 are the measured ones (x1_measured, x2_measured).

    Raises:
        BagError: the files are not readable or lack a column.
    """
    try:
        if (path / 'timeseries.npz').exists():
            with np.load(path / 'timeseries.npz') as z:
                cols = {k: z[k] for k in z.files}
        else:
            arr = np.genfromtxt(path / 'timeseries.csv', delimiter=',', names=True)
            cols = {k: np.atleast_1d(arr[k]) for k in arr.dtype.names or ()}
        meta = json.loads((path / 'metrics.json').read_text()) \
            if (path / 'metrics.json').exists() else {}
    except (OSError, ValueError) as exc:
        raise BagError(f'{path}: cannot read the pam-sim output: {exc}') from exc
    missing = [c for c in ('t', 'x1', 'x2', 'u_applied') if c not in cols]
    if missing:
        raise BagError(f'{path}: the pam-sim output has no {", ".join(missing)} column')
    # what the controller measured (an encoder's counts), as a bag's joint_states holds it;
    # the true state only in an output from before these columns
    x1, x2 = ((cols['x1_measured'], cols['x2_measured']) if 'x1_measured' in cols
              else (cols['x1'], cols['x2']))
    data = {'t': cols['t'], 'x1': x1, 'x2': x2, 'u': cols['u_applied'],
            'v': cols.get('v_cmd', np.full(len(cols['t']), np.nan))}
    name = (meta.get('parameters') or {}).get('name')
    return data, ({'scenario': name} if name else {})


def _pair_applied(a_val: np.ndarray, a_log: np.ndarray, js_log: np.ndarray,
                  v: np.ndarray) -> np.ndarray:
    """u over [t_k, t_k+1) for each joint state k but the last.

    The plant publishes one valve_applied (u of the period that ends) just before each joint
    state, so the one before joint state k+1 holds the u applied after joint state k. With a
    few messages more than joint states (one at start-up or shutdown) the sequences are
    aligned at the offset where u best matches the commands; with messages lost (best effort),
    each joint state takes the last valve_applied received before it.
    """
    n = len(js_log)
    extra = len(a_val) - n
    if 0 <= extra <= 5:
        best, best_score = a_val[:n], -1.0
        for j in range(extra + 1):
            cand = a_val[j:j + n]
            ok = np.isfinite(v)
            score = (float(np.mean(np.abs(cand[1:][ok] - v[ok]) <= 1e-9 * np.maximum(
                1.0, np.abs(v[ok])))) if ok.any() else (1.0 if j == extra else 0.0))
            if score > best_score:
                best, best_score = cand, score
        return best[1:]
    idx = np.searchsorted(a_log, js_log, side='right') - 1
    u_end = np.where(idx >= 0, a_val[np.clip(idx, 0, None)], np.nan)
    return u_end[1:]


def true_coefficients(custom: dict[str, Any]) -> dict[str, float] | None:
    """The simulated plant's (9) coefficients, when the bag says which scenario it ran (for
    comparing a fit with the truth; a real rig has none)."""
    name = custom.get('scenario')
    if not name:
        return None
    try:
        from pam_control.core.plant.model import derived_coefficients
        from pam_control.core.config.scenario import load_scenario
        overrides = json.loads(custom.get('overrides') or '[]')
        sc = load_scenario(name, [o for o in overrides if o.startswith('plant.')])
    except Exception:   # noqa: BLE001 - a bag from elsewhere: no truth to show
        return None
    if sc.plant.physical is not None:
        return derived_coefficients(sc.plant.physical)._asdict()
    assert sc.plant.linear is not None
    lin = sc.plant.linear
    return {'d1': lin.d1, 'd2': lin.d2, 'b0': lin.b0, 'b2': 0.0}


def write_params(path: Path, params: dict[str, Any], header: list[str],
                 tune: dict[str, Any] | None = None) -> None:
    """The params file: comments, then one section for the controller in any namespace (and
    ``tune``: pam-tune's, a section no node reads)."""
    doc: dict[str, Any] = {'/**/adaptive_controller': {'ros__parameters': params}}
    if tune:
        doc['pam_tune'] = {'ros__parameters': tune}
    body = yaml.safe_dump(doc, sort_keys=False)
    path.parent.mkdir(parents=True, exist_ok=True)
    path.write_text(''.join(f'# {line}\n' for line in header) + body)


def figure(fit_: Any, path: Path) -> None:
    """Validation: measured and simulated x1 on the held-out data, and u."""
    import matplotlib
    matplotlib.use('Agg')
    import matplotlib.pyplot as plt
    val = fit_.validation
    fig, ax = plt.subplots(2, 1, figsize=(8, 5), sharex=True)
    ax[0].plot(val['t'], val['x1'], label='measured x1')
    ax[0].plot(val['t'], val['x1_sim'], '--', label='(48) fitted, simulated')
    ax[0].set_ylabel('x1 [rad]')
    ax[0].set_title(f'held-out validation: fit {fit_.validation_fit:.1f} %, R^2 of the '
                    f'acceleration {fit_.r2:.4f}')
    ax[0].legend(loc='upper right')
    ax[1].plot(val['t'], val['u'], color='tab:gray')
    ax[1].set_ylabel('u applied [V]')
    ax[1].set_xlabel('t [s]')
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)


def _parser() -> argparse.ArgumentParser:
    """pam-identify's arguments."""
    ap = argparse.ArgumentParser(prog='pam-identify', description=__doc__,
                                 formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument('bag', type=Path)
    add_out(ap, 'the params file to write')
    ap.add_argument('--report', type=Path, default=None, metavar='DIR',
                    help='write fit.json and validation.png here')
    ap.add_argument('--control-rate', type=float, default=None,
                    help="rate the controller will run at [Hz] (default: the bag's sample "
                         'rate); bounds the gains')
    ap.add_argument('--cutoff', type=float, default=20.0,
                    help='zero-phase low-pass on every column [Hz]')
    ap.add_argument('--theta2', action='store_true',
                    help='also fit b2 of the theta^2 input gain (reported; the controller '
                         'uses b0)')
    ap.add_argument('--max-delay', type=int, default=0,
                    help='search an input delay of 0..N control periods')
    ap.add_argument('--valve', action='store_true',
                    help='fit the valve of a real rig too: its pressure lag tau and a transport '
                         'delay of any length (replaces --max-delay; docs/rig.md), and bound '
                         'the gains by them')
    ap.add_argument('--max-tau', type=float, default=FitOptions.max_tau,
                    help='--valve: largest lag searched [s]')
    ap.add_argument('--max-valve-delay', type=float, default=FitOptions.max_valve_delay,
                    help='--valve: largest delay searched [s]')
    ap.add_argument('--highpass', type=float, default=None,
                    help='band-pass from this frequency [Hz] instead of a low-pass: removes a '
                         'slow load or drift the model lacks (default 1.0 with --valve, '
                         'else 0 = off)')
    ap.add_argument('--velocity', choices=('measured', 'from-x1'), default=None,
                    help="x2 of the fit: joint_states' velocity, or the central difference of "
                         'the position (default from-x1 with --valve: a velocity a driver '
                         'filters from encoder counts lags, and the lag would be taken for '
                         'valve delay; else measured)')
    ap.add_argument('--friction', action='store_true',
                    help='also fit a Coulomb friction term f_c sign(x2) [rad/s^2], and write '
                         'its compensation (controller.compensation.coulomb)')
    ap.add_argument('--hysteresis', action='store_true',
                    help='also fit a Prandtl-Ishlinskii hysteresis of x1 (reported; without '
                         'it a muscle with hysteresis biases the other parameters, b0 20-60 %% '
                         'low on rig_sin)')
    ap.add_argument('--holdout', type=float, default=0.3,
                    help='share of the data, at the end, kept for validation')
    ap.add_argument('--u-M', dest='u_M', type=float, default=None,
                    help='the valve bound u_M [V] when known (default: the largest |u| '
                         'recorded, if the valve saturated; else none is written)')
    ap.add_argument('--tau-adapt', type=float, default=GainRule.tau_adapt,
                    help='time constant of d1_hat, d2_hat at the operating scale [s]')
    ap.add_argument('--bandwidth-ratio', type=float, default=GainRule.bandwidth_ratio,
                    help='c1 = c2 = ratio * omega_n (bounded, docs/bringup.md)')
    ap.add_argument('--valve-lead', type=float, default=GainRule.valve_lead,
                    help="with --valve: write the controller's lead that makes the fitted lag "
                         'tau this many times faster (controller.compensation.valve_tau, '
                         'docs/rig.md); 1 = no lead, c bounded by 1 / (tau + delay) alone')
    ap.add_argument('--no-spread', dest='spread', action='store_false',
                    help='skip the refits that show a bias (the first and the second half, '
                         'without each effect: core.bringup.spread), and the bands pam-tune '
                         'draws from')
    ap.add_argument('--observer', choices=('auto', 'kalman', 'alpha_beta', 'none'),
                    default='auto',
                    help="write the controller's velocity observer (controller.observer, "
                         'docs/rig.md) on the fitted model, its noise levels from the data; '
                         'auto: kalman where the position comes from an encoder (on a grid of '
                         'counts), else none')
    return ap


def _highpass(ap: argparse.ArgumentParser, a: argparse.Namespace) -> float:
    """The arguments checked (a bad one: argparse's error, exit 2); the band-pass's lower
    edge."""
    if not 0.0 <= a.holdout < 0.9:
        ap.error('--holdout must be in [0, 0.9)')
    if a.cutoff <= 0 or a.max_delay < 0 or a.tau_adapt <= 0 or a.bandwidth_ratio <= 0:
        ap.error('--cutoff, --tau-adapt and --bandwidth-ratio must be > 0, --max-delay >= 0')
    if not a.valve_lead >= 1.0:
        ap.error('--valve-lead must be >= 1 (1 = no lead)')
    if not (a.max_tau > 0 and a.max_valve_delay >= 0):
        ap.error('--max-tau must be > 0 and --max-valve-delay >= 0')
    highpass = a.highpass if a.highpass is not None else (1.0 if a.valve else 0.0)
    if not 0.0 <= highpass < a.cutoff:
        ap.error(f'--highpass must be in [0, --cutoff = {a.cutoff:g}) Hz')
    return highpass


def _u_M(a: argparse.Namespace, p: Fit, params: dict[str, Any]) -> str:
    """u_M into params when known (given, or the recorded bound of a saturated valve); what
    is said of it."""
    u_max = max(abs(p.u_range[0]), abs(p.u_range[1]))
    if a.u_M is not None:
        params['controller.saturation.u_M'] = float(a.u_M)
        u_M_note = 'given with --u-M'
    elif p.saturated_fraction > 0.0:
        u_M_note = (f'the largest |u| recorded; the valve saturated '
                    f'{100 * p.saturated_fraction:.1f} % of the time')
    else:
        u_M_note = (f'not written: the valve never saturated (it applied every command, up to '
                    f'{u_max:.4g} V), so the data show only u_M >= {u_max:.4g} V; give --u-M')
    return u_M_note


def _header(a: argparse.Namespace, p: Fit, u_M_note: str) -> list[str]:
    """The params file's header: where it comes from, the fit, its quality, its residual."""
    se = p.se
    header = [
        f'adaptive_controller parameters identified by pam-identify from {a.bag}',
        f'on {time.strftime("%Y-%m-%d %H:%M:%S")}; the rule of each value: docs/bringup.md.',
        f'fit of (48): d1 = {p.d1:.6g} +- {se["d1"]:.2g} 1/s^2, d2 = {p.d2:.6g} +- '
        f'{se["d2"]:.2g} 1/s, b0 = {p.b0:.6g} +- {se["b0"]:.2g} rad/(s^2 V), c = {p.c:.4g}'
        + (f', b2 = {p.b2:.4g} +- {se["b2"]:.2g}' if p.b2 is not None else '')
        + (f', f_c = {p.fc:.4g} +- {se["fc"]:.2g} rad/s^2' if p.fc is not None else '')
        + (f', valve: tau = {p.tau:.4g} +- {se["tau"]:.2g} s, delay = {p.valve_delay:.4g} +- '
           f'{se["valve_delay"]:.2g} s'
           + ('' if p.valve_split else
              f' (not told apart: the excitation stays below the corner; tau + delay = '
              f'{p.tau + p.valve_delay:.4g} +- {se["tau+delay"]:.2g} s)')
           if p.tau is not None else f', input delay {p.delay} periods'),
        *([f'hysteresis (Prandtl-Ishlinskii, stop operators at '
           f'{", ".join(f"{r:.3g}" for r in p.hysteresis_thresholds)} rad): weights '
           f'{", ".join(f"{w:.4g}" for w in p.hysteresis_weights)} 1/s^2']
          if p.hysteresis_thresholds else []),
        f'R^2 {p.r2:.4f}, residual std {p.residual_std:.3g} rad/s^2, held-out fit '
        f'{p.validation_fit:.1f} %, {p.n_samples} samples over {p.duration:.1f} s',
        f'omega_n = {p.omega_n:.4g} rad/s, zeta = {p.zeta:.3g}; u_M: {u_M_note}',
    ]
    st = p.structure
    header.append(
        f'residual by direction of motion: split {st["mean_split"]:.3g} rad/s^2 '
        f'({100 * st["split_to_drive"]:.1f} % of the drive), {100 * st["direction_share"]:.1f} %'
        ' of the residual variance (dry friction or hysteresis the model lacks; docs/rig.md)')
    return header


def _warn(a: argparse.Namespace, p: Fit, params: dict[str, Any], rate: float,
          rule: GainRule) -> None:
    """What the user must know of the gains: a valve that bounds them, a residual that
    follows the direction of motion."""
    st = p.structure
    if p.tau is not None:
        c_joint = min(max(rule.bandwidth_ratio * p.omega_n, rule.c_min), rate / rule.rate_ratio)
        c_valve = params['controller.gains.c1']
        lead = params.get('controller.compensation.valve_lead')
        if lead is not None:
            print(f'pam-identify: the valve lead makes the lag {lead:g}x faster '
                  f'(controller.compensation.valve_tau = {1e3 * p.tau:.1f} ms); it multiplies '
                  "the command's noise by as much (docs/rig.md)")
        if c_valve < 0.75 * c_joint:
            why = (f'with the lead, tau / {lead:g} + delay = '
                   f'{1e3 * (p.tau / lead + p.valve_delay):.1f} ms' if lead is not None else
                   f'tau {1e3 * p.tau:.1f} ms, delay {1e3 * p.valve_delay:.1f} ms, no lead'
                   + ('' if p.valve_split else ': the excitation did not reach the lag corner, '
                      'so the lag is not known apart from the delay'))
            print(f'pam-identify: warning: the valve ({why}) bounds c1 = c2 to {c_valve:.3g}, '
                  f'below the {c_joint:.3g} the joint asks for: the loop stays clear of the '
                  "valve's limit cycle but tracks that much slower (docs/rig.md)",
                  file=sys.stderr)
    if st['direction_share'] > 0.1 or st['split_to_drive'] > 0.02:
        print('pam-identify: warning: the residual follows the direction of motion '
              f'({100 * st["direction_share"]:.0f} % of its variance, a split of '
              f'{100 * st["split_to_drive"]:.1f} % of the drive): friction or hysteresis the '
              'model lacks' + ('' if a.friction else '; try --friction') +
              '; a loop with these gains may stick or cycle at reversals', file=sys.stderr)


def _spread_line(sp: Spread) -> str:
    """The header's line of the refits (core.bringup.spread)."""
    done = [k for k, r in sp.refits if not isinstance(r, str)]
    refused = [k for k, r in sp.refits if isinstance(r, str)]
    b = bands(sp)
    return (f'spread over refits ({", ".join(done)}' + (f'; refused: {", ".join(refused)}'
                                                       if refused else '') + '): '
            + ', '.join(f'{k} {100 * m:.1f} %' for k, m in sp.move.items())
            + '; over the halves alone: '
            + ', '.join(f'{k} {100 * m:.1f} %' for k, m in sp.data_move.items())
            + f'; pam-tune bands {b["band"]:g} (model), {b["rig_band"]:g} (rig), from the halves')


def _observer(a: argparse.Namespace, p: Fit, data: dict[str, np.ndarray],
              params: dict[str, Any]) -> NoiseLevels | None:
    """--observer: its parameters into ``params``, chosen on the excitation's own position and
    applied input (core.bringup.noise); what was chosen, said. None: off."""
    if a.observer == 'none':
        return None
    grid = encoder_step(data['x1'])
    if a.observer == 'auto' and grid is None:
        print('pam-identify: the position lies on no grid of counts (no encoder): the '
              'observer is left off (--observer kalman writes it)')
        return None
    kind = 'kalman' if a.observer == 'auto' else a.observer
    model, delay = observer_model(p)
    x1 = data['x1']
    # the loop's observer takes the u held over the period that ends at each sample
    u_prev = np.concatenate([[data['u'][0]], data['u'][:-1]])
    ok = np.isfinite(x1) & np.isfinite(u_prev)
    x1, u_prev = x1[ok], u_prev[ok]          # (a bag's missing samples: left out)
    levels = noise_levels(x1, u_prev, p.period, model, delay, a.cutoff)
    params.update(observer_parameters(p, levels, kind))
    print(f'pam-identify: observer {kind}: position noise {1e3 * levels.position_noise:.3g} '
          'mrad' + (f' (an encoder of {2 * np.pi / grid:.0f} counts/rev)' if grid else '')
          + f', acceleration noise {levels.accel_noise:g} rad/s^2, disturbance '
          + (f'{levels.disturbance_noise:g} rad/s^3' if levels.disturbance_noise else 'none')
          + f' (the likeliest; its innovations {levels.consistency:.2f} times the variance it '
          'expects)')
    return levels


def _report(a: argparse.Namespace, p: Fit, params: dict[str, Any], custom: Any,
            levels: NoiseLevels | None, sp: Spread | None = None) -> None:
    """--report: fit.json (with the errors against the true coefficients a simulated bag
    stores) and validation.png."""
    a.report.mkdir(parents=True, exist_ok=True)
    out = {'bag': str(a.bag), 'fit': p.summary(), 'parameters': params,
           'true_local': true_coefficients(custom),
           'observer': None if levels is None else levels.summary(),
           'spread': None if sp is None else sp.summary()}
    truth = out['true_local']
    if truth:
        out['errors_percent'] = {k: 100.0 * (getattr(p, k) / truth[k] - 1.0)
                                 for k in ('d1', 'd2', 'b0') if truth[k]}
    (a.report / 'fit.json').write_text(json.dumps(out, indent=2, default=_json))
    if p.validation:
        figure(p, a.report / 'validation.png')
    print(f'pam-identify: report in {a.report}')


@interruptible('pam-identify')
def main(argv: list[str] | None = None) -> int:
    """Entry point of pam-identify."""
    ap = _parser()
    a = ap.parse_args(argv)
    highpass = _highpass(ap, a)
    try:
        data, custom = (sim_series(a.bag) if (a.bag / 'timeseries.csv').exists()
                        or (a.bag / 'timeseries.npz').exists() else bag_series(a.bag))
    except BagError as exc:
        print(f'pam-identify: {exc}', file=sys.stderr)
        return 2
    v = data['v'] if np.any(np.isfinite(data['v'])) else None
    if v is not None:
        v = np.where(np.isfinite(v), v, data['u'])     # unanswered steps: no saturation seen
    opts = FitOptions(cutoff=a.cutoff, theta2=a.theta2, max_delay=a.max_delay,
                      holdout=a.holdout, valve=a.valve, max_tau=a.max_tau,
                      max_valve_delay=a.max_valve_delay, friction=a.friction,
                      hysteresis=a.hysteresis,
                      velocity=(a.velocity or ('from-x1' if a.valve else 'measured')
                                ).replace('-', '_'),
                      highpass=highpass)
    try:
        p = fit(data['t'], data['x1'], data['x2'], data['u'], v, opts)
    except IdentificationError as exc:
        print(f'pam-identify: {a.bag}: {exc}', file=sys.stderr)
        return 3
    rate = a.control_rate or 1.0 / p.period
    rule = GainRule(bandwidth_ratio=a.bandwidth_ratio, tau_adapt=a.tau_adapt,
                    valve_lead=a.valve_lead)
    params = controller_parameters(p, rate, rule)
    levels = _observer(a, p, data, params)
    header = _header(a, p, _u_M(a, p, params))
    sp = spread(data['t'], data['x1'], data['x2'], data['u'], v, opts, p) if a.spread else None
    if sp is not None:
        header.append(_spread_line(sp))
    write_params(a.out, params, header, bands(sp) if sp is not None else None)
    print('\n'.join(header[2:]))
    _warn(a, p, params, rate, rule)
    if sp is not None and sp.wide():
        print('pam-identify: warning: the fit moves with the data or the model (' +
              ', '.join(f'{k} {100 * sp.move[k]:.0f} %, {sp.in_se[k]:.1f} standard errors'
                        for k in sp.wide()) +
              '): a bias its standard errors do not show; pam-tune draws within the bands '
              'written (docs/tuning.md)', file=sys.stderr)
    print(f'pam-identify: wrote {a.out}')
    if a.report is not None:
        _report(a, p, params, custom, levels, sp)
    return 0


def _json(x: Any) -> Any:
    """numpy scalars for json.dumps (Fit.summary already turns non-finite floats to None)."""
    if isinstance(x, np.generic):
        return x.item()
    raise TypeError(type(x).__name__)


if __name__ == '__main__':
    sys.exit(main())
