"""One command for docs/benchmarks.md: how well, and how fast, the controller does its job.

    python benchmarks/report.py            # full: Monte Carlo N = 100, DDS runs of 60 s (~12 min)
    python benchmarks/report.py --quick    # N = 20, DDS runs of 20 s (~5 min)

Prints the Markdown and writes it to docs/benchmarks.md (``--out`` to change). Sections:
control quality of the paper's controller (sign and smooth), the controller without auxiliary
system and a tuned PID with anti-windup on every scenario of pam_control.compare.CASES; the
Monte Carlo robustness; the software speed, each figure side by side with what it is compared
against; the targets of the issue, met or not. Everything comes from this run.
"""

from __future__ import annotations

import argparse
import datetime
import os
import platform
import sys
import time
import timeit
from importlib import metadata
from pathlib import Path

import numpy as np

from pam_control import compare
from pam_control.core.control.controller import AdaptiveBacksteppingController, ControllerConfig
from pam_control.core.config.scenario import load_scenario
from pam_control.core.sim.simulator import simulate

sys.path.insert(0, str(Path(__file__).resolve().parent))
from bench_core import bench_loop as bench_sim, bench_step  # noqa: E402
from bench_loop import run_loop  # noqa: E402
from bench_recorder import run_recorder  # noqa: E402

ROOT = Path(__file__).resolve().parent.parent


def machine() -> str:
    """One paragraph on where the figures come from."""
    cpu = platform.processor() or platform.machine()
    try:
        for line in Path('/proc/cpuinfo').read_text().splitlines():
            if line.startswith('model name'):
                cpu = line.split(':', 1)[1].strip()
                break
    except OSError:
        pass
    try:
        mem = int(Path('/proc/meminfo').read_text().split()[1]) / 2**20
        mem_s = f'{mem:.0f} GiB RAM'
    except (OSError, ValueError, IndexError):
        mem_s = 'RAM unknown'
    try:
        rclpy_v = metadata.version('ros-jazzy-rclpy')
    except metadata.PackageNotFoundError:
        rclpy_v = 'not installed'
    return (f'{cpu}, {os.cpu_count()} cores, {mem_s}; {platform.system()} '
            f'{platform.release()}; Python {platform.python_version()}; ros-jazzy-rclpy '
            f'{rclpy_v} (PyPI wheels), EventsExecutor, Fast DDS')


def _f(x: float | None, fmt: str = '.3g') -> str:
    return '—' if x is None or x != x else format(x, fmt)


# -- control quality ---------------------------------------------------------------------------
def quality(ex) -> tuple[dict, dict, dict]:
    pids, tuning = {}, {}
    for fam, scen in compare.FAMILY_TUNING.items():
        pids[fam], tuning[fam] = compare.tune_pid(scen, ex)
    tasks = [compare.task_for(c, k, pids[c.family]) for c in compare.CASES
             for k in compare.CONTROLLERS]
    res = compare.run_all(tasks, ex, desc='control quality')
    rows = {}
    i = 0
    for c in compare.CASES:
        for k in compare.CONTROLLERS:
            rows[c.label, k] = res[i]
            i += 1
    return pids, tuning, rows


def verdict(rows: dict, c: compare.Case) -> str:
    """The paper's controller (sign) against each alternative on RMS error, in words."""
    p = rows[c.label, 'paper_sign']
    if not p['bounded']:
        alive = [compare.LABELS[k] for k in compare.CONTROLLERS[1:]
                 if rows[c.label, k]['bounded']]
        return ('**paper (sign) diverges**' + (f'; bounded: {", ".join(alive)}' if alive
                                               else '; so does every other controller'))
    out = []
    for k in ('pid', 'no_aux'):
        o = rows[c.label, k]
        if not o['bounded']:
            out.append(f'{compare.LABELS[k]} diverges')
        elif abs(o['rms_error'] - p['rms_error']) <= 1e-3 * p['rms_error']:
            out.append(f'ties with {compare.LABELS[k]} (RMS within 0.1 %)')
        elif o['rms_error'] < p['rms_error']:
            # physical_step: the PID's integral brings the error to 0.0 in floating point
            how = (f'RMS {p["rms_error"] / o["rms_error"]:.3g}x as large' if o['rms_error'] > 0
                   else 'whose RMS is 0.0')
            out.append(f'**loses to {compare.LABELS[k]}** ({how})')
        else:
            ratio = o['rms_error'] / p['rms_error']
            out.append(f'beats {compare.LABELS[k]} (whose RMS is {ratio:.3g}x as large)')
    return '; '.join(out)


