"""Signals: the commands and nodes leave the process as they found it, and a burst of SIGINTs
during a node's shutdown (a terminal's Ctrl-C plus the one ros2 launch forwards) is one stop."""

import os
import signal
import subprocess
import sys
import time

import pytest

import dds
from pam_control.cli import sim
from pam_control.nodes.common import lifecycle


def test_a_cli_main_called_in_process_leaves_sigint_and_the_hook_as_they_were(capsys):
    before, hook = signal.getsignal(signal.SIGINT), sys.unraisablehook
    assert sim.main(['--list']) == 0
    assert signal.getsignal(signal.SIGINT) is before
    assert sys.unraisablehook is hook


def test_a_cli_main_that_was_interrupted_leaves_sigint_as_it_was():
    code = """
import signal, sys
from pam_control.cli import interruptible

@interruptible('t')
def main():
    raise KeyboardInterrupt

assert main() == 130
assert signal.getsignal(signal.SIGINT) is signal.default_int_handler, signal.getsignal(2)
try:
    signal.raise_signal(signal.SIGINT)
except KeyboardInterrupt:
    print('ctrl-c works')
"""
    r = subprocess.run([sys.executable, '-c', code], capture_output=True, text=True, timeout=60)
    assert r.returncode == 0 and 'ctrl-c works' in r.stdout, r


def test_stop_handlers_restore_the_previous_ones(monkeypatch):
    monkeypatch.setattr(lifecycle, 'SIGINT_GRACE', 0.2)
    before_int, before_term = signal.getsignal(signal.SIGINT), signal.getsignal(signal.SIGTERM)
    stop = lifecycle.install_stop_handlers()
    try:
        signal.raise_signal(signal.SIGINT)
        signal.raise_signal(signal.SIGINT)       # a second one is the same stop
        assert stop.is_set()
    finally:
        stop.restore()
    assert signal.getsignal(signal.SIGTERM) is before_term
    signal.raise_signal(signal.SIGINT)           # within the grace: still part of the stop
    time.sleep(0.25)
    with pytest.raises(KeyboardInterrupt):
        signal.raise_signal(signal.SIGINT)       # after it: the old handler, put back
    assert signal.getsignal(signal.SIGINT) is before_int


def test_stop_handlers_after_a_normal_end_restore_sigint_at_once():
    before = signal.getsignal(signal.SIGINT)
    stop = lifecycle.install_stop_handlers()
    stop.set()                                   # a node ended by itself (the duration)
    stop.restore()
    assert signal.getsignal(signal.SIGINT) is before


@pytest.mark.dds
def test_a_burst_of_sigints_during_shutdown_does_not_kill_the_node(tmp_path):
    # before the fix, 4 of 4 such runs ended with -2 (a SIGINT after Python had reset its
    # handlers, while DDS tore down) or -6 (the handler interrupted by itself inside rclpy)
    codes = []
    for i in range(3):
        p = subprocess.Popen([sys.executable, '-m', 'pam_control.nodes.plant_sim'],
                             env=dds.env(), stdout=subprocess.DEVNULL, stderr=subprocess.PIPE,
                             text=True, start_new_session=True)
        try:
            end = time.monotonic() + 60.0
            line = ''
            while 'plant_sim: linear' not in line and time.monotonic() < end:
                line = p.stderr.readline()
                assert line or p.poll() is None, 'plant_sim exited before it started'
            time.sleep(0.2 * i)
            end = time.monotonic() + 60.0
            while p.poll() is None and time.monotonic() < end:
                try:
                    os.kill(p.pid, signal.SIGINT)
                except ProcessLookupError:
                    break
                time.sleep(0.002)
            p.wait(timeout=30)
            codes.append((p.returncode, p.stderr.read()[-2000:]))
        finally:
            dds.stop(p)
    assert all(c == 0 for c, _ in codes), codes


@pytest.mark.dds
def test_a_teardown_that_hangs_ends_with_the_stacks_in_the_log():
    # seen once in a clean-clone suite: a recorder closed its bag on SIGINT, then its process
    # did not exit in 60 s. A node whose close never returns stands in for that hang here
    code = """
import sys, threading
from rclpy.node import Node
from pam_control.nodes.common import lifecycle
lifecycle.TEARDOWN_LIMIT = 1.0

class Stuck(Node):
    def __init__(self):
        super().__init__('stuck')
        self.create_timer(0.2, lambda: self.stop_event.set())

    def close(self):
        threading.Event().wait()          # never

sys.exit(lifecycle.spin(Stuck, [], lambda: ''))
"""
    import dds
    r = subprocess.run([sys.executable, '-c', code], capture_output=True, text=True,
                       timeout=60, env=dds.env())
    assert r.returncode == 1 and 'Timeout (0:00:01)!' in r.stderr, r
    assert 'in close' in r.stderr, r.stderr
