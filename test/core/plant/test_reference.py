"""References: analytic derivatives against central finite differences (Assumption 1)."""

import numpy as np
import pytest
from numpy.testing import assert_allclose

from pam_control.core.params import build
from pam_control.core.plant.reference import ReferenceConfig, make_reference

KINDS = [
    {'kind': 'sin', 'amplitude': 0.7, 'omega': 2.0, 'phase': 0.3, 'offset': 0.1},
    {'kind': 'exp', 'amplitude': 0.5, 'rate': 1.5},
    {'kind': 'step', 'initial': -0.2, 'final': 0.8, 't0': 1.0, 'rise_time': 2.0},
    {'kind': 'chirp', 'amplitude': 0.5, 'f0': 0.1, 'f1': 1.0, 'sweep_time': 5.0},
    {'kind': 'sum_of_sines', 'amplitudes': [0.5, 0.2], 'omegas': [1.0, 3.0],
     'phases': [0.0, 1.0]},
    {'kind': 'constant', 'value': 0.4},
]


@pytest.mark.parametrize('spec', KINDS, ids=[k['kind'] for k in KINDS])
def test_derivatives_match_finite_differences(spec):
    f = make_reference(build(ReferenceConfig, spec))
    h = 1e-5
    for t in np.linspace(0.05, 9.7, 157):
        y, yd, ydd = f(t)
        ym, ydm, _ = f(t - h)
        yp, ydp, _ = f(t + h)
        assert_allclose(yd, (yp - ym) / (2 * h), atol=1e-6)
        assert_allclose(ydd, (ydp - ydm) / (2 * h), atol=1e-5)


def test_paper_references():
    f = make_reference(build(ReferenceConfig, {'kind': 'sin'}))
    assert_allclose(f(1.0), (np.sin(1.0), np.cos(1.0), -np.sin(1.0)))
    g = make_reference(build(ReferenceConfig, {'kind': 'exp'}))
    assert_allclose(g(2.0), (0.5 * np.exp(-2), -0.5 * np.exp(-2), 0.5 * np.exp(-2)))


def test_step_is_continuous_to_second_order_at_its_ends():
    f = make_reference(build(ReferenceConfig, KINDS[2]))
    for te in (1.0, 3.0):
        assert_allclose(f(te - 1e-9), f(te + 1e-9), atol=1e-6)
    assert f(0.0)[0] == -0.2 and f(10.0)[0] == 0.8
