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
The hardening defects, each reproduced through what a user touches: parameters, topics, services.

The node runs in process with a private Context and the test drives its cycles, so every check is
deterministic. Defect numbers refer to the hardening issue.
"""

from diagnostic_msgs.msg import DiagnosticStatus
from node_harness import cycles, deliver, make_node, own_cycles
from prs3_ros.config import ConfigError
from prs3_ros.conversions import pose_goal_msg
from prs3_ros.node import CONFLICT, RUNNING, WAITING
import pytest
from rclpy.parameter import Parameter
from sensor_msgs.msg import JointState
from std_srvs.srv import Trigger

NAMES = ['slider_1', 'slider_2', 'slider_3']


@pytest.fixture
def node(context):
    n = make_node(context)
    yield n
    n.destroy_node()


def goal(node, psi, theta, dz=0.0):
    mech = node.controller.mechanism
    deliver(node, pose_goal_msg(psi, theta, mech.home_z + dz, frame_id='prs3_base'))


def commanded(node):
    return tuple(node._messages.joints.position)


def status(node):
    s = node.diagnostics_msg().status[0]
    level = s.level if isinstance(s.level, int) else int.from_bytes(s.level, 'little')
    return level, s.message, {kv.key: kv.value for kv in s.values}


def assert_alive_and_moving(node):
    """Check that a valid goal after the abuse is reached, inside the stroke."""
    goal(node, 0.1, -0.05)
    cycles(node, 600)
    target = node.controller.mechanism.inverse(0.1, -0.05, node.controller.mechanism.home_z)
    assert max(abs(a - b) for a, b in zip(commanded(node), target)) < 1e-9


@pytest.mark.parametrize(
    'changes',
    [
        [('mechanism.pm1.R_m', 1e308)],
        [('mechanism.pm1.r_m', 1e308)],
        [('mechanism.pm1.r_m', -1e308)],
        [('mechanism.preset', 'pm2'), ('mechanism.pm2.c_m', 0.0)],
        [('mechanism.preset', 'pm2'), ('mechanism.pm2.c_m', 5e-324)],
    ],
    ids=['R=1e308', 'r=1e308', 'r=-1e308', 'pm2 c=0', 'pm2 c=5e-324'],
)
def test_defect_1_extreme_geometry_is_refused_and_the_node_lives(node, changes):
    cycles(node, 2)
    result = node.set_parameters_atomically([Parameter(k, value=v) for k, v in changes])
    assert not result.successful and 'mechanism.' in result.reason
    cycles(node, 2)
    assert node.controller.mechanism.name == 'pm1'
    assert_alive_and_moving(node)


@pytest.mark.parametrize(
    'name, value',
    [
        ('limits.max_velocity_m_s', [1e-7] * 3),
        ('limits.max_acceleration_m_s2', [1e-10] * 3),
        ('limits.max_jerk_m_s3', [1e-15] * 3),
    ],
)
def test_defect_2_limits_ruckig_cannot_plan_with_are_refused(node, name, value):
    result = node.set_parameters([Parameter(name, value=value)])[0]
    assert not result.successful, result
    assert_alive_and_moving(node)


def test_defect_3_a_measurement_outside_the_stroke_is_an_error_never_a_command(node):
    cycles(node, 5)
    before = commanded(node)
    lo, hi = node.controller.mechanism.stroke
    for bad in ([0.15, hi + 0.01, 0.15], [0.1, 0.1, 0.1]):
        node._on_joint_states(JointState(name=NAMES, position=bad))
        cycles(node, 5)
        assert commanded(node) == before
        level, message, _ = status(node)
        assert level == 2 and 'joint_states refused' in message and 'stroke' in message
    assert_alive_and_moving(node)  # not stuck: goals (home included) still work
    assert node.controller.home() is not None


def test_defect_3_a_node_waiting_for_joint_states_starts_only_at_a_valid_one(context):
    node = make_node(context, start_from='joint_states')
    try:
        cycles(node, 5)
        assert node.mode == WAITING and node.commands_published == 0
        level, message, _ = status(node)
        assert level == 1 and 'waiting for joint_states' in message
        goal(node, 0.1, 0.0)  # refused while nothing is known
        assert node.controller.last_rejection.limit == 'waiting'
        node._on_joint_states(JointState(name=NAMES, position=[0.2, 0.2, 0.2]))
        cycles(node, 5)
        assert node.mode == WAITING and node.commands_published == 0
        measured = node.controller.mechanism.inverse(0.05, 0.02, node.controller.mechanism.home_z)
        node._on_joint_states(JointState(name=NAMES[::-1], position=list(measured[::-1])))
        cycles(node, 1)
        assert node.mode == RUNNING
        assert commanded(node) == tuple(measured)  # the first command is where the drive is
        assert_alive_and_moving(node)
    finally:
        node.destroy_node()


def test_brake_to_rest_stops_a_moving_head_where_braking_takes_it_and_holds(node):
    """
    Every way the commands stop brakes the head to rest where its fastest stop ends, not at a goal.

    Its cycles are the node's own (at the control period, the node's clock a period on for
    each); from a move at speed the stop keeps the limits and the head holds afterwards.
    """
    mech = node.controller.mechanism
    target = mech.inverse(0.2, -0.1, mech.home_z)
    goal(node, 0.2, -0.1)
    cycles(node, 40)  # 80 ms into a move of about half a second: at speed
    assert node.controller.moving and max(map(abs, node._messages.joints.velocity)) > 0.01
    stop = node.controller.trajectory.stop_plan()
    braked_at = stop.at_time(stop.duration)[0]
    published = node.commands_published
    with own_cycles(node):
        assert node.brake_to_rest('test stop') is True
    assert not node.controller.moving and node.controller.held
    final = commanded(node)
    assert final == pytest.approx(braked_at, abs=1e-9)
    assert max(abs(a - b) for a, b in zip(final, target)) > 1e-3  # short of the goal
    # the stop went out, cycle by cycle, its last command at rest
    assert node.commands_published > published
    assert max(map(abs, node._messages.joints.velocity)) == 0.0
    goal(node, 0.0, 0.0)  # held: refused until resume
    assert node.controller.last_rejection.limit == 'held'


def test_goals_in_a_command_conflict_are_refused_with_the_conflict_named(node):
    """While another publisher commands the joints, no goal is taken (none plans behind it)."""
    cycles(node, 3)
    node.mode, node._conflict = CONFLICT, '/joint_commands has 2 publishers (/other)'
    node.controller.halt()
    before = commanded(node)
    goal(node, 0.1, 0.05)
    rejection = node.controller.last_rejection
    assert rejection.limit == 'conflict' and '/other' in str(rejection)
    assert not node.controller.moving
    cycles(node, 5)
    assert commanded(node) == before
    assert node._rejection.limit == 'conflict' and '/other' in node._rejection.reason


def test_another_commander_found_while_waiting_keeps_the_node_from_starting(context):
    """
    A node waiting for joint_states that finds another publisher on its commands does not start.

    Otherwise the first valid measurement would start it commanding beside the other one, until
    the next check a conflict-check period later.
    """
    import time

    import rclpy

    node = make_node(context, start_from='joint_states')
    intruder = rclpy.create_node('intruder', context=node.context)
    try:
        intruder.create_publisher(JointState, 'joint_commands', 10)
        for _ in range(500):  # the graph learns of it (a condition, not a time, is waited for)
            if node.count_publishers('/joint_commands') == 2:
                break
            time.sleep(0.01)
        cycles(node, 10)  # checked every 10th cycle at 500 Hz
        assert node.mode == CONFLICT
        mech = node.controller.mechanism
        node._on_joint_states(JointState(name=NAMES, position=list(mech.inverse(*mech.home))))
        cycles(node, 10)
        assert node.mode == CONFLICT and node.commands_published == 0
    finally:
        intruder.destroy_node()
        node.destroy_node()


def test_a_refused_measurement_is_no_place_to_restart_from_after_a_conflict(context):
    """
    The last valid measurement before a refused one is stale: a resume after a conflict waits.

    A drive that reports nonsense has said nothing about where it is now; starting over at the
    reading before it would command from a place the joints may have left.
    """
    node = make_node(context, start_from='joint_states')
    try:
        mech = node.controller.mechanism
        node._on_joint_states(JointState(name=NAMES, position=list(mech.inverse(*mech.home))))
        cycles(node, 2)
        assert node.mode == RUNNING
        lo, hi = mech.stroke
        node._on_joint_states(JointState(name=NAMES, position=[0.15, hi + 0.01, 0.15]))
        node.mode, node._conflict = CONFLICT, 'another publisher (gone since)'
        response = node._on_resume(Trigger.Request(), Trigger.Response())
        assert response.success and node.mode == WAITING, response.message
        valid = list(mech.inverse(0.02, 0.0, mech.home_z))
        node._on_joint_states(JointState(name=NAMES, position=valid))
        cycles(node, 1)
        assert node.mode == RUNNING and commanded(node) == tuple(valid)
    finally:
        node.destroy_node()


def test_defect_4_a_stroke_that_excludes_the_sliders_is_refused(node):
    cycles(node, 2)
    home = commanded(node)
    result = node.set_parameters([Parameter('limits.stroke_m', value=[0.16, 0.19])])[0]
    assert not result.successful and 'excludes the sliders' in result.reason
    assert 'leg' in result.reason
    assert node.set_parameters([Parameter('limits.stroke_m', value=[0.12, 0.18])])[0].successful
    cycles(node, 2)
    assert node.controller.mechanism.stroke == (0.12, 0.18) and commanded(node) == home
    assert_alive_and_moving(node)


def test_defect_4_a_change_staged_mid_move_waits_until_the_sliders_are_inside(node):
    goal(node, 0.25, 0.0)
    cycles(node, 10)
    # inside the new stroke now and at the target, so accepted; it applies at rest
    target = node.controller.trajectory.target
    lo, hi = min(target + commanded(node)) - 0.002, max(target + commanded(node)) + 0.002
    assert node.set_parameters([Parameter('limits.stroke_m', value=[lo, hi])])[0].successful
    cycles(node, 2)
    assert node.controller.pending_configuration
    assert 'rest' in status(node)[2]['pending_parameters']
    cycles(node, 800)
    assert not node.controller.pending_configuration
    assert node.controller.mechanism.stroke == pytest.approx((lo, hi))


def test_defect_5_duplicate_joint_names_with_different_values_are_refused(context):
    node = make_node(context, start_from='joint_states')
    try:
        home = node.controller.home_joints()
        node._on_joint_states(
            JointState(name=NAMES + ['slider_2'], position=list(home) + [home[1] + 0.01])
        )
        cycles(node, 3)
        assert node.mode == WAITING
        level, message, _ = status(node)
        assert level == 2 and "lists 'slider_2' twice" in message
    finally:
        node.destroy_node()


def test_defect_7_integers_for_doubles_at_start_and_at_runtime(context):
    node = make_node(context, control_rate_hz=250, **{'limits.max_velocity_m_s': [1, 1, 1]})
    try:
        assert node.get_parameter('control_rate_hz').value == 250.0
        assert node.get_parameter('limits.max_velocity_m_s').value == [1.0, 1.0, 1.0]
        result = node.set_parameters([Parameter('control_rate_hz', value=100)])[0]
        assert result.successful, result.reason
        assert node.get_parameter('control_rate_hz').value == 100.0
        result = node.set_parameters([Parameter('control_rate_hz', value='fast')])[0]
        assert not result.successful
    finally:
        node.destroy_node()


def test_defect_7_unknown_parameters_are_refused_at_start(context):
    with pytest.raises(ConfigError) as err:
        make_node(context, control_rate_hs=100.0)
    assert "did you mean 'control_rate_hz'" in str(err.value)
    with pytest.raises(ConfigError):
        make_node(context, control_rate_hz='fast')


def test_an_unknown_name_at_runtime_is_refused_with_the_nearest_known_one(node):
    """The name rclpy refused with only 'Invalid access to undeclared parameter(s): []'."""
    from prs3_ros.node import UnknownParameter

    with pytest.raises(UnknownParameter) as err:
        node.set_parameters([Parameter('control_rate_hs', value=100.0)])
    assert str(err.value).startswith(
        "unknown parameter 'control_rate_hs' (did you mean 'control_rate_hz'?); known: "
    )
    assert node.get_parameter('control_rate_hz').value == 500.0


def test_a_fit_window_range_upside_down_is_one_refusal_at_start_up_and_at_runtime(context, node):
    """It raised TypeError (a ConfigError without its parameter): a traceback, exit 1."""
    words = 'stream.max_fit_window_s (0.02 s) must be at least stream.fit_window_s (0.03 s)'
    with pytest.raises(ConfigError) as err:
        make_node(context, **{'stream.max_fit_window_s': 0.02})
    assert str(err.value).startswith(words)
    assert err.value.parameter == 'stream.max_fit_window_s'
    result = node.set_parameters([Parameter('stream.max_fit_window_s', value=0.02)])[0]
    assert not result.successful and result.reason.startswith(words), result.reason
    both = [
        Parameter('stream.fit_window_s', value=0.01),
        Parameter('stream.max_fit_window_s', value=0.02),
    ]
    assert node.set_parameters_atomically(both).successful  # together they are valid
    assert node.controller.tracker.settings.max_fit_window_s == 0.02


def test_read_only_parameters_cannot_change_at_runtime(node):
    for name, value in (('axes', 'head_xy'), ('start_from', 'joint_states')):
        assert not node.set_parameters([Parameter(name, value=value)])[0].successful


def call(node, handler):
    return handler(Trigger.Request(), Trigger.Response())


def test_hold_brakes_within_limits_refuses_goals_until_resume(node):
    goal(node, 0.25, -0.1)
    cycles(node, 60)
    assert max(map(abs, node._messages.joints.velocity)) > 0.01
    assert call(node, node._on_hold).success
    cycles(node, 300)
    assert max(map(abs, node._messages.joints.velocity)) == 0.0
    stopped = commanded(node)
    goal(node, 0.0, 0.0)
    assert node.controller.last_rejection.limit == 'held'
    cycles(node, 10)
    assert commanded(node) == stopped
    assert node.controller.refused_while_held == 1
    status = node.diagnostics_msg().status[0]
    assert status.level == DiagnosticStatus.WARN  # refused while held: expected, not an ERROR
    assert status.message == 'holding: hold service (1 goals refused while held)'
    # home while held moves home and keeps holding: goals refused until resume
    assert call(node, node._on_home).success
    cycles(node, 600)
    home = node.controller.home_joints()
    assert max(abs(a - b) for a, b in zip(commanded(node), home)) < 1e-9
    assert node._in_position is True
    goal(node, 0.1, 0.0)
    assert node.controller.last_rejection.limit == 'held'
    assert call(node, node._on_resume).success
    goal(node, 0.1, 0.0)
    assert node.controller.last_rejection is None and node.controller.goals_accepted == 3


def test_in_position_is_latched_and_follows_the_goal(node):
    cycles(node, 3)
    assert node._in_position is False  # nothing asked yet
    goal(node, 0.1, 0.1)
    cycles(node, 5)
    assert node._in_position is False
    cycles(node, 600)
    assert node._in_position is True
    # a measured drive far from the goal keeps it false
    far = [v + 1e-3 for v in commanded(node)]
    node._on_joint_states(JointState(name=NAMES, position=far))
    cycles(node, 2)
    assert node._in_position is False
