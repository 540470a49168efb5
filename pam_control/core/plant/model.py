"""PAM joint models of the paper's Section II and the valve saturation (12).

Symbols (paper, Section II):
    theta = x1      joint angle [rad] (7)
    theta_dot = x2  joint velocity [rad/s] (7)
    F1, F2          muscle pulling forces [N] (1)
    eps1, eps2      contraction ratios [-] (2)
    P1, P2          muscle pressures [MPa] (3)
    k0, ku          proportionality factor and voltage coefficient [MPa/V] (3)
    u0              initial (bias) voltage [V] (3); P0 = k0*u0
    J, b_v, r       inertia [kg m^2], viscous damping [N m s/rad], joint radius [m] (4)
    vartheta        unknown torque (disturbance, unmodelled dynamics) [N m] (4)
    d1, d2, b0      coefficients of the linearised model (8)-(9)
    eta             vartheta / J, lumped uncertainty [rad/s^2] (10)
    u_M             valve saturation level (12)

Two plants share one interface (:class:`Plant`): ``deriv(t, x1, x2, u)``, ``constrain`` and
``effort``. :class:`PhysicalPlant` integrates (1)-(4) themselves, so it keeps the
theta^2-dependent input gain that (6) drops, keeps pressures physical (0 <= P <= supply) and
muscles slack-only (F >= 0), and has end stops where the contraction would leave the range of the
force map. :class:`LinearPlant` is (48).
"""

from __future__ import annotations

import ast
import functools
import inspect
import math
import textwrap
from collections.abc import Callable
from dataclasses import dataclass
from math import cos, sin
from typing import Any, NamedTuple, Protocol, Union

import numpy as np

from pam_control.core.errors import ConfigError
from pam_control.core.kernel import bind, rebind
from pam_control.core.params import param
from pam_control.core.plant.rig import FrictionConfig, SensorConfig, ValveConfig

# ---------------------------------------------------------------------------------------------
# Parameter records


@dataclass(frozen=True)
class LinearPlantConfig:
    """Coefficients of the paper's linear model (48) (Section V)."""

    d1: float = param(description='(48) coefficient of x1 (unknown to the controller)',
                      unit='1/s^2')
    d2: float = param(description='(48) coefficient of x2 (unknown to the controller)',
                      unit='1/s')
    b0: float = param(description='(48) input gain b0', unit='rad/(s^2 V)', low=0.0,
                      low_open=True)


@dataclass(frozen=True)
class PhysicalPlantConfig:
    """Physical antagonistic PAM joint (1)-(4).

    Values and provenance: ``scenarios/params/physical_joint.yaml``.
    """

    C1: float = param(description='(1) force-map coefficient of eps^2', unit='N/MPa')
    C2: float = param(description='(1) force-map coefficient of eps', unit='N/MPa')
    C3: float = param(description='(1) force-map constant per pressure', unit='N/MPa')
    C4: float = param(description='(1) force-map offset', unit='N')
    eps0: float = param(description='(2) initial contraction ratio', low=0.0, high=1.0,
                        low_open=True, high_open=True)
    eps_max: float = param(description='upper end of the force-map validity; end stops keep '
                                       '0 <= eps <= eps_max', low=0.0, high=1.0, low_open=True)
    l0: float = param(description='(2) initial muscle length', unit='m', low=0.0, low_open=True)
    r: float = param(description='(4) joint (gear) radius b1 = b2 = r', unit='m', low=0.0,
                     low_open=True)
    J: float = param(description='(4) moment of inertia', unit='kg m^2', low=0.0, low_open=True)
    b_v: float = param(description='(4) viscous damping', unit='N m s/rad', low=0.0)
    k0: float = param(description='(3) proportionality factor, P0 = k0 u0', unit='MPa/V',
                      low=0.0, low_open=True)
    ku: float = param(description='(3) voltage coefficient, dP = ku u', unit='MPa/V', low=0.0,
                      low_open=True)
    u0: float = param(description='(3) initial (bias) voltage', unit='V', low=0.0)
    P_supply: float = param(description='supply pressure; valve pressures are clamped to '
                                        '[0, P_supply]', unit='MPa', low=0.0, low_open=True)
    hysteresis: float = param(0.0, description="half-width of the muscle force's hysteresis "
                                               'loop, a fraction of the force (Maxwell-slip on '
                                               'the contraction; 0: none)', low=0.0, high=0.5)
    hysteresis_strain: float = param(0.01, description='the change of contraction over which '
                                                       "the hysteresis loop's branches saturate",
                                     low=0.0, low_open=True)

    def validate(self, path: str) -> None:
        """Cross-field checks: the bias point must be physical."""
        if not self.eps0 < self.eps_max:
            raise ConfigError(f'{path}.eps0', f'must be below eps_max ({self.eps_max})')
        if self.k0 * self.u0 > self.P_supply:
            raise ConfigError(f'{path}.u0', f'bias pressure k0*u0 = {self.k0 * self.u0} MPa '
                                            f'exceeds P_supply = {self.P_supply} MPa')