def quality_md(rows: dict, pids: dict, tuning: dict) -> list[str]:
    md = ['## Control quality', '',
          'Each scenario, each controller, one run (`pam_control.compare`, sampled mode, 1 kHz, '
          'RK4). RMS and max |e| over t >= 10 s (after the transient); settling: last entry '
          'into |e| <= 0.05 rad; TV(u): total variation of the applied input, a measure of '
          'chattering; saturated: share of samples with u != v. "diverges" = the run left '
          '|x| < 50 or |v|, |r| < 1e6 (the time is given).', '',
          '| scenario | controller | RMS e [rad] | max abs e [rad] | settling [s] | TV(u) [V] '
          '| saturated | bounded |',
          '|---|---|---|---|---|---|---|---|']
    for c in compare.CASES:
        for k in compare.CONTROLLERS:
            m = rows[c.label, k]
            b = 'yes' if m['bounded'] else f'**no** (t = {m["t_unbounded"]:.2f} s)'
            md.append(f'| {c.label} | {compare.LABELS[k]} | {_f(m["rms_error"])} | '
                      f'{_f(m["max_abs_error"])} | {_f(m["settling_time"], ".2f")} | '
                      f'{_f(m["total_variation_u"])} | {100 * m["saturation_fraction"]:.1f} % '
                      f'| {b} |')
    md += ['', '**Verdict per scenario** (paper, sign(z2) against the others, on RMS error):', '']
    for c in compare.CASES:
        md.append(f'- {c.label}: {verdict(rows, c)}')
    md += ['', "**The PID** (`compare.tune_pid`: pam-tune's seeded differential evolution, "
           f'{compare.PID_BUDGET} candidates, b0-normalised gains, on the nominal sin scenario '
           'of each plant; RMS objective, saturation admitted, limit cycles and latches '
           'refused; noise budget: the command noise '
           f'from {compare.SIGMA_X1 * 1e3:g} mrad / {compare.SIGMA_X2 * 1e3:g} mrad/s of '
           f'sensor noise stays within {compare.NOISE_BUDGET:.0%} of u_M; back-calculation '
           'anti-windup with T_t = sqrt(T_i T_d), or T_i without D):', '',
           '| plant | tuned on | kp [V/rad] | ki [V/(rad s)] | kd [V s/rad] | RMS there | runs |',
           '|---|---|---|---|---|---|---|']
    for fam, p in pids.items():
        t = tuning[fam]
        md.append(f'| {fam} | {t["scenario"]} | {p.kp:.4g} | {p.ki:.4g} | {p.kd:.4g} | '
                  f'{t["rms_error"]:.3g} | {t["runs"]} |')
    return md


def rig_md() -> list[str]:
    """Where the rig's comparison is: its own benchmark (minutes of CLI chains), not this run."""
    return ['', "## The real rig: the paper's law, the identified file, the tuned file and a PID",
            '', '`python benchmarks/rig_bringup.py` (about 6 min on 2 cores) brings rig_sin up '
            "from data and compares, on the same rig: the paper's law with the shipped gains "
            '(sign as printed, and tanh as shipped), the remedy, the identified file with and '
            'without its valve lead, its hysteresis and its friction compensation, and a PID '
            'tuned on rig_sin by the search above; then the chain again for the valve alone, '
            'each effect doubled and a delay beyond doubled. Its tables, with what they say and '
            'how a limit cycle is detected, are in [docs/rig.md](rig.md); the gains pam-tune '
            'finds for the rig, and the law tuned against the PID tuned with one budget and '
            'cost, in [docs/tuning.md](tuning.md) and [docs/baselines.md](baselines.md). They '
            'are not rerun here.', '']


