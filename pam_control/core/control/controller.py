"""The paper's adaptive backstepping controller with auxiliary saturation signals (Section III).

Notation as in the paper:

=============  ==========================================================  ======
symbol         meaning                                                      eq.
=============  ==========================================================  ======
x1, x2         measured joint angle and velocity                            (7)
y_r            reference and its derivatives y_r_dot, y_r_ddot              Ass. 1
v              control signal (valve command before saturation)             (25)
u              input actually applied by the valve, u = sat(v)              (12)
delta_u        u - v, what saturation took away                             (14)
r1, r2         auxiliary signals driven by delta_u                          (14)
ck1, ck2       gains of the auxiliary system                                (14)
z1, z2         tracking errors shifted by r1, r2                            (15)
alpha1         virtual control, alpha1 = -c1 z1 - ck1 r1                    (19)
alpha1_dot     its time derivative, computed analytically                   (19)
alpha_bar      the stabilising function                                     (26)
c1, c2         backstepping gains                                           (19),(26)
b0             known input gain                                             (10)
d1_hat, d2_hat estimates of d1, d2                                          (28)
D_hat          estimate of the bound D of eta                               (28)
eta_*, l_*     adaptation rates and leakage (sigma-modification) gains       (28)
d10, d20, D0   leakage centres                                               (28)
delta          known part of the bound of eta, |eta| <= D + delta(x, t)      (11)
psi_sgn        smooth approximation of sign, parameter delta0               (27)
epsilon        scaling of the argument of psi_sgn                           (26)
=============  ==========================================================  ======

Options that resolve what the paper leaves open (each documented in docs/paper.md, errata):

- ``v_form``: ``inverse_b0`` (default) sends v = alpha_bar / b0. (22) multiplies v by b0, so the
  cancellation in (33) and with it Theorem 1 need v = alpha_bar / b0; ``literal`` sends v =
  alpha_bar as (25) is printed (identical when b0 = 1).
- ``robust.d_term``: the D_hat term of (26). ``sign`` (default) is the paper's law; ``tanh`` uses
  D_hat tanh(z2 / boundary_layer) and ``psi_sgn`` uses D_hat psi_sgn(z2 / boundary_layer), both
  continuous; they add at most 0.2785 D_hat boundary_layer resp. D_hat boundary_layer delta0 to
  Xi in (41), so boundedness still follows.
- ``robust.delta_c, delta_x1, delta_x2``: delta(x, t) = delta_c + delta_x1 |x1| + delta_x2 |x2|;
  the paper never states delta.
- ``initial``: d1_hat(0), d2_hat(0), D_hat(0); the paper gives only D_hat(0) = 0.
- ``adaptation.projection_bound`` and ``v_limit``: safety bounds not in the paper (inf = off).
- ``auxiliary``: ``enabled`` (default, the paper); ``disabled`` keeps r1 = r2 = 0, i.e. plain
  adaptive backstepping with no saturation compensation, the baseline that measures what (14)
  buys.

Discrete time: :meth:`AdaptiveBacksteppingController.step` is called once per control period with
the sampled measurement and the input u that was measured to be applied over the last period. It
first advances (14) and (28) over that period by forward Euler, with delta_u = u - v of that
period, then evaluates (15), (19), (26), (25) at the new sample. The same :func:`law` and
:func:`rates` serve the continuous mode of the simulator.
"""

from __future__ import annotations

import dataclasses
import math
from dataclasses import dataclass
from math import tanh
from typing import Any, Callable, NamedTuple

from pam_control.core.errors import ConfigError, NumericalError
from pam_control.core.kernel import bind
from pam_control.core.params import param
from pam_control.core.control.observer import Observer
from pam_control.core.control.recoverable import Region, region_tuple, safe_limit
from pam_control.core.control.recoverable import margin as region_margin

_INF = math.inf


@dataclass(frozen=True)
class Gains:
    """Backstepping and auxiliary-system gains (paper, Section V values)."""

    c1: float = param(1.0, description='(19) gain c1 of the virtual control', low=0.0,
                      low_open=True)
    c2: float = param(1.0, description='(26) gain c2 on z2', low=0.0, low_open=True)
    ck1: float = param(1.0, description='(14) auxiliary gain C_k1', low=0.0, low_open=True)
    ck2: float = param(1.0, description='(14) auxiliary gain C_k2', low=0.0, low_open=True)


