"""A reference beyond the joint's limits over DDS: the reference node clamps what it publishes,
the controller clamps what it gets (the last line), each says it once per excursion and counts
it on /diagnostics. physical_step (0 -> 0.8 rad) on limits of +-0.4 rad (controller) and
+-0.6 rad (reference), wall mode at 200 Hz."""

from __future__ import annotations


import numpy as np
import pytest

import dds

pytestmark = pytest.mark.dds


def test_a_reference_beyond_the_limits_is_clamped_by_both_nodes(tmp_path):
    params = {'/**': {'scenario': 'physical_step'},
              'plant_sim': {'node.publish_rate': 200.0},
              'adaptive_controller': {'node.position_limits': [-0.4, 0.4]},
              'reference': {'node.position_limits': [-0.6, 0.6]}}
    col = dds.Collector(tmp_path, topics=['joint_states', 'controller_state', 'diagnostics'])
    names = ('adaptive_controller', 'reference', 'plant_sim')
    procs = [dds.start_node(n, params, tmp_path) for n in names]
    try:
        # the step at 1 s, 0.5 s long, then 6 s at the limit: 8 s of the loop at 200 Hz
        assert dds.wait_for(lambda: col.count('controller_state') >= 1600
                            or any(p.poll() is not None for p in procs), 120), \
            dds.explain(tmp_path)
        alive = all(p.poll() is None for p in procs)
    finally:
        data = col.stop()
        dds.stop(*procs)
    assert alive, dds.explain(tmp_path)
    ref_log = (tmp_path / 'reference.log').read_text()
    ctrl_log = (tmp_path / 'adaptive_controller.log').read_text()
    assert ref_log.count('reference clamped') == 1, ref_log
    assert 'beyond the position limit 0.6 rad' in ref_log
    assert ctrl_log.count('reference clamped') == 1, ctrl_log
    assert 'beyond the position limit 0.4 rad' in ctrl_log
    last = {}
    for d in data['diagnostics']:
        last[d[2]] = d
    ref, ctrl = last['/reference: limits'], last['/adaptive_controller: loop']
    assert ref[5]['reference_excursions'] == '1' and int(ref[5]['reference_clamped_samples']) > 0
    assert ctrl[5]['reference_excursions'] == '1'
    assert int(ctrl[5]['reference_clamped_steps']) > 200 * 3
    assert ctrl[3] == 1 and 'joint limits' in ctrl[4]          # WARN while it lasts
    # the joint went to the controller's limit, not to the 0.8 rad asked for
    x1 = np.array([r[2][0] for r in data['joint_states']])
    assert 0.3 < x1[-1] < 0.5 and np.max(x1) < 0.55, (x1[-1], np.max(x1))


@pytest.mark.parametrize('name', ['adaptive_controller', 'reference'])
def test_limits_with_lower_not_below_upper_are_refused_at_start_with_one_line(tmp_path, name):
    p = dds.start_node(name, {name: {'node.position_limits': [0.5, -0.5]}}, tmp_path)
    try:
        assert p.wait(timeout=60) == 2
    finally:
        dds.stop(p)
    log = (tmp_path / f'{name}.log').read_text()
    lines = [x for x in log.splitlines() if 'configuration error' in x]
    assert lines == ['configuration error: node.position_limits: lower 0.5 must be below '
                     'upper -0.5'], log
    assert 'Traceback' not in log