def monte_carlo_md(ex, pids: dict, n: int, seed: int, figures: Path | None) -> list[str]:
    md = ['', '## Monte Carlo robustness, judged against the physical limit', '',
          f'N = {n} seeded draws (seed {seed}) per paper case: d1, d2 each x U(0.5, 1.5), the '
          "plant's b0 x U(0.8, 1.2) (the controller keeps the nominal b0 and what "
          'controller.saturation tells it: the nominal u_M, d1, d2), u_M x U(0.7, 1.3), '
          'x0 + U(+-0.5 rad, +-0.5 rad/s). Every controller sees the same draws. A draw is '
          '**feasible** when its initial state lies in the recoverable region of its own (48) '
          '(the strip shrunk by the disturbance bound) and its reference needs at most b0 u_M '
          "(max |y_r'' - d1 y_r - d2 y_r'| + the disturbance bound, `compare.feasibility`); "
          'an infeasible draw may still stay bounded (the disturbance bound is a worst case), '
          'but no controller can be blamed for it. Same table and a figure per case: '
          '`pam-montecarlo --n N --out DIR`. RMS over the bounded draws.', '']
    cases = [c for c in compare.CASES if c.paper]
    res = compare.run_monte_carlo(cases, compare.CONTROLLERS, n, seed, pids, ex)
    md += compare.monte_carlo_table(res)
    if figures is not None:
        from pam_control.plots import monte_carlo_figure
        figures.mkdir(parents=True, exist_ok=True)
        for label, r in res.items():
            monte_carlo_figure(label, r['feasibility'], r['runs'],
                               figures / f'fig_montecarlo_{label}.png')
        md += ['', 'Figures: ' + ', '.join(
            f'[{label}](figures/fig_montecarlo_{label}.png)' for label in res)]
    return md


def faults_md() -> list[str]:
    """The two-host fault matrix (benchmarks/bench_faults.py) at 200 Hz and 1 kHz."""
    import bench_faults
    return ['', '## Two hosts: link cut, packet loss, controller restart', '',
            'plant_sim in one network namespace, adaptive_controller and reference in another, '
            'joined by a veth pair (DDS over UDPv4 on the veth), wall mode on physical_sin: 8 s '
            'baseline, a 3 s cut (iptables DROP both ways), 5 s, 10 s of 5 % random loss each '
            'way (iptables statistic), 3 s, a SIGKILL and immediate restart of the controller, '
            '13 s. RMS of e from controller_state: baseline 3-8 s, after the cut 13-16 s, the '
            'loss 16-26 s, after the restart 36-42 s. `sudo .venv/bin/python '
            'benchmarks/bench_faults.py`.', ''] + bench_faults.run([200.0, 1000.0])


def dask_md(n: int) -> list[str]:
    """The same Monte Carlo on the process pool and on a 2-worker Dask LocalCluster."""
    from bench_dask import compare_executors
    r = compare_executors(n, 'case1_exp', 'paper_remedy', 2026)
    md = ['', '## Sweeps: process pool against a Dask LocalCluster', '',
          f'N = {n} draws of case1_exp with the remedy, the same draws on each executor '
          f'(`benchmarks/bench_dask.py --n {n}`); identical results draw for draw: '
          f'**{r["identical"]}**.', '',
          '| executor | start [s] | sweep [s] | stop [s] | runs/s | others used |',
          '|---|---|---|---|---|---|']
    for name, v in r['executors'].items():
        md.append(f'| {name} | {v["start_s"]:.2f} | {v["sweep_s"]:.1f} | {v["stop_s"]:.2f} | '
                  f'{n / v["sweep_s"]:.1f} | {100 * v["others_cpu_cores"]:.1f} % of a core'
                  f'{" **(under load)**" if v["under_load"] else ""} |')
    md += ['', f'Overhead ratio (Dask sweep / pool sweep): **{r["overhead_ratio"]:.3f}**.']
    return md


# -- software speed ----------------------------------------------------------------------------
def step_speed() -> tuple[float, float]:
    """(us per call of the controller's step, as bench_core measures it; us per call of the
    same step fed numpy float64 scalars, as a node would that kept its samples in arrays:
    the same code, a different number type)."""
    c = AdaptiveBacksteppingController(ControllerConfig(), 2.0)
    f = np.float64
    args = (f(0.5), f(0.1), f(0.01), f(0.99), f(-0.01), f(0.3), f(1e-3))
    c.step(*args)
    t_np = min(timeit.repeat(lambda: c.step(*args), number=20_000, repeat=5)) / 20_000
    return bench_step(), t_np * 1e6