@dataclass(frozen=True)
class Adaptation:
    """Update laws (28). Leakage centres may be any real (the physical joint has d1, d2 < 0)."""

    eta_d1: float = param(1.0, description='(28) adaptation rate of d1_hat', low=0.0)
    eta_d2: float = param(1.0, description='(28) adaptation rate of d2_hat', low=0.0)
    eta_D: float = param(0.01, description='(28) adaptation rate of D_hat', low=0.0)
    l_d1: float = param(0.1, description='(28) leakage gain of d1_hat', low=0.0)
    l_d2: float = param(0.1, description='(28) leakage gain of d2_hat', low=0.0)
    l_D: float = param(0.01, description='(28) leakage gain of D_hat', low=0.0)
    d10: float = param(0.2, description='(28) leakage centre of d1_hat', unit='1/s^2')
    d20: float = param(0.5, description='(28) leakage centre of d2_hat', unit='1/s')
    D0: float = param(0.01, description='(28) leakage centre of D_hat', unit='rad/s^2',
                      low=0.0)
    projection_bound: float = param(
        _INF, description='not in the paper: |d1_hat|, |d2_hat| and D_hat are projected onto '
                          '[-bound, bound] (D_hat onto [0, bound]); inf = off',
        low=0.0, low_open=True, allow_inf=True)
    # Not in the paper: the rates of (28) stated on a physical scale (docs/bringup.md,
    # adaptation on a physical scale). With exact cancellation elsewhere,
    # z2 ~ (d1_err x1 + d2_err x2) / c2, so (28) gives d1_err' ~ -eta_d1 x1^2 d1_err / c2:
    # a time constant c2 / (eta_d1 x1^2).
    tau_d1: float = param(0.0, description='not in the paper: time constant of d1_hat at '
                                           '|x1| = x1_scale; sets eta_d1 = c2 / (tau_d1 '
                                           'x1_scale^2); 0 = use eta_d1 as given',
                          unit='s', low=0.0)
    tau_d2: float = param(0.0, description='not in the paper: time constant of d2_hat at '
                                           '|x2| = x2_scale; sets eta_d2 = c2 / (tau_d2 '
                                           'x2_scale^2); 0 = use eta_d2 as given',
                          unit='s', low=0.0)
    tau_leak: float = param(0.0, description='not in the paper: time constant of the leakage '
                                             'pull of d1_hat, d2_hat to d10, d20; sets l_d1 = '
                                             '1 / (tau_leak eta_d1), likewise l_d2; 0 = use '
                                             'l_d1, l_d2 as given', unit='s', low=0.0)
    x1_scale: float = param(0.5, description='the operating amplitude of x1 for tau_d1 (rms of '
                                             'the identification data)', unit='rad', low=0.0,
                            low_open=True)
    x2_scale: float = param(0.5, description='the operating amplitude of x2 for tau_d2',
                            unit='rad/s', low=0.0, low_open=True)

    def effective(self, c2: float) -> 'Adaptation':
        """The rates and leakage gains (28) uses: the time constants turned into eta_d1,
        eta_d2, l_d1, l_d2 (and then set to 0), or this record when none is set."""
        if not (self.tau_d1 or self.tau_d2 or self.tau_leak):
            return self
        e1 = c2 / (self.tau_d1 * self.x1_scale ** 2) if self.tau_d1 else self.eta_d1
        e2 = c2 / (self.tau_d2 * self.x2_scale ** 2) if self.tau_d2 else self.eta_d2
        l1, l2 = self.l_d1, self.l_d2
        if self.tau_leak:
            l1 = 1.0 / (self.tau_leak * e1) if e1 > 0.0 else l1
            l2 = 1.0 / (self.tau_leak * e2) if e2 > 0.0 else l2
        return dataclasses.replace(self, eta_d1=e1, eta_d2=e2, l_d1=l1, l_d2=l2, tau_d1=0.0,
                                   tau_d2=0.0, tau_leak=0.0)


@dataclass(frozen=True)
class Robust:
    """The uncertainty terms of (26): the D_hat term and delta psi_sgn, with (27)."""

    d_term: str = param('sign', description='D_hat term of (26): sign (paper), tanh or psi_sgn '
                                            '(smooth, width boundary_layer)',
                        choices=('sign', 'tanh', 'psi_sgn'))
    boundary_layer: float = param(0.05, description='width of the smooth D_hat term '
                                                    '(unused with sign)',
                                  low=0.0, low_open=True)
    delta0: float = param(0.1, description='(27) design parameter delta0 of psi_sgn', low=0.0,
                          low_open=True)
    epsilon: float = param(0.1, description='(26) scaling epsilon of the psi_sgn argument',
                           low=0.0, low_open=True)
    delta_c: float = param(0.1, description='(11) delta(x,t) = delta_c + delta_x1 |x1| + '
                                            'delta_x2 |x2|: constant part',
                           unit='rad/s^2', low=0.0)
    delta_x1: float = param(0.0, description='(11) delta(x,t): weight of |x1|', unit='1/s^2',
                            low=0.0)
    delta_x2: float = param(0.0, description='(11) delta(x,t): weight of |x2|', unit='1/s',
                            low=0.0)


@dataclass(frozen=True)
class Compensation:
    """Not in the paper: what a real rig adds that the law can cancel from an identified value
    (docs/rig.md)."""

    coulomb: float = param(0.0, description='Coulomb friction f_c of the joint per inertia '
                                            '(pam-identify --friction), compensated by '
                                            '+ f_c tanh(x2_d / coulomb_velocity) in (26), x2_d = '
                                            'alpha1 + y_r_dot + r2 the velocity (15) asks for; '
                                            '0 = off', unit='rad/s^2', low=0.0)
    # 0.01 rad/s hunted around a step's set point on rig_step (a 4.6 Hz limit cycle of
    # 3 mrad: the sign of x2_d flips with z1); 0.05 did not, and tracked rig_sin the same
    coulomb_velocity: float = param(0.05, description="width of the compensation's smooth "
                                                      'sign', unit='rad/s', low=0.0,
                                    low_open=True)
    valve_tau: float = param(0.0, description="the valve's first-order lag tau "
                                              '(pam-identify --valve), cancelled by the lead '
                                              '(tau s + 1) / (tau / valve_lead s + 1) between '
                                              'v and the valve; (14) sees delta_u through its '
                                              'inverse; 0 = off', unit='s', low=0.0)
    hysteresis_thresholds: tuple[float, ...] = param(
        (0.0,), description='thresholds r_j of the Prandtl-Ishlinskii stop operators s_j(x1) '
                            '(pam-identify --hysteresis)', unit='rad', low=0.0)
    hysteresis_weights: tuple[float, ...] = param(
        (0.0,), description='their weights h_j: (26) cancels the fitted sum_j h_j s_j(x1) as it '
                            'cancels d1 x1; all 0 = off', unit='rad/s^2')
    # 4, with c <= 0.5 / (tau / 4 + delta) instead of 1 / (tau + delta), moved rig_sin's
    # valve alone doubled (80 ms, 15 ms) from 0.0290 to 0.0054 rad (docs/rig.md)
    valve_lead: float = param(4.0, description='how much faster the lead makes the valve: its '
                                               'pole at valve_lead / valve_tau (the high-'
                                               "frequency gain, and the command's noise, grow "
                                               'by as much)', low=1.0)

    def validate(self, path: str) -> None:
        """One weight per threshold, and a positive threshold under each nonzero weight."""
        if len(self.hysteresis_thresholds) != len(self.hysteresis_weights):
            raise ConfigError(f'{path}.hysteresis_weights', 'needs one weight per threshold '
                              f'({len(self.hysteresis_thresholds)}), got '
                              f'{len(self.hysteresis_weights)}')
        for j, (r, h) in enumerate(zip(self.hysteresis_thresholds, self.hysteresis_weights)):
            if h != 0.0 and not r > 0.0:
                raise ConfigError(f'{path}.hysteresis_thresholds[{j}]',
                                  f'must be > 0 under the weight {h:g}')

    @property
    def hysteresis(self) -> tuple[tuple[float, float], ...]:
        """The stop operators that are on: (r_j, h_j) with h_j != 0."""
        return tuple((r, h) for r, h in zip(self.hysteresis_thresholds,
                                            self.hysteresis_weights) if h != 0.0)


