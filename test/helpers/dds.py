"""Helpers of the DDS tests: isolated environment, node and collector processes, cleanup.

Every test gets its own ROS_DOMAIN_ID (from ``TEST_DOMAINS``: 61-101 and 215-232, the ids safe on
Linux that pam-run never picks by itself, starting from the pid) and discovery on localhost only,
so tests and parallel runs never cross-talk: a run holds a lock file on each domain it talks on
(its last three), and another run on the machine skips a locked one. Every process a test
starts is stopped in ``finally`` (SIGINT, then SIGKILL). When a test fails, :func:`explain` puts
the children's own words (traceback, log tail) into the assertion message.
"""

from __future__ import annotations

import fcntl
import json
import os
import tempfile
import signal
import subprocess
import sys
import time
from pathlib import Path

import yaml

from pam_control.cli.run import TEST_DOMAINS, child_env, stop_all

HERE = Path(__file__).resolve().parent
_domain = [os.getpid() % len(TEST_DOMAINS)]


_held: list[int] = []          # lock files of the domains this run talks on, oldest first


def new_domain() -> int:
    """Move to the next ROS_DOMAIN_ID of TEST_DOMAINS that no other run on this machine holds:
    each test talks on a domain of its own, so a process an earlier test left behind, or a test
    of a suite run beside this one (seen: two suites at once on one machine), cannot reach it.
    The last three are held (a test may talk on two domains at once)."""
    n = len(TEST_DOMAINS)
    for step in range(1, n + 1):
        i = (_domain[0] + step) % n
        path = os.path.join(tempfile.gettempdir(),
                            f'pam_control-test-domain-{TEST_DOMAINS[i]}.lock')
        fd = os.open(path, os.O_CREAT | os.O_RDWR, 0o666)
        try:
            fcntl.flock(fd, fcntl.LOCK_EX | fcntl.LOCK_NB)
        except OSError:               # another run's (or one this run still holds)
            os.close(fd)
            continue
        _domain[0] = i
        _held.append(fd)
        while len(_held) > 3:
            os.close(_held.pop(0))
        return TEST_DOMAINS[i]
    _domain[0] = (_domain[0] + 1) % n       # every one taken: share, as before the locks
    return TEST_DOMAINS[_domain[0]]


def domain() -> int:
    """The current test's ROS_DOMAIN_ID."""
    return TEST_DOMAINS[_domain[0]]


def tail(text: str, lines: int = 40) -> str:
    """The last ``lines`` lines of a child's output."""
    return '\n'.join(text.splitlines()[-lines:])


def explain(*sources: object, lines: int = 40) -> str:
    """A failure message with what the children said: for each source (a log file or folder of
    logs, a CompletedProcess, a string) its last ``lines`` lines, named."""
    out = []
    for src in sources:
        if isinstance(src, subprocess.CompletedProcess):
            out.append(f'--- exit {src.returncode}: {" ".join(map(str, src.args))[:200]}')
            for name in ('stdout', 'stderr'):
                text = getattr(src, name)
                if text:
                    text = text.decode(errors='replace') if isinstance(text, bytes) else text
                    out.append(f'--- {name}:\n{tail(text, lines)}')
        elif isinstance(src, Path):
            files = sorted(src.rglob('*.log')) if src.is_dir() else [src]
            for f in files:
                if f.exists():
                    out.append(f'--- {f.name}:\n{tail(f.read_text(errors="replace"), lines)}')
        else:
            out.append(str(src))
    return '\n'.join(out)


def env() -> dict[str, str]:
    """The isolated environment of the current test."""
    e = child_env(domain())
    e['ROS_AUTOMATIC_DISCOVERY_RANGE'] = 'LOCALHOST'
    return e


def start_node(name: str, params: dict, tmp: Path, remaps: list[str] | None = None,
               extra_env: dict[str, str] | None = None) -> subprocess.Popen:
    """Start a node with the params file made from ``params`` ({node: {name: value}}), in the
    test's environment plus ``extra_env``."""
    f = tmp / f'{name}.params.yaml'
    f.write_text(yaml.safe_dump({k: {'ros__parameters': v} for k, v in params.items()}))
    cmd = [sys.executable, '-m', f'pam_control.nodes.{name}', '--ros-args', '--params-file',
           str(f)]
    for r in remaps or []:
        cmd += ['-r', r]
    log = (tmp / f'{name}.log').open('wb')
    return subprocess.Popen(cmd, stdout=log, stderr=subprocess.STDOUT,
                            env=env() | (extra_env or {}), start_new_session=True)


class Collector:
    """The collector process (test/collector.py) as a context manager."""

    def __init__(self, tmp: Path, quiet_exit: float = 0.0,
                 topics: list[str] | None = None, reliable: bool = False) -> None:
        self.out = tmp / 'collected.json'
        cmd = [sys.executable, str(HERE / 'collector.py'), str(self.out)]
        if topics:
            cmd += ['--topics', *topics]
        if reliable:            # every message of a lockstep loop's reliable writers
            cmd += ['--reliable']
        if quiet_exit:
            cmd += ['--quiet-exit', str(quiet_exit)]
        self.proc = subprocess.Popen(cmd, stdout=subprocess.PIPE, stderr=subprocess.STDOUT,
                                     env=env(), start_new_session=True)
        line = self.proc.stdout.readline().decode()
        if 'collector ready' not in line:       # it died: show its traceback, not one line
            try:
                rest = self.proc.communicate(timeout=10)[0].decode(errors='replace')
            except subprocess.TimeoutExpired:
                os.killpg(self.proc.pid, signal.SIGKILL)
                rest = self.proc.communicate()[0].decode(errors='replace')
            raise AssertionError(f'the collector did not start:\n{line}{tail(rest)}')

    def count(self, key: str) -> int:
        """How many records of ``key`` arrived so far, from the progress file the collector
        rewrites while it runs: a topic's name, ``diagnostics:<prefix>`` for the statuses
        whose name starts with the prefix, or ``matched:<topic>`` for the writers its
        subscription has matched."""
        try:
            counts = json.loads(Path(str(self.out) + '.progress').read_text())
        except (OSError, ValueError):
            return 0
        if key.startswith('diagnostics:'):
            return sum(n for k, n in counts.items() if k.startswith(key))
        return int(counts.get(key, 0))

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
