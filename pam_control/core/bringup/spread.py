"""How far to trust a fit: the same fit again on held-out segments and without each effect.

The standard errors of :func:`~pam_control.core.bringup.identify.fit` measure noise, not bias:
on a rig whose friction is doubled the valve's lag came out 86 ms for 40, a bias of 100 % with
a standard error of 8 % (docs/rig.md). A bias shows as a fit that moves when the data or the
model change. :func:`spread` refits on the first and the second half of the experiment (each
with its own held-out part) and, where the fit has them, without the friction and without the
hysteresis terms, and reports for each parameter the largest relative move from the full fit.

pam-identify writes it into the params file's header, warns where a parameter moves more than
:data:`WIDE` or more than :data:`BIAS_SE` of its standard errors, and writes the bands pam-tune
draws from (:func:`bands`) under a ``pam_tune`` section, which the nodes ignore. The bands come
from the halves alone: they show what the data leave open about this model. A refit without an
effect the rig has shows the model's sensitivity to it (rig_sin without friction: τ 65 ms
for 39, the friction read as lag), which a rig that has the effect never sees; it is reported
and warned of, not drawn from.
"""

from __future__ import annotations

import dataclasses
import math
from dataclasses import dataclass

import numpy as np

from pam_control.core.bringup.identify import Fit, FitOptions, IdentificationError, fit

#: the parameters compared, where the fit has them
PARAMS = ('d1', 'd2', 'b0', 'tau', 'valve_delay', 'fc')
#: a relative move above this is wide (pam-identify warns)
WIDE = 0.2
#: ... and a move above this many standard errors is a bias the errors hide
BIAS_SE = 3.0
#: pam-tune's bands are the spread times this, within [BAND_MIN, BAND_MAX]
BAND_FACTOR, BAND_MIN, BAND_MAX = 1.5, 0.1, 0.9


@dataclass(frozen=True)
class Spread:
    """The refits (label, the parameters or the refusal's message) and, per parameter, the
    largest relative move from the full fit and how many of its standard errors that is."""

    refits: tuple[tuple[str, dict[str, float] | str], ...]
    move: dict[str, float]
    in_se: dict[str, float]
    #: the largest relative move over the halves alone (what the bands come from)
    data_move: dict[str, float] = dataclasses.field(default_factory=dict)

    def wide(self) -> list[str]:
        """The parameters whose move is wide, or a bias beyond their standard errors."""
        return [k for k, m in self.move.items()
                if m > WIDE or (self.in_se.get(k, 0.0) > BIAS_SE and m > 0.05)]

    def summary(self) -> dict[str, object]:
        return {'refits': [{'refit': k, 'result': v} for k, v in self.refits],
                'relative_move': dict(self.move), 'in_standard_errors': dict(self.in_se),
                'relative_move_over_the_halves': dict(self.data_move), 'bands': bands(self)}


def _params(p: Fit) -> dict[str, float]:
    return {k: float(getattr(p, k)) for k in PARAMS if getattr(p, k, None) is not None}


def spread(t: np.ndarray, x1: np.ndarray, x2: np.ndarray, u: np.ndarray,
           v: np.ndarray | None, options: FitOptions, full: Fit) -> Spread:
    """The refits of the module's docstring against ``full`` (the fit of all the data with
    ``options``). A refit that is refused is kept as its message; it moves nothing."""
    n = len(t)
    h = n // 2
    cuts = [('first half', slice(0, h)), ('second half', slice(h, n))]
    variants: list[tuple[str, slice, FitOptions]] = [(k, s, options) for k, s in cuts]
    if options.friction:
        variants.append(('without friction', slice(0, n),
                         dataclasses.replace(options, friction=False)))
    if options.hysteresis:
        variants.append(('without hysteresis', slice(0, n),
                         dataclasses.replace(options, hysteresis=False)))
    base = _params(full)
    refits: list[tuple[str, dict[str, float] | str]] = []
    move = {k: 0.0 for k in base}
    in_se = {k: 0.0 for k in base}
    data_move = {k: 0.0 for k in base}
    for label, s, o in variants:
        try:
            p = fit(t[s], x1[s], x2[s], u[s], None if v is None else v[s], o)
        except IdentificationError as exc:
            refits.append((label, str(exc)))
            continue
        got = _params(p)
        refits.append((label, got))
        for k, x in base.items():
            if k not in got:
                continue
            scale = max(abs(x), full.period if k == 'valve_delay' else 1e-12)
            m = abs(got[k] - x) / scale
            if label.endswith('half') and m > data_move[k]:
                data_move[k] = m
            if m > move[k]:
                move[k] = m
                se = full.se.get(k, 0.0)
                in_se[k] = abs(got[k] - x) / se if se > 0.0 else math.inf
    return Spread(tuple(refits), move, in_se, data_move)


def bands(s: Spread) -> dict[str, float]:
    """pam-tune's bands from a spread: ``band`` (the model's parameters) from d1, d2 and b0's
    largest move over the halves, ``rig_band`` (the rig's effects) from the valve's and the
    friction's, each times :data:`BAND_FACTOR` within [:data:`BAND_MIN`, :data:`BAND_MAX`]."""
    def of(keys: tuple[str, ...]) -> float:
        m = max((s.data_move[k] for k in keys if k in s.data_move), default=0.0)
        return float(round(min(max(BAND_FACTOR * m, BAND_MIN), BAND_MAX), 3))
    return {'band': of(('d1', 'd2', 'b0')), 'rig_band': of(('tau', 'valve_delay', 'fc'))}