@dataclass(frozen=True)
class Initial:
    """Initial estimates (not given by the paper, except D_hat(0) = 0)."""

    d1_hat: float = param(0.2, description='d1_hat(0); default: the leakage centre d10',
                          read_only=True)
    d2_hat: float = param(0.5, description='d2_hat(0); default: the leakage centre d20',
                          read_only=True)
    D_hat: float = param(0.0, description='D_hat(0) (paper: 0)', low=0.0, read_only=True)


@dataclass(frozen=True)
class Saturation:
    """Not in the paper: what the controller knows of the valve bound (12), for the recoverable
    region of (48) (:mod:`pam_control.core.control.recoverable`), its margin and the remedy."""

    u_M: float = param(_INF, description='the valve bound u_M of (12) as the controller knows '
                                         'it '
                                         "(the valve's rated range); inf = unknown: the margin "
                                         'is not computed and the remedy is off',
                       unit='V', low=0.0, low_open=True, allow_inf=True)
    u_M_observed: bool = param(False, description='lower the known u_M to |u| whenever the '
                                                  'measured applied input is smaller than the '
                                                  'command sent (the valve saturated there); '
                                                  'for valves whose measured output is the '
                                                  'held command, not one that lags it')
    model: str = param('estimates', description='d1, d2 of the region: estimates (d1_hat, '
                                                 'd2_hat of (28), every step) or nominal '
                                                 '(saturation.d1, saturation.d2)',
                       choices=('estimates', 'nominal'))
    d1: float = param(0.0, description='nominal d1 of (48) for model "nominal"', unit='1/s^2')
    d2: float = param(0.0, description='nominal d2 of (48) for model "nominal"', unit='1/s')
    eta: str = param('estimate', description='the disturbance bound that shrinks the region: '
                                             'estimate (D_hat + delta(x, t) of (11)) or value '
                                             '(saturation.eta_max)',
                     choices=('estimate', 'value'))
    eta_max: float = param(0.0, description='the disturbance bound for eta "value"',
                           unit='rad/s^2', low=0.0)
    remedy: str = param('none', description="none: the paper's law; filter: a safety filter on "
                                            'v that keeps the margin >= keep_margin '
                                            '(docs/saturation.md, remedy)',
                        choices=('none', 'filter'))
    keep_margin: float = param(0.3, description='filter: the margin it keeps, 0..1 of the '
                                                "strip's half-width",
                               low=0.0, high=1.0, high_open=True)
    gamma: float = param(2.0, description='filter: rate at which |w x| may approach the kept '
                                          "strip's edge, and returns from beyond it",
                         unit='1/s', low=0.0, low_open=True)

    def region_params(self) -> tuple[bool, float, float, bool, float]:
        """:func:`region_of`'s s: (model estimates, d1, d2, eta estimate, eta_max)."""
        return (self.model == 'estimates', self.d1, self.d2, self.eta == 'estimate',
                self.eta_max)

    def validate(self, path: str) -> None:
        if self.remedy != 'none' and self.u_M == _INF:
            raise ConfigError(f'{path}.remedy', 'the remedy needs the valve bound: set '
                                                f'{path}.u_M')


