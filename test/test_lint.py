"""ruff keeps the code to the style of ../shared/STYLE.md (99 columns, single quotes)."""

import shutil
import subprocess
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]


@pytest.mark.skipif(shutil.which('ruff') is None, reason='ruff not installed')
def test_ruff():
    r = subprocess.run(['ruff', 'check', str(ROOT)], capture_output=True, text=True)
    assert r.returncode == 0, r.stdout + r.stderr
