"""The excitation node logs what its loop object asks, each at its own severity: rclpy ties a
call site to the severity of its first call, and a warn after an error from one line raised
"Logger severity cannot be changed between calls" (seen in the installed package: the node
died on its second bad joint state). The node built in a process of its own, its callback fed
directly (rclpy initialised, nothing to talk to)."""

from __future__ import annotations

import subprocess
import sys

import dds
import pytest

pytestmark = pytest.mark.dds

FEED = """
import rclpy
from sensor_msgs.msg import JointState
rclpy.init(args=['--ros-args', '-p', 'excitation.duration:=0.004',
                 '-p', 'excitation.ramp_time:=0.001'])
from pam_control.nodes.excitation import ExcitationNode
node = ExcitationNode()

def js(ns, name='pam_joint'):
    m = JointState(name=[name], position=[0.0], velocity=[0.0])
    m.header.stamp.sec, m.header.stamp.nanosec = divmod(ns, 1_000_000_000)
    return m

node._on_joint_state(js(1_000_000, 'other'))     # a warn (no joint), then an error (stopped)
node.loop.activate()                              # an info: the experiment again
node._on_joint_state(js(5_000_000))
for k in range(6, 12):                            # ends: an info
    node._on_joint_state(js(k * 1_000_000))
print('fed')
import os
os._exit(0)
"""


def test_the_excitation_logs_warn_error_and_info_from_its_callback_without_dying():
    out = subprocess.run([sys.executable, '-c', FEED], capture_output=True, text=True,
                         env=dds.env(), timeout=120)
    assert out.returncode == 0 and 'fed' in out.stdout, out.stderr[-3000:]
    err = out.stderr
    assert "without position and velocity of 'pam_joint'" in err
    assert 'experiment stopped' in err and 'starts from its beginning' in err
    assert 'experiment complete' in err
