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

"""The README's claims that no other test held: each checked as the README states it."""

import contextlib
import io
import math
from pathlib import Path
import re

from diagnostic_msgs.msg import DiagnosticArray, DiagnosticStatus, KeyValue
from node_harness import cycles, make_node
import numpy as np
from prs3_ros import node as node_module
from prs3_ros.config import load_parameters, machine_from_params, mechanism_from_params
from prs3_ros.controller import GoalRejected, SpindleHeadController
from prs3_ros.conversions import goal_from_pose, InvalidMessage, pose_goal_msg, pose_msg
from prs3_ros.kinematics import WorkspaceError
import pytest
from rclpy.parameter import Parameter
from references import MALFORMED_REFUSALS
from sensor_msgs.msg import JointState

REPO = Path(__file__).resolve().parents[1]
README = (REPO / 'README.md').read_text()


def test_the_tcp_table_is_what_prs3_analyze_tcp_computes():
    from prs3_ros.analysis import tcp_error_table

    rows = re.findall(
        r'^\| (-?\d+), (-?\d+) \| (-?[\d.]+) \| (-?[\d.]+) \| ([\d.]+) \| ([\d.]+) \| ([\d.]+) \| '
        r'([\de.-]+) \|$',
        README,
        flags=re.M,
    )
    assert len(rows) == 4
    machine = machine_from_params(load_parameters(REPO / 'config' / 'pm1_xy.yaml'))
    got = {(r['psi_deg'], r['theta_deg']): r for r in tcp_error_table(machine)}
    for psi, theta, px, py, lever, none, lever_only, ours in rows:
        r = got[(int(psi), int(theta))]
        for text, key in (
            (px, 'parasitic_x_mm'),
            (py, 'parasitic_y_mm'),
            (lever, 'lever_mm'),
            (none, 'error_uncompensated_mm'),
            (lever_only, 'error_lever_only_mm'),
        ):
            assert round(r[key], 3) == pytest.approx(float(text), abs=1.5e-3), (psi, theta, key)
        assert r['error_compensated_mm'] < 1e-6 and float(ours) < 1e-6


@pytest.mark.parametrize(
    'config, inside_deg, outside_deg', [('pm1.yaml', 23.0, 24.0), ('pm2.yaml', 26.5, 27.5)]
)
def test_the_tilt_squares_the_readme_gives_at_home_height(config, inside_deg, outside_deg):
    mech = mechanism_from_params(load_parameters(REPO / 'config' / config))
    z = mech.home_z

    def square(deg):
        a = math.radians(deg)
        for psi in np.linspace(-a, a, 9):
            for theta in (-a, a):
                yield psi, theta
                yield theta, psi

    for psi, theta in square(inside_deg):  # the whole edge of the square, not only its corners
        mech.inverse(psi, theta, z)
    misses = 0
    for psi, theta in square(outside_deg):
        try:
            mech.inverse(psi, theta, z)
        except WorkspaceError as exc:
            assert exc.limit == 'stroke'
            misses += 1
    assert misses > 0
    if config == 'pm1.yaml':  # +-30 degrees in each tilt alone
        for a in (-math.radians(30.0), math.radians(30.0)):
            mech.inverse(a, 0.0, z)
            mech.inverse(0.0, a, z)


def test_a_warning_near_a_singularity(context, monkeypatch):
    node = make_node(context)
    try:
        cycles(node, 5)
        status = node.diagnostics_msg().status[0]
        assert 'singularity' not in status.message
        cond = float({kv.key: kv.value for kv in status.values}['condition_number'])
        monkeypatch.setattr(node_module, 'SINGULARITY_CONDITION_THRESHOLD', 0.5 * cond)
        status = node.diagnostics_msg().status[0]
        level = status.level if isinstance(status.level, int) else ord(status.level)
        assert level == ord(DiagnosticStatus.WARN)
        assert 'near a singularity: condition number' in status.message
    finally:
        node.destroy_node()


def test_runtime_changes_of_rates_and_the_command_topic(context):
    node = make_node(context, command_out_type='Float64MultiArray')
    try:
        assert node.set_parameters([Parameter('control_rate_hz', value=250.0)])[0].successful
        cycles(node)  # staged changes are applied between cycles
        assert node._period_ns == 4_000_000
        assert node.controller.joints.cycle_time_s == pytest.approx(0.004)
        assert node._timer.timer_period_ns == 4_000_000
        node.destroy_timer(node._timer)  # the test drives the cycles
        assert node.set_parameters([Parameter('command_out_topic', value='other_cmd')])[
            0
        ].successful
        cycles(node)
        assert node._pub_command.topic_name == '/other_cmd'
        # diagnostics at 2 Hz instead of 10: count them over 4 s of cycles at 250 Hz
        assert node.set_parameters([Parameter('diagnostics_rate_hz', value=2.0)])[0].successful
        seen = []
        real = node._pub_diag

        class Recorder:
            topic_name = real.topic_name

            def publish(self, msg):
                if msg.status[0].name.endswith('spindle head'):
                    seen.append(node.sim_clock.ns)

        node._pub_diag = Recorder()
        node.sim_clock.ns += 1_000_000_000  # the next is due now
        for _ in range(1000):
            node.sim_clock.ns += 4_000_000
            node._on_cycle()
        assert 8 <= len(seen) <= 10, len(seen)
    finally:
        node.destroy_node()