@dataclass(frozen=True)
class PaperCase1Disturbance:
    """eta = A sin(x1 + x2) cos t, the paper's (49)."""

    KIND = 'paper_case1'
    amplitude: float = param(description='A in A sin(x1 + x2) cos t (49)')


@dataclass(frozen=True)
class PaperCase2Disturbance:
    """eta = A sin(x2), the paper's Case 2."""

    KIND = 'paper_case2'
    amplitude: float = param(description='A in A sin(x2) (Case 2)')


@dataclass(frozen=True)
class ConstantDisturbance:
    """A constant offset (a load torque, a bias)."""

    KIND = 'constant'
    amplitude: float = param(description='constant value')


@dataclass(frozen=True)
class SineDisturbance:
    """A sin(omega t + phase)."""

    KIND = 'sine'
    amplitude: float = param(description='amplitude')
    omega: float = param(1.0, description='angular frequency', unit='rad/s', low=0.0)
    phase: float = param(0.0, description='phase', unit='rad')


@dataclass(frozen=True)
class NoiseDisturbance:
    """Seeded Gaussian noise, held constant over ``hold`` seconds (so RK4 stages agree)."""

    KIND = 'noise'
    amplitude: float = param(description='standard deviation', low=0.0)
    seed: int = param(0, description='seed of the generator (same seed, same sequence)', low=0)
    hold: float = param(1e-3, description='hold interval of each sample', unit='s', low=0.0,
                        low_open=True)


DisturbanceConfig = Union[PaperCase1Disturbance, PaperCase2Disturbance, ConstantDisturbance,
                          SineDisturbance, NoiseDisturbance]


def disturbance_bound(terms: tuple[DisturbanceConfig, ...]) -> float:
    """A bound on |eta| of the disturbance terms: the sum of their amplitudes (each term is
    bounded by its amplitude), inf when a term is Gaussian noise (unbounded)."""
    total = 0.0
    for d in terms:
        if isinstance(d, NoiseDisturbance):
            return math.inf if d.amplitude > 0.0 else total
        total += abs(d.amplitude)
    return total


@dataclass(frozen=True)
class PlantConfig:
    """Which plant, its saturation, its disturbance and its initial state."""

    model: str = param(description='plant model: linear (48) or physical (1)-(4)',
                       choices=('linear', 'physical'), read_only=True)
    u_M: float = param(description='(12) valve saturation level, unknown to the controller',
                       unit='V', low=0.0, low_open=True)
    linear: LinearPlantConfig | None = param(None, description='coefficients of (48)')
    physical: PhysicalPlantConfig | None = param(None, description='physical joint (1)-(4)')
    disturbance: tuple[DisturbanceConfig, ...] = param(
        (), description='terms summed into eta (linear, rad/s^2) or vartheta (physical, N m)')
    x0: tuple[float, float] = param((0.0, 0.0), description='initial state [x1(0), x2(0)]',
                                    unit='rad, rad/s', read_only=True)
    valve: ValveConfig = param(ValveConfig(), description='a real valve: pressure lag, transport '
                                                          'delay, deadband (off by default)')
    sensor: SensorConfig = param(SensorConfig(), description='a real encoder: quantized x1, x2 '
                                                             'from the counts (off by default)')
    friction: FrictionConfig = param(FrictionConfig(), description='dry friction of the joint '
                                                                   '(off by default)')

    @property
    def rig_effects(self) -> bool:
        """Whether any of the rig's effects is on (valve, encoder, friction, the muscles'
        hysteresis): what only the sampled mode's plant loop models."""
        return self.valve_line or bool(self.sensor.counts_per_rev)

    @property
    def valve_line(self) -> bool:
        """Whether the joint is integrated through the rig's valve line
        (:func:`pam_control.core.plant.rig.valve_integrate`): a valve effect, dry friction or
        the muscles' hysteresis; every rig effect but the encoder."""
        v, fr, ph = self.valve, self.friction, self.physical
        return bool(v.tau or v.delay or v.deadband or fr.coulomb or fr.static
                    or (ph is not None and ph.hysteresis))

    def validate(self, path: str) -> None:
        """The section of the chosen model must be there, and only that one."""
        chosen, other = (('linear', 'physical') if self.model == 'linear'
                         else ('physical', 'linear'))
        if getattr(self, chosen) is None:
            raise ConfigError(f'{path}.{chosen}', f'missing required section for model {chosen}')
        if getattr(self, other) is not None:
            raise ConfigError(f'{path}.{other}', f'section given but plant.model is {chosen}')


