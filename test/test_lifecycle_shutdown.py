# Copyright 2026 prs3_ros developers
#
# Licensed under the Apache License, Version 2.0 (the "License");
# you may not use this file except in compliance with the License.
# You may obtain a copy of the License at
#
#     http://www.apache.org/licenses/LICENSE-2.0
#
# Unless required by applicable law or agreed to in writing, software
# distributed under the License is distributed on an "AS IS" BASIS,
# WITHOUT WARRANTIES OR CONDITIONS OF ANY KIND, either express or implied.
# See the License for the specific language governing permissions and
# limitations under the License.

"""
The managed node shut down from active while a stream moves the head, in process, many rounds.

The node runs on the executor ``prs3_lifecycle_node`` uses, with its real timer, and the
transition comes through the standard ``change_state`` service, as ``ros2 lifecycle set`` sends
it: so a timer event queued behind the transition meets the torn-down node, as it once did
(``cannot use Destroyable because destruction was requested``, one round in eight).
"""

import gc
import math
import subprocess
import sys
import threading
import time

from geometry_msgs.msg import PoseStamped
from lifecycle_msgs.msg import Transition
from lifecycle_msgs.srv import ChangeState
from prs3_ros.config import load_parameters, mechanism_from_params, motion_limits_from_params
from prs3_ros.conversions import pose_goal_msg
from prs3_ros.lifecycle_node import Prs3LifecycleNode
from prs3_ros.runtime import make_executor, spin_until
import rclpy
from rclpy.context import Context
from rclpy.parameter import Parameter
from ros_probe import assert_command_limits, domain_id, REPO, stamp_ns
from sensor_msgs.msg import JointState

PARAMS = load_parameters(REPO / 'config' / 'pm1.yaml')
MECH = mechanism_from_params(PARAMS)
LIMITS = motion_limits_from_params(PARAMS)
ROUNDS = 20


def wait(predicate, timeout_s: float, what: str) -> None:
    end = time.monotonic() + timeout_s
    while not predicate():
        assert time.monotonic() < end, f'timed out after {timeout_s} s waiting for {what}'
        time.sleep(0.002)


def one_round(domain: int) -> tuple[list, list, bool]:
    """Stream, shut down from active while moving; return (commands, errors, success)."""
    ctx = Context()
    rclpy.init(context=ctx, domain_id=domain)
    node = Prs3LifecycleNode(
        context=ctx,
        parameter_overrides=[Parameter('start_from', value='home')]
        + [Parameter(k, value=v) for k, v in PARAMS.items()],
    )
    probe = rclpy.create_node('prs3_test_probe', context=ctx)
    commands: list = []
    probe.create_subscription(
        JointState,
        'joint_commands',
        lambda m: commands.append(
            (stamp_ns(m.header.stamp), tuple(m.position), tuple(m.velocity))
        ),
        1000,
    )
    goals = probe.create_publisher(PoseStamped, 'pose_goal', 100)
    client = probe.create_client(ChangeState, '/prs3_kinematics/change_state')
    executor = make_executor(ctx)
    executor.add_node(node)
    executor.add_node(probe)
    errors: list = []
    stop = threading.Event()

    def spin():
        try:
            spin_until(executor, stop, context=ctx)  # as prs3_ros.runtime spins the node
        except Exception as exc:  # noqa: B902 - what a callback raised ends the round
            errors.append(repr(exc))

    thread = threading.Thread(target=spin, daemon=True)
    thread.start()

    def change(transition_id: int) -> bool:
        future = client.call_async(ChangeState.Request(transition=Transition(id=transition_id)))
        wait(lambda: future.done() or errors, 30.0, f'transition {transition_id}')
        return bool(future.done() and future.result().success)

    try:
        assert client.wait_for_service(timeout_sec=30.0)
        assert change(Transition.TRANSITION_CONFIGURE)
        assert change(Transition.TRANSITION_ACTIVATE)
        t0 = time.monotonic()

        def streamed_and_moving() -> bool:
            t = time.monotonic() - t0
            ramp = min(1.0, t / 0.2)
            w = math.pi * t
            goals.publish(
                pose_goal_msg(
                    0.15 * ramp * math.sin(w),
                    0.15 * ramp * math.cos(w),
                    MECH.home_z,
                    stamp=node.get_clock().now().to_msg(),
                )
            )
            time.sleep(0.005)
            return bool(errors) or (len(commands) > 50 and max(map(abs, commands[-1][2])) > 0.01)

        wait(streamed_and_moving, 30.0, 'the head moving with the stream')
        success = change(Transition.TRANSITION_ACTIVE_SHUTDOWN)
        # what the executor had queued behind the transition (timer events) runs now
        count = len(commands)
        wait(lambda: node.get_clock().now().nanoseconds > 0, 1.0, 'the clock')
        for _ in range(20):
            executor_busy = len(commands)
            time.sleep(0.01)
            assert len(commands) == executor_busy or not success
        assert len(commands) == count, 'commands after the shutdown'
    finally:
        stop.set()
        thread.join(timeout=5.0)
        executor.shutdown()
        executor = None  # the C++ EventsExecutor lets go of the node's handles when destroyed
        probe.destroy_node()
        node.destroy_node()
        rclpy.try_shutdown(context=ctx)
    return commands, errors, success