def test_prs3_echo_prints_the_commanded_sliders_and_the_parasitic_offset(context):
    from prs3_ros.echo import Monitor

    node = Monitor(2, context=context)
    try:
        offset = pose_msg(
            (130.5e-6, 792.8e-6, 0.0), (0.0, 0.0, math.sin(-0.8155e-3), 1.0), frame_id='prs3_base'
        )
        node.on_offset(offset)
        diag = DiagnosticArray()
        reason = (
            'goal rejected: tilt psi 0.723598776 rad beyond limit 0.523598776 rad (the limit '
            'a user needs to read whole)'
        )
        st = DiagnosticStatus(
            name='/head1/prs3_kinematics: spindle head',
            level=DiagnosticStatus.WARN,
            message=reason,
        )
        st.values = [KeyValue(key='goals_rejected', value='3')]
        loop = DiagnosticStatus(
            name='/head1/prs3_kinematics: control loop',
            level=DiagnosticStatus.WARN,
            message='198 of the last 2000 cycles late (> 1.5 periods): see realtime_priority',
        )
        diag.status = [st, loop]
        node.on_diag(diag)
        out = io.StringIO()
        with contextlib.redirect_stdout(out):
            for k in range(4):
                msg = JointState()
                msg.position = [0.135989, 0.163433, 0.151030]
                msg.velocity = [0.00981, 0.01540, -0.02535]
                node.on_joints(msg)
        lines = out.getvalue().splitlines()
        assert len(lines) == 2  # one line every 2 commands
        line = lines[0]
        assert 'd[mm]  135.989  163.433  151.030' in line
        assert 'v[mm/s]    9.81   15.40  -25.35' in line
        assert 'parasitic x    130.5 um y    792.8 um phi  -1.631 mrad' in line
        # the whole message (it was cut at 70 characters, mid-word), the refusals counted, and
        # the loop's own warning apart from the head's
        assert line.endswith(
            f'| refused 3 | WARN: {reason} | loop WARN: 198 of the last 2000 cycles late '
            '(> 1.5 periods): see realtime_priority'
        ), line
    finally:
        node.destroy_node()


def test_the_mock_step_pattern_and_its_malformed_goals_are_refused_with_the_reason(context):
    from prs3_ros.mock_cnc import build_parser, malformed, MALFORMED_KINDS, MockCnc

    mech = mechanism_from_params(load_parameters(REPO / 'config' / 'pm1.yaml'))
    args = build_parser().parse_args(['--pattern', 'step', '--psi', '0.15', '--theta', '-0.1'])
    mock = MockCnc(args, mech, context=context)
    sent = []
    mock.pub.publish = sent.append
    try:
        for _ in range(3):
            mock.tick()
    finally:
        mock.destroy_node()
    goals = [goal_from_pose(m, base_frame='prs3_base') for m in sent]
    np.testing.assert_allclose([g[:2] for g in goals], [(0.15, -0.1), (-0.15, 0.1), (0.15, -0.1)])
    ctl = SpindleHeadController(mech, load_limits(), cycle_time_s=0.002)
    good = pose_goal_msg(0.1, 0.05, mech.home_z, frame_id='prs3_base')
    assert set(MALFORMED_REFUSALS) == set(MALFORMED_KINDS)
    for kind, limit in MALFORMED_REFUSALS.items():
        bad = malformed(kind, pose_goal_msg(0.1, 0.05, mech.home_z, frame_id='prs3_base'), mech)
        with pytest.raises((InvalidMessage, GoalRejected)) as err:
            ctl.submit(*goal_from_pose(bad, base_frame='prs3_base'))
        assert err.value.limit == limit, (kind, err.value.limit)
    ctl.submit(*goal_from_pose(good, base_frame='prs3_base'))  # and a good one is taken


def load_limits():
    from prs3_ros.config import motion_limits_from_params

    return motion_limits_from_params(load_parameters(REPO / 'config' / 'pm1.yaml'))