# ---------------------------------------------------------------------------------------------
# Saturation (12)


def sat(v: float, u_M: float) -> float:
    """Valve saturation (12): u = sat(v), clipped to [-u_M, u_M]."""
    return u_M if v > u_M else (-u_M if v < -u_M else v)


# ---------------------------------------------------------------------------------------------
# Derived coefficients (9)


class Coefficients(NamedTuple):
    """Coefficients of (8)-(9) at the bias point, plus the theta^2 gain that (6) drops.

    The input gain of the full model is b(theta) = b0 + b2 * theta^2.
    """

    d1: float
    d2: float
    b0: float
    b2: float


def derived_coefficients(p: PhysicalPlantConfig, convention: str = 'eq3') -> Coefficients:
    """d1, d2 and b0 of (9) from the physical parameters.

    Expanding (1)-(4) with P1,2 = k0 u0 +- ku u (3) gives the input term
    2 ku r (C1 eps0^2 + C2 eps0 + C3 + C1 (r theta / l0)^2) u / J: only ku multiplies u.
    The paper's (5) and (9) print k0*ku instead.

    Args:
        p: physical parameters.
        convention: 'eq3' (ku, consistent with (3); default) or 'eq9' (k0*ku, as printed).

    Returns:
        d1, d2, b0 and b2.
    """
    if convention not in ('eq3', 'eq9'):
        raise ConfigError('convention', f'{convention!r} is not one of eq3, eq9')
    gain = p.ku if convention == 'eq3' else p.k0 * p.ku
    a = p.r / p.l0
    b0 = 2.0 * gain * p.r * (p.C1 * p.eps0 ** 2 + p.C2 * p.eps0 + p.C3) / p.J
    d1 = 2.0 * p.k0 * p.u0 * p.r ** 2 * (2.0 * p.C1 * p.eps0 + p.C2) / (p.l0 * p.J)
    d2 = -p.b_v / p.J
    b2 = 2.0 * gain * p.r * p.C1 * a * a / p.J
    return Coefficients(d1, d2, b0, b2)


# ---------------------------------------------------------------------------------------------
# Disturbances

Disturbance = Callable[[float, float, float], float]


def _noise(cfg: NoiseDisturbance) -> Disturbance:
    rng = np.random.default_rng(cfg.seed)
    table: list[float] = []
    std, hold = cfg.amplitude, cfg.hold

    def w(t: float, x1: float, x2: float) -> float:
        k = int(t / hold) if t > 0.0 else 0
        while k >= len(table):
            table.extend((rng.standard_normal(4096) * std).tolist())
        return table[k]
    return w


# each term's formula of t, x1 and x2, written once, in kernel form: the pure path compiles
# the sum of a plant's terms into eta and into the plants' derivatives (from these functions'
# expressions: the integrator's four stages then make no call for it); the compiled path calls
# them through :func:`eta` with the terms' constants in a table
def _paper_case1(A: float, t: float, x1: float, x2: float) -> float:
    return A * sin(x1 + x2) * cos(t)


def _paper_case2(A: float, t: float, x1: float, x2: float) -> float:
    return A * sin(x2)


def _constant(A: float, t: float, x1: float, x2: float) -> float:
    return A