@dataclass(frozen=True)
class ControllerConfig:
    """Everything the controller needs. The paper's law is never told u_M; only the
    ``saturation`` group (margin and remedy, off while its u_M is inf) uses it."""

    b0_source: str = param('plant', description='where the known input gain b0 of (10) comes '
                                                'from: "plant" the plant\'s own (for the '
                                                'physical joint: (9) with ku, from (3)), "eq9" '
                                                "the physical joint's as (9) prints it "
                                                '(k0*ku), "value" the number b0',
                           choices=('plant', 'eq9', 'value'))
    b0: float = param(1.0, description='known input gain b0 of (10) when b0_source is "value" '
                                       '(the nodes show the b0 in use here whatever the '
                                       'source; setting it selects "value")',
                      unit='rad/(s^2 V)', low=0.0, low_open=True)
    v_form: str = param('inverse_b0', description='v = alpha_bar / b0 (inverse_b0, needed by '
                                                  'the proof of Section IV) or v = alpha_bar '
                                                  '(literal (25))',
                        choices=('inverse_b0', 'literal'))
    auxiliary: str = param('enabled', description='enabled: the auxiliary system (14) (paper); '
                                                  'disabled: r1 = r2 = 0, plain adaptive '
                                                  'backstepping (a baseline)',
                           choices=('enabled', 'disabled'))
    v_limit: float = param(_INF, description='not in the paper: hardware bound on the command '
                                             '|v|, distinct from the unknown u_M; inf = off',
                           unit='V', low=0.0, low_open=True, allow_inf=True)
    gains: Gains = param(Gains(), description='gains of (14), (19), (26)')
    adaptation: Adaptation = param(Adaptation(), description='update laws (28)')
    robust: Robust = param(Robust(), description='uncertainty terms of (26)-(27)')
    initial: Initial = param(Initial(), description='initial estimates')
    compensation: Compensation = param(Compensation(), description='not in the paper: '
                                                                   'compensation of a real '
                                                                   "rig's friction")
    saturation: Saturation = param(Saturation(), description='not in the paper: the valve '
                                                             'bound, the recoverable region '
                                                             'and the remedy')
    observer: Observer = param(Observer(), description="not in the paper: the law's velocity "
                                                       'from a state observer (none: the '
                                                       "joint state's)")

    def resolved(self) -> 'ControllerConfig':
        """This configuration with the adaptation's time constants turned into the rates and
        leakage gains of (28) (:meth:`Adaptation.effective`)."""
        a = self.adaptation.effective(self.gains.c2)
        return self if a is self.adaptation else dataclasses.replace(self, adaptation=a)

    @staticmethod
    def normalize(data: dict[str, Any], path: str) -> dict[str, Any]:
        """The YAML shorthand ``b0: plant | eq9 | <number>`` (scenario files, --set): a word
        goes to b0_source, a number alone selects b0_source "value"."""
        b0 = data.get('b0')
        if isinstance(b0, str):
            if data.get('b0_source') == 'value':
                raise ConfigError(f'{path}.b0', f'b0_source "value" needs a number, got {b0!r}')
            # an explicit b0_source (a later override) wins over the word of a scenario file
            data = {'b0_source': b0, **data}
            del data['b0']
        elif isinstance(b0, (int, float)) and not isinstance(b0, bool) \
                and 'b0_source' not in data:
            data = {**data, 'b0_source': 'value'}
        return data


class Signals(NamedTuple):
    """Every internal signal of one control step, as published and recorded."""

    v: float           # (25) the designed control signal
    v_cmd: float       # v limited to +-v_limit: what is sent to the valve
    alpha_bar: float   # (26)
    u: float           # measured applied input of the last period
    delta_u: float     # (14) u - v of the last period
    z1: float          # (15)
    z2: float          # (15)
    r1: float          # (14)
    r2: float          # (14)
    alpha1: float      # (19)
    alpha1_dot: float  # d/dt of (19), analytic
    d1_hat: float      # (28)
    d2_hat: float      # (28)
    D_hat: float       # (28)
    e: float           # y - y_r, the tracking error
    margin: float      # to the recoverable region's edge: 1 inside the plane or on the strip's
    #                    centre line, 0 on its edge, < 0 outside (clipped at -1000, also for an
    #                    empty region); 0 when not known (two unstable modes, a bad estimate)


SIGNAL_NAMES: tuple[str, ...] = Signals._fields
#: builds a Signals from a tuple without the Python-level __new__ of a NamedTuple (hot path)
_new_signals = tuple.__new__


def psi_sgn(xi: float, delta0: float) -> float:
    """Smooth approximation of sign(xi), (27)."""
    if xi >= delta0:
        return 1.0
    if xi <= -delta0:
        return -1.0
    s = delta0 * delta0 - xi * xi
    return xi / (s * s + abs(xi))


#: the D_hat term of (26), by its index in :attr:`StepGains.d_term`
D_TERMS = ('sign', 'tanh', 'psi_sgn')


class StepGains(NamedTuple):
    """The parameters of (14)-(28) as plain floats, resolved once per configuration (the time
    constants of (28) turned into rates, b0 and v_form into one gain): what :func:`evaluate` and
    :func:`derivatives` take, so the node's step and the simulator's continuous mode run one
    source of the law."""

    c1: float
    c2: float
    ck1: float
    ck2: float
    b0: float
    eta_d1: float
    eta_d2: float
    eta_D: float
    l_d1: float
    l_d2: float
    l_D: float
    d10: float
    d20: float
    D0: float
    projection_bound: float
    d_term: int              # index in D_TERMS
    boundary_layer: float
    delta0: float
    epsilon: float
    delta_c: float
    delta_x1: float
    delta_x2: float
    v_gain: float            # (25): 1 / b0 (inverse_b0) or 1 (literal)
    v_limit: float
    auxiliary: bool          # (14) on
    coulomb: float = 0.0     # Compensation: f_c (0 = off)
    coulomb_velocity: float = 0.05
    clipped: bool = False    # v_limit finite: v_cmd is v within it (inf: v_cmd is v)
    delta_fixed: bool = True  # delta_x1 = delta_x2 = 0: (11) is delta_c

    @classmethod
    def of(cls, cfg: ControllerConfig, b0: float) -> 'StepGains':
        """The gains of ``cfg`` with the known input gain ``b0`` (resolved)."""
        g, a, rb = cfg.gains, cfg.adaptation.effective(cfg.gains.c2), cfg.robust
        return cls(g.c1, g.c2, g.ck1, g.ck2, b0, a.eta_d1, a.eta_d2, a.eta_D, a.l_d1, a.l_d2,
                   a.l_D, a.d10, a.d20, a.D0, a.projection_bound, D_TERMS.index(rb.d_term),
                   rb.boundary_layer, rb.delta0, rb.epsilon, rb.delta_c, rb.delta_x1,
                   rb.delta_x2, 1.0 / b0 if cfg.v_form == 'inverse_b0' else 1.0, cfg.v_limit,
                   cfg.auxiliary == 'enabled', cfg.compensation.coulomb,
                   cfg.compensation.coulomb_velocity, cfg.v_limit != _INF,
                   rb.delta_x1 == 0.0 and rb.delta_x2 == 0.0)


