"""RK4 against closed forms."""

import math

import pytest
from numpy.testing import assert_allclose

from pam_control.core.plant.integrators import rk4_step, rk4_step2


def _decay(h):
    x, t = 1.0, 0.0
    for _ in range(int(round(1.0 / h))):
        x, _ = rk4_step2(lambda t, a, b, u: (-a, 0.0), t, x, 0.0, 0.0, h)
        t += h
    return x


@pytest.mark.parametrize('h', [0.1, 0.01])
def test_rk4_on_exponential_decay(h):
    # local error O(h^5), global O(h^4): e^-1 to within h^4 / 100
    assert abs(_decay(h) - math.exp(-1.0)) < h ** 4 / 100


def test_rk4_is_fourth_order():
    ratio = abs(_decay(0.1) - math.exp(-1)) / abs(_decay(0.05) - math.exp(-1))
    assert 14.0 < ratio < 18.0   # 2^4 = 16


def test_rk4_tuple_matches_rk4_2_on_harmonic_oscillator():
    f2 = lambda t, x, v, u: (v, -x + u)  # noqa: E731
    fn = lambda t, y: (y[1], -y[0] + 0.3)  # noqa: E731
    a = rk4_step2(f2, 0.0, 1.0, 0.0, 0.3, 0.01)
    b = rk4_step(fn, 0.0, (1.0, 0.0), 0.01)
    assert_allclose(a, b, rtol=0, atol=1e-15)
    y = (1.0, 0.0)
    for k in range(628):
        y = rk4_step(lambda t, y: (y[1], -y[0]), k * 0.01, y, 0.01)
    assert_allclose(y, (math.cos(6.28), -math.sin(6.28)), atol=1e-9)
