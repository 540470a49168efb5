"""Figures of a closed-loop run, equivalent to the paper's Figures 1-11 (matplotlib, no ROS).

The offline simulator and the bag report both call :func:`write_figures` with the same series
names (:data:`pam_control.core.sim.simulator.COLUMNS`).
"""

from __future__ import annotations

from collections.abc import Mapping
from pathlib import Path

import numpy as np

FIGURES = {
    'fig_tracking.png': 'y against y_r and the error e = y - y_r (paper Figs. 1, 6, 8, 10)',
    'fig_x2.png': 'joint velocity x2 (Fig. 2)',
    'fig_v.png': 'control signal v (Fig. 3)',
    'fig_u_v.png': 'applied u against commanded v (Figs. 4, 7, 9, 11)',
    'fig_r1_r2.png': 'auxiliary signals r1, r2 (Fig. 5)',
    'fig_estimates.png': 'estimates d1_hat, d2_hat, D_hat (not shown in the paper)',
}


def write_figures(data: Mapping[str, np.ndarray], out: Path, title: str = '') -> list[Path]:
    """Write the PNG figures of one run into ``out``.

    Args:
        data: series by name; needs t, x1, y_r, e, x2, v, v_cmd, u_applied, r1, r2, d1_hat,
            d2_hat, D_hat (missing ones are skipped with their figure).
        out: existing directory.
        title: prefix of every figure title.

    Returns:
        The files written.
    """
    import matplotlib
    matplotlib.use('Agg')
    import matplotlib.pyplot as plt

    t = data['t']
    written: list[Path] = []

    def save(fig: 'plt.Figure', name: str) -> None:
        fig.suptitle(f'{title}: {FIGURES[name].split(" (")[0]}' if title else FIGURES[name])
        fig.tight_layout()
        path = out / name
        fig.savefig(path, dpi=110)
        plt.close(fig)
        written.append(path)

    def has(*names: str) -> bool:
        return all(n in data and len(data[n]) == len(t) for n in names)

    if has('x1', 'y_r', 'e'):
        fig, (a, b) = plt.subplots(2, 1, figsize=(7, 5), sharex=True)
        a.plot(t, data['x1'], label='y = x1')
        a.plot(t, data['y_r'], '--', label='y_r')
        a.set_ylabel('rad')
        a.legend()
        b.plot(t, data['e'], color='C3')
        b.set_ylabel('e = y - y_r [rad]')
        b.set_xlabel('t [s]')
        save(fig, 'fig_tracking.png')
    for name, key, label in (('fig_x2.png', 'x2', 'x2 [rad/s]'), ('fig_v.png', 'v', 'v [V]')):
        if has(key):
            fig, a = plt.subplots(figsize=(7, 3))
            a.plot(t, data[key])
            a.set_ylabel(label)
            a.set_xlabel('t [s]')
            save(fig, name)
    if has('u_applied', 'v_cmd'):
        fig, a = plt.subplots(figsize=(7, 3.5))
        a.plot(t, data['v_cmd'], label='v (command)', alpha=0.7)
        a.plot(t, data['u_applied'], label='u (applied)')
        a.set_ylabel('V')
        a.set_xlabel('t [s]')
        a.legend()
        save(fig, 'fig_u_v.png')
    if has('r1', 'r2'):
        fig, a = plt.subplots(figsize=(7, 3.5))
        a.plot(t, data['r1'], label='r1')
        a.plot(t, data['r2'], label='r2')
        a.set_xlabel('t [s]')
        a.legend()
        save(fig, 'fig_r1_r2.png')
    if has('d1_hat', 'd2_hat', 'D_hat'):
        fig, axes = plt.subplots(3, 1, figsize=(7, 5), sharex=True)
        for a, key in zip(axes, ('d1_hat', 'd2_hat', 'D_hat')):
            a.plot(t, data[key])
            a.set_ylabel(key)
        axes[-1].set_xlabel('t [s]')
        save(fig, 'fig_estimates.png')
    return written


def monte_carlo_figure(label: str, feasibility: list[dict], runs: Mapping[str, list[dict]],
                       path: Path) -> Path:
    """The draws of one Monte Carlo case in the (d2 factor, u_M factor) plane, one panel per
    controller: bounded, diverged, and the infeasible draws (grey, by outcome)."""
    import matplotlib
    matplotlib.use('Agg')
    import matplotlib.pyplot as plt

    kinds = list(runs)
    fig, axes = plt.subplots(1, len(kinds), figsize=(3.2 * len(kinds), 3.4), sharex=True,
                             sharey=True, squeeze=False)
    d2 = np.array([f['d2'] for f in feasibility])
    uM = np.array([f['u_M'] for f in feasibility])
    feas = np.array([f['verdict'] == 'feasible' for f in feasibility])
    styles = (('feasible, bounded', True, True, dict(c='tab:green', marker='o')),
              ('feasible, diverged', True, False, dict(c='tab:red', marker='x')),
              ('infeasible, bounded', False, True, dict(c='0.75', marker='o')),
              ('infeasible, diverged', False, False, dict(c='0.35', marker='x')))
    for ax, k in zip(axes[0], kinds):
        bounded = np.array([m['bounded'] for m in runs[k]])
        for name, f_ok, b_ok, st in styles:
            sel = (feas == f_ok) & (bounded == b_ok)
            ax.scatter(d2[sel], uM[sel], s=14, label=f'{name} ({sel.sum()})', **st)
        ax.set_title(k, fontsize=9)
        ax.set_xlabel('d2 factor')
        ax.legend(fontsize=6, loc='lower right')
    axes[0][0].set_ylabel('u_M factor')
    fig.suptitle(f'Monte Carlo, {label}: {len(feasibility)} draws', fontsize=10)
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)
    return path
