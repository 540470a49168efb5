"""A test helper process: lifecycle transitions, get_state and ~/reset of a node, as
``ros2 lifecycle set/get`` and ``ros2 service call`` do them; prints one JSON line per call.

    python test/helpers/lifecycle_call.py NODE ACTION [ACTION ...]

ACTION: get, reset, or a transition label (configure, activate, deactivate, cleanup, shutdown,
or any other label: refused by the node), or ``id:N`` for a transition by number.
"""

import json
import sys

import rclpy
from lifecycle_msgs.msg import Transition
from lifecycle_msgs.srv import ChangeState, GetState
from rclpy.node import Node
from std_srvs.srv import Trigger


def call(node, cli, req):
    if not cli.wait_for_service(timeout_sec=30.0):
        return None
    fut = cli.call_async(req)
    rclpy.spin_until_future_complete(node, fut, timeout_sec=30.0)
    return fut.result()


def main():
    name, actions = sys.argv[1], sys.argv[2:]
    rclpy.init()
    node = Node('test_lifecycle_call')
    change = node.create_client(ChangeState, f'/{name}/change_state')
    get = node.create_client(GetState, f'/{name}/get_state')
    reset = node.create_client(Trigger, f'/{name}/reset')
    for a in actions:
        if a == 'get':
            r = call(node, get, GetState.Request())
            out = {'state': None if r is None else r.current_state.label}
        elif a == 'reset':
            r = call(node, reset, Trigger.Request())
            out = {'success': None, 'message': 'no answer'} if r is None else \
                {'success': r.success, 'message': r.message}
        else:
            t = Transition(id=int(a[3:])) if a.startswith('id:') else Transition(label=a)
            r = call(node, change, ChangeState.Request(transition=t))
            out = {'success': None if r is None else r.success}
        print(json.dumps({'action': a, **out}), flush=True)
    node.destroy_node()
    rclpy.try_shutdown()


if __name__ == '__main__':
    main()
