"""How far to trust a fit (core.bringup.spread): refits on the halves and without each effect
move an unbiased fit little and a biased one much, and the bands pam-tune draws from follow the
halves."""

import pytest
from test_identify import VALVE_ONLY, excite

from pam_control.core.bringup.identify import FitOptions, fit
from pam_control.core.bringup.spread import BAND_FACTOR, BAND_MAX, BAND_MIN, WIDE, bands, spread

pytestmark = pytest.mark.slow


def test_the_valve_alone_fits_the_same_on_each_half_and_the_bands_stay_at_their_floor():
    # rig_sin's valve alone (exact sensor, no friction or hysteresis), 40 s: the model is the
    # plant's, and each half gives the same fit (measured: b0 0.6 %, tau 1.5 %, delay 2.8 %)
    t, x1, x2, u, v = excite(*VALVE_ONLY, duration=40.0)
    o = FitOptions(valve=True, highpass=1.0, velocity='from_x1')
    s = spread(t, x1, x2, u, v, o, fit(t, x1, x2, u, v, o))
    assert [k for k, _ in s.refits] == ['first half', 'second half']    # no effect to drop
    assert max(s.move.values()) < 0.05 and not s.wide(), s
    assert bands(s) == {'band': BAND_MIN, 'rig_band': BAND_MIN}


def test_the_whole_rig_moves_with_the_model_and_the_halves_set_the_bands():
    # the whole rig with the valve, friction and hysteresis fitted: without the friction term
    # the friction reads as lag (tau 65 ms for 39, measured: 66 %, 13 standard errors); the
    # halves move tau 24 % and the delay 40 % (the bands: 0.17 and 0.59)
    t, x1, x2, u, v = excite(duration=40.0)
    o = FitOptions(valve=True, highpass=1.0, friction=True, hysteresis=True,
                   velocity='from_x1')
    p = fit(t, x1, x2, u, v, o)
    s = spread(t, x1, x2, u, v, o, p)
    labels = [k for k, _ in s.refits]
    assert labels == ['first half', 'second half', 'without friction', 'without hysteresis']
    without = dict(s.refits)['without friction']
    assert isinstance(without, dict) and without['tau'] > 1.3 * p.tau, without
    assert 'tau' in s.wide() and s.move['tau'] > 2 * WIDE
    assert all(s.data_move[k] <= s.move[k] for k in s.move)
    b = bands(s)
    want = min(max(BAND_FACTOR * max(s.data_move[k] for k in ('tau', 'valve_delay', 'fc')),
                   BAND_MIN), BAND_MAX)
    assert b['rig_band'] == pytest.approx(want, abs=1e-3) and b['rig_band'] > b['band']
