"""bind: a kernel function's pure-path copy, its parameters constants, from its own source."""

import math
import traceback

import numpy as np
import pytest

from pam_control.core.control.controller import (StepGains, law_derivatives, law_evaluate,
                                                 make_law)
from pam_control.core.config.scenario import load_scenario
from pam_control.core.kernel import bind, rebind
from pam_control.core.plant.model import (disturbance_table, linear_deriv, make_plant,
                                          physical_deriv)


def k_plain(p, x1, x2):
    """a kernel"""
    c1, c2 = p
    return -c1 * x1 - c2 * x2


def k_sum(p, w, x1):
    a, = p
    return a * x1 + term(w, x1)


def term(w, x1):
    return w[0] * x1


def k_no_unpack(p, x1):
    return p[0] * x1


def k_uses_dropped(p, w, x1):
    a, = p
    return a * x1 + w[0]


def k_fails(p, x1):
    a, = p
    return a / x1


def test_bind_makes_the_parameters_constants_and_keeps_the_docstring():
    f = bind(k_plain, (2.0, 3.0))
    assert f(1.0, 1.0) == k_plain((2.0, 3.0), 1.0, 1.0) == -5.0
    assert f.__doc__ == 'a kernel' and f.kernel is k_plain
    assert 'c1' in f.__code__.co_names            # a global of the copy, not an argument


def test_inline_replaces_a_call_or_drops_the_last_term_of_a_sum():
    assert bind(k_sum, (2.0,), drop=('w',), inline={'term': None})(3.0) == 6.0
    f = bind(k_sum, (2.0,), drop=('w',), inline={'term': '(b * x1)'}, namespace={'b': 5.0})
    assert f(3.0) == 21.0


def test_bind_refuses_what_is_not_of_the_form():
    with pytest.raises(TypeError, match='must unpack p'):
        bind(k_no_unpack, (1.0,))
    with pytest.raises(TypeError, match='unpacks 2 parameters, 3 given'):
        bind(k_plain, (1.0, 2.0, 3.0))
    with pytest.raises(TypeError, match="still uses \\['w'\\]"):
        bind(k_uses_dropped, (1.0,), drop=('w',))
    with pytest.raises(TypeError, match='calls none of'):
        bind(k_plain, (1.0, 2.0), inline={'term': None})


def k_factor(p, x1):
    a, m = p
    return m * (a * x1) if x1 > 0.0 else x1 * m


def test_a_unit_parameter_drops_out_and_a_rebound_one_is_read_from_the_next_call():
    f = bind(k_factor, (2.0, 1.0), unit=('m',))
    assert 'm' not in f.__code__.co_names and f(3.0) == 6.0 and f(-2.0) == -2.0
    assert f.parameters == ('a',)
    with pytest.raises(TypeError, match='unit parameter m is 2.0, not 1.0'):
        bind(k_factor, (2.0, 2.0), unit=('m',))
    g = bind(k_factor, (2.0, 1.0))
    assert g(3.0) == 6.0
    rebind(g, m=0.5)
    assert g(3.0) == 3.0 and g(-2.0) == -1.0 and f(3.0) == 6.0    # the other copy unchanged
    with pytest.raises(TypeError, match="\\['b'\\] are not parameters"):
        rebind(g, b=1.0)
    with pytest.raises(TypeError, match='are not parameters'):
        rebind(f, m=2.0)                   # gone from the copy


def test_a_bound_copy_fails_on_its_own_source_line():
    f = bind(k_fails, (1.0,))
    with pytest.raises(ZeroDivisionError) as exc:
        f(0.0)
    last = traceback.extract_tb(exc.tb)[-1]
    assert last.filename == __file__ and last.line == 'return a / x1'


@pytest.mark.parametrize('overrides', [[], ['robust.d_term=tanh', 'v_limit=0.5'],
                                       ['robust.d_term=psi_sgn', 'robust.delta_x1=0.1',
                                        'compensation.coulomb=0.2', 'auxiliary=disabled']])
def test_the_bound_law_is_the_kernel_law_to_the_bit(overrides):
    cfg = load_scenario('case1_sin', [f'controller.{o}' for o in overrides]).controller
    k = StepGains.of(cfg, 2.0)
    evaluate, derivatives = make_law(k)
    rng = np.random.default_rng(1)
    for args in rng.normal(size=(200, 11)).tolist():
        args[10] = abs(args[10])
        assert evaluate(*args) == law_evaluate(k, *args)
        a = args[:9] + [args[9]]
        assert derivatives(*a[:9]) == law_derivatives(k, *a[:9])


@pytest.mark.parametrize('name', ['case1_sin', 'case2_sin', 'physical_sin', 'dmsp10_step'])
def test_the_plants_bound_derivative_is_the_kernels_with_its_table(name):
    sc = load_scenario(name)
    plant = make_plant(sc.plant)
    kern = linear_deriv if sc.plant.model == 'linear' else physical_deriv
    w = disturbance_table(sc.plant.disturbance)
    rng = np.random.default_rng(2)
    for t, x1, x2, u in rng.normal(size=(200, 4)).tolist():
        got = plant.deriv(t, x1, x2, u)
        want = kern(plant.kernel_params(), w, t, x1, x2, u)
        assert got == want
    assert math.isfinite(plant.deriv(0.0, 0.0, 0.0, 0.0)[1])


def test_the_hysteresis_rebinds_the_factors_of_the_plants_derivative():
    sc = load_scenario('physical_sin', ['plant.physical.hysteresis=0.07'])
    plant = make_plant(sc.plant)
    w = disturbance_table(sc.plant.disturbance)
    for k in range(50):
        plant.hysteresis_step(0.002 * k, 0.002 * (k + 1))
        assert plant.kernel_params()[-2:] == plant._factors != (1.0, 1.0)
        for x1, u in ((0.01 * k, 0.5), (-0.2, -1.0)):
            assert plant.deriv(0.1, x1, 0.3, u) == physical_deriv(plant.kernel_params(), w, 0.1,
                                                                  x1, 0.3, u)