def _sine(A: float, w: float, ph: float, t: float, x1: float, x2: float) -> float:
    return A * sin(w * t + ph)


#: each term's formula and the fields its constants come from, in the formula's order; its
#: index is its kind in :func:`eta`'s table
_TERMS: tuple[tuple[type, Callable[..., float], tuple[str, ...]], ...] = (
    (PaperCase1Disturbance, _paper_case1, ('amplitude',)),
    (PaperCase2Disturbance, _paper_case2, ('amplitude',)),
    (ConstantDisturbance, _constant, ('amplitude',)),
    (SineDisturbance, _sine, ('amplitude', 'omega', 'phase')),
)
_TERM_OF = {cls: (kind, fn, fields) for kind, (cls, fn, fields) in enumerate(_TERMS)}


def eta(w: np.ndarray, t: float, x1: float, x2: float) -> float:
    """The disturbance of a table ``w`` of terms (rows: kind, then the formula's constants),
    in kernel form: the compiled path's (:func:`disturbance_table`)."""
    s = 0.0
    for i in range(w.shape[0]):
        kind = w[i, 0]
        if kind == 0.0:
            s += _paper_case1(w[i, 1], t, x1, x2)
        elif kind == 1.0:
            s += _paper_case2(w[i, 1], t, x1, x2)
        elif kind == 2.0:
            s += _constant(w[i, 1], t, x1, x2)
        else:
            s += _sine(w[i, 1], w[i, 2], w[i, 3], t, x1, x2)
    return s


def disturbance_table(terms: tuple[DisturbanceConfig, ...]) -> np.ndarray | None:
    """The terms as :func:`eta`'s table (an empty one for none); None when a term has no
    formula there (noise: its generator is Python's)."""
    w = np.zeros((len(terms), 4))
    for i, c in enumerate(terms):
        if type(c) not in _TERM_OF:
            return None
        kind, _, fields = _TERM_OF[type(c)]
        w[i, 0] = kind
        w[i, 1:1 + len(fields)] = [float(getattr(c, f)) for f in fields]
    return w


@functools.lru_cache(maxsize=None)
def _expression(fn: Callable[..., float], suffix: str) -> str:
    """The formula a term function returns, its constants' names suffixed (one term's apart
    from another's)."""
    fdef = ast.parse(textwrap.dedent(inspect.getsource(fn))).body[0]
    assert isinstance(fdef, ast.FunctionDef) and isinstance(fdef.body[-1], ast.Return)
    consts = {a.arg for a in fdef.args.args} - {'t', 'x1', 'x2'}
    expr = fdef.body[-1].value
    assert expr is not None
    for node in ast.walk(expr):
        if isinstance(node, ast.Name) and node.id in consts:
            node.id += suffix
    return ast.unparse(expr)


class Compiled(NamedTuple):
    """A disturbance as a Python expression of t, x1, x2 and the names it reads."""

    expression: str
    namespace: dict[str, Any]


def compiled(name: str, args: str, body: str, namespace: dict[str, Any]) -> Callable[..., Any]:
    """The function ``name(args)`` of ``body`` (its lines, with their indentation), compiled
    with ``namespace`` as its globals: the hot paths' code built once from formulas written
    once."""
    ns = dict(namespace)
    exec(compile(f'def {name}({args}):\n{body}\n', f'<pam_control {name}>', 'exec'), ns)
    return ns[name]


def disturbance_terms(terms: tuple[DisturbanceConfig, ...]) -> Compiled | None:
    """The sum of the configured terms as one expression (None: no term). A noise term is a
    call of its generator; the others are their formulas with their constants."""
    if not terms:
        return None
    parts: list[str] = []
    ns: dict[str, Any] = {'sin': math.sin, 'cos': math.cos}
    for i, c in enumerate(terms):
        if isinstance(c, NoiseDisturbance):
            ns[f'noise_{i}'] = _noise(c)
            parts.append(f'noise_{i}(t, x1, x2)')
            continue
        _, fn, fields = _TERM_OF[type(c)]
        names = [a for a in inspect.signature(fn).parameters if a not in ('t', 'x1', 'x2')]
        for sym, field in zip(names, fields):
            ns[f'{sym}_{i}'] = float(getattr(c, field))
        parts.append(_expression(fn, f'_{i}'))
    return Compiled(' + '.join(f'({p})' for p in parts), ns)


