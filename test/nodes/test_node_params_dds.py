"""The nodes' parameters over DDS: invalid ones refused (at start, one line; at run time, with
the reason), integers for floats, misspelled names, and a parameter dump that loads back."""

from __future__ import annotations

import json
import subprocess
import sys

import pytest


import dds

pytestmark = pytest.mark.dds


def test_invalid_parameters_are_rejected(tmp_path):
    # at start: a params file with a negative gain, an int for a float, a NaN
    for bad in ({'controller.gains.c1': -1.0}, {'controller.gains.c1': 'abc'},
                {'controller.robust.delta_c': float('nan')}, {'scenario': 'nope'}):
        p = dds.start_node('adaptive_controller', {'adaptive_controller': bad}, tmp_path)
        try:
            assert p.wait(timeout=60) == 2
        finally:
            dds.stop(p)
        log = (tmp_path / 'adaptive_controller.log').read_text()
        key = next(iter(bad))
        lines = [x for x in log.splitlines() if 'configuration error' in x]
        # one line "configuration error: <key>: <reason>", the key said once
        assert len(lines) == 1 and lines[0].startswith(f'configuration error: {key}: '), log
        assert lines[0].count(f'{key}:') == 1, lines[0]
        assert 'Traceback' not in log
    # at run time: rejected with a reason, the node keeps its value
    p = dds.start_node('adaptive_controller', {'adaptive_controller': {}}, tmp_path)
    try:
        def set_(name, value):
            r = subprocess.run([sys.executable, str(dds.HERE / 'set_param.py'),
                                'adaptive_controller', name, value], env=dds.env(),
                               capture_output=True, text=True, timeout=90)
            return json.loads(r.stdout.strip().splitlines()[-1])
        r = set_('controller.gains.c1', '-1.0')
        assert r['successful'] is False
        assert r['reason'] == 'controller.gains.c1: -1.0 is out of range: must be > 0.0', r
        r = set_('controller.gains.c1', '3')                  # an integer for a float
        assert r['successful'] is True, r
        r = set_('controller.robust.d_term', 'sgn')
        assert r['successful'] is False and 'd_term' in r['reason']
        r = set_('controller.gains.c1', '"abc"')
        assert r['successful'] is False
        r = set_('controller.adaptation.l_d1', '.nan')
        assert r['successful'] is False
        r = set_('controller.initial.d1_hat', '1.0')
        assert r['successful'] is False                       # read-only
        r = set_('controller.gains.c1', '2.0')
        assert r['successful'] is True
        assert p.poll() is None
    finally:
        dds.stop(p)


def test_integers_for_floats_and_misspelled_names(tmp_path):
    # -p controller.gains.c1:=2 (an integer) starts the node with c1 = 2.0; a misspelled name
    # gets a WARN naming the closest valid one, and the node still runs
    log = tmp_path / 'adaptive_controller.log'
    p = subprocess.Popen([sys.executable, '-m', 'pam_control.nodes.adaptive_controller',
                          '--ros-args', '-p', 'controller.gains.c1:=2',
                          '-p', 'controller.gains.c9:=1.0', '-p', 'node.dt_mx:=0.1'],
                         env=dds.env(), stdout=log.open('wb'), stderr=subprocess.STDOUT,
                         start_new_session=True)
    try:
        assert dds.wait_for(lambda: 'b0 =' in log.read_text(), 60), dds.explain(log)
        out = subprocess.run([sys.executable, str(dds.HERE / 'param_roundtrip.py'),
                              'adaptive_controller', str(tmp_path / 'dump.yaml')],
                             env=dds.env(), capture_output=True, text=True, timeout=180)
        assert p.poll() is None, dds.explain(log)
    finally:
        dds.stop(p)
    text = log.read_text()
    assert 'controller.gains.c9: unknown parameter, ignored; did you mean controller.gains.c' \
        in text, text
    assert 'node.dt_mx: unknown parameter, ignored; did you mean node.dt_max?' in text, text
    before = json.loads(out.stdout.strip().splitlines()[-1])['before']
    assert before['controller.gains.c1'] == '2.0'


@pytest.mark.parametrize('name,scenario', [('plant_sim', 'physical_sin'),
                                           ('adaptive_controller', 'physical_sin'),
                                           ('adaptive_controller', 'case1_sin'),
                                           ('reference', 'case1_sin')])
def test_param_dump_loads_back(tmp_path, name, scenario):
    # ros2 param dump, then ros2 param load of that file, with rclpy's own client and parser:
    # every writable parameter loads back (inf, 1e-05 and controller.b0 included), read-only ones
    # are refused only for being read-only, and no value changes
    p = dds.start_node(name, {name: {'scenario': scenario}}, tmp_path)
    try:
        out = subprocess.run([sys.executable, str(dds.HERE / 'param_roundtrip.py'), name,
                              str(tmp_path / 'dump.yaml')], env=dds.env(),
                             capture_output=True, text=True, timeout=180)
        assert out.returncode == 0, dds.explain(out, tmp_path)
    finally:
        dds.stop(p)
    r = json.loads(out.stdout.strip().splitlines()[-1])
    dump = (tmp_path / 'dump.yaml').read_text()
    failed = {k: why for k, (ok, why) in r['loaded'].items() if not ok}
    assert all('read-only' in why for why in failed.values()), failed
    assert len(r['loaded']) - len(failed) >= 4
    assert r['before'] == r['after']
    if name == 'adaptive_controller':
        assert 'controller.v_limit' not in failed
        assert scenario != 'case1_sin' or 'v_limit: .inf' in dump
        assert 'node.dt_min' not in failed and 'controller.b0' not in failed
