"""Shared fixtures of the test suite."""

import os
import signal
import sys

import pytest

sys.path.insert(0, os.path.join(os.path.dirname(__file__), 'helpers'))

# A suite started with SIGINT ignored (nohup, or `cmd &` in a script without job control: seen,
# 2026-12-17, six failures of a clean-clone run) would pass that to every node it starts, and
# the nodes' Ctrl-C and SIGINT shutdown, which the suite tests, would never run. Python's own
# handler instead: the children get SIGINT's default back at exec.
if signal.getsignal(signal.SIGINT) == signal.SIG_IGN:
    signal.signal(signal.SIGINT, signal.default_int_handler)

from pam_control.core.config.scenario import load_scenario


@pytest.fixture
def case1():
    """The paper's Case 1 scenario (y_r = sin t)."""
    return load_scenario('case1_sin')


@pytest.fixture(autouse=True)
def _dds_domain(request):
    """A DDS test (and a module-scoped fixture's first use) gets a ROS_DOMAIN_ID of its own."""
    if request.node.get_closest_marker('dds') is not None:
        import dds
        dds.new_domain()
    yield