def sim_speed() -> tuple[float, float, float]:
    """(steps/s of the simulator, steps/s of per-sample solve_ivp, max |x1| difference)."""
    rk4 = 20_001 / bench_sim('case1_sin', repeat=3)     # 20 s at 1 kHz, as bench_core
    sc = load_scenario('case1_sin')
    # best of 3 after a warm-up, as the simulator's figure: the first call of solve_ivp pays
    # one-time costs (a cold single call, as this report timed it until 2026-12-15, ran 3.6x
    # slower than the warm ones and showed 37-78x instead of about 11x)
    b = compare.solve_ivp_loop(sc, 2.0)
    best = float('inf')
    for _ in range(3):
        t0 = time.perf_counter()
        compare.solve_ivp_loop(sc, 2.0)
        best = min(best, time.perf_counter() - t0)
    ivp = 2_001 / best
    a = simulate(load_scenario('case1_sin', ['sim.duration=2.0']))
    return rk4, ivp, float(np.max(np.abs(a['x1'] - b['x1'])))


def speed_md(dds_duration: float, skip_dds: bool) -> tuple[list[str], dict]:
    t_py, t_np = step_speed()
    rk4, ivp, dx = sim_speed()
    fig = {'step_us': t_py, 'numpy_us': t_np, 'rk4_sps': rk4, 'ivp_sps': ivp}
    md = ['', '## Software speed', '',
          '| what | measured | compared with | ratio |', '|---|---|---|---|',
          f'| one controller step | {t_py:.2f} us/call | the same step fed numpy float64 '
          f'scalars: {t_np:.1f} us/call | {t_np / t_py:.1f}x faster |',
          f'| offline simulator, case1_sin 1 kHz, RK4 | {rk4:,.0f} steps/s | per-sample '
          f'`solve_ivp` (RK45, default tolerances, ZOH): {ivp:,.0f} steps/s (max abs x1 '
          f'difference over 2 s: {dx:.1e} rad) | {rk4 / ivp:.0f}x faster |']
    if skip_dds:
        md.append('| DDS loop | not run (--skip-dds) | | |')
        return md, fig
    def flag(r: dict) -> str:
        m = r['machine']
        return (f' **(under load: others used {100 * m["others_cpu_cores"]:.0f} % of a core)**'
                if m['under_load'] else '')

    loops = {}
    for rate in (200.0, 500.0, 1000.0):
        loops[rate] = r = run_loop(rate, dds_duration, False, 'physical_sin')
        cpu = ', '.join(f'{n} {c:.0f} %' for n, c in r['cpu'].items())
        md.append(f'| DDS loop, wall clock, {rate:g} Hz, {dds_duration:g} s, 3 processes | '
                  f'{r["command_rate_hz"]:.1f} commands/s; latency p50 {r["p50_ms"]:.2f} ms, '
                  f'p99 {r["p99_ms"]:.2f} ms; {r["lost"]} lost; {r["published"]} joint_states '
                  f'| CPU of one core: {cpu}{flag(r)} | |')
    rel = ['node.loop_qos=reliable']
    loops['reliable'] = r = run_loop(1000.0, dds_duration, False, 'physical_sin', overrides=rel)
    cpu = ', '.join(f'{n} {c:.0f} %' for n, c in r['cpu'].items())
    md.append(f'| DDS loop, wall clock, 1 kHz, {dds_duration:g} s, 3 processes, reliable QoS | '
              f'{r["command_rate_hz"]:.1f} commands/s; latency p50 {r["p50_ms"]:.2f} ms, '
              f'p99 {r["p99_ms"]:.2f} ms; {r["lost"]} lost; {r["published"]} joint_states '
              f'| CPU of one core: {cpu}{flag(r)} | |')
    comps = {}
    for qos, sep in (('best effort', loops[1000.0]), ('reliable', loops['reliable'])):
        comps[qos] = comp = run_loop(1000.0, dds_duration, False, 'physical_sin', composed=True,
                                     overrides=rel if qos == 'reliable' else [])
        total_sep, total_comp = sum(sep['cpu'].values()), sum(comp['cpu'].values())
        md.append(f'| DDS loop, wall clock, 1 kHz, {dds_duration:g} s, composed (one process, '
                  f'intra-process), {qos} | {comp["command_rate_hz"]:.1f} commands/s; latency '
                  f'p50 {comp["p50_ms"]:.2f} ms, p99 {comp["p99_ms"]:.2f} ms; {comp["lost"]} '
                  f'lost; {comp["published"]} joint_states | total CPU {total_comp:.0f} % of '
                  f'one core against {total_sep:.0f} % for the 3 processes ({qos})'
                  f'{flag(comp)} | {total_sep / total_comp:.2f}x less |')
    comp = comps['best effort']
    lock = {}
    for label, composed, scenario, dds in (('separate', False, 'case1_sin', False),
                                           ('composed', True, 'case1_sin', False),
                                           ('composed', True, 'physical_sin', False),
                                           ('composed, DDS between its nodes', True,
                                            'case1_sin', True)):
        runs = [run_loop(1000.0, min(dds_duration, 20.0), True, scenario, composed, dds)
                for _ in range(3)]
        rtf = sorted(r['rtf'] for r in runs)
        lock[label, scenario] = {'rtf': rtf, 'runs': runs}
        md.append(f'| lockstep, 1 kHz control, {scenario}, {label} | real-time factor median '
                  f'{rtf[1]:.2f} (3 runs: {", ".join(f"{x:.2f}" for x in rtf)}; '
                  f'{sum(r["lockstep_timeouts"] for r in runs)} timeouts) | wall clock'
                  f'{"".join(flag(r) for r in runs[:1])} | {rtf[1]:.2f}x |')
    rec = run_recorder(dds_duration)
    md.append(f'| recorder, all loop topics at 1 kHz, MCAP | {rec["messages_per_s"]:,.0f} '
              f'messages/s, {rec["cpu"]:.0f} % of one core, {rec["mb_per_min"]:.0f} MB/min '
              f'| {rec["missing_joint_states"]} of {rec["published"]} joint_states not in the '
              'bag | |')
    fig.update(loops=loops, comp=comp, comps=comps, lock=lock, rec=rec)
    return md, fig