def make_disturbance(terms: tuple[DisturbanceConfig, ...]) -> Disturbance | None:
    """Build eta(t, x1, x2) (or vartheta) as the sum of the configured terms.

    Returns:
        The function, or None when there is no term (the plant then skips it).
    """
    d = disturbance_terms(terms)
    if d is None:
        return None
    eta = compiled('eta', 't, x1, x2', f'    return {d.expression}', d.namespace)
    eta.compiled = d                   # type: ignore[attr-defined]  # for the plants
    return eta


def _eta_inline(disturbance: Disturbance | None) -> tuple[str | None, dict[str, Any]]:
    """What :func:`bind` puts for a kernel derivative's ``eta(w, t, x1, x2)``: the formula and
    the names it reads; None and {} without a disturbance (the term is dropped); a call of a
    disturbance not made by :func:`make_disturbance`."""
    if disturbance is None:
        return None, {}
    d = getattr(disturbance, 'compiled', None)
    if d is None:
        return '_eta_call(t, x1, x2)', {'_eta_call': disturbance}
    return f'({d.expression})', d.namespace


def linear_deriv(p: tuple[float, ...], w: np.ndarray, t: float, x1: float, x2: float,
                 u: float) -> tuple[float, float]:
    """(48) in kernel form: p = (d1, d2, b0), w the disturbance's table (:func:`eta`)."""
    d1, d2, b0 = p
    return x2, d1 * x1 + d2 * x2 + b0 * u + eta(w, t, x1, x2)


def physical_deriv(p: tuple[float, ...], w: np.ndarray, t: float, x1: float, x2: float,
                   u: float) -> tuple[float, float]:
    """(4) with :meth:`PhysicalPlant.forces` inline, in kernel form: p =
    :meth:`PhysicalPlant.kernel_params` (m1, m2 the hysteresis's factors on the muscles'
    forces, 1.0 without it), w the disturbance's table (:func:`eta`)."""
    C1, C2, C3, C4, eps0, eps_max, a, ku, P0, Ps, r, b_v, inv_J, m1, m2 = p
    e1 = eps0 + a * x1
    e2 = eps0 - a * x1
    e1 = 0.0 if e1 < 0.0 else (eps_max if e1 > eps_max else e1)
    e2 = 0.0 if e2 < 0.0 else (eps_max if e2 > eps_max else e2)
    P1 = P0 + ku * u
    P2 = P0 - ku * u
    P1 = 0.0 if P1 < 0.0 else (Ps if P1 > Ps else P1)
    P2 = 0.0 if P2 < 0.0 else (Ps if P2 > Ps else P2)
    F1 = P1 * (C1 * e1 * e1 + C2 * e1 + C3) + C4
    F2 = P2 * (C1 * e2 * e2 + C2 * e2 + C3) + C4
    T = (r * ((m1 * F1 if F1 > 0.0 else 0.0) - (m2 * F2 if F2 > 0.0 else 0.0)) - b_v * x2
         + eta(w, t, x1, x2))
    return x2, T * inv_J


def physical_factors(p: tuple[float, ...], m1: float, m2: float) -> tuple[float, ...]:
    """:func:`physical_deriv`'s p with the hysteresis's factors m1, m2, in kernel form."""
    return p[:13] + (m1, m2)


def linear_factors(p: tuple[float, ...], m1: float, m2: float) -> tuple[float, ...]:
    """(48) has no muscles: its p as it is (the sweeps' loop calls a plant's factors alike)."""
    return p