def limit(v: float, v_limit: float) -> float:
    """v_cmd: v within the hardware bound +-v_limit (not in the paper; inf = off). The one
    home of that clip: the law, the valve lead, :func:`command` and the baselines call it."""
    return v if -v_limit <= v <= v_limit else math.copysign(v_limit, v)


def box(d1_hat: float, d2_hat: float, D_hat: float,
        bound: float) -> tuple[float, float, float]:
    """The projection of the estimates (28) onto their box: D_hat >= 0, and each within
    +-bound (adaptation.projection_bound; inf = off). The step and :func:`project` call it."""
    if D_hat < 0.0:
        D_hat = 0.0
    if bound == _INF:
        return d1_hat, d2_hat, D_hat
    return (min(max(d1_hat, -bound), bound), min(max(d2_hat, -bound), bound),
            min(D_hat, bound))


def law_evaluate(k: StepGains, x1: float, x2: float, y_r: float, y_r_dot: float,
                 y_r_ddot: float, r1: float, r2: float, d1_hat: float, d2_hat: float,
                 D_hat: float, hysteresis: float = 0.0
                 ) -> tuple[float, float, float, float, float, float, float, float]:
    """The law (15), (19), (26), (25) at one instant, for the gains ``k``, in kernel form
    (:mod:`pam_control.core.kernel`): (v, v_cmd, alpha_bar, z1, z2, alpha1, alpha1_dot,
    delta); v of (25), v_cmd within v_limit (:func:`limit`); ``hysteresis``: the compensated
    sum taken from (26)."""
    (c1, c2, ck1, ck2, _, _, _, _, _, _, _, _, _, _, _, d_term, boundary_layer, delta0,
     epsilon, delta_c, delta_x1, delta_x2, v_gain, v_limit, _, coulomb, coulomb_velocity,
     clipped, delta_fixed) = k
    z1 = x1 - y_r - r1                                   # (15)
    alpha1 = -c1 * z1 - ck1 * r1                         # (19)
    z2 = x2 - alpha1 - y_r_dot - r2                      # (15)
    r1_dot = r2 - ck1 * r1                               # (14)
    alpha1_dot = -c1 * (x2 - y_r_dot - r1_dot) - ck1 * r1_dot     # d/dt (19), with (16)
    if d_term == 0:
        sgn = 1.0 if z2 > 0.0 else (-1.0 if z2 < 0.0 else 0.0)
    elif d_term == 1:
        sgn = tanh(z2 / boundary_layer)
    else:
        sgn = psi_sgn(z2 / boundary_layer, delta0)
    delta = (delta_c if delta_fixed
             else delta_c + delta_x1 * abs(x1) + delta_x2 * abs(x2))     # (11)
    alpha_bar = (-z1 - c2 * z2 - d1_hat * x1 - d2_hat * x2 + y_r_ddot - sgn * D_hat
                 - ck2 * r2 + alpha1_dot
                 - delta * psi_sgn(z2 * delta / epsilon, delta0))         # (26), (27)
    if coulomb:                                 # Compensation, not in the paper
        alpha_bar += coulomb * tanh((alpha1 + y_r_dot + r2) / coulomb_velocity)
    if hysteresis:                              # Compensation, not in the paper
        alpha_bar -= hysteresis
    v = alpha_bar * v_gain                      # (25), v_form
    return (v, limit(v, v_limit) if clipped else v, alpha_bar, z1, z2, alpha1, alpha1_dot,
            delta)


def law_derivatives(k: StepGains, x1: float, x2: float, z2: float, r1: float, r2: float,
                    d1_hat: float, d2_hat: float, D_hat: float,
                    delta_u: float) -> tuple[float, float, float, float, float]:
    """The rates (14) and (28) for the gains ``k``, in kernel form: (r1_dot, r2_dot,
    d1_hat_dot, d2_hat_dot, D_hat_dot)."""
    (_, _, ck1, ck2, b0, eta_d1, eta_d2, eta_D, l_d1, l_d2, l_D, d10, d20, D0, _, _, _, _, _,
     _, _, _, _, _, auxiliary, _, _, _, _) = k
    if auxiliary:
        r1_dot = r2 - ck1 * r1                                     # (14)
        r2_dot = -ck2 * r2 + b0 * delta_u                          # (14)
    else:
        r1_dot = r2_dot = 0.0
    return (r1_dot, r2_dot,
            eta_d1 * (z2 * x1 - l_d1 * (d1_hat - d10)),            # (28)
            eta_d2 * (z2 * x2 - l_d2 * (d2_hat - d20)),            # (28)
            eta_D * (abs(z2) - l_D * (D_hat - D0)))                # (28)


def make_law(k: StepGains) -> tuple[Callable[..., tuple[float, ...]],
                                     Callable[..., tuple[float, float, float, float, float]]]:
    """:func:`law_evaluate` and :func:`law_derivatives` with the gains ``k`` bound
    (:func:`~pam_control.core.kernel.bind`: the hot path reads them as constants).

    Returns:
        ``evaluate(x1, x2, y_r, y_r_dot, y_r_ddot, r1, r2, d1_hat, d2_hat, D_hat,
        hysteresis=0)`` and ``derivatives(x1, x2, z2, r1, r2, d1_hat, d2_hat, D_hat, delta_u)``.
    """
    return bind(law_evaluate, k), bind(law_derivatives, k)


class Law(NamedTuple):
    """Output of :func:`law`."""

    alpha_bar: float
    z1: float
    z2: float
    alpha1: float
    alpha1_dot: float


