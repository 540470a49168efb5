"""The core (and the offline simulator, plots and CLI) import with rclpy made unimportable."""

import subprocess
import sys

import pytest

BLOCKER = """
import sys
class Block:
    def find_spec(self, name, path=None, target=None):
        if name.split('.')[0] in ('rclpy', 'std_msgs', 'sensor_msgs', 'diagnostic_msgs',
                                  'rosgraph_msgs', 'rosbags'):
            raise ImportError('blocked for this test: ' + name)
sys.meta_path.insert(0, Block())
import importlib, pkgutil
import pam_control.core
for m in pkgutil.walk_packages(pam_control.core.__path__, 'pam_control.core.'):
    importlib.import_module(m.name)
import pam_control, pam_control.cli.sim, pam_control.plots
from pam_control.core.config.scenario import load_scenario
from pam_control.core.sim.simulator import simulate
simulate(load_scenario('case1_sin', ['sim.duration=0.5']))
try:
    import rclpy
except ImportError:
    print('ok')
"""


def test_core_imports_and_runs_with_rclpy_unavailable():
    out = subprocess.run([sys.executable, '-c', BLOCKER], capture_output=True, text=True,
                         timeout=120)
    assert out.returncode == 0, out.stderr
    assert out.stdout.strip().endswith('ok')


#: each module of the core imported first in a fresh interpreter, then the names its package
#: re-exports: an import cycle between the subpackages fails one of them
FIRST = """
import importlib, pkgutil, subprocess, sys
import pam_control.core
names = [m.name for m in pkgutil.walk_packages(pam_control.core.__path__, 'pam_control.core.')]
code = ('import importlib, sys\\n'
        'm = importlib.import_module(sys.argv[1])\\n'
        'for n in getattr(m, "__all__", []):\\n'
        '    getattr(m, n)\\n')
failed = []
for name in names:
    out = subprocess.run([sys.executable, '-c', code, name], capture_output=True, text=True)
    if out.returncode:
        failed.append(name + ': ' + out.stderr.strip().splitlines()[-1])
print(len(names))
print('\\n'.join(failed))
"""


def test_every_core_module_imports_first_and_each_package_gives_its_names():
    out = subprocess.run([sys.executable, '-c', FIRST], capture_output=True, text=True,
                         timeout=300)
    assert out.returncode == 0, out.stderr
    count, *failed = out.stdout.strip().split('\n')
    assert int(count) >= 30 and not [f for f in failed if f], failed


def test_a_package_refuses_a_name_it_does_not_give():
    import pam_control.core.control as control
    assert 'ControllerLoop' in dir(control) and 'ControllerLoop' in control.__all__
    with pytest.raises(AttributeError, match="has no attribute 'nothing'"):
        control.nothing  # noqa: B018