def hysteresis_update(hp: tuple[float, float, float], z: Any, x1_before: float,
                      x1_after: float) -> tuple[float, float]:
    """The Maxwell-slip elements of the two muscles (``z``: muscle 1's
    :data:`HYSTERESIS_ELEMENTS`, then muscle 2's) after a step that moved the joint from
    x1_before to x1_after, and the factors (m1, m2) on the muscles' forces, in kernel form
    (hp = (h, hysteresis_strain, a = r / l0)): each element takes the change of its muscle's
    contraction over its yield strain (evenly spaced up to hysteresis_strain), within [-1, 1];
    a factor is 1 - h S (S its muscle's elements' mean), so a contracting muscle pulls up to h
    less and an extending one up to h more than (1) (rate-independent; docs/rig.md)."""
    h, strain, a = hp
    d = a * (x1_after - x1_before)          # muscle 1 contracts by d, muscle 2 by -d
    n = len(z) // 2
    s1 = 0.0
    s2 = 0.0
    for j in range(n):
        y = strain * (j + 1) / n
        v = z[j] + d / y
        v = 1.0 if v > 1.0 else (-1.0 if v < -1.0 else v)
        z[j] = v
        s1 += v
        v = z[n + j] - d / y
        v = 1.0 if v > 1.0 else (-1.0 if v < -1.0 else v)
        z[n + j] = v
        s2 += v
    return 1.0 - h * s1 / n, 1.0 - h * s2 / n


# ---------------------------------------------------------------------------------------------
# Plants


class Plant(Protocol):
    """What the simulator and plant_sim need of a plant."""

    u_M: float

    def deriv(self, t: float, x1: float, x2: float, u: float) -> tuple[float, float]:
        """State derivative (x1_dot, x2_dot) for the applied (saturated) input u."""

    def constrain(self, x1: float, x2: float) -> tuple[float, float]:
        """Apply hard constraints (end stops) after an integration step."""

    def effort(self, t: float, x1: float, x2: float, u: float) -> float:
        """Actuator effort for JointState.effort (N m for the physical plant)."""


class LinearPlant:
    """The paper's linear model (48): x2_dot = d1 x1 + d2 x2 + b0 u + eta(x, t)."""

    def __init__(self, cfg: LinearPlantConfig, u_M: float,
                 disturbance: Disturbance | None = None) -> None:
        self.d1, self.d2, self.b0 = cfg.d1, cfg.d2, cfg.b0
        self.u_M = u_M
        self.eta = disturbance
        self._deriv = self._make_deriv()

    #: no end stops: the integrator need not call :meth:`constrain`
    has_end_stops = False

    def deriv(self, t: float, x1: float, x2: float, u: float) -> tuple[float, float]:
        """(48)."""
        return self._deriv(t, x1, x2, u)

    def kernel_params(self) -> tuple[float, ...]:
        """:func:`linear_deriv`'s p."""
        return (self.d1, self.d2, self.b0)

    def _make_deriv(self) -> Callable[[float, float, float, float], tuple[float, float]]:
        # the integrator's hot path: (48) with its coefficients and eta's formula compiled in
        expr, ns = _eta_inline(self.eta)
        return bind(linear_deriv, self.kernel_params(), drop=('w',), inline={'eta': expr},
                    namespace=ns)

    def constrain(self, x1: float, x2: float) -> tuple[float, float]:
        """The linear model has no end stops."""
        return x1, x2

    def effort(self, t: float, x1: float, x2: float, u: float) -> float:
        """b0 u: the input term of (48), in rad/s^2 (the linear model has no inertia)."""
        return self.b0 * u


#: Maxwell-slip elements per muscle, their yield strains evenly spaced up to
#: ``hysteresis_strain``: the loop's branches are then piecewise-linear approximations of a
#: smooth curve
HYSTERESIS_ELEMENTS = 8


def end_stops(p: tuple[float], x1: float, x2: float) -> tuple[float, float]:
    """Inelastic end stops at +-theta_max (p = (theta_max,)), in kernel form."""
    m, = p
    if x1 > m:
        return m, min(x2, 0.0)
    if x1 < -m:
        return -m, max(x2, 0.0)
    return x1, x2


