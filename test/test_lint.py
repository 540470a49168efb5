"""ruff keeps the code to the style of ../shared/STYLE.md (99 columns, single quotes)."""

import subprocess
import sys
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]


def test_ruff():
    pytest.importorskip('ruff', reason='ruff is not installed (it is in the [test] extra: '
                                       'pip install "pam_control[test]")')
    r = subprocess.run([sys.executable, '-m', 'ruff', 'check', str(ROOT)], capture_output=True,
                       text=True, timeout=120)
    assert r.returncode == 0, r.stdout + r.stderr
