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

"""The managed node over DDS, driven through the real lifecycle services."""

import signal

from lifecycle_msgs.msg import State, Transition
from lifecycle_msgs.srv import ChangeState, GetState
from prs3_ros.config import load_parameters, mechanism_from_params, motion_limits_from_params
from prs3_ros.conversions import pose_goal_msg
from ros_probe import assert_command_limits, domain_id, Probe, REPO, start_head, stop

CONFIG = REPO / 'config' / 'pm1.yaml'
PARAMS = load_parameters(CONFIG)
MECH = mechanism_from_params(PARAMS)
LIMITS = motion_limits_from_params(PARAMS)
NODE = '/prs3_kinematics'


def transition(probe, transition_id):
    res = probe.call(
        ChangeState,
        f'{NODE}/change_state',
        ChangeState.Request(transition=Transition(id=transition_id)),
    )
    return res.success


def state(probe):
    return probe.call(GetState, f'{NODE}/get_state', GetState.Request()).current_state.id


def test_commands_only_while_active_and_a_deactivation_brakes_first(tmp_path):
    domain = domain_id(27)
    log = tmp_path / 'node.log'
    proc = start_head('prs3_ros.lifecycle_node', CONFIG, domain, log)
    probe = Probe(domain, poses=False)
    try:
        probe.wait_for(
            lambda: any(
                n == f'{NODE}/get_state' for n, _ in probe.node.get_service_names_and_types()
            ),
            20.0,
            'the lifecycle services',
        )
        assert state(probe) == State.PRIMARY_STATE_UNCONFIGURED
        assert not probe.node.get_publishers_info_by_topic('/joint_commands')  # nothing built

        assert transition(probe, Transition.TRANSITION_CONFIGURE)
        assert state(probe) == State.PRIMARY_STATE_INACTIVE
        probe.wait_for(
            lambda: any('inactive' in d[2] for d in probe.diagnostics), 10.0, 'inactive status'
        )
        probe.goal_pub.publish(pose_goal_msg(0.1, 0.0, MECH.home_z, frame_id='prs3_base'))
        probe.wait_for(
            lambda: any(d[1] == 2 and 'inactive' in d[2] for d in probe.diagnostics),
            10.0,
            'the goal refused while inactive',
        )
        assert not probe.joints  # configured, inactive: silent

        assert transition(probe, Transition.TRANSITION_ACTIVATE)
        probe.wait_for(lambda: len(probe.joints) > 20, 10.0, 'commands once active')
        probe.goal_pub.publish(pose_goal_msg(0.25, -0.2, MECH.home_z, frame_id='prs3_base'))
        probe.wait_for(lambda: max(map(abs, probe.joints[-1][2])) > 0.02, 10.0, 'the head moving')
        assert transition(probe, Transition.TRANSITION_DEACTIVATE)  # while it moves
        with probe.lock:
            joints = list(probe.joints)
        # the stop was commanded, within the limits, to rest, and then the commands ceased
        assert max(map(abs, joints[-1][2])) == 0.0
        assert_command_limits(joints, LIMITS, [MECH.stroke] * 3)
        count = len(joints)
        seen = len(probe.diagnostics)
        probe.wait_for(lambda: len(probe.diagnostics) > seen + 3, 10.0, 'more diagnostics')
        assert len(probe.joints) == count

        assert transition(probe, Transition.TRANSITION_CLEANUP)
        assert state(probe) == State.PRIMARY_STATE_UNCONFIGURED
        probe.wait_for(
            lambda: not probe.node.get_publishers_info_by_topic('/joint_commands'),
            10.0,
            'the publishers gone',
        )
        assert transition(probe, Transition.TRANSITION_UNCONFIGURED_SHUTDOWN)
        assert state(probe) == State.PRIMARY_STATE_FINALIZED
    finally:
        probe.close()
        code = stop(proc)
    assert code == 0, log.read_text()[-3000:]


def _move_then(probe, what) -> list:
    """Send a large step goal, wait until the head moves fast, do ``what()``; return commands."""
    probe.goal_pub.publish(pose_goal_msg(0.25, -0.2, MECH.home_z, frame_id='prs3_base'))
    probe.wait_for(lambda: max(map(abs, probe.joints[-1][2])) > 0.02, 20.0, 'the head moving')
    what()
    with probe.lock:
        return list(probe.joints)


def test_a_shutdown_from_active_brakes_a_moving_head_to_rest(tmp_path):
    domain = domain_id(28)
    log = tmp_path / 'node.log'
    proc = start_head('prs3_ros.lifecycle_node', CONFIG, domain, log)
    probe = Probe(domain, poses=False)
    try:
        probe.wait_for(
            lambda: any(
                n == f'{NODE}/get_state' for n, _ in probe.node.get_service_names_and_types()
            ),
            30.0,
            'the lifecycle services',
        )
        assert transition(probe, Transition.TRANSITION_CONFIGURE)
        assert transition(probe, Transition.TRANSITION_ACTIVATE)
        probe.wait_for(lambda: len(probe.joints) > 20, 20.0, 'commands once active')
        joints = _move_then(
            probe, lambda: assert_transition(probe, Transition.TRANSITION_ACTIVE_SHUTDOWN)
        )
        assert state(probe) == State.PRIMARY_STATE_FINALIZED
        assert max(map(abs, joints[-1][2])) == 0.0, joints[-1]
        assert_command_limits(joints, LIMITS, [MECH.stroke] * 3)
    finally:
        probe.close()
        code = stop(proc)
    text = log.read_text()
    assert code == 0, text[-3000:]
    assert 'Traceback' not in text and 'FATAL' not in text, text[-3000:]


def assert_transition(probe, transition_id) -> None:
    assert transition(probe, transition_id)


def test_sigint_and_sigterm_brake_a_moving_head_before_the_node_exits(tmp_path):
    """What a drive sees when the node is stopped mid-move: a stop within the limits, at rest."""
    for k, sig in enumerate((signal.SIGINT, signal.SIGTERM)):
        domain = domain_id(29 + k)
        log = tmp_path / f'node_{k}.log'
        proc = start_head('prs3_ros.node', CONFIG, domain, log)
        probe = Probe(domain, poses=False)
        try:
            probe.wait_connected(30.0)
            _move_then(probe, lambda: proc.send_signal(sig))
            code = proc.wait(timeout=30.0)
            # what was published before the exit still arrives: a stop at rest, or the test fails
            probe.wait_for(
                lambda: max(map(abs, probe.joints[-1][2])) == 0.0, 10.0, 'a command at rest'
            )
            with probe.lock:
                joints = list(probe.joints)
        finally:
            probe.close()
            stop(proc)
        text = log.read_text()
        assert code == 0, text[-3000:]
        assert 'braking to rest' in text, text[-3000:]
        assert max(map(abs, joints[-1][2])) == 0.0, (sig, joints[-1])
        assert_command_limits(joints, LIMITS, [MECH.stroke] * 3)
