"""Every node declares its parameters in one call from the registry's table, and the b0
shorthand of scenario files means the same given with ``-p``: each node built in a process of
its own (rclpy initialised, no other node to talk to)."""

from __future__ import annotations

import json
import subprocess
import sys

import dds
import pytest

pytestmark = pytest.mark.dds

#: builds the node named by argv[1] with the ROS arguments after it, prints its parameters
BUILD = """
import json, sys
import rclpy
from rclpy.parameter import Parameter
node_name, args = sys.argv[1], sys.argv[2:]
rclpy.init(args=['--ros-args', '--log-level', 'error', *args])
from pam_control.core.errors import ConfigError
from pam_control.nodes.adaptive_controller import AdaptiveController
from pam_control.nodes.excitation import ExcitationNode
from pam_control.nodes.plant_sim import PlantSim
from pam_control.nodes.reference import Reference
cls = {'adaptive_controller': AdaptiveController, 'excitation': ExcitationNode,
       'plant_sim': PlantSim, 'reference': Reference}[node_name]
try:
    node = cls()
except ConfigError as e:
    print(json.dumps({'error': str(e)}))
    raise SystemExit(2)
names = node.list_parameters([], 0).names
print(json.dumps({n: node.get_parameter(n).value for n in names
                  if node.get_parameter(n).type_ != Parameter.Type.BYTE_ARRAY}, default=list))
import os
os._exit(0)
"""


def build(node: str, *args: str) -> tuple[int, dict]:
    out = subprocess.run([sys.executable, '-c', BUILD, node, *args], capture_output=True,
                         text=True, env=dds.env(), timeout=120)
    lines = [ln for ln in out.stdout.splitlines() if ln.startswith('{')]
    assert lines, out.stderr[-2000:]
    return out.returncode, json.loads(lines[-1])


@pytest.mark.parametrize('node', ['plant_sim', 'adaptive_controller', 'reference',
                                  'excitation'])
def test_a_node_declares_what_the_registry_lists_and_nothing_else(node):
    from pam_control.core.config.registry import node_records
    from pam_control.core.config.scenario import load_scenario
    from pam_control.core.params import walk
    rc, params = build(node, '-p', 'scenario:=physical_sin')
    assert rc == 0, params
    listed = {leaf.key for record, prefix, _ in node_records(load_scenario('physical_sin'))[node]
              for leaf in walk(record, prefix) if leaf.value is not None}
    if node == 'reference':
        listed.add('reference.kind')
    own = {'scenario', 'use_sim_time', 'start_type_description_service'}
    assert set(params) - own == listed


@pytest.mark.parametrize('args,source,b0', [
    (['-p', 'scenario:=physical_sin', '-p', 'controller.b0:=eq9'], 'eq9', 5.09193),
    (['-p', 'scenario:=physical_sin', '-p', 'controller.b0_source:=eq9'], 'eq9', 5.09193),
    (['-p', 'scenario:=case1_sin', '-p', 'controller.b0:=3.5'], 'value', 3.5),
    (['-p', 'scenario:=case1_sin', '-p', 'controller.b0:=3'], 'value', 3.0),
    (['-p', 'scenario:=case1_sin'], 'plant', 2.0),
])
def test_the_b0_shorthand_given_with_p_is_the_scenario_files(args, source, b0):
    rc, params = build('adaptive_controller', *args)
    assert rc == 0, params
    assert params['controller.b0_source'] == source
    assert params['controller.b0'] == pytest.approx(b0, rel=1e-5)


def test_a_b0_word_with_b0_source_value_is_refused_as_in_a_scenario_file():
    # before, the node dropped the word and ran on the scenario's b0 without a word
    rc, out = build('adaptive_controller', '-p', 'scenario:=physical_sin', '-p',
                    'controller.b0:=eq9', '-p', 'controller.b0_source:=value')
    assert rc == 2
    assert out['error'] == 'controller.b0: b0_source "value" needs a number, got \'eq9\''


#: the controller built, then parameters set at run time one call at a time (as ros2 param set)
SETS = """
import json, sys
import rclpy
from rclpy.parameter import Parameter
rclpy.init(args=['--ros-args', '--log-level', 'error', '-p', 'scenario:=physical_sin'])
from pam_control.nodes.adaptive_controller import AdaptiveController
node = AdaptiveController()
seen = []
for name, value in json.loads(sys.argv[1]):
    ok = node.set_parameters([Parameter(name, value=value)])[0].successful
    seen.append([ok, node.get_parameter('controller.b0_source').value,
                 node.get_parameter('controller.b0').value, node.cfg.b0])
print(json.dumps(seen))
import os
os._exit(0)
"""


def test_controller_b0_shows_the_b0_in_use_and_set_alone_selects_value():
    sets = [('controller.b0_source', 'eq9'), ('controller.b0', 3.0),
            ('controller.b0_source', 'plant')]
    out = subprocess.run([sys.executable, '-c', SETS, json.dumps(sets)], capture_output=True,
                         text=True, env=dds.env(), timeout=120)
    lines = [ln for ln in out.stdout.splitlines() if ln.startswith('[')]
    assert lines, out.stderr[-2000:]
    (ok1, src1, shown1, used1), (ok2, src2, shown2, used2), (ok3, src3, shown3, used3) = \
        json.loads(lines[-1])
    assert ok1 and src1 == 'eq9' and shown1 == pytest.approx(5.09193, rel=1e-5) == used1
    assert ok2 and src2 == 'value' and shown2 == 3.0 == used2      # b0 alone selects "value"
    assert ok3 and src3 == 'plant' and shown3 == used3 != 3.0      # the plant's b0, shown
