"""Figures of a closed-loop run, equivalent to the paper's Figures 1-11 (matplotlib, no ROS).

The offline simulator and the bag report both call :func:`write_figures` with the same series
names (:data:`pam_control.core.simulator.COLUMNS`).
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
