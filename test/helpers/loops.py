"""Helpers of the DDS tests that run the loop: pam-run, the composed executable, a signal of
what a collector heard."""

from __future__ import annotations

import subprocess
import sys

import numpy as np

import dds


def pam_run(tmp, *args, timeout=300):
    return subprocess.run([sys.executable, '-m', 'pam_control.cli.run', *args,
                           '--out', str(tmp / 'run')], env=dds.env(), capture_output=True,
                          text=True, timeout=timeout)


def series(collected, topic, name):
    recs = collected[topic]
    names = recs[0][2]
    i = names.index(name)
    return np.array([r[1] for r in recs]), np.array([r[3][i] for r in recs])


def loop_process(tmp, *ros_args, code=''):
    """The composed executable ``loop`` (optionally after ``code``, run first in its process)."""
    script = f'{code}\nimport sys\nfrom pam_control.nodes.loop import main\n' \
             'sys.exit(main(sys.argv[1:]))'
    log = tmp / 'loop.log'
    proc = subprocess.Popen([sys.executable, '-c', script, '--ros-args', *ros_args],
                            env=dds.env(), stdout=log.open('wb'), stderr=subprocess.STDOUT,
                            start_new_session=True)
    return proc, log
