"""The four cases of Section V and the physical joint, each with its bound stated here.

Bounds are what this implementation measures (docs/paper.md, Section V table) with a margin; a
run the paper calls stable but that diverges is asserted to diverge, cleanly.
"""

import numpy as np
import pytest
from numpy.testing import assert_allclose

from pam_control.core.config.scenario import load_scenario
from pam_control.core.sim.simulator import simulate

# scenario: rms_error bound over t >= 10 s [rad], max_abs_error bound [rad]
BOUNDED = {
    'case1_sin': (0.03, 0.06),
    'case2_sin': (0.06, 0.1),
    'case2_exp': (1e-3, 1e-3),
    'physical_sin': (0.03, 0.05),
    'physical_step': (0.1, 0.12),
    # the paper's law with the shipped gains on the rig's effects (docs/rig.md): measured
    # 0.0399 / 0.0658 and 0.0111 / 0.0173
    'rig_sin': (0.06, 0.1),
    'rig_step': (0.02, 0.03),
}


@pytest.mark.parametrize('name', sorted(BOUNDED))
def test_bounded_scenarios_track_within_their_bound(name):
    m = simulate(load_scenario(name)).metrics
    rms_bound, max_bound = BOUNDED[name]
    assert m['bounded'], m['reason']
    assert m['rms_error'] < rms_bound
    assert m['max_abs_error'] < max_bound


def test_case1_exp_diverges_and_stops_cleanly():
    # Case 1 is open-loop unstable (d2 = 0.65 > 0) and |u| <= 0.75: with c_k1 = c_k2 = 5 the
    # first overshoot reaches |x2| ~ 2.5 rad/s, where 0.65 |x2| > b0 u_M = 1.5, and no input
    # can brake any more. r1, r2 absorb the error, so z1, z2 stay small while x1 runs away.
    res = simulate(load_scenario('case1_exp'))
    m = res.metrics
    assert not m['bounded']
    assert 5.0 < m['t_unbounded'] < 10.0
    assert 'x1' in m['reason']
    assert all(np.isfinite(a).all() for a in res.data.values())
    assert abs(res['z1'][-1]) < 0.1 < abs(res['r1'][-1])


@pytest.mark.slow
def test_sampled_mode_converges_to_continuous_mode():
    a = simulate(load_scenario('case2_sin', ['sim.control_rate=10000.0']))
    b = simulate(load_scenario('case2_sin', ['sim.mode=continuous', 'sim.continuous_step=1e-4']))
    assert_allclose(a['x1'][::10], b['x1'][::10], atol=2e-3)


def test_substeps_do_not_change_a_smooth_run_much():
    a = simulate(load_scenario('physical_sin', ['sim.duration=5.0']))
    b = simulate(load_scenario('physical_sin', ['sim.duration=5.0', 'sim.substeps=4']))
    # 1e-5 rad: RK4's own error is far smaller, but the nearly discontinuous delta psi_sgn term
    # of (26) turns tiny differences into a different sample-to-sample switching pattern.
    assert_allclose(a['x1'], b['x1'], atol=1e-5)


def test_eq9_b0_is_a_16x_wrong_gain_and_it_shows():
    good = simulate(load_scenario('physical_sin')).metrics
    bad = simulate(load_scenario('physical_sin', ['controller.b0=eq9'])).metrics
    assert bad['parameters']['controller']['b0_resolved'] < good['parameters']['controller'][
        'b0_resolved'] / 16
    assert (not bad['bounded']) or bad['saturation_fraction'] > good['saturation_fraction']
