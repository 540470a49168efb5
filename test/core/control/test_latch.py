"""The end-stop latch: the pinned rule, the detector that latches after its timeout, and the
offline longest pinned stretch, which applies the same rule."""

import math

import numpy as np
import pytest

from pam_control.core.control.latch import LatchDetector, longest_pinned, pinned

INF = math.inf


@pytest.mark.parametrize('x2, e, v_cmd, u, v_limit, want, why', [
    (0.0, -0.3, 2.0, 1.0, INF, True, 'still, short of the reference, the valve clips'),
    (0.0, -0.3, 5.0, 5.0, 5.0, True, 'the command at the hardware bound'),
    (0.0, -0.3, 10.0, math.nan, 10.0, True, 'at the hardware bound, u not measured'),
    (0.1, -0.3, 2.0, 1.0, INF, False, 'moving'),
    (0.0, -0.01, 2.0, 1.0, INF, False, 'at the reference'),
    (0.0, 0.3, 2.0, 1.0, INF, False, 'pushing away from the reference'),
    (0.0, -0.3, 2.0, 2.0, INF, False, 'applied as asked'),
    (0.0, -0.3, 2.0, math.nan, INF, False, 'u not measured, no bound'),
    (0.0, -0.3, 2.0, 2.0 - 1e-9, INF, False, 'a last-bit difference is not a clip'),
    (math.nan, -0.3, 2.0, 1.0, INF, False, 'a NaN velocity is not still'),
])
def test_the_pinned_rule(x2, e, v_cmd, u, v_limit, want, why):
    assert bool(pinned(x2, e, v_cmd, u, v_limit, 0.05, 0.02)) is want, why
    # the same rule on arrays, as the offline metric applies it
    a = pinned(*(np.array([q, q]) for q in (x2, e, v_cmd, u)), v_limit, 0.05, 0.02)
    assert a.tolist() == [want, want], why


def test_the_detector_latches_after_its_timeout_once_and_clears_on_one_free_step():
    d = LatchDetector(timeout=1.0)
    args = (0.0, -0.3, 2.0, 1.0, INF)
    engaged = [d.update(k * 0.1, *args) for k in range(15)]
    assert engaged.index(True) == 10 and sum(engaged) == 1 and d.latched and d.events == 1
    assert not d.update(1.5, 0.5, -0.3, 2.0, 1.0, INF)       # it moves: cleared
    assert not d.update(1.6, 0.0, -0.3, 2.0, None, INF)      # u not measured: not pinned
    assert not d.latched and d.since is None
    assert not LatchDetector(timeout=0.0).update(100.0, *args)   # 0 = off


def test_the_offline_stretch_is_what_the_detector_sees_on_the_same_steps():
    rng = np.random.default_rng(4)
    n = 3000
    t = np.arange(n) * 1e-3
    # stretches of a pinned joint between free ones
    x2 = np.where((t > 0.5) & (t < 1.4) | (t > 2.0) & (t < 2.3), 0.0, 0.3)
    e = np.full(n, -0.3)
    v = np.full(n, 2.0) + 0.1 * rng.standard_normal(n)
    u = np.minimum(v, 1.5)
    best = longest_pinned(t, x2, e, v, u, INF)
    d = LatchDetector(timeout=1e-9)
    longest = 0.0
    for k in range(n):
        d.update(t[k], x2[k], e[k], v[k], u[k], INF)
        if d.since is not None:
            longest = max(longest, t[k] - d.since)
    assert best == pytest.approx(longest, abs=1e-12) and best == pytest.approx(0.898, abs=2e-3)
    assert longest_pinned(t[:1], x2[:1], e[:1], v[:1], u[:1], INF) == 0.0
