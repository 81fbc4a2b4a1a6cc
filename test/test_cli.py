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
The node driven with the real ros2 CLI, as its users drive it.

``ros2 topic echo`` of the compensated joint topics, ``ros2 param set``, ``ros2 service call`` of
hold / resume / home, ``ros2 topic pub`` of a goal, ``ros2 lifecycle set``, and ``ros2 launch``.
Skipped where the ros2 CLI is missing (``../shared/launch-jazzy`` installs it; ``ros2 launch`` also
needs a sourced colcon install of the package), with the same behaviour covered by the probe-based
process tests.
"""

import os
import shutil
import signal
import subprocess
import sys
import time

from launch_support import LAUNCH_MISSING
import pytest
from ros_probe import domain_id, REPO, ros_env, start_head, stop
import yaml

ROS2 = shutil.which('ros2', path=os.path.dirname(sys.executable)) or shutil.which('ros2')
pytestmark = pytest.mark.skipif(ROS2 is None, reason='the ros2 CLI is not installed')
CONFIG = REPO / 'config' / 'pm1.yaml'
NODE = '/prs3_kinematics'


def run_ros2(domain, args, timeout):
    """
    Run ``ros2 args`` once on the test's domain, from the repository; return the process.

    A ``ros2 lifecycle set`` that printed its answer and then did not exit (seen once under
    ``scripts/stress.sh``: 'Transitioning successful', then 60 s of a CLI that would not end) has
    done its job: its answer is returned, exit code 0; the tests judge the node's state after it
    with ``lifecycle get``. Any other command that does not end is a failure.
    """
    try:
        text = subprocess.run(
            [ROS2, *args],
            env=ros_env(domain),
            cwd=REPO,
            capture_output=True,
            text=True,
            timeout=timeout,
        )
    except subprocess.TimeoutExpired as exc:
        out = exc.output.decode() if isinstance(exc.output, bytes) else (exc.output or '')
        if args[:2] == ('lifecycle', 'set') and 'Transitioning successful' in out:
            return subprocess.CompletedProcess(exc.cmd, 0, out, '')
        raise
    return text


def ros2(domain, *args, timeout=60.0, check=True, within_s=60.0):
    """
    Run ``ros2 args`` on the test's domain; return its stdout.

    "Node not found" is the daemon's graph missing the node for a moment (seen on a loaded
    machine): nothing was done, so the command is run again, until ``within_s``.
    """
    deadline = time.monotonic() + within_s
    while True:
        proc = run_ros2(domain, args, timeout)
        if 'Node not found' not in proc.stderr or time.monotonic() > deadline:
            break
        time.sleep(0.5)
    if check:
        assert proc.returncode == 0, (args, proc.stdout, proc.stderr)
    return proc.stdout


def ros2_retry(domain, *args, within_s=90.0):
    """
    Run ``ros2 args`` until it succeeds (a fresh daemon may not have discovered the node yet).

    A condition with a generous deadline, not a count: on a loaded machine each try takes seconds.
    """
    deadline = time.monotonic() + within_s
    while time.monotonic() < deadline:
        proc = run_ros2(domain, args, 60.0)
        if proc.returncode == 0:
            return proc.stdout
        time.sleep(0.5)
    return ros2(domain, *args)


def echo_once(domain, topic, msg_type, *options):
    """Return the first message on ``topic`` as ``ros2 topic echo --once`` prints it (YAML)."""
    args = ['topic', 'echo', '--no-daemon', '--once', *options, topic, msg_type]
    out = ros2(domain, *args, timeout=60.0)
    return yaml.safe_load(out.split('---')[0])


def goal_yaml(psi):
    # a tilt psi about X: the tool axis (0, -sin psi, cos psi); quaternion of Rx(psi)
    import math

    return (
        '{header: {frame_id: prs3_base}, pose: {position: {z: 0.344872}, '
        f'orientation: {{x: {math.sin(psi / 2)}, w: {math.cos(psi / 2)}}}}}}}'
    )


@pytest.fixture
def node(tmp_path):
    domain = domain_id(28)
    proc = start_head('prs3_ros.node', CONFIG, domain, tmp_path / 'node.log')
    yield domain
    assert stop(proc) == 0, (tmp_path / 'node.log').read_text()[-2000:]


def test_echo_param_and_services_as_a_user_does(node):
    domain = node
    try:
        check_echo_param_and_services(domain)
    finally:
        ros2(domain, 'daemon', 'stop', check=False)


def check_echo_param_and_services(domain):
    joints = echo_once(domain, '/joint_commands', 'sensor_msgs/msg/JointState')
    assert joints['name'] == ['slider_1', 'slider_2', 'slider_3'] and len(joints['position']) == 3
    offset = echo_once(domain, '/parasitic_offset', 'geometry_msgs/msg/PoseStamped')
    assert offset['header']['frame_id'] == 'prs3_base'
    # an integer for a double parameter: accepted (ROS 2's usual 'expected DOUBLE' refusal)
    out = ros2_retry(domain, 'param', 'set', NODE, 'control_rate_hz', '250')
    assert 'successful' in out
    out = ros2(domain, 'param', 'get', NODE, 'control_rate_hz')
    assert '250.0' in out
    out = ros2(domain, 'param', 'describe', NODE, 'stream.timeout_s')
    assert 'Min value: 0.001' in out and '[s]' in out
    # hold: goals refused until resume; home moves home, held (a pause: a stream's next
    # setpoint would otherwise take the head back), and resume accepts goals again
    out = ros2(domain, 'service', 'call', f'{NODE}/hold', 'std_srvs/srv/Trigger')
    assert 'success=True' in out
    ros2(
        domain,
        'topic',
        'pub',
        '--once',
        '-w',
        '1',
        '/pose_goal',
        'geometry_msgs/msg/PoseStamped',
        goal_yaml(0.1),
    )
    out = ros2(domain, 'service', 'call', f'{NODE}/home', 'std_srvs/srv/Trigger')
    assert 'success=True' in out and 'moving home' in out
    # in_position is latched: each echo gets the last value at once; true once home is reached
    latched = ('--qos-durability', 'transient_local', '--qos-reliability', 'reliable')
    for _ in range(20):
        if echo_once(domain, '/in_position', 'std_msgs/msg/Bool', *latched)['data'] is True:
            break
    assert echo_once(domain, '/in_position', 'std_msgs/msg/Bool', *latched)['data'] is True
    out = ros2(domain, 'service', 'call', f'{NODE}/resume', 'std_srvs/srv/Trigger')
    assert 'success=True' in out


def test_lifecycle_set_drives_the_managed_node(tmp_path):
    domain = domain_id(29)
    proc = start_head('prs3_ros.lifecycle_node', CONFIG, domain, tmp_path / 'node.log')
    try:
        for _ in range(30):  # the node's services appear with discovery
            if 'unconfigured' in ros2(domain, 'lifecycle', 'get', NODE, check=False):
                break
        assert 'unconfigured' in ros2(domain, 'lifecycle', 'get', NODE)
        assert 'successful' in ros2(domain, 'lifecycle', 'set', NODE, 'configure')
        assert 'inactive' in ros2(domain, 'lifecycle', 'get', NODE)
        assert 'successful' in ros2(domain, 'lifecycle', 'set', NODE, 'activate')
        assert 'active' in ros2(domain, 'lifecycle', 'get', NODE)
        joints = echo_once(domain, '/joint_commands', 'sensor_msgs/msg/JointState')
        assert len(joints['position']) == 3
        assert 'successful' in ros2(domain, 'lifecycle', 'set', NODE, 'deactivate')
        assert 'successful' in ros2(domain, 'lifecycle', 'set', NODE, 'cleanup')
        assert 'unconfigured' in ros2(domain, 'lifecycle', 'get', NODE)
    finally:
        code = stop(proc)
        ros2(domain, 'daemon', 'stop', check=False)
    assert code == 0, (tmp_path / 'node.log').read_text()[-2000:]


@pytest.mark.skipif(LAUNCH_MISSING is not None, reason=str(LAUNCH_MISSING))
@pytest.mark.parametrize('managed', ['false', 'true'])
def test_ros2_launch_with_the_mock_runs_and_stops_cleanly(tmp_path, managed):
    domain = domain_id(30 if managed == 'false' else 31)
    log = open(tmp_path / 'launch.log', 'w')
    launch = subprocess.Popen(
        [
            ROS2,
            'launch',
            'prs3_ros',
            'spindle_head.launch.py',
            'mock:=true',
            f'managed:={managed}',
        ],
        env=ros_env(domain),
        stdout=log,
        stderr=subprocess.STDOUT,
        start_new_session=True,
    )
    try:
        if managed == 'true':  # the lifecycle node: commands only once configured and active
            assert 'successful' in ros2_retry(domain, 'lifecycle', 'set', NODE, 'configure')
            assert 'successful' in ros2(domain, 'lifecycle', 'set', NODE, 'activate')
        offset = echo_once(domain, '/parasitic_offset', 'geometry_msgs/msg/PoseStamped')
        assert offset['header']['frame_id'] == 'prs3_base'
        joints = echo_once(domain, '/joint_commands', 'sensor_msgs/msg/JointState')
        assert len(joints['velocity']) == 3
    finally:
        ros2(domain, 'daemon', 'stop', check=False)
        launch.send_signal(signal.SIGINT)  # what Ctrl-C does
        try:
            code = launch.wait(30)
        except subprocess.TimeoutExpired:
            os.killpg(launch.pid, signal.SIGKILL)
            code = 'hung'
    text = (tmp_path / 'launch.log').read_text()
    assert code == 0, text[-3000:]
    assert 'process has died' not in text, text[-3000:]


def launch_once(domain, *arguments, timeout=120.0):
    """Run ``ros2 launch prs3_ros spindle_head.launch.py arguments`` to its end; return it."""
    return subprocess.run(
        [ROS2, 'launch', 'prs3_ros', 'spindle_head.launch.py', *arguments],
        env=ros_env(domain),
        capture_output=True,
        text=True,
        timeout=timeout,
    )


@pytest.mark.skipif(LAUNCH_MISSING is not None, reason=str(LAUNCH_MISSING))
def test_ros2_launch_refuses_a_config_it_cannot_use_before_starting_anything(tmp_path):
    """launch_ros only warns on a missing file: the node would move on PM I's defaults."""
    domain = domain_id(32)
    wrong_section = tmp_path / 'other_node.yaml'
    wrong_section.write_text('/**/another_node:\n  ros__parameters:\n    a: 1\n')
    not_yaml = tmp_path / 'broken.yaml'
    not_yaml.write_text('/**/prs3_kinematics:\n  ros__parameters: [1,\n')
    for path, words in (
        (tmp_path / 'does_not_exist.yaml', 'No such file'),
        (not_yaml, 'not valid YAML'),
        (wrong_section, 'has no section for prs3_kinematics'),
    ):
        proc = launch_once(domain, f'config:={path}', 'mock:=true')
        text = proc.stdout + proc.stderr
        assert proc.returncode != 0, text
        assert 'refused, nothing started' in text and words in text, text
        assert 'process started' not in text, text


@pytest.mark.skipif(LAUNCH_MISSING is not None, reason=str(LAUNCH_MISSING))
def test_ros2_launch_ends_with_an_error_when_the_node_refuses_its_configuration(tmp_path):
    domain = domain_id(33)
    config = tmp_path / 'typo.yaml'
    config.write_text('/**/prs3_kinematics:\n  ros__parameters:\n    control_rate_hs: 100.0\n')
    proc = launch_once(domain, f'config:={config}', 'mock:=true')
    text = proc.stdout + proc.stderr
    assert proc.returncode == 1, text
    assert "did you mean 'control_rate_hz'?" in text, text
    assert 'exited with code 2' in text, text
