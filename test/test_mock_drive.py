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

"""``prs3_mock_drive`` in process: its start position, then each command as the measured state."""

from pathlib import Path

from prs3_ros import mock_drive
from prs3_ros.config import load_parameters, mechanism_from_params
from prs3_ros.mock_drive import MockDrive
import pytest
from ros_probe import domain_id, REPO
from sensor_msgs.msg import JointState


@pytest.fixture
def default_context():
    """Initialise rclpy's default context for the drive's node (it takes none); shut it down."""
    import rclpy

    rclpy.init(domain_id=domain_id(62))
    yield
    rclpy.try_shutdown()


def recorded(node: MockDrive) -> list:
    """Make ``node`` record what it publishes: (stamp ns, names, positions, velocities)."""
    sent = []

    def publish(msg):
        stamp = msg.header.stamp.sec * 1_000_000_000 + msg.header.stamp.nanosec
        sent.append((stamp, list(msg.name), list(msg.position), list(msg.velocity)))

    node.pub.publish = publish
    return sent


def built_by_main(monkeypatch, *argv: str) -> MockDrive:
    """Return the node ``prs3_mock_drive argv`` would run."""
    built = []

    def run(name, ros_args, make_node, until=None):
        built.append(make_node())
        return 0

    monkeypatch.setattr(mock_drive, 'run', run)
    assert mock_drive.main(list(argv)) == 0
    return built[0]


def test_the_drive_reports_its_start_then_each_command_by_joint_name(default_context):
    """Commands in any order, naming some joints, without velocities or short: taken by name."""
    node = MockDrive(['a', 'b', 'c'], [0.1, 0.2, 0.3], 250.0)
    sent = recorded(node)
    try:
        assert [t.timer_period_ns for t in node.timers] == [4_000_000]
        assert node.pub.topic_name == '/joint_states'
        before = node.get_clock().now().nanoseconds
        node.publish()
        after = node.get_clock().now().nanoseconds
        assert before <= sent[-1][0] <= after  # stamped now
        assert sent[-1][1:] == (['a', 'b', 'c'], [0.1, 0.2, 0.3], [0.0, 0.0, 0.0])
        node.on_command(
            JointState(name=['c', 'x', 'a'], position=[3.0, 9.0, 1.0], velocity=[-3.0, 9.0, -1.0])
        )
        node.publish()
        assert sent[-1][2:] == ([1.0, 0.2, 3.0], [-1.0, 0.0, -3.0])
        node.on_command(JointState(name=['b'], position=[2.0]))  # no velocities: at rest
        node.publish()
        assert sent[-1][2:] == ([1.0, 2.0, 3.0], [-1.0, 0.0, -3.0])
        # a position list shorter than the names: the unpositioned joint keeps its state
        node.on_command(JointState(name=['b', 'a'], position=[2.5], velocity=[0.5, 7.0]))
        node.publish()
        assert sent[-1][2:] == ([1.0, 2.5, 3.0], [-1.0, 0.5, -3.0])
        # a velocity list shorter than the positions: the joint without one at rest
        node.on_command(JointState(name=['c', 'a'], position=[3.5, 1.5], velocity=[0.25]))
        node.publish()
        assert sent[-1][2:] == ([1.5, 2.5, 3.5], [0.0, 0.5, 0.25])
        assert all(stamp > 0 for stamp, *_ in sent)
        assert [s for s, *_ in sent] == sorted(s for s, *_ in sent)
    finally:
        node.destroy_node()


def test_main_starts_the_drive_at_the_configs_home_in_its_joint_order(
    default_context, monkeypatch, tmp_path
):
    """Home sliders, X = Y = 0 first with head_xy (mid-travel where 0 is outside); at 250 Hz."""
    pm1 = load_parameters(REPO / 'config' / 'pm1.yaml')
    mech = mechanism_from_params(pm1)
    home = list(mech.inverse_tuple(*mech.home))
    node = built_by_main(monkeypatch, '--config', str(REPO / 'config' / 'pm1.yaml'))
    try:
        assert node.names == ['slider_1', 'slider_2', 'slider_3']
        assert node.position == pytest.approx(home, abs=1e-12)
        assert [t.timer_period_ns for t in node.timers] == [4_000_000]
    finally:
        node.destroy_node()
    xy = Path(REPO / 'config' / 'pm1_xy.yaml').read_text()
    xy_mech = mechanism_from_params(load_parameters(REPO / 'config' / 'pm1_xy.yaml'))
    xy_home = list(xy_mech.inverse_tuple(*xy_mech.home))
    shifted = tmp_path / 'shifted.yaml'
    travel = 'xy_travel_m: [-0.3, 0.3, -0.3, 0.3]'
    assert xy.count(travel) == 1
    shifted.write_text(xy.replace(travel, 'xy_travel_m: [0, 0.6, 0.1, 0.5]'))
    for config, x, y in ((REPO / 'config' / 'pm1_xy.yaml', 0.0, 0.0), (shifted, 0.0, 0.3)):
        node = built_by_main(monkeypatch, '--config', str(config), '--rate-hz', '100')
        try:
            assert node.names == ['axis_x', 'axis_y', 'slider_1', 'slider_2', 'slider_3']
            assert node.position == pytest.approx([x, y, *xy_home], abs=1e-12), config
            assert [t.timer_period_ns for t in node.timers] == [10_000_000]
        finally:
            node.destroy_node()
    node = built_by_main(monkeypatch, '--start', '0.12', '0.13', '0.14')
    try:
        assert node.position == [0.12, 0.13, 0.14]
    finally:
        node.destroy_node()


@pytest.mark.parametrize(
    'argv, said',
    [
        (['--start', '0.12', '0.13'], '--start needs 3 values (slider_1, slider_2, slider_3)'),
        (['--start', '0.12', '0.13', '0.14', '0.15'], '--start needs 3 values'),
        (['--rate-hz', '0'], '--rate-hz must be positive'),
        (['--rate-hz', 'nan'], '--rate-hz must be positive'),
    ],
)
def test_main_refuses_a_start_of_the_wrong_length_and_a_rate_not_positive(
    monkeypatch, capsys, argv, said
):
    """Exit code 2 and the reason, before any node is made."""
    monkeypatch.setattr(mock_drive, 'run', lambda *a, **k: pytest.fail('a node was made'))
    with pytest.raises(SystemExit) as exc:
        mock_drive.main(argv)
    assert exc.value.code == 2
    assert said in capsys.readouterr().err
