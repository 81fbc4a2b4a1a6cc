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

"""``prs3_echo``'s line, in process: what it prints, when, and when it stops."""

import contextlib
import io
import types

from diagnostic_msgs.msg import DiagnosticArray, DiagnosticStatus, KeyValue
from prs3_ros import echo
from prs3_ros.echo import Monitor
import pytest
from sensor_msgs.msg import JointState

HEAD = '/prs3_kinematics: spindle head'
LOOP = '/prs3_kinematics: control loop'


def status(name: str, level: bytes, message: str, **values) -> DiagnosticStatus:
    """Return one status as the node publishes it."""
    st = DiagnosticStatus(name=name, level=level, message=message)
    st.values = [KeyValue(key=k, value=v) for k, v in values.items()]
    return st


def diagnostics(*statuses: DiagnosticStatus) -> DiagnosticArray:
    """Return a /diagnostics message holding these statuses."""
    return DiagnosticArray(status=list(statuses))


def lines_of(node: Monitor, commands) -> list[str]:
    """Return the lines ``node`` prints for these joint commands (positions, velocities)."""
    out = io.StringIO()
    with contextlib.redirect_stdout(out):
        for position, velocity in commands:
            node.on_joints(JointState(position=position, velocity=velocity))
    return out.getvalue().splitlines()


def test_a_line_every_nth_command_numbered_by_it_and_five_joints_labelled_as_axes(context):
    """``--every 3``: commands 3 and 6 of 7 printed as ``#3`` and ``#6``; X Y first for five."""
    node = Monitor(3, context=context)
    try:
        three = ([0.1, 0.2, 0.15], [0.0, 0.001, -0.002])
        lines = lines_of(node, [three] * 7)
        assert [ln.split(' d[mm] ')[0] for ln in lines] == ['#     3', '#     6']
        assert lines[0].startswith('#     3 d[mm]  100.000  200.000  150.000 | v[mm/s]    0.00')
        five = ([0.01, -0.02, 0.1, 0.2, 0.15], [0.0] * 5)
        (line,) = lines_of(node, [five] * 3)
        assert line.startswith('#     9 X Y d[mm]   10.000  -20.000  100.000  200.000  150.000 |')
    finally:
        node.destroy_node()


def test_a_warning_leaves_the_line_once_the_head_and_its_loop_are_ok_again(context):
    """The head's reason and the loop's warning go when they report OK; STALE is told apart."""
    node = Monitor(1, context=context)
    command = ([0.1, 0.2, 0.15], [0.0] * 3)
    try:
        node.on_diag(
            diagnostics(
                status(HEAD, DiagnosticStatus.WARN, 'goal rejected: tilt', goals_rejected='2'),
                status(LOOP, DiagnosticStatus.WARN, '9 of the last 2000 cycles late'),
            )
        )
        (line,) = lines_of(node, [command])
        assert line.endswith(
            '| refused 2 | WARN: goal rejected: tilt | loop WARN: 9 of the last 2000 cycles late'
        ), line
        node.on_diag(
            diagnostics(
                status(HEAD, DiagnosticStatus.OK, 'tracking', goals_rejected='2'),
                status(LOOP, DiagnosticStatus.OK, 'on time'),
            )
        )
        (line,) = lines_of(node, [command])
        assert line.endswith('| refused 2 | OK'), line
        node.on_diag(
            diagnostics(status(HEAD, DiagnosticStatus.STALE, 'no joint_states for 1.0 s'))
        )
        (line,) = lines_of(node, [command])
        assert line.endswith('| refused 2 | STALE: no joint_states for 1.0 s'), line
    finally:
        node.destroy_node()


def test_main_takes_every_at_least_1_and_stops_its_duration_after_the_first_command(
    context, monkeypatch
):
    """``--every 0`` prints every command; ``--duration-s`` counts from the first command."""
    clock = [100.0]
    monkeypatch.setattr(echo, 'time', types.SimpleNamespace(monotonic=lambda: clock[0]))
    monkeypatch.setattr(echo, 'Monitor', lambda every: Monitor(every, context=context))
    built = []

    def run(name, ros_args, make_node, until=None):
        built.append((make_node(), until))
        return 0

    monkeypatch.setattr(echo, 'run', run)
    assert echo.main([]) == 0
    assert echo.main(['--every', '0', '--duration-s', '2']) == 0
    (default, _), (node, done) = built
    try:
        assert default.every == 50
        assert node.every == 1
        assert not done(node)  # no command yet: no end, however long it waits
        clock[0] = 500.0
        assert not done(node)
        command = ([0.1, 0.2, 0.15], [0.0] * 3)
        assert len(lines_of(node, [command])) == 1
        clock[0] = 501.9
        assert len(lines_of(node, [command])) == 1
        assert not done(node)
        clock[0] = 502.0
        assert done(node)  # 2 s after the first command, not after the last
    finally:
        default.destroy_node()
        node.destroy_node()


@pytest.mark.parametrize('duration', ['0', '0.0'])
def test_main_without_a_duration_runs_until_stopped(context, monkeypatch, duration):
    """``--duration-s 0`` (the default) never ends the loop by itself."""
    clock = [100.0]
    monkeypatch.setattr(echo, 'time', types.SimpleNamespace(monotonic=lambda: clock[0]))
    monkeypatch.setattr(echo, 'Monitor', lambda every: Monitor(every, context=context))
    built = []
    monkeypatch.setattr(
        echo, 'run', lambda name, argv, make, until=None: built.append((make(), until)) or 0
    )
    assert echo.main(['--duration-s', duration]) == 0
    node, done = built[0]
    try:
        lines_of(node, [([0.1, 0.2, 0.15], [0.0] * 3)])
        clock[0] = 1e9
        assert not done(node)
    finally:
        node.destroy_node()
