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
A fuzz test over DDS: many kinds of malformed goals, measured states and parameter changes.

One node process takes all of it, interleaved with valid goals, from a seeded random order. At
the end it must be alive, have published nothing non-finite, outside the stroke or beyond its
velocity limit, reach a valid goal, and exit 0.
"""

import math
import random

from geometry_msgs.msg import PoseStamped
import numpy as np
from prs3_ros.config import load_parameters, mechanism_from_params, motion_limits_from_params
from prs3_ros.conversions import pose_goal_msg, pose_msg, quaternion_from_angles
from rcl_interfaces.msg import ParameterType, ParameterValue
from ros_probe import domain_id, REPO, running_node
from sensor_msgs.msg import JointState

CONFIG = REPO / 'config' / 'pm1.yaml'
MECH = mechanism_from_params(load_parameters(CONFIG))
LIMITS = motion_limits_from_params(load_parameters(CONFIG))
NAMES = ['slider_1', 'slider_2', 'slider_3']
NODE = '/prs3_kinematics'


def goal(psi=0.1, theta=-0.05, dz=0.0):
    return pose_goal_msg(psi, theta, MECH.home_z + dz, frame_id='prs3_base')


def broken_goals():
    """Yield (name, PoseStamped) for every way a goal can be wrong."""
    for field in ('x', 'y', 'z'):
        for value in (math.nan, math.inf, -math.inf, 1e308):
            m = goal()
            setattr(m.pose.position, field, value)
            yield f'position.{field}={value}', m
    for field in ('x', 'y', 'z', 'w'):
        for value in (math.nan, math.inf, 1e308, 5e-324):
            m = goal()
            setattr(m.pose.orientation, field, value)
            yield f'orientation.{field}={value}', m
    zero = goal()
    zero.pose.orientation.x = zero.pose.orientation.y = zero.pose.orientation.z = 0.0
    zero.pose.orientation.w = 0.0
    yield 'zero quaternion', zero
    big = goal()
    big.pose.orientation.w *= 2.0
    yield 'quaternion norm 2', big
    down = pose_msg(
        (0.0, 0.0, MECH.home_z), quaternion_from_angles(0.0, 3.0, 0.0), frame_id='prs3_base'
    )
    yield 'tool axis pointing down', down
    for frame in ('', 'prs3_machine', 'x' * 10_000):
        m = goal()
        m.header.frame_id = frame
        yield f'frame {frame[:12]!r}', m
    yield 'tilt beyond limit', goal(MECH.tilt_max[0] + 0.01, 0.0)
    yield 'tilt far beyond', goal(1.5, -1.5)
    yield 'unreachable height', goal(0.0, 0.0, 0.5)
    yield 'below the stroke', goal(0.0, 0.0, -0.1)
    yield 'corner outside the workspace', goal(0.5, 0.5)


def broken_joint_states():
    home = list(MECH.inverse_tuple(*MECH.home))
    lo, hi = MECH.stroke
    yield 'empty', JointState()
    yield 'names only', JointState(name=NAMES)
    yield 'nan', JointState(name=NAMES, position=[math.nan, 0.15, 0.15])
    yield 'inf', JointState(name=NAMES, position=[0.15, math.inf, 0.15])
    yield 'outside the stroke', JointState(name=NAMES, position=[hi + 0.01, 0.15, 0.15])
    yield 'all below', JointState(name=NAMES, position=[lo - 0.05] * 3)
    yield (
        'duplicate, conflicting',
        JointState(name=NAMES + ['slider_1'], position=home + [home[0] + 0.01]),
    )
    yield 'partial', JointState(name=NAMES[:2], position=home[:2])
    yield 'other joints', JointState(name=['elbow', 'wrist'], position=[1.0, 2.0])
    yield (
        'a thousand joints',
        JointState(name=[f'j{i}' for i in range(1000)] + NAMES, position=[0.0] * 1000 + home),
    )


def pv(kind, **value):
    return ParameterValue(type=kind, **value)


T = ParameterType


def broken_parameters():
    """Yield (name, parameter, value) refused by the node or by rclpy."""
    yield 'string for double', 'control_rate_hz', pv(T.PARAMETER_STRING, string_value='fast')
    yield 'bool for array', 'limits.stroke_m', pv(T.PARAMETER_BOOL, bool_value=True)
    yield 'double for string', 'base_frame', pv(T.PARAMETER_DOUBLE, double_value=1.0)
    yield 'nan rate', 'control_rate_hz', pv(T.PARAMETER_DOUBLE, double_value=math.nan)
    yield 'inf rate', 'control_rate_hz', pv(T.PARAMETER_DOUBLE, double_value=math.inf)
    yield 'rate out of range', 'control_rate_hz', pv(T.PARAMETER_DOUBLE, double_value=1e6)
    yield (
        'negative velocity',
        'limits.max_velocity_m_s',
        pv(T.PARAMETER_DOUBLE_ARRAY, double_array_value=[0.1, -0.1, 0.1]),
    )
    yield (
        'zero jerk',
        'limits.max_jerk_m_s3',
        pv(T.PARAMETER_DOUBLE_ARRAY, double_array_value=[0.0] * 3),
    )
    yield (
        'tiny velocity',
        'limits.max_velocity_m_s',
        pv(T.PARAMETER_DOUBLE_ARRAY, double_array_value=[1e-7] * 3),
    )
    yield (
        'tiny acceleration',
        'limits.max_acceleration_m_s2',
        pv(T.PARAMETER_DOUBLE_ARRAY, double_array_value=[1e-10] * 3),
    )
    yield (
        'wrong size',
        'limits.max_velocity_m_s',
        pv(T.PARAMETER_DOUBLE_ARRAY, double_array_value=[0.1] * 2),
    )
    yield 'empty array', 'limits.stroke_m', pv(T.PARAMETER_DOUBLE_ARRAY, double_array_value=[])
    yield (
        'stroke reversed',
        'limits.stroke_m',
        pv(T.PARAMETER_DOUBLE_ARRAY, double_array_value=[0.2, 0.1]),
    )
    yield (
        'stroke excludes sliders',
        'limits.stroke_m',
        pv(T.PARAMETER_DOUBLE_ARRAY, double_array_value=[0.17, 0.19]),
    )
    yield 'huge R', 'mechanism.pm1.R_m', pv(T.PARAMETER_DOUBLE, double_value=1e308)
    yield 'negative r', 'mechanism.pm1.r_m', pv(T.PARAMETER_DOUBLE, double_value=-1e308)
    yield 'tiny link', 'mechanism.leg_length_m', pv(T.PARAMETER_DOUBLE, double_value=1e-3)
    yield 'unknown preset', 'mechanism.preset', pv(T.PARAMETER_STRING, string_value='pm3')
    yield 'unknown mode', 'mechanism.mode', pv(T.PARAMETER_STRING, string_value='sideways')
    yield 'read-only axes', 'axes', pv(T.PARAMETER_STRING, string_value='head_xy')
    yield 'read-only start', 'start_from', pv(T.PARAMETER_STRING, string_value='home')
    yield 'undeclared', 'control_rate_hs', pv(T.PARAMETER_DOUBLE, double_value=100.0)
    yield (
        'duplicate joint names',
        'joint_names',
        pv(T.PARAMETER_STRING_ARRAY, string_array_value=['a', 'a', 'b']),
    )
    yield 'bad output type', 'command_out_type', pv(T.PARAMETER_STRING, string_value='Twist')
    yield 'empty frame', 'base_frame', pv(T.PARAMETER_STRING, string_value='')
    yield 'cone nan', 'limits.cone_max_rad', pv(T.PARAMETER_DOUBLE, double_value=math.nan)
    yield (
        'tilt zero',
        'limits.tilt_max_rad',
        pv(T.PARAMETER_DOUBLE_ARRAY, double_array_value=[0.0, 0.0]),
    )


def test_fuzz_goals_states_and_parameters_over_dds(tmp_path):
    domain = domain_id(80)
    log = tmp_path / 'node.log'
    with running_node(CONFIG, domain, log) as (proc, probe):
        tool_pub = probe.node.create_publisher(PoseStamped, 'tool_goal', 100)
        probe.wait_for(
            lambda: probe.joint_state_pub.get_subscription_count() > 0,
            10.0,
            'the joint_states subscription',
        )
        cases = [('goal', n, m) for n, m in broken_goals()]
        cases += [('state', n, m) for n, m in broken_joint_states()]
        cases += [('param', n, (p, v)) for n, p, v in broken_parameters()]
        cases += [('tool', 'tool goal in head mode', goal())]
        cases = cases * 3
        rng = random.Random(2026)
        rng.shuffle(cases)
        accepted = []
        for i, (kind, name, payload) in enumerate(cases):
            if i % 7 == 0:  # valid goals among the abuse keep the head moving
                probe.goal_pub.publish(goal(rng.uniform(-0.2, 0.2), rng.uniform(-0.2, 0.2)))
            if kind == 'goal':
                probe.goal_pub.publish(payload)
            elif kind == 'state':
                probe.joint_state_pub.publish(payload)
            elif kind == 'tool':
                tool_pub.publish(payload)
            else:
                result = probe.set_param(NODE, *payload)
                if result.successful:
                    accepted.append(name)
        assert not accepted, f'accepted bad parameters: {accepted}'
        assert proc.poll() is None, log.read_text()[-3000:]
        target = tuple(MECH.inverse(-0.1, 0.08, MECH.home_z))
        probe.goal_pub.publish(goal(-0.1, 0.08))
        probe.wait_for(lambda: probe.settled(target), 20.0, 'the last valid goal')
        joints, offsets, _, diags = probe.snapshot()
        pos = np.array([j[1] for j in joints])
        vel = np.array([j[2] for j in joints])
        assert np.isfinite(pos).all() and np.isfinite(vel).all()
        assert (pos >= MECH.stroke[0]).all() and (pos <= MECH.stroke[1]).all()
        assert (np.abs(vel) <= np.array(LIMITS.max_velocity) * (1 + 1e-9)).all()
        assert all(np.isfinite(v).all() for v in offsets.values())
        reasons = {d[3].get('rejected_limit') for d in diags if d[1] == 2}
        assert {'non_finite', 'quaternion', 'frame', 'tilt'} <= reasons, reasons
        assert probe.get_param(NODE, 'control_rate_hz') == 500.0  # nothing bad stuck
        assert probe.get_param(NODE, 'limits.stroke_m') == [0.105, 0.195]