def test_a_shutdown_from_active_while_moving_brakes_to_rest_and_never_fails():
    domain = domain_id(71)
    for k in range(ROUNDS):
        commands, errors, success = one_round(domain)
        assert not errors, f'round {k}: {errors}'
        assert success, f'round {k}: the shutdown transition failed'
        # the last command is at rest, reached within the limits from the stream's speed
        assert max(map(abs, commands[-1][2])) == 0.0, f'round {k}: {commands[-1]}'
        moving = [i for i, c in enumerate(commands) if max(map(abs, c[2])) > 0.01]
        assert moving and moving[-1] < len(commands) - 1
        first = moving[0]
        assert_command_limits(commands[first:], LIMITS, [MECH.stroke] * 3)


def test_a_destroyed_lifecycle_node_leaves_the_graph_at_once():
    """
    destroy_node() takes the node and its lifecycle services out of the graph, not the collector.

    rclpy's mixin keeps the state machine, which holds the node's handle, until it is collected:
    the node then stayed in the graph beside the next round's node on the same domain (this file's
    rounds once waited 30 s for a ``change_state`` service that a running node offered).
    """
    domain = domain_id(71)
    ctx, watch_ctx = Context(), Context()
    rclpy.init(context=ctx, domain_id=domain)
    rclpy.init(context=watch_ctx, domain_id=domain)
    watcher = rclpy.create_node('prs3_test_watcher', context=watch_ctx)

    def in_graph() -> bool:
        names = watcher.get_node_names_and_namespaces()
        services = dict(watcher.get_service_names_and_types())
        return ('prs3_kinematics', '/') in names or '/prs3_kinematics/change_state' in services

    gc.disable()  # what is tested is the teardown's own work, not a collection that may follow it
    try:
        node = Prs3LifecycleNode(
            context=ctx, parameter_overrides=[Parameter(k, value=v) for k, v in PARAMS.items()]
        )
        wait(in_graph, 30.0, 'the node in the graph')
        node.destroy_node()
        wait(lambda: not in_graph(), 10.0, 'the destroyed node gone from the graph')
    finally:
        gc.enable()
        watcher.destroy_node()
        rclpy.try_shutdown(context=ctx)
        rclpy.try_shutdown(context=watch_ctx)


AFTER_DESTROY = """
import rclpy
from rclpy.context import Context
from prs3_ros.lifecycle_node import Prs3LifecycleNode
ctx = Context()
rclpy.init(context=ctx, domain_id=DOMAIN)
node = Prs3LifecycleNode(context=ctx)
node.destroy_node()
try:
    node.trigger_shutdown()
except AttributeError:
    print('refused')
rclpy.try_shutdown(context=ctx)
"""


def test_a_transition_asked_of_a_destroyed_lifecycle_node_fails_in_python_not_the_process():
    """The destroyed state machine is let go: a late transition raises, it does not crash (139)."""
    script = AFTER_DESTROY.replace('DOMAIN', str(domain_id(72)))
    done = subprocess.run(
        [sys.executable, '-c', script], capture_output=True, text=True, timeout=120, cwd=REPO
    )
    assert done.returncode == 0, (done.returncode, done.stderr[-2000:])
    assert done.stdout.strip().endswith('refused'), done.stdout