def law(cfg: ControllerConfig, b0: float, x1: float, x2: float, y_r: float, y_r_dot: float,
        y_r_ddot: float, r1: float, r2: float, d1_hat: float, d2_hat: float,
        D_hat: float) -> Law:
    """:func:`make_law`'s evaluate for a configuration: (15), (19), alpha1_dot and (26) at
    one instant.

    Returns:
        alpha_bar (26), z1, z2 (15), alpha1 (19) and alpha1_dot.
    """
    evaluate, _ = make_law(StepGains.of(cfg, b0))
    return Law(*evaluate(x1, x2, y_r, y_r_dot, y_r_ddot, r1, r2, d1_hat, d2_hat, D_hat)[2:7])


def rates(cfg: ControllerConfig, b0: float, x1: float, x2: float, z2: float, r1: float,
          r2: float, d1_hat: float, d2_hat: float, D_hat: float,
          delta_u: float) -> tuple[float, float, float, float, float]:
    """:func:`make_law`'s derivatives for a configuration: the right-hand sides of (14) and (28).

    Returns:
        (r1_dot, r2_dot, d1_hat_dot, d2_hat_dot, D_hat_dot).
    """
    _, derivatives = make_law(StepGains.of(cfg, b0))
    return derivatives(x1, x2, z2, r1, r2, d1_hat, d2_hat, D_hat, delta_u)


def command(cfg: ControllerConfig, b0: float, alpha_bar: float) -> tuple[float, float]:
    """(25): v from alpha_bar per ``v_form``, and v_cmd, v limited to +-v_limit (what
    :func:`make_law`'s evaluate returns with the law).

    Delta_u = u - v uses v, not v_cmd: the hardware limit is one more saturation in front of
    the valve, and (14) accounts for both.
    """
    v = alpha_bar * (1.0 / b0 if cfg.v_form == 'inverse_b0' else 1.0)
    return v, limit(v, cfg.v_limit)


def project(cfg: ControllerConfig, d1_hat: float, d2_hat: float,
            D_hat: float) -> tuple[float, float, float]:
    """Projection of the estimates onto the box of ``cfg`` (:func:`box`)."""
    return box(d1_hat, d2_hat, D_hat, cfg.adaptation.projection_bound)


def margin_of(cfg: ControllerConfig, b0: float, x1: float, x2: float, d1_hat: float,
              d2_hat: float, D_hat: float, u_M: float | None = None) -> float:
    """The margin of :class:`Signals` at one instant (the continuous mode's; the discrete
    controller computes it in its step, with the u_M it has observed)."""
    sc = cfg.saturation
    u_M = sc.u_M if u_M is None else u_M
    if u_M == _INF:
        return 1.0
    rb = cfg.robust
    delta = rb.delta_c + rb.delta_x1 * abs(x1) + rb.delta_x2 * abs(x2)
    return region_of(sc.region_params(), b0, u_M, d1_hat, d2_hat, D_hat + delta, x1, x2)[2]


def region_of(s: tuple[bool, float, float, bool, float], b0: float, u_M: float,
              d1_hat: float, d2_hat: float, eta_estimate: float, x1: float,
              x2: float) -> tuple[tuple[str, float, float, float, float], float, float]:
    """The region (:func:`~pam_control.core.control.recoverable.region_tuple`'s fields) per
    the saturation's ``s`` (:meth:`Saturation.region_params`), the disturbance bound used,
    and the margin of (x1, x2) in it (:func:`~pam_control.core.control.recoverable.margin`,
    finite for a topic: clipped at -1000, an empty region too; 0 where it is not known). In
    kernel form."""
    estimates, d1, d2, from_estimate, eta_max = s
    a1, a2 = (d1_hat, d2_hat) if estimates else (d1, d2)
    eta = eta_estimate if from_estimate else eta_max
    r = region_tuple(a1, a2, b0, u_M, eta)
    m = region_margin(r, x1, x2)
    return r, eta, (m if m > -1000.0 else (0.0 if m != m else -1000.0))


def _non_finite(x1: float, x2: float, y_r: float, y_r_dot: float, y_r_ddot: float,
                u: float | None, r1: float, r2: float, d1_hat: float, d2_hat: float,
                D_hat: float) -> str:
    """What was not finite in a step (the error path only)."""
    if not all(map(math.isfinite, (x1, x2, y_r, y_r_dot, y_r_ddot))):
        return (f'non-finite input: x1={x1}, x2={x2}, y_r={y_r}, y_r_dot={y_r_dot}, '
                f'y_r_ddot={y_r_ddot}')
    if u is not None and not math.isfinite(u):
        return f'non-finite applied input u={u}'
    return (f'controller state overflowed: r1={r1}, r2={r2}, '
            f'estimates=({d1_hat}, {d2_hat}, {D_hat})')


def lead_inverse(ld: tuple[float, float, float], st: Any, u_used: float, dt: float) -> float:
    """delta_u with the valve lead on (Compensation.valve_tau), in kernel form (ld = (tau,
    tau_f, N); st = [the lead's low-pass, the inverse's state, the lead's last output]): what
    the valve took from the lead's output, seen through the lead's inverse (tau_f s + 1) / (tau
    s + 1) = 1/N + (1 - 1/N) / (tau s + 1); zero when nothing clips."""
    tau, tau_f, n = ld
    pu = st[2]
    st[1] += dt / (tau + dt) * (u_used - pu - st[1])
    return (u_used - pu) / n + (1.0 - 1.0 / n) * st[1]


def lead_output(ld: tuple[float, float, float], st: Any, v: float, dt: float, first: bool,
                v_limit: float) -> float:
    """v_cmd with the valve lead on, in kernel form (:func:`lead_inverse`'s ld and st): (tau s
    + 1) / (tau_f s + 1) = N - (N - 1) / (tau_f s + 1) of v, backward Euler, within v_limit;
    it starts (and restarts after a gap: ``first``) at u = v."""
    tau, tau_f, n = ld
    if first:
        st[0] = v
        st[1] = 0.0
    else:
        st[0] += dt / (tau_f + dt) * (v - st[0])
    u_lead = n * v - (n - 1.0) * st[0]
    st[2] = u_lead
    return limit(u_lead, v_limit)


