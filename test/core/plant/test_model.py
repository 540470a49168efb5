"""Plant models: (9) against a hand computation, the theta^2 gain, physical limits, (12), eta."""

import math

import pytest
from numpy.testing import assert_allclose

from pam_control.core.plant.model import (LinearPlant, LinearPlantConfig, PhysicalPlant,
                                          derived_coefficients, make_disturbance, sat)
from pam_control.core.params import build
from pam_control.core.plant.model import DisturbanceConfig
from pam_control.core.config.scenario import load_scenario


@pytest.fixture
def phys():
    return load_scenario('physical_sin').plant.physical


def test_derived_coefficients_by_hand(phys):
    # By hand from (9): G0 = C1 eps0^2 + C2 eps0 + C3 = 35676/64 - 17558/8 + 2816
    G0 = 35676.0 * 0.125 ** 2 - 17558.0 * 0.125 + 2816.0          # 1178.6875 N/MPa
    b0_eq3 = 2 * 0.06 * 0.03 * G0 / 0.05                            # 84.8655
    b0_eq9 = 2 * 0.06 * 0.06 * 0.03 * G0 / 0.05                     # 5.09193
    d1 = 2 * 0.06 * 5.0 * 0.03 ** 2 * (2 * 35676.0 * 0.125 - 17558.0) / (0.3 * 0.05)
    c3, c9 = derived_coefficients(phys, 'eq3'), derived_coefficients(phys, 'eq9')
    assert_allclose([c3.d1, c3.d2, c3.b0], [d1, -0.35 / 0.05, b0_eq3], rtol=1e-12)
    assert_allclose(c9.b0, b0_eq9, rtol=1e-12)
    assert_allclose(c3.b0 / c9.b0, 1 / 0.06)          # the k0 that (5)/(9) add
    assert_allclose([c3.d1, c3.b0], [-311.004, 84.8655], rtol=1e-6)


def test_physical_model_linearises_to_eq3_coefficients(phys):
    p = PhysicalPlant(phys, 5.0)
    c = derived_coefficients(phys, 'eq3')
    h = 1e-6
    d1 = (p.deriv(0, h, 0, 0)[1] - p.deriv(0, -h, 0, 0)[1]) / (2 * h)
    d2 = (p.deriv(0, 0, h, 0)[1] - p.deriv(0, 0, -h, 0)[1]) / (2 * h)
    b0 = (p.deriv(0, 0, 0, h)[1] - p.deriv(0, 0, 0, -h)[1]) / (2 * h)
    assert_allclose([d1, d2, b0], [c.d1, c.d2, c.b0], rtol=1e-6)


@pytest.mark.parametrize('theta', [-0.6, -0.3, 0.2, 0.5])
def test_input_gain_keeps_the_theta_squared_term(phys, theta):
    # (5): the input term is 2 ku r (G0 + C1 (r theta / l0)^2) u / J, i.e. b0 + b2 theta^2,
    # which (6) drops. Checked where both muscles are inflated (no slack, no clamp).
    p = PhysicalPlant(phys, 5.0)
    c = derived_coefficients(phys)
    h = 1e-4
    gain = (p.deriv(0, theta, 0, h)[1] - p.deriv(0, theta, 0, -h)[1]) / (2 * h)
    assert_allclose(gain, c.b0 + c.b2 * theta ** 2, rtol=1e-6)
    assert gain > c.b0


def test_pressures_stay_physical_and_muscles_only_pull(phys):
    p = PhysicalPlant(phys, 5.0)
    for u in (-50.0, -5.0, 0.0, 5.0, 50.0):
        F1, F2 = p.forces(0.0, u)
        assert F1 >= 0.0 and F2 >= 0.0
    # beyond the supply, more voltage adds nothing
    assert p.forces(0.0, 5.0) == p.forces(0.0, 50.0)


def test_end_stops_bound_the_contraction(phys):
    p = PhysicalPlant(phys, 5.0)
    assert_allclose(p.theta_max, 1.25)
    assert p.constrain(2.0, 3.0) == (1.25, 0.0)
    assert p.constrain(-2.0, -3.0) == (-1.25, 0.0)
    assert p.constrain(1.25, -1.0) == (1.25, -1.0)      # leaving the stop is free
    e1 = phys.eps0 + p.a * p.theta_max
    assert 0.0 <= e1 <= phys.eps_max


