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


def test_every_benchmark_imports():
    # a benchmark is run by hand, so a moved module breaks it unseen: bench_faults.py imported
    # test/netns.py after it had moved to test/helpers/, and report.py died after 17 minutes
    names = sorted(p.stem for p in (ROOT / 'benchmarks').glob('*.py'))
    code = ('import importlib, sys\n'
            f'sys.path.insert(0, {str(ROOT / "benchmarks")!r})\n'
            f'for n in {names!r}:\n'
            '    importlib.import_module(n)\n')
    r = subprocess.run([sys.executable, '-c', code], capture_output=True, text=True,
                       timeout=300, cwd=ROOT)
    assert r.returncode == 0, r.stdout + r.stderr
