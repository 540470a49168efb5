"""Which parameters each node has, and what a plant mode implies: one table, no ROS.

The nodes declare their parameters from :func:`node_records`; ``--help``, the unknown-name check,
``pam-run`` (the types of ``--set`` values) and the launch file read the same table, and
:func:`mode_parameters` is the one statement of what lockstep means for the other nodes.
"""

from __future__ import annotations

import dataclasses
from typing import Any, NamedTuple

from pam_control.core.bringup.excitation import ExcitationConfig
from pam_control.core.control.controller import ControllerConfig
from pam_control.core.control.limits import joint_limits
from pam_control.core.errors import ConfigError
from pam_control.core.params import walk
from pam_control.core.config.settings import (ControllerNodeSettings, DriverSettings,
                                              ExcitationNodeSettings, PlantSimSettings,
                                              RecorderSettings, ReferenceNodeSettings)
from pam_control.core.config.scenario import Scenario, resolve_b0
from pam_control.core.plant.model import PlantConfig
from pam_control.core.plant.reference import ReferenceConfig

#: the nodes whose parameters do not depend on a scenario: they have no ``scenario`` parameter
SCENARIO_FREE = ('recorder',)

#: the nodes whose clock and synchronisation follow the plant's node.mode
FOLLOWERS = ('adaptive_controller', 'reference', 'excitation', 'recorder')


def controller_node_settings(sc: Scenario) -> ControllerNodeSettings:
    """adaptive_controller's node.* defaults for scenario ``sc``: the joint limits are the
    scenario's (core.control.limits)."""
    position, velocity = joint_limits(sc)
    return ControllerNodeSettings(position_limits=position, velocity_limit=velocity)


def reference_node_settings(sc: Scenario) -> ReferenceNodeSettings:
    """The reference node's node.* defaults for scenario ``sc``."""
    position, velocity = joint_limits(sc)
    return ReferenceNodeSettings(position_limits=position, velocity_limit=velocity)


def _with_b0_in_use(sc: Scenario) -> ControllerConfig:
    """The controller's record with controller.b0 the b0 in use, whatever its source (a b0 the
    plant cannot give is the controller's error, raised when it resolves it: not here, where
    every node and --help read the table)."""
    try:
        return dataclasses.replace(sc.controller, b0=resolve_b0(sc))
    except ConfigError:
        return sc.controller


class NodeRecord(NamedTuple):
    """One core record a node declares: its values (the defaults), the prefix of its
    parameters' names, and the class its parameters are built back into."""

    record: Any
    prefix: str
    cls: Any


def node_records(sc: Scenario) -> dict[str, list[NodeRecord]]:
    """The core records each node declares, for scenario ``sc``: the one table the nodes
    declare from (nodes.common.parameters.declare_node), and ``--help``, the unknown-name
    check and ``pam-run`` read."""
    return {
        'plant_sim': [NodeRecord(sc.plant, 'plant', PlantConfig),
                      NodeRecord(PlantSimSettings(), 'node', PlantSimSettings)],
        'adaptive_controller': [
            NodeRecord(_with_b0_in_use(sc), 'controller', ControllerConfig),
            NodeRecord(controller_node_settings(sc), 'node', ControllerNodeSettings)],
        'reference': [NodeRecord(sc.reference, 'reference', ReferenceConfig),
                      NodeRecord(reference_node_settings(sc), 'node', ReferenceNodeSettings)],
        'excitation': [NodeRecord(sc.excitation, 'excitation', ExcitationConfig),
                       NodeRecord(ExcitationNodeSettings(), 'node', ExcitationNodeSettings)],
        # plant_sim's contract; of the plant only u_M and the sensor are used (core.wire.driver)
        'valve_driver': [NodeRecord(sc.plant, 'plant', PlantConfig),
                         NodeRecord(DriverSettings(), 'node', DriverSettings)],
        # the recorder's parameters have no prefix (output, topics...)
        'recorder': [NodeRecord(RecorderSettings(), '', RecorderSettings)],
    }


def parameter_names(sc: Scenario) -> set[str]:
    """Every parameter a pam_control node declares for scenario ``sc``."""
    names = {'scenario', 'reference.kind'}
    for records in node_records(sc).values():
        for record, prefix, _ in records:
            names.update(leaf.key for leaf in walk(record, prefix))
    return names


def float_parameter_names(sc: Scenario) -> set[str]:
    """The float parameters among them (ROS takes a parameter's type from its default)."""
    return {leaf.key for records in node_records(sc).values() for record, prefix, _ in records
            for leaf in walk(record, prefix) if isinstance(leaf.value, float)}


def mode_parameters(mode: str) -> dict[str, dict[str, Any]]:
    """What the plant's ``node.mode`` implies for the other nodes: in lockstep they run on
    /clock (use_sim_time) and the controller waits for each step's inputs (node.sync)."""
    lock = mode == 'lockstep'
    out: dict[str, dict[str, Any]] = {n: {'use_sim_time': lock} for n in FOLLOWERS}
    out['adaptive_controller']['node.sync'] = 'lockstep' if lock else 'latest'
    return out


def follows_lockstep(use_sim_time: bool) -> bool:
    """A follower (:data:`FOLLOWERS`) runs in lockstep exactly when it is on sim time: the one
    statement of :func:`mode_parameters`, read back by the node (its QoS, its refusal to
    deactivate)."""
    return bool(use_sim_time)
