"""The registry (core.config.registry): the one table of every node's parameters, and what a
plant mode means for the others."""

import dataclasses
import typing

import pytest

from pam_control.core.config.registry import (FOLLOWERS, SCENARIO_FREE, float_parameter_names,
                                              follows_lockstep, mode_parameters, node_records,
                                              parameter_names)
from pam_control.core.config.scenario import load_scenario, resolve_b0
from pam_control.core.errors import ConfigError
from pam_control.core.params import walk


@pytest.mark.parametrize('scenario', ['case1_sin', 'physical_sin', 'rig_step'])
def test_each_node_has_its_records_and_builds_each_into_its_class(scenario):
    table = node_records(load_scenario(scenario))
    assert set(table) == {'plant_sim', 'valve_driver', 'adaptive_controller', 'reference',
                          'excitation', 'recorder'}
    for node, records in table.items():
        for record, prefix, cls in records:
            kinds = typing.get_args(cls) or (cls,)          # a tagged union: the reference
            assert type(record) in kinds, (node, prefix, cls)
            assert (prefix == '') == (node == 'recorder')


def test_the_controllers_b0_is_the_one_in_use_and_every_name_is_known():
    sc = load_scenario('physical_sin', ['controller.b0=eq9'])
    (ctrl, prefix, _), _ = node_records(sc)['adaptive_controller']
    assert prefix == 'controller' and ctrl.b0 == resolve_b0(sc) != sc.controller.b0
    names = parameter_names(sc)
    for records in node_records(sc).values():
        for record, prefix, _ in records:
            assert {leaf.key for leaf in walk(record, prefix)} <= names
    assert {'scenario', 'output', 'hold_until', 'plant.u_M'} <= names
    assert 'controller.gains.c1' in float_parameter_names(sc)
    assert 'node.state_batch' not in float_parameter_names(sc)      # an integer


def test_a_b0_the_plant_cannot_give_is_left_to_the_controller_to_refuse():
    sc = load_scenario('case1_sin')          # a linear plant: (9) cannot give a b0
    bad = dataclasses.replace(sc, controller=dataclasses.replace(sc.controller,
                                                                 b0_source='eq9'))
    with pytest.raises(ConfigError, match='needs plant.model: physical'):
        resolve_b0(bad)
    (ctrl, _, _), _ = node_records(bad)['adaptive_controller']   # no raise: --help still works
    assert ctrl == bad.controller


def test_lockstep_means_sim_time_for_the_followers_and_sync_for_the_controller():
    lock, wall = mode_parameters('lockstep'), mode_parameters('wall')
    assert set(lock) == set(FOLLOWERS) and all(lock[n]['use_sim_time'] for n in FOLLOWERS)
    assert lock['adaptive_controller']['node.sync'] == 'lockstep'
    assert wall['adaptive_controller']['node.sync'] == 'latest'
    assert not any(wall[n]['use_sim_time'] for n in FOLLOWERS)
    assert all(follows_lockstep(lock[n]['use_sim_time']) for n in FOLLOWERS)
    assert SCENARIO_FREE == ('recorder',) and 'scenario' not in {
        leaf.key for r, p, _ in node_records(load_scenario('case1_sin'))['recorder']
        for leaf in walk(r, p)}