# -- targets -----------------------------------------------------------------------------------
def targets_md(rows: dict, fig: dict) -> list[str]:
    md = ['', '## Targets', '']
    lines = []
    for c in (c for c in compare.CASES if c.paper):
        p, q = rows[c.label, 'paper_sign'], rows[c.label, 'pid']
        if p['bounded'] and q['bounded']:
            ok = p['rms_error'] < q['rms_error']
            lines.append(f'{c.label}: {"met" if ok else "**NOT met**"} (paper '
                         f'{p["rms_error"]:.3g}, PID {q["rms_error"]:.3g})')
        else:
            lines.append(f'{c.label}: not compared (paper bounded: {p["bounded"]}, PID '
                         f'bounded: {q["bounded"]})')
    md.append("- The paper's controller beats the tuned PID on RMS error in every paper case "
              'where both stay bounded: ' + '; '.join(lines) + '.')
    lines = []
    for c in compare.CASES:
        s, t = rows[c.label, 'paper_sign'], rows[c.label, 'paper_tanh']
        if not (s['bounded'] and t['bounded']):
            continue
        tv = s['total_variation_u'] / max(t['total_variation_u'], 1e-300)
        rms = t['rms_error'] / s['rms_error']
        ok = tv >= 2.0 and abs(rms - 1.0) <= 0.1
        lines.append(f'{c.label}: TV x{tv:.2g} at RMS x{rms:.3g} ({"met" if ok else "not met"})')
    md.append('- The smooth variant cuts TV(u) >= 2x against sign(z2) at equal RMS (+-10 %): '
              + '; '.join(lines) + '.')
    md.append(f'- Controller step <= 2 us: {fig["step_us"]:.2f} us, '
              f'{"met" if fig["step_us"] <= 2.0 else "**NOT met**"}.')
    r = fig['rk4_sps'] / fig['ivp_sps']
    md.append(f'- Offline simulation >= 40x faster than per-sample solve_ivp: {r:.0f}x, '
              f'{"met" if r >= 40 else "**NOT met**"}.')
    if 'loops' in fig:
        for qos, key in (('best effort (the default)', 1000.0), ('reliable', 'reliable')):
            lp = fig['loops'][key]
            ctrl = lp['cpu'].get('adaptive_controller', float('nan'))
            ok = (lp['published'] >= 59940 * lp['duration'] / 60.0 and lp['lost'] == 0
                  and lp['p50_ms'] <= 0.5 and lp['p99_ms'] <= 2.0 and ctrl <= 35.0)
            md.append(f'- Wall clock, 1 kHz, 3 processes, {qos}: >= 59 940 joint states per '
                      f'60 s, 0 lost, p50 <= 0.5 ms, p99 <= 2 ms, controller <= 35 % of a core: '
                      f'{lp["published"]} joint states, {lp["lost"]} lost, p50 '
                      f'{lp["p50_ms"]:.2f} ms, p99 {lp["p99_ms"]:.2f} ms, controller '
                      f'{ctrl:.0f} %: {"met" if ok else "**NOT met**"}.')
            c = fig['comps']['best effort' if key == 1000.0 else 'reliable']
            ok = c['lost'] == 0 and sum(c['cpu'].values()) < sum(lp['cpu'].values())
            md.append(f'- Wall clock, 1 kHz, composed, {qos}: the same rate, 0 lost, less '
                      f'total CPU than the 3 processes: {c["command_rate_hz"]:.1f} commands/s, '
                      f'{c["lost"]} lost, {sum(c["cpu"].values()):.0f} % against '
                      f'{sum(lp["cpu"].values()):.0f} % (ratio '
                      f'{sum(lp["cpu"].values()) / sum(c["cpu"].values()):.2f}): '
                      f'{"met" if ok else "**NOT met**"}.')
        for (label, scenario), want in ((('composed', 'case1_sin'), 10.0),
                                        (('composed', 'physical_sin'), 10.0),
                                        (('separate', 'case1_sin'), 3.0)):
            rtf = fig['lock'][label, scenario]['rtf'][1]
            md.append(f'- Lockstep at 1 kHz, {label}, {scenario}: real-time factor >= '
                      f'{want:g}: median {rtf:.2f}, {"met" if rtf >= want else "**NOT met**"}.')
    return md


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__,
                                 formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument('--quick', action='store_true', help='N = 20 draws, DDS runs of 20 s')
    ap.add_argument('--mc', type=int, default=None, help='Monte Carlo draws per case')
    ap.add_argument('--seed', type=int, default=2026)
    ap.add_argument('--dds-duration', type=float, default=None)
    ap.add_argument('--skip-dds', action='store_true', help='no DDS figures (no ROS needed)')
    ap.add_argument('--scheduler', metavar='ADDRESS',
                    help='run the sweeps on a running dask.distributed scheduler')
    ap.add_argument('--workers', type=int, metavar='N',
                    help='without --scheduler: a Dask LocalCluster of N workers (default: a '
                         'process pool on every core)')
    ap.add_argument('--dask-draws', type=int, default=None,
                    help='draws of the pool-against-Dask timing (default 1000, 100 with '
                         '--quick; 0: skip it)')
    ap.add_argument('--no-figures', action='store_true',
                    help='no Monte Carlo figures next to the output')
    ap.add_argument('--out', default=str(ROOT / 'docs' / 'benchmarks.md'))
    args = ap.parse_args()
    n = args.mc if args.mc is not None else (20 if args.quick else 100)
    dds = args.dds_duration if args.dds_duration is not None else (20.0 if args.quick else 60.0)
    t0 = time.monotonic()
    figures = None if args.no_figures else Path(args.out).parent / 'figures'
    with compare.executor(args.scheduler, args.workers) as ex:
        pids, tuning, rows = quality(ex)
        # each section's text right after its runs: a section that cannot be written fails
        # here, not after the 20 minutes of the others
        quality_text = quality_md(rows, pids, tuning)
        mc = monte_carlo_md(ex, pids, n, args.seed, figures)
    speed, fig = speed_md(dds, args.skip_dds)    # after the pool: nothing else loads the CPU
    n_dask = args.dask_draws if args.dask_draws is not None else (100 if args.quick else 1000)
    sweeps = dask_md(n_dask) if n_dask > 0 else []
    faults = [] if args.skip_dds else faults_md()
    from bench_bringup import bringup_md
    bringup = bringup_md()
    cmd = 'python benchmarks/report.py' + (' --quick' if args.quick else '') + \
        (f' --mc {args.mc}' if args.mc is not None else '') + \
        (' --skip-dds' if args.skip_dds else '')
    head = ['# Benchmarks: control quality and software speed', '',
            f'Generated by `{cmd}` on {datetime.date.today().isoformat()} in '
            f'{time.monotonic() - t0:.0f} s. Machine: {machine()}.', '',
            'Every figure below comes from that one run; rerun the command to check them. The '
            'DDS figures depend on the load of the machine (2 shared cores here).', '']
    md = (head + quality_text + rig_md() + bringup + mc + sweeps + speed + faults
          + targets_md(rows, fig))
    text = '\n'.join(md) + '\n'
    out = Path(args.out)
    out.parent.mkdir(parents=True, exist_ok=True)
    out.write_text(text)
    print(text)
    print(f'written to {out}', file=sys.stderr)


if __name__ == '__main__':
    main()