class PhysicalPlant:
    """The antagonistic PAM joint (1)-(4), integrated as written (theta^2 gain kept).

    Pressures are clamped to [0, P_supply], forces to F >= 0 (a muscle only pulls), and end stops
    at +-theta_max keep 0 <= eps1,2 <= eps_max, the validity range of the force map.
    """

    def __init__(self, cfg: PhysicalPlantConfig, u_M: float,
                 disturbance: Disturbance | None = None) -> None:
        self.cfg = cfg
        self.u_M = u_M
        self.vartheta = disturbance
        self.a = cfg.r / cfg.l0
        self.P0 = cfg.k0 * cfg.u0
        self.theta_max = min(cfg.eps_max - cfg.eps0, cfg.eps0) / self.a
        #: the hysteresis (:func:`hysteresis_update`): its parameters and its elements'
        #: states, muscle 1's then muscle 2's; None without hysteresis
        self.hysteresis: tuple[float, float, float] | None = None
        self.hyst: list[float] | None = None
        self._factors = (1.0, 1.0)
        if cfg.hysteresis > 0.0:
            self.hysteresis = (cfg.hysteresis, cfg.hysteresis_strain, self.a)
            self.hyst = [0.0] * (2 * HYSTERESIS_ELEMENTS)
        self._deriv = self._make_deriv()
        #: ``constrain(x1, x2)``: :func:`end_stops` at +-theta_max
        self.constrain = bind(end_stops, (self.theta_max,), name='constrain')

    #: end stops at +-theta_max (:meth:`constrain`)
    has_end_stops = True

    def forces(self, x1: float, u: float) -> tuple[float, float]:
        """(1)-(3): muscle forces F1, F2 [N] at angle x1 and applied voltage u (with the
        hysteresis's present factors)."""
        c = self.cfg
        e1 = min(max(c.eps0 + self.a * x1, 0.0), c.eps_max)
        e2 = min(max(c.eps0 - self.a * x1, 0.0), c.eps_max)
        P1, P2 = self.pressures(u)
        F1 = P1 * (c.C1 * e1 * e1 + c.C2 * e1 + c.C3) + c.C4
        F2 = P2 * (c.C1 * e2 * e2 + c.C2 * e2 + c.C3) + c.C4
        m1, m2 = self._factors
        return (m1 * F1 if F1 > 0.0 else 0.0), (m2 * F2 if F2 > 0.0 else 0.0)

    def pressures(self, u: float) -> tuple[float, float]:
        """(3): the muscle pressures P1, P2 [MPa] at applied voltage u, within [0, P_supply]."""
        c = self.cfg
        dP = c.ku * u
        return (min(max(self.P0 + dP, 0.0), c.P_supply), min(max(self.P0 - dP, 0.0), c.P_supply))

    def hysteresis_step(self, x1_before: float, x1_after: float) -> None:
        """The hysteresis after an integration step that moved the joint from x1_before to
        x1_after (:func:`hysteresis_update`): its elements and the factors the derivative and
        :meth:`forces` use from now on."""
        m = self._factors = hysteresis_update(self.hysteresis, self.hyst, x1_before, x1_after)
        rebind(self._deriv, m1=m[0], m2=m[1])

    def deriv(self, t: float, x1: float, x2: float, u: float) -> tuple[float, float]:
        """(4): J theta_ddot = r (F1 - F2) - b_v theta_dot + vartheta."""
        return self._deriv(t, x1, x2, u)

    def _make_deriv(self) -> Callable[[float, float, float, float], tuple[float, float]]:
        # The integrator's hot path: :meth:`forces` and (4) with every constant a local; the
        # hysteresis's factors are rebound after each step (without it they drop out)
        expr, ns = _eta_inline(self.vartheta)
        return bind(physical_deriv, self.kernel_params(), drop=('w',), inline={'eta': expr},
                    namespace=ns, unit=() if self.hyst is not None else ('m1', 'm2'))

    def kernel_params(self) -> tuple[float, ...]:
        """:func:`physical_deriv`'s p, with the hysteresis's present factors."""
        c = self.cfg
        return (c.C1, c.C2, c.C3, c.C4, c.eps0, c.eps_max, self.a, c.ku, self.P0, c.P_supply,
                c.r, c.b_v, 1.0 / c.J, *self._factors)

    def effort(self, t: float, x1: float, x2: float, u: float) -> float:
        """Muscle torque r (F1 - F2) [N m]."""
        F1, F2 = self.forces(x1, u)
        return self.cfg.r * (F1 - F2)


def make_plant(cfg: PlantConfig) -> LinearPlant | PhysicalPlant:
    """Build the configured plant with its disturbance."""
    w = make_disturbance(cfg.disturbance)
    if cfg.model == 'linear':
        assert cfg.linear is not None
        return LinearPlant(cfg.linear, cfg.u_M, w)
    assert cfg.physical is not None
    return PhysicalPlant(cfg.physical, cfg.u_M, w)
