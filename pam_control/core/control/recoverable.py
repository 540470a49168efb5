"""The recoverable (null-controllable) region of the linear model (48) under |u| <= u_M.

    x1' = x2,  x2' = d1 x1 + d2 x2 + b0 u + eta,   |u| <= u_M,  |eta| <= eta_max (= D + delta)

Theorem 1 claims every initial state is brought back; with an unstable plant and a bounded input
that cannot be. Which states can be, by any controller, follows from the eigenvalues of
A = [[0, 1], [d1, d2]], the roots of lambda^2 - d2 lambda - d1 = 0:

- no eigenvalue with a positive real part (the physical joint: d1, d2 < 0): the whole plane;
- one real unstable eigenvalue lambda_u > 0, the other <= 0 (Case 1 and Case 2 of Section V,
  d1 > 0): the row vector w = [d1 / lambda_u, 1] is a left eigenvector (w A = lambda_u w) with
  w B = b0 and w [0, 1]^T = 1, so the unstable mode xi = w x obeys
  xi' = lambda_u xi + b0 u + eta, whatever the stable mode does. Its magnitude can be made to
  shrink, whatever the disturbance, exactly when lambda_u |xi| < b0 u_M - eta_max: the region
  is the open strip |w x| < (b0 u_M - eta_max) / lambda_u between two parallel lines (empty
  when eta_max >= b0 u_M). Outside it, even u = -u_M sign(xi) leaves |xi| growing;
- two eigenvalues with positive real parts: the region is bounded; not computed here
  (``Region.kind == 'unsupported'``).
"""

from __future__ import annotations

import math
from typing import NamedTuple


class Region(NamedTuple):
    """The recoverable region of (48); see the module docstring.

    ``kind``: 'plane' (every state), 'strip' (|w1 x1 + w2 x2| < bound), 'empty' (the disturbance
    bound is at least b0 u_M: nothing is recoverable for sure), 'unsupported' (two unstable
    modes). ``lambda_u``: the unstable eigenvalue (0 for 'plane').
    """

    kind: str
    w1: float = 0.0
    w2: float = 0.0
    bound: float = math.inf
    lambda_u: float = 0.0


_INF = math.inf
#: the fields of the two regions that need no numbers (:func:`region_tuple`)
_PLANE = ('plane', 0.0, 0.0, _INF, 0.0)
_UNSUPPORTED = ('unsupported', 0.0, 0.0, _INF, 0.0)
_new_region = tuple.__new__     # a Region of a tuple without the Python-level __new__


def region(d1: float, d2: float, b0: float, u_M: float, eta_max: float = 0.0) -> Region:
    """The recoverable region of (48) with |u| <= u_M and |eta| <= eta_max.

    Args:
        d1, d2: the coefficients of (48) [1/s^2, 1/s].
        b0: the input gain (> 0) [rad/(s^2 V)].
        u_M: the saturation bound (12) (> 0) [V].
        eta_max: a bound on |eta| of (11), D + delta (>= 0) [rad/s^2].

    Raises:
        ValueError: b0 or u_M not > 0, eta_max < 0, or a non-finite argument.
    """
    s = d1 + d2 + b0 + u_M + eta_max
    if s - s != 0.0 or b0 <= 0.0 or u_M <= 0.0 or eta_max < 0.0:    # a NaN or inf, or out
        args = (d1, d2, b0, u_M, eta_max)
        raise ValueError(f'region needs finite d1, d2, b0 > 0, u_M > 0, eta_max >= 0; got {args}')
    return region_or_plane(d1, d2, b0, u_M, eta_max)


def region_or_plane(d1: float, d2: float, b0: float, u_M: float, eta_max: float) -> Region:
    """:func:`region`, with an unbounded input (u_M = inf) giving the whole plane and a
    non-finite estimate giving 'unsupported' instead of an error."""
    return _new_region(Region, region_tuple(d1, d2, b0, u_M, eta_max))


def region_tuple(d1: float, d2: float, b0: float, u_M: float,
                 eta_max: float) -> tuple[str, float, float, float, float]:
    """:func:`region_or_plane`'s fields as a plain tuple, in kernel form
    (:mod:`pam_control.core.kernel`): the controller's per-step call."""
    if u_M == _INF:
        return _PLANE
    s = d1 + d2 + eta_max
    if s - s != 0.0 or not (b0 > 0.0 and u_M > 0.0 and eta_max >= 0.0) \
            or b0 == _INF or u_M != u_M:
        return _UNSUPPORTED
    disc = d2 * d2 + 4.0 * d1
    if disc < 0.0:                            # complex pair, real part d2 / 2
        return _PLANE if d2 <= 0.0 else _UNSUPPORTED
    root = math.sqrt(disc)
    lam_u, lam_s = 0.5 * (d2 + root), 0.5 * (d2 - root)
    if lam_u <= 0.0:
        return _PLANE
    if lam_s > 0.0:
        return ('unsupported', 0.0, 0.0, _INF, lam_u)
    bound = (b0 * u_M - eta_max) / lam_u
    if bound <= 0.0:
        return ('empty', d1 / lam_u, 1.0, 0.0, lam_u)
    return ('strip', d1 / lam_u, 1.0, bound, lam_u)


def margin(r: tuple[str, float, float, float, float], x1: float, x2: float) -> float:
    """How far inside the region a state is: 1 on the strip's centre line, 0 on its boundary,
    negative outside (-1: as far outside as the centre is inside); 1 everywhere for 'plane';
    -inf for 'empty'; nan for 'unsupported' (not known). Kernel form: r a :class:`Region` or
    its plain tuple.
    """
    kind, w1, w2, bound, _ = r
    if kind == 'strip':                  # the common case first: the controller's every step
        return 1.0 - abs(w1 * x1 + w2 * x2) / bound
    if kind == 'plane':
        return 1.0
    if kind == 'empty':
        return -math.inf
    return math.nan                      # unsupported


def safe_limit(r: Region, x1: float, x2: float, b0: float, eta_max: float, keep: float,
               gamma: float) -> float:
    """The largest admissible sign(xi) u of the remedy's safety filter (docs/saturation.md).

    With xi = w x, the unstable mode of a 'strip' obeys xi' = lambda_u xi + b0 u + eta, so

        d|xi|/dt <= lambda_u |xi| + sign(xi) b0 u + eta_max.

    Requiring d|xi|/dt <= gamma (xi_keep - |xi|), with xi_keep = (1 - keep) bound, keeps
    |xi| <= xi_keep once there and brings it back at rate gamma from beyond (a control barrier
    function on h = xi_keep - |xi|). That is the linear bound on u

        sign(xi) u <= (gamma (xi_keep - |xi|) - lambda_u |xi| - eta_max) / b0,

    which at |xi| = xi_keep asks for sign(xi) u <= -(lambda_u xi_keep + eta_max) / b0, within
    [-u_M, u_M] because xi_keep <= bound: the bound is always admissible inside the kept strip.

    Returns:
        The limit on sign(xi) u [V], +inf when the region is not a strip (nothing to keep).
    """
    if r.kind != 'strip':
        return math.inf
    a = abs(r.w1 * x1 + r.w2 * x2)
    return (gamma * ((1.0 - keep) * r.bound - a) - r.lambda_u * a - eta_max) / b0
