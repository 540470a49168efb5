"""Shared fixtures of the test suite."""

import pytest

from pam_control.core.scenario import load_scenario


@pytest.fixture
def case1():
    """The paper's Case 1 scenario (y_r = sin t)."""
    return load_scenario('case1_sin')
