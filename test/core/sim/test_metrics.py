"""The metrics of one run: errors after the transient, settling, saturation, chattering, and
the limit-cycle test of the error's spectrum."""

import numpy as np
import pytest

from pam_control.core.sim.metrics import OSC_F_MIN, OSC_RMS, compute_metrics, oscillation


def test_errors_settling_saturation_and_variation_by_hand():
    t = np.arange(0.0, 20.001, 0.01)
    e = np.where(t < 3.0, 0.5, 0.01)
    v = np.where(t < 1.0, 6.0, 1.0)
    u = np.minimum(v, 5.0)
    m = compute_metrics(t, e, u, v, t_start=10.0, settle_band=0.02)
    assert m['rms_error'] == pytest.approx(0.01) and m['max_abs_error'] == pytest.approx(0.01)
    assert m['settling_time'] == pytest.approx(3.0)
    assert m['saturation_fraction'] == pytest.approx(100 / t.size)
    assert m['total_variation_u'] == pytest.approx(4.0)
    assert m['bounded'] and m['samples'] == t.size and m['t_end'] == pytest.approx(20.0)
    assert m['limit_cycle'] is False


def test_a_run_that_ends_early_or_outside_the_band_says_so():
    t = np.arange(0.0, 5.0, 0.01)
    m = compute_metrics(t, np.full(t.size, 0.5), t * 0, t * 0, t_start=10.0, settle_band=0.02,
                        bounded=False, t_unbounded=4.99, reason='x1 beyond the bound')
    assert m['rms_error'] is None and m['settling_time'] is None
    assert not m['bounded'] and m['t_unbounded'] == 4.99 and m['reason']
    assert m['limit_cycle'] is None                     # no sample after t_start


def test_an_oscillation_of_the_loop_is_a_limit_cycle_and_tracking_error_is_not():
    t = np.arange(0.0, 20.0, 1e-3)
    slow = 0.01 * np.sin(2 * np.pi * 0.16 * t)           # the reference's own frequency
    cycle = slow + 0.02 * np.sin(2 * np.pi * 7.1 * t)    # a loop past its lag bound
    noise = slow + 0.02 * np.random.default_rng(1).standard_normal(t.size)   # broadband
    o = oscillation(t, cycle, 10.0)
    assert o['limit_cycle'] and o['oscillation_hz'] == pytest.approx(7.1, abs=0.1)
    assert o['oscillation_rms'] == pytest.approx(0.02 / np.sqrt(2), rel=0.02)
    assert o['oscillation_concentration'] > 0.95        # the threshold is 0.8
    assert oscillation(t, slow, 10.0)['limit_cycle'] is False    # nothing above OSC_F_MIN
    n = oscillation(t, noise, 10.0)
    # measured: 0.0198 rad, 15 % of the power in the peak's band (10 % of its frequency)
    assert n['oscillation_rms'] > 5 * OSC_RMS and n['oscillation_concentration'] < 0.4
    assert not n['limit_cycle'] and OSC_F_MIN == 2.0