def test_linear_model_48():
    p = LinearPlant(LinearPlantConfig(d1=0.1, d2=0.65, b0=2.0), 0.75)
    assert p.deriv(0.0, 2.0, -1.0, 0.5) == (-1.0, 0.1 * 2.0 - 0.65 + 1.0)


@pytest.mark.parametrize('v,u', [(-2.0, -0.75), (-0.75, -0.75), (0.3, 0.3), (0.75, 0.75),
                                 (9.0, 0.75)])
def test_saturation_12(v, u):
    assert sat(v, 0.75) == u


def test_disturbances():
    def mk(*specs):
        return make_disturbance(tuple(build(DisturbanceConfig, s) for s in specs))
    assert mk() is None
    w1 = mk({'kind': 'paper_case1', 'amplitude': 0.2})
    assert_allclose(w1(1.0, 0.3, 0.4), 0.2 * math.sin(0.7) * math.cos(1.0))
    w2 = mk({'kind': 'paper_case2', 'amplitude': 0.1})
    assert_allclose(w2(5.0, 9.0, 0.4), 0.1 * math.sin(0.4))
    ws = mk({'kind': 'constant', 'amplitude': 0.5}, {'kind': 'sine', 'amplitude': 1.0,
                                                     'omega': 2.0, 'phase': 0.1})
    assert_allclose(ws(0.3, 0, 0), 0.5 + math.sin(0.7))
    n1 = mk({'kind': 'noise', 'amplitude': 0.1, 'seed': 7, 'hold': 0.01})
    n2 = mk({'kind': 'noise', 'amplitude': 0.1, 'seed': 7, 'hold': 0.01})
    seq1 = [n1(k * 0.004, 0, 0) for k in range(5000)]
    seq2 = [n2(k * 0.004, 0, 0) for k in range(5000)]
    assert seq1 == seq2                                   # same seed, same sequence
    assert n1(0.011, 0, 0) == n1(0.019, 0, 0)             # held over the hold interval
    assert 0.08 < float(__import__('numpy').std(seq1[::3])) < 0.12


def test_the_plants_compile_the_disturbance_into_their_derivative_with_the_same_floats(phys):
    # each term's formula is written once (model._TERMS) and compiled into eta and into the
    # plants' deriv: the integrator's stages make no call for it, and the floats are those of
    # x2_dot = (48) + eta(t, x1, x2) and T = (4) + vartheta, in that order
    terms = tuple(build(DisturbanceConfig, s) for s in (
        {'kind': 'paper_case1', 'amplitude': 0.2}, {'kind': 'sine', 'amplitude': 0.3,
                                                    'omega': 2.0, 'phase': 0.1},
        {'kind': 'noise', 'amplitude': 0.05, 'seed': 3, 'hold': 0.01}))
    eta = make_disturbance(terms)
    plain = LinearPlant(LinearPlantConfig(d1=1.0, d2=-0.5, b0=2.0), 0.75)
    fused = LinearPlant(LinearPlantConfig(d1=1.0, d2=-0.5, b0=2.0), 0.75, eta)
    called = LinearPlant(LinearPlantConfig(d1=1.0, d2=-0.5, b0=2.0), 0.75,
                         lambda t, x1, x2: eta(t, x1, x2))      # not made here: called
    pp = PhysicalPlant(phys, 5.0)
    pf = PhysicalPlant(phys, 5.0, eta)
    for t, x1, x2, u in ((0.0, 0.1, -0.2, 0.3), (1.234, -0.4, 0.7, -1.1), (7.5, 0.0, 0.0, 0.0)):
        w = eta(t, x1, x2)
        x2d = plain.deriv(t, x1, x2, u)[1] + w
        assert fused.deriv(t, x1, x2, u) == called.deriv(t, x1, x2, u) == (x2, x2d)
        T = pp.deriv(t, x1, x2, u)[1] * phys.J
        assert pf.deriv(t, x1, x2, u)[1] == pytest.approx((T + w) / phys.J, rel=1e-14)
