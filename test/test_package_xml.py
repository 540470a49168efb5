"""package.xml: every rosdep key resolves on Ubuntu Noble / Jazzy, checked offline.

``rosdep install --from-paths src --ignore-src -y``, a ROS 2 user's first step after cloning,
stops at the first key it cannot resolve and installs nothing. This runs rosdep against the
snapshot of the rosdep database in ``../shared/rosdep`` (see its README), with no network.
"""

import os
import shutil
import subprocess
import sys
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]
RULES = ROOT.parent / 'shared' / 'rosdep'


def rosdep_cmd() -> list[str]:
    exe = Path(sys.executable).parent / 'rosdep'
    if exe.exists():
        return [str(exe)]
    if shutil.which('rosdep'):
        return ['rosdep']
    pytest.skip('rosdep is not installed (pip install rosdep, or the [test] extra)')


@pytest.mark.slow
def test_every_rosdep_key_of_package_xml_resolves_on_noble_jazzy(tmp_path):
    if not (RULES / 'base.yaml').exists():
        pytest.skip(f'no rosdep database snapshot at {RULES}')
    cmd = rosdep_cmd()
    (tmp_path / 'sources.list.d').mkdir()
    (tmp_path / 'sources.list.d' / '20-local.list').write_text(''.join(
        f'yaml file://{RULES / f}\n' for f in ('base.yaml', 'python.yaml')))
    (tmp_path / 'index.yaml').write_text(
        'type: index\nversion: 4\ndistributions:\n  jazzy:\n'
        f'    distribution: [file://{RULES / "jazzy" / "distribution.yaml"}]\n'
        '    distribution_status: active\n    distribution_type: ros2\n    python_version: 3\n')
    src = tmp_path / 'ws' / 'src' / 'pam_control'
    src.mkdir(parents=True)
    shutil.copy(ROOT / 'package.xml', src)          # rosdep reads nothing else
    env = dict(os.environ, ROSDEP_SOURCE_PATH=str(tmp_path / 'sources.list.d'),
               ROS_HOME=str(tmp_path / 'home'),
               ROSDISTRO_INDEX_URL=f'file://{tmp_path / "index.yaml"}')
    env.pop('ROS_DISTRO', None)
    up = subprocess.run([*cmd, 'update', '--rosdistro', 'jazzy'], env=env, capture_output=True,
                        text=True, timeout=300)
    assert up.returncode == 0, up.stdout + up.stderr
    r = subprocess.run([*cmd, 'install', '--from-paths', str(src.parent), '--ignore-src', '-s',
                        '-y', '--os=ubuntu:noble', '--rosdistro=jazzy'], env=env,
                       capture_output=True, text=True, timeout=300)
    assert r.returncode == 0, r.stdout + r.stderr
    # what the user's machine then installs: the ROS packages from apt, rosbags from pip
    assert 'apt-get install -y ros-jazzy-rclpy' in r.stdout, r.stdout
    assert 'pip3 install -U rosbags' in r.stdout, r.stdout