def stop_operators(r: Any, h: Any, s: Any, dx: float) -> float:
    """The fitted hysteresis sum_j h_j s_j that (26) less it compensates (Compensation, not in
    the paper), in kernel form: each stop operator s_j (threshold r_j) follows x1's change dx
    since the last step."""
    total = 0.0
    for j in range(len(r)):
        e = s[j] + dx
        e = r[j] if e > r[j] else (-r[j] if e < -r[j] else e)
        s[j] = e
        total += h[j] * e
    return total


class AdaptiveBacksteppingController:
    """Discrete-time implementation of (14), (15), (19), (25)-(28).

    :meth:`step` runs the derivatives of :func:`make_law` (forward Euler over the last period)
    and then its evaluate, with the parameters resolved once (:class:`StepGains`).

    Args:
        cfg: controller parameters.
        b0: the known input gain, resolved (see
            :func:`pam_control.core.config.scenario.resolve_b0`).
    """

    __slots__ = ('cfg', 'b0', 'r1', 'r2', 'd1_hat', 'd2_hat', 'D_hat', '_prev', 'gains',
                 '_evaluate', '_derivatives', '_pbound',
                 'u_M_known', '_region', 'filter_active', '_v_sent', '_guarded', '_region_of',
                 '_lead', '_ls', '_stops', '_sr', '_sh', '_s', '_sx1')

    def __init__(self, cfg: ControllerConfig, b0: float) -> None:
        if not (b0 > 0.0 and math.isfinite(b0)):
            raise ValueError(f'b0 must be finite and > 0, got {b0!r}')
        self.cfg = cfg
        self.b0 = b0
        #: the parameters of the law as plain floats
        self.gains = StepGains.of(cfg, b0)
        self._evaluate, self._derivatives = make_law(self.gains)
        self._pbound = self.gains.projection_bound
        #: the saturation group's region, margin and remedy run only with a known u_M
        self._guarded = cfg.saturation.u_M != _INF
        self._region_of = bind(region_of, cfg.saturation.region_params())
        cp = cfg.compensation
        #: the valve lead (Compensation.valve_tau): (tau, tau / valve_lead, valve_lead)
        self._lead = ((cp.valve_tau, cp.valve_tau / cp.valve_lead, cp.valve_lead)
                      if cp.valve_tau > 0.0 and cp.valve_lead > 1.0 else None)
        #: the hysteresis cancelled (Compensation.hysteresis): (r_j, h_j), () = off
        self._stops = cp.hysteresis
        self._sr = tuple(r for r, _ in self._stops)       # their thresholds and weights
        self._sh = tuple(h for _, h in self._stops)
        self.reset()

    def reset(self) -> None:
        """Back to the initial state: r1 = r2 = 0, initial estimates, no previous sample."""
        i = self.cfg.initial
        self.r1 = 0.0
        self.r2 = 0.0
        self.d1_hat, self.d2_hat, self.D_hat = i.d1_hat, i.d2_hat, i.D_hat
        self._prev: tuple[float, float, float, float] | None = None   # x1, x2, z2, v
        self._v_sent: float | None = None
        self._ls = [0.0, 0.0, 0.0]                 # the valve lead's states (off: unused)
        self._s = [0.0] * len(self._stops)         # the stop operators, from 0 at the start
        self._sx1: float | None = None             # the x1 they last saw
        self.u_M_known = self.cfg.saturation.u_M
        self._region = region_tuple(0.0, 0.0, self.b0, _INF, 0.0)
        self.filter_active = False

    @property
    def region(self) -> Region:
        """The recoverable region of the last step (the plane before a known u_M's first)."""
        return tuple.__new__(Region, self._region)   # no Python-level __new__ (the remedy: a step)

    def resume(self) -> None:
        """After a gap in the input: the next step neither integrates (14) and (28) over the gap
        nor uses a delta_u from before it; r1, r2 and the estimates stay as they are."""
        self._prev = None
        self._v_sent = None

    def reconfigured(self, cfg: ControllerConfig, b0: float) -> 'AdaptiveBacksteppingController':
        """A controller with new parameters that goes on from this one's state: r1, r2, the
        estimates, the last sample (no bump, no gap), and the u_M the valve has shown when the
        known u_M is unchanged."""
        new = AdaptiveBacksteppingController(cfg, b0)
        new.r1, new.r2 = self.r1, self.r2
        new.d1_hat, new.d2_hat, new.D_hat = self.d1_hat, self.d2_hat, self.D_hat
        new._prev, new._v_sent = self._prev, self._v_sent
        if self._lead is not None:
            new._ls = list(self._ls)
        elif self._prev is not None:
            # a lead switched on goes on from the v last sent, as after a gap: no bump
            new._ls[0] = new._ls[2] = self._prev[3]
        if new._stops == self._stops:
            new._s, new._sx1 = list(self._s), self._sx1
        if cfg.saturation.u_M == self.cfg.saturation.u_M:
            new.u_M_known = self.u_M_known
        return new

    def set_estimates(self, d1_hat: float, d2_hat: float, D_hat: float) -> None:
        """Start from these estimates (a warm start), projected onto their box."""
        self.d1_hat, self.d2_hat, self.D_hat = project(self.cfg, d1_hat, d2_hat, D_hat)

    @property
    def last_v(self) -> float | None:
        """The designed v of the last step (None before the first)."""
        return None if self._prev is None else self._prev[3]

    def step(self, x1: float, x2: float, y_r: float, y_r_dot: float, y_r_ddot: float,
             u: float | None, dt: float) -> Signals:
        """One control period.

        Args:
            x1, x2: sampled state.
            y_r, y_r_dot, y_r_ddot: reference at the sampling instant.
            u: input measured to be applied over the last period (None: no measurement, take
                u = v, so delta_u = 0; ignored on the first step).
            dt: time since the previous step [s], > 0 (ignored on the first step).

        Returns:
            All signals of this step; ``v_cmd`` is the command to send.

        Raises:
            NumericalError: a non-finite input, or a state that overflowed.
            ValueError: dt <= 0 after the first step.
        """
        r1, r2 = self.r1, self.r2
        d1_hat, d2_hat, D_hat = self.d1_hat, self.d2_hat, self.D_hat
        prev = self._prev
        lead = self._lead
        if prev is None:
            u_used = 0.0 if u is None else u
            delta_u = 0.0
        else:
            if not dt > 0.0:
                raise ValueError(f'dt must be > 0, got {dt!r}')
            px1, px2, pz2, pv = prev
            if lead is None:
                u_used = pv if u is None else u
                delta_u = u_used - pv
            else:
                u_used, delta_u = self._through_lead_inverse(u, dt)
            # forward Euler of (14) and (28) over the last period, then the projection
            r1_dot, r2_dot, d1_dot, d2_dot, D_dot = self._derivatives(
                px1, px2, pz2, r1, r2, d1_hat, d2_hat, D_hat, delta_u)
            r1 += dt * r1_dot
            r2 += dt * r2_dot
            d1_hat += dt * d1_dot
            d2_hat += dt * d2_dot
            D_hat += dt * D_dot
            pbound = self._pbound
            if D_hat < 0.0 or pbound != _INF:      # box() can change them: not a no-op call
                d1_hat, d2_hat, D_hat = box(d1_hat, d2_hat, D_hat, pbound)
        v, v_cmd, alpha_bar, z1, z2, alpha1, alpha1_dot, delta = self._evaluate(
            x1, x2, y_r, y_r_dot, y_r_ddot, r1, r2, d1_hat, d2_hat, D_hat,
            self._hysteresis(x1) if self._stops else 0.0)
        # every input enters v (26) with a nonzero weight, and u enters the sum: one test
        # catches a NaN or inf anywhere, before any state is kept
        st = r1 + r2 + d1_hat + d2_hat + D_hat + v + u_used
        if st - st != 0.0:
            raise NumericalError(_non_finite(x1, x2, y_r, y_r_dot, y_r_ddot, u, r1, r2,
                                             d1_hat, d2_hat, D_hat))
        self.r1, self.r2 = r1, r2
        self.d1_hat, self.d2_hat, self.D_hat = d1_hat, d2_hat, D_hat
        self._prev = (x1, x2, z2, v)
        if lead is not None:
            v_cmd = self._lead_output(v, dt, prev is None)
        if self._guarded:
            margin, v_cmd = self._guard(x1, x2, u, delta + D_hat, v_cmd)
        else:
            margin = 1.0
        self._v_sent = v_cmd
        return _new_signals(Signals, (v, v_cmd, alpha_bar, u_used, delta_u, z1, z2, r1, r2,
                                      alpha1, alpha1_dot, d1_hat, d2_hat, D_hat, x1 - y_r,
                                      margin))

    def _through_lead_inverse(self, u: float | None, dt: float) -> tuple[float, float]:
        """(u used, delta_u) with the valve lead on (:func:`lead_inverse`; no measurement: the
        lead's last output)."""
        u_used = self._ls[2] if u is None else u
        return u_used, lead_inverse(self._lead, self._ls, u_used, dt)

    def _lead_output(self, v: float, dt: float, first: bool) -> float:
        """v_cmd with the valve lead on (:func:`lead_output`)."""
        return lead_output(self._lead, self._ls, v, dt, first, self.gains.v_limit)

    def _hysteresis(self, x1: float) -> float:
        """The fitted hysteresis that (26) less it compensates (:func:`stop_operators`): the
        stop operators follow x1's change since the last step (across a gap too: the muscle's
        hysteresis does not forget)."""
        dx = 0.0 if self._sx1 is None or x1 - x1 != 0.0 else x1 - self._sx1
        self._sx1 = x1
        return stop_operators(self._sr, self._sh, self._s, dx)

    def _guard(self, x1: float, x2: float, u: float | None, eta_estimate: float,
               v_cmd: float) -> tuple[float, float]:
        """The saturation group: the known u_M, the region, the margin and the remedy.

        The remedy replaces only the command sent (v_cmd); v, and so delta_u = u - v of the
        next step, stays the law's, so the auxiliary system (14) sees what the filter took away
        as it sees what the valve took away.
        """
        sc = self.cfg.saturation
        if sc.u_M_observed and u is not None and self._v_sent is not None \
                and abs(u) < abs(self._v_sent) - 1e-9 * max(1.0, abs(u)) and abs(u) > 0.0:
            self.u_M_known = abs(u)           # the valve saturated at |u|
        self._region, eta, margin = self._region_of(self.b0, self.u_M_known, self.d1_hat,
                                                    self.d2_hat, eta_estimate, x1, x2)
        self.filter_active = False
        if sc.remedy == 'filter':
            r = self.region
            lim = safe_limit(r, x1, x2, self.b0, eta, sc.keep_margin, sc.gamma)
            sg = 1.0 if r.w1 * x1 + r.w2 * x2 >= 0.0 else -1.0
            if sg * v_cmd > lim:
                u_M = min(self.u_M_known, self.cfg.v_limit)
                v_cmd = min(max(sg * lim, -u_M), u_M)
                self.filter_active = True
        return margin, v_cmd
