"""Helpers of the DDS tests: isolated environment, node and collector processes, cleanup.

Every test gets its own ROS_DOMAIN_ID (101-220, starting from the pid, away from the
launcher's 1-100) and discovery on localhost only, so tests and parallel runs never cross-talk.
Every process a test starts is stopped in ``finally`` (SIGINT, then SIGKILL).
"""

from __future__ import annotations

import json
import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import yaml

from pam_control.cli.run import child_env, stop_all

HERE = Path(__file__).resolve().parent
_domain = [101 + os.getpid() % 120]


def new_domain() -> int:
    """Move to the next ROS_DOMAIN_ID (101-220): each test talks on a domain of its own, so a
    process an earlier test left behind cannot reach it."""
    _domain[0] = 101 + (_domain[0] - 101 + 1) % 120
    return _domain[0]


def env() -> dict[str, str]:
    """The isolated environment of the current test."""
    e = child_env(_domain[0])
    e['ROS_AUTOMATIC_DISCOVERY_RANGE'] = 'LOCALHOST'
    return e


def start_node(name: str, params: dict, tmp: Path, remaps: list[str] | None = None
               ) -> subprocess.Popen:
    """Start a node with the params file made from ``params`` ({node: {name: value}})."""
    f = tmp / f'{name}.params.yaml'
    f.write_text(yaml.safe_dump({k: {'ros__parameters': v} for k, v in params.items()}))
    cmd = [sys.executable, '-m', f'pam_control.nodes.{name}', '--ros-args', '--params-file',
           str(f)]
    for r in remaps or []:
        cmd += ['-r', r]
    log = (tmp / f'{name}.log').open('wb')
    return subprocess.Popen(cmd, stdout=log, stderr=subprocess.STDOUT, env=env(),
                            start_new_session=True)


class Collector:
    """The collector process (test/collector.py) as a context manager."""

    def __init__(self, tmp: Path, quiet_exit: float = 0.0,
                 topics: list[str] | None = None) -> None:
        self.out = tmp / 'collected.json'
        cmd = [sys.executable, str(HERE / 'collector.py'), str(self.out)]
        if topics:
            cmd += ['--topics', *topics]
        if quiet_exit:
            cmd += ['--quiet-exit', str(quiet_exit)]
        self.proc = subprocess.Popen(cmd, stdout=subprocess.PIPE, stderr=subprocess.STDOUT,
                                     env=env(), start_new_session=True)
        line = self.proc.stdout.readline().decode()
        assert 'collector ready' in line, line

    def stop(self, timeout: float = 30.0) -> dict:
        """Stop it (if it has not exited) and return what it collected."""
        if self.proc.poll() is None:
            os.killpg(self.proc.pid, signal.SIGINT)
        try:
            self.proc.wait(timeout=timeout)
        except subprocess.TimeoutExpired:
            os.killpg(self.proc.pid, signal.SIGKILL)
            self.proc.wait()
        return json.loads(self.out.read_text())


def stop(*procs: subprocess.Popen) -> None:
    """Stop processes started by a test (SIGINT, then SIGTERM, then SIGKILL)."""
    stop_all({str(i): p for i, p in enumerate(procs)}, grace=10.0)


def wait_for(pred, timeout: float, period: float = 0.1) -> bool:
    """Poll ``pred`` until it is true or ``timeout`` seconds pass."""
    end = time.monotonic() + timeout
    while time.monotonic() < end:
        if pred():
            return True
        time.sleep(period)
    return bool(pred())
