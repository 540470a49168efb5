"""The recoverable region of (48) against brute force: bang-bang from a grid of initial states."""

import math

import numpy as np
import pytest

from pam_control.core.recoverable import margin, region


def bang_bang(d1, d2, b0, u_M, eta_max, r, x1, x2, T=15.0, h=1e-3):
    """The strongest recovery there is for the unstable mode, u = -u_M sign(w x), against the
    worst disturbance, eta = +eta_max sign(w x); returns |w x| over time."""
    out = []
    for _ in range(int(T / h)):
        xi = r.w1 * x1 + r.w2 * x2
        s = 1.0 if xi >= 0.0 else -1.0
        u, eta = -u_M * s, eta_max * s
        x1, x2 = x1 + h * x2, x2 + h * (d1 * x1 + d2 * x2 + b0 * u + eta)
        out.append(abs(r.w1 * x1 + r.w2 * x2))
        if out[-1] > 100 * r.bound:
            break
    return np.array(out)


@pytest.mark.parametrize('d1,d2,b0,u_M,eta_max', [
    (0.1, 0.65, 2.0, 0.75, 0.0),       # Case 1
    (0.1, 0.65, 2.0, 0.75, 0.3),       # Case 1, |eta| <= D + delta = 0.3
    (0.88, 0.3, 3.0, 0.75, 0.2),       # Case 2
    (2.0, -1.0, 1.0, 1.0, 0.0),        # one unstable mode with damping
])
def test_strip_against_bang_bang(d1, d2, b0, u_M, eta_max):
    r = region(d1, d2, b0, u_M, eta_max)
    assert r.kind == 'strip'
    lam = r.lambda_u
    np.testing.assert_allclose(lam * lam - d2 * lam - d1, 0.0, atol=1e-12)
    # w is a left eigenvector: w A = lambda w
    np.testing.assert_allclose([r.w2 * d1, r.w1 + r.w2 * d2], [lam * r.w1, lam * r.w2],
                               atol=1e-12)
    inside = outside = 0
    for x1 in np.linspace(-4.0, 4.0, 9):
        for x2 in np.linspace(-4.0, 4.0, 9):
            m = margin(r, x1, x2)
            if abs(m) < 0.05:           # too close to the boundary for a finite simulation
                continue
            xi = bang_bang(d1, d2, b0, u_M, eta_max, r, x1, x2)
            if m > 0:
                inside += 1
                assert xi[-1] < 0.05 * r.bound + 1e-3, (x1, x2, m, xi[-1])
            else:
                outside += 1
                assert xi[-1] > 10 * r.bound, (x1, x2, m, xi[-1])
    assert inside >= 5 and outside >= 5


def test_the_other_cases():
    assert region(-311.0, -7.0, 84.9, 5.0).kind == 'plane'          # the physical joint
    assert margin(region(-311.0, -7.0, 84.9, 5.0), 100.0, 100.0) == 1.0
    assert region(-1.0, 0.0, 1.0, 1.0).kind == 'plane'              # a centre
    assert region(-1.0, 0.5, 1.0, 1.0).kind == 'unsupported'        # an unstable focus
    assert math.isnan(margin(region(-1.0, 0.5, 1.0, 1.0), 0.0, 0.0))
    assert region(-0.1, 1.0, 1.0, 1.0).kind == 'unsupported'        # two unstable real modes
    r = region(0.1, 0.65, 2.0, 0.75, eta_max=2.0)                    # disturbance beats u_M
    assert r.kind == 'empty' and margin(r, 0.0, 0.0) == -math.inf
    # case1_exp starts inside the strip, x(0) = (2.5, 0); it diverges because the paper's law
    # overshoots out of it (x2 about -2.5 rad/s near x1 = 0.5 at t = 1.5 s; README, Section V)
    case1 = region(0.1, 0.65, 2.0, 0.75)
    assert margin(case1, 2.5, 0.0) > 0.8 and margin(case1, 0.5, -2.5) < 0.0
    with pytest.raises(ValueError):
        region(0.1, 0.65, 0.0, 0.75)
    with pytest.raises(ValueError):
        region(0.1, math.nan, 2.0, 0.75)
