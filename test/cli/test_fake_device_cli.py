"""pam-fake-device and valve_driver from the command line: clear errors, a clean stop, and the
board's commands on stdin."""

from __future__ import annotations

import json
import os
import signal
import subprocess
import sys
import time

import pytest

from pam_control.cli import fake_device


def test_bad_options_are_one_line_and_exit_2(capsys):
    assert fake_device.main(['case1_sin']) == 2            # the linear model has no encoder
    assert 'needs an encoder' in capsys.readouterr().err
    assert fake_device.main(['rig_sin', '--faults', 'crc=2']) == 2
    assert 'a probability in [0, 1]' in capsys.readouterr().err
    assert fake_device.main(['rig_sin', '--faults', 'fire=0.1']) == 2
    assert 'KIND one of crc, drop' in capsys.readouterr().err
    assert fake_device.main(['rig_sin', '--link', '/nonexistent/dir/valve']) == 2
    assert '--link: /nonexistent/dir/valve' in capsys.readouterr().err


def test_sigint_ends_it_cleanly_and_removes_the_link(tmp_path):
    link = tmp_path / 'valve'
    p = subprocess.Popen([sys.executable, '-m', 'pam_control.cli.fake_device', 'rig_sin',
                          '--link', str(link), '--stats', str(tmp_path / 's.json')],
                         stdin=subprocess.PIPE, stdout=subprocess.PIPE, stderr=subprocess.PIPE,
                         text=True, start_new_session=True)
    try:
        line = p.stdout.readline()
        assert f'{link} -> /dev/pts/' in line, line + p.stderr.read()
        assert link.is_symlink() and os.readlink(link).startswith('/dev/pts/')
        p.stdin.write('reset\ncrc 3\nbogus 1\nstats\n')
        p.stdin.flush()
        st = json.loads(p.stdout.readline())
        assert st['resets'] == 1 and st['injected'] == {'reset': 1, 'crc': 3}
        os.killpg(p.pid, signal.SIGINT)
        _, err = p.communicate(timeout=30)
    finally:
        if p.poll() is None:
            p.kill()
    assert p.returncode == 0, err
    assert "unknown fault 'bogus'" in err and 'Traceback' not in err
    assert not link.exists() and not link.is_symlink()
    assert json.loads((tmp_path / 's.json').read_text())['resets'] == 1


@pytest.mark.dds
def test_valve_driver_without_a_port_or_in_the_wrong_mode_exits_2_with_one_line(tmp_path):
    sys.path.insert(0, str(__import__('pathlib').Path(__file__).resolve().parents[1]
                           / 'helpers'))
    import dds
    r = subprocess.run([sys.executable, '-m', 'pam_control.nodes.valve_driver', '--ros-args',
                        '-p', 'scenario:=rig_sin'], env=dds.env(), capture_output=True,
                       text=True, timeout=120)
    assert r.returncode == 2, r.stderr
    assert 'configuration error: node.port: the serial device' in r.stderr
    assert 'Traceback' not in r.stderr
    link = tmp_path / 'valve'
    dev = subprocess.Popen([sys.executable, '-m', 'pam_control.cli.fake_device', 'rig_sin',
                            '--link', str(link)], stdout=subprocess.PIPE, text=True,
                           start_new_session=True)
    try:
        dev.stdout.readline()
        r = subprocess.run([sys.executable, '-m', 'pam_control.nodes.valve_driver',
                            '--ros-args', '-p', 'scenario:=rig_sin', '-p',
                            f'node.port:={link}', '-p', 'node.mode:=lockstep'],
                           env=dds.env(), capture_output=True, text=True, timeout=120)
    finally:
        os.killpg(dev.pid, signal.SIGTERM)
        dev.wait(30)
    assert r.returncode == 2, r.stderr
    assert 'node.mode: lockstep: the board' in r.stderr and 'not in step mode' in r.stderr
    assert 'Traceback' not in r.stderr
    time.sleep(0)
