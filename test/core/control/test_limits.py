"""The joint's limits: where they come from (the end stops, or given), the reference limiter
that clamps a sample beyond them, and the warning before a run whose reference leaves them."""

import math

import pytest

from pam_control.core.config.scenario import limit_warning, load_scenario
from pam_control.core.config.settings import ControllerNodeSettings
from pam_control.core.control.limits import ReferenceLimiter, joint_limits, reference_excursion
from pam_control.core.errors import ConfigError
from pam_control.core.params import build
from pam_control.core.sim.simulator import simulate


def test_limits_with_lower_not_below_upper_are_rejected():
    with pytest.raises(ConfigError, match='position_limits: lower 1.0 must be below upper'):
        build(ControllerNodeSettings, {'position_limits': [1.0, -1.0]}, 'node')
    with pytest.raises(ConfigError, match='position_limits'):
        build(ControllerNodeSettings, {'position_limits': [0.0, 0.0]}, 'node')
    with pytest.raises(ConfigError, match='limits.position'):
        load_scenario('physical_sin', ['limits.position=[0.5, 0.1]'])


def test_the_physical_scenarios_take_their_limits_from_the_end_stops():
    sc = load_scenario('physical_step')
    theta_max = 1.25             # min(eps_max - eps0, eps0) / (r / l0) = 0.125 / 0.1
    assert joint_limits(sc) == ((-0.9 * theta_max, 0.9 * theta_max), math.inf)
    assert sc.excitation.position_limit == pytest.approx(0.9 * theta_max)
    assert joint_limits(load_scenario('case1_sin')) == ((-math.inf, math.inf), math.inf)
    assert load_scenario('case1_sin').excitation.position_limit == 1.0
    # given explicitly, they win, and so does an explicit excitation limit
    sc = load_scenario('physical_step', ['limits.position=[-0.4, 0.3]',
                                         'excitation.position_limit=0.2'])
    assert joint_limits(sc)[0] == (-0.4, 0.3) and sc.excitation.position_limit == 0.2
    assert load_scenario('physical_step', ['limits.position=[-0.4, 0.3]']
                         ).excitation.position_limit == 0.3


def test_a_reference_beyond_the_limits_is_warned_before_the_run_and_clamped_offline():
    assert limit_warning(load_scenario('physical_step')) is None
    sc = load_scenario('physical_step', ['limits.position=[-0.42, 0.42]',
                                         'sim.duration=6.0'])
    w = limit_warning(sc)
    assert w is not None and 'position limits [-0.42, 0.42]' in w and 'spans [0, 0.8]' in w
    res = simulate(sc)
    # the controller tracked the clamped reference: its error is against 0.42, not 0.8
    assert abs(res['e'][-1]) < 0.05 and res['x1'][-1] < 0.5
    assert limit_warning(load_scenario('case1_sin')) is None


def test_the_limiter_counts_only_the_current_sample_of_a_window():
    lim = ReferenceLimiter((-1.0, 1.0), 5.0)
    assert lim.apply(2.0, 1.0, 1.0, count=False) == (1.0, 0.0, 0.0)
    assert lim.clamped == 0 and lim.excursions == 0
    assert lim.apply(-2.0, 1.0, 1.0) == (-1.0, 0.0, 0.0) and lim.excursions == 1
    assert lim.apply(0.0, -7.0, 1.0) == (0.0, -5.0, 0.0) and lim.excursions == 1
    assert lim.apply(0.0, 0.0, 1.0) == (0.0, 0.0, 1.0) and lim.inside
    assert reference_excursion(load_scenario('case1_sin').reference, 10.0,
                               (-0.5, 0.5), math.inf).startswith('y_r leaves')


@pytest.mark.parametrize('name, position, velocity', [
    ('case1_sin', (-0.5, 0.5), math.inf), ('physical_step', (-0.42, 0.42), math.inf),
    ('case2_sin', (-2.0, 2.0), 0.3), ('case1_sin', (-2.0, 2.0), math.inf)])
def test_the_compiled_scan_of_the_reference_says_what_the_pure_one_says(name, position,
                                                                        velocity):
    pytest.importorskip('numba', reason='the compiled path needs pam_control[fast] (numba)')
    from pam_control.core.sim.compiled import excursion_scan
    cfg = load_scenario(name).reference
    pure = reference_excursion(cfg, 20.0, position, velocity)
    assert reference_excursion(cfg, 20.0, position, velocity, scan=excursion_scan()) == pure
    assert (pure is None) == (position == (-2.0, 2.0) and velocity == math.inf)
