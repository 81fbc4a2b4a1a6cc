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
The hardening defects that need real processes.

Configuration on the command line, namespaces, two heads on one topic, the demo script, signals.
Defect numbers refer to the hardening issue.
"""

import json
import math
import os
import random
import re
import signal
import subprocess
import sys
import time
import warnings

from diagnostic_msgs.msg import DiagnosticArray
from prs3_ros.config import load_parameters, mechanism_from_params
from prs3_ros.conversions import pose_goal_msg
import pytest
from ros_probe import domain_id, Probe, REPO, ros_env, start, stop
from sensor_msgs.msg import JointState
from std_srvs.srv import Trigger

CONFIG = REPO / 'config' / 'pm1.yaml'
MECH = mechanism_from_params(load_parameters(CONFIG))
BIN = os.path.dirname(sys.executable)  # the venv's executables (pip install -e of the package)


def run_to_exit(args, domain, timeout=30.0):
    """Run a command to its end; return (exit code, combined output)."""
    proc = subprocess.run(
        args, env=ros_env(domain), cwd=REPO, capture_output=True, text=True, timeout=timeout
    )
    return proc.returncode, proc.stdout + proc.stderr


def node_cmd(*ros_args):
    return [sys.executable, '-m', 'prs3_ros.node', '--ros-args', *ros_args]


def problem_lines(output: str) -> list[str]:
    return [line for line in output.splitlines() if line.strip()]


@pytest.mark.parametrize(
    'args, expected',
    [
        (
            ['-p', 'control_rate_hs:=100.0'],
            "unknown parameter 'control_rate_hs' (did you mean 'control_rate_hz'?)",
        ),
        (['-p', 'control_rate_hz:=fast'], 'control_rate_hz takes numbers'),
        (['--params-file', '/nonexistent/pm1.yaml'], 'cannot read parameter file /nonexistent'),
        (['-p', 'limits.stroke_m:=[0.2, 0.1]'], 'min < max'),
    ],
)
def test_defect_7_a_bad_start_up_configuration_is_one_line_and_exit_2(args, expected):
    code, output = run_to_exit(node_cmd(*args), domain_id(70))
    assert code == 2, output
    lines = problem_lines(output)
    assert len(lines) == 1 and expected in lines[0], output
    assert lines[0].startswith('prs3_node: error:')


def test_defect_7_malformed_and_misspelled_yaml_files(tmp_path):
    broken = tmp_path / 'broken.yaml'
    broken.write_text('/**/prs3_kinematics:\n  ros__parameters:\n    limits: {stroke_m: [0.1\n')
    typo = tmp_path / 'typo.yaml'
    typo.write_text(CONFIG.read_text().replace('tilt_max_rad:', 'tilt_maxx_rad:'))
    for path, expected in (
        (broken, 'not valid YAML at line'),
        (typo, "'limits.tilt_maxx_rad' (did you mean 'limits.tilt_max_rad'"),
    ):
        code, output = run_to_exit(node_cmd('--params-file', str(path)), domain_id(71))
        lines = problem_lines(output)
        assert code == 2 and len(lines) == 1 and expected in lines[0], output


def test_defects_6_and_7_namespaced_heads_get_their_files_and_integers_are_doubles(tmp_path):
    """Two heads in one domain: each namespaced node gets the file it was given."""
    domain = domain_id(72)
    head1 = start(
        'prs3_ros.node',
        [
            '--ros-args',
            '-r',
            '__ns:=/head1',
            '--params-file',
            str(REPO / 'config' / 'pm1_xy.yaml'),
        ],
        domain,
        tmp_path / 'head1.log',
    )
    head2 = start(
        'prs3_ros.node',
        [
            '--ros-args',
            '-r',
            '__ns:=/head2',
            '--params-file',
            str(REPO / 'config' / 'pm2.yaml'),
            '-p',
            'control_rate_hz:=250',
        ],
        domain,
        tmp_path / 'head2.log',
    )
    probe = Probe(domain)
    names = set()  # the statuses on /diagnostics: each head's own, by its full name
    probe.node.create_subscription(
        DiagnosticArray,
        '/diagnostics',
        lambda msg: names.update((s.name, s.hardware_id) for s in msg.status),
        100,
    )
    try:
        # the first answer waits for the node to start (a minute with every core busy)
        assert probe.get_param('/head1/prs3_kinematics', 'axes', timeout=60.0) == 'head_xy'
        tilt = probe.get_param('/head1/prs3_kinematics', 'limits.tilt_max_rad')
        assert tilt == pytest.approx([math.radians(30.0)] * 2)  # the file's, not the built-in 60
        assert probe.get_param('/head2/prs3_kinematics', 'mechanism.preset', 60.0) == 'pm2'
        rate = probe.get_param('/head2/prs3_kinematics', 'control_rate_hz')
        assert rate == 250.0 and isinstance(rate, float)
        # at runtime too, as `ros2 param set /head2/prs3_kinematics control_rate_hz 200` sends it
        assert probe.set_param('/head2/prs3_kinematics', 'control_rate_hz', 200).successful
        assert probe.get_param('/head2/prs3_kinematics', 'control_rate_hz') == 200.0
        expected = {
            (f'/{ns}/prs3_kinematics: {what}', f'/{ns}/prs3_kinematics')
            for ns in ('head1', 'head2')
            for what in ('spindle head', 'control loop')
        }
        probe.wait_for(lambda: expected <= names, 60.0, f'the statuses {sorted(expected)}')
        assert {n for n, _ in names if 'prs3_kinematics' in n} == {n for n, _ in expected}
    finally:
        probe.close()
        assert stop(head1) == 0, (tmp_path / 'head1.log').read_text()
        assert stop(head2) == 0, (tmp_path / 'head2.log').read_text()


def test_defect_3_the_node_waits_for_joint_states_and_starts_where_the_drive_is(tmp_path):
    domain = domain_id(73)
    proc = start(
        'prs3_ros.node',
        ['--ros-args', '-r', '__ns:=/head1', '--params-file', str(CONFIG)],
        domain,
        tmp_path / 'node.log',
    )
    probe = Probe(domain, namespace='head1')
    try:
        probe.wait_for(
            lambda: any('waiting for joint_states' in d[2] for d in probe.diagnostics),
            20.0,
            'a diagnostics status saying the node waits',
        )
        assert not probe.joints, 'commands before any measured state'
        lo, hi = MECH.stroke
        probe.wait_for(
            lambda: probe.joint_state_pub.get_subscription_count() > 0,
            10.0,
            'the joint_states subscription',
        )
        names = ['slider_1', 'slider_2', 'slider_3']
        probe.joint_state_pub.publish(JointState(name=names, position=[0.15, hi + 0.01, 0.15]))
        probe.wait_for(
            lambda: any(d[1] == 2 and 'above stroke max' in d[2] for d in probe.diagnostics),
            10.0,
            'an ERROR for it',
        )
        measured = tuple(MECH.inverse(0.04, -0.03, MECH.home_z))
        probe.joint_state_pub.publish(JointState(name=names[::-1], position=list(measured[::-1])))
        probe.wait_for(lambda: len(probe.joints) >= 5, 10.0, 'the first commands')
        joints, _, _, _ = probe.snapshot()
        assert joints[0][1] == pytest.approx(measured, abs=1e-12)  # no jump, not home
        assert all(lo <= v <= hi for j in joints for v in j[1])
    finally:
        probe.close()
        assert stop(proc) == 0, (tmp_path / 'node.log').read_text()


def conflict_reports(probe):
    """Return {pid: stamp_ns of its first 'another publisher' ERROR}."""
    first = {}
    for d in probe.diagnostics:
        if d[1] == 2 and 'another publisher' in d[2]:
            first.setdefault(d[3]['pid'], d[4])
    return first


def test_defect_8_two_heads_on_one_command_topic_stop_and_say_so(tmp_path):
    domain = domain_id(74)
    args = ['--ros-args', '--params-file', str(CONFIG), '-p', 'start_from:=home']
    first = start('prs3_ros.node', args, domain, tmp_path / 'first.log')
    probe = Probe(domain)
    second = None
    try:
        probe.wait_connected()
        target = tuple(MECH.inverse(0.15, 0.05, MECH.home_z))
        probe.goal_pub.publish(pose_goal_msg(0.15, 0.05, MECH.home_z, frame_id='prs3_base'))
        probe.wait_for(lambda: probe.settled(target), 20.0, 'the first head to reach its goal')
        second = start('prs3_ros.node', args, domain, tmp_path / 'second.log')
        probe.wait_for(
            lambda: len(conflict_reports(probe)) == 2,
            30.0,
            'both heads to report the other publisher',
        )
        detected = max(conflict_reports(probe).values())

        # wait for half a second of each head's diagnostics beyond the later detection, by
        # their stamps
        def reported_after(t_ns):
            return {d[3].get('pid') for d in probe.diagnostics if d[4] > t_ns}

        probe.wait_for(
            lambda: len(reported_after(detected + 500_000_000)) == 2,
            10.0,
            "both heads' diagnostics half a second later",
        )
        joints, _, _, diags = probe.snapshot()
        late = [j for j in joints if j[0] > detected + 100_000_000]
        assert not late, f'{len(late)} commands after both heads stopped'
        # the commands that have not arrived yet cannot be judged by arrival: each head's own
        # count of the commands it published, from 0.1 s after the later detection on, stays
        counts = {}
        for d in diags:
            if d[4] > detected + 100_000_000 and 'commands_published' in d[3]:
                counts.setdefault(d[3]['pid'], set()).add(d[3]['commands_published'])
        assert len(counts) == 2, counts  # both heads reported after the detection
        assert all(len(c) == 1 for c in counts.values()), counts
        messages = {d[2] for d in diags if d[1] == 2}
        assert any('/joint_commands has 2 publishers' in m for m in messages), messages
        # the second head goes; the first resumes from where it stopped, on request
        assert stop(second) == 0, (tmp_path / 'second.log').read_text()
        second = None
        probe.wait_for(
            lambda: probe.node.count_publishers('/joint_commands') == 1,
            10.0,
            'the second head to leave the graph',
        )
        probe.clear()
        response = probe.call(Trigger, '/prs3_kinematics/resume', Trigger.Request())
        assert response.success, response.message
        probe.wait_for(lambda: probe.settled(target, tol=1e-9), 10.0, 'commands again, unmoved')
    finally:
        probe.close()
        if second is not None:
            stop(second)
        assert stop(first) == 0, (tmp_path / 'first.log').read_text()


def test_defect_9_the_demo_fails_loudly(tmp_path):
    env = dict(ros_env(domain_id(75)), PRS3_VENV=sys.prefix, TMPDIR=str(tmp_path))
    demo = ['bash', str(REPO / 'scripts' / 'demo.sh')]
    for args, expected in (
        (['5', 'config/nope.yaml'], 'cannot read parameter file config/nope'),
        (['5', 'config/pm1.yaml', 'wiggle'], "invalid choice: 'wiggle'"),
    ):
        proc = subprocess.run(
            demo + args, env=env, cwd=REPO, capture_output=True, text=True, timeout=60
        )
        assert proc.returncode != 0, proc.stdout + proc.stderr
        assert expected in proc.stdout + proc.stderr, proc.stdout + proc.stderr
        assert 'logs kept in' in proc.stderr  # where to look, kept
    kept = sorted(tmp_path.glob('prs3-demo.*'))
    proc = subprocess.run(
        demo + ['4'], env=env, cwd=REPO, capture_output=True, text=True, timeout=120
    )
    assert proc.returncode == 0, proc.stdout + proc.stderr
    assert 'd[mm]' in proc.stdout and 'parasitic x' in proc.stdout, proc.stdout
    assert 'breaks every 400th goal on purpose' in proc.stdout and 'refused ' in proc.stdout
    # only the mock's broken goals are refused (4 s at 200 Hz: 2, a third with a second's
    # slack): the stream starts once the node commands, not while it waits for the drive's
    # first joint_states (a loaded machine had shown 'refused 254' from the first line on)
    refused = [int(m) for m in re.findall(r'\| refused (\d+) \|', proc.stdout)]
    assert refused and max(refused) <= 3, proc.stdout
    assert sorted(tmp_path.glob('prs3-demo.*')) == kept  # a run that ends well leaves nothing


EXECUTABLES = {
    'prs3_node': ['--ros-args', '-p', 'start_from:=home'],
    'prs3_mock_cnc': ['--rate-hz', '500'],
    'prs3_mock_drive': ['--rate-hz', '500'],
    'prs3_echo': ['--every', '1000000'],
}
NODE_NAMES = {
    'prs3_node': 'prs3_kinematics',
    'prs3_mock_cnc': 'prs3_mock_cnc',
    'prs3_mock_drive': 'prs3_mock_drive',
    'prs3_echo': 'prs3_echo',
}


def test_defect_10_every_executable_exits_0_on_sigint_and_sigterm(tmp_path):
    """Each installed executable, started and signalled 8 times at random moments while busy."""
    domain = domain_id(76)
    rng = random.Random(7)
    probe = Probe(domain, poses=False)
    failures = []
    try:
        for round_ in range(8):
            procs = {}
            for exe, args in EXECUTABLES.items():
                log = tmp_path / f'{exe}-{round_}.log'
                procs[exe] = (
                    subprocess.Popen(
                        [os.path.join(BIN, exe), *args],
                        env=ros_env(domain),
                        cwd=REPO,
                        stdout=open(log, 'w'),
                        stderr=subprocess.STDOUT,
                    ),
                    log,
                )

            def all_up():
                names = {n for n, _ in probe.node.get_node_names_and_namespaces()}
                return set(NODE_NAMES.values()) <= names

            probe.wait_for(all_up, 30.0, 'every executable in the graph')
            for exe, (proc, log) in procs.items():
                time.sleep(rng.uniform(0.0, 0.3))
                proc.send_signal(signal.SIGINT if (round_ + len(exe)) % 2 else signal.SIGTERM)
            for exe, (proc, log) in procs.items():
                try:
                    code = proc.wait(15)
                except subprocess.TimeoutExpired:
                    proc.kill()
                    code = 'hung'
                if code != 0:
                    failures.append(f'{exe} round {round_}: {code}\n{log.read_text()[-1500:]}')
                elif 'after the shutdown signal' in log.read_text():
                    # ended by the shutdown watchdog: exit 0, but a teardown hung; show where
                    warnings.warn(f'{exe} round {round_} hung at exit:\n{log.read_text()[-3000:]}')
            probe.wait_for(
                lambda: (
                    not set(NODE_NAMES.values())
                    & {n for n, _ in probe.node.get_node_names_and_namespaces()}
                ),
                20.0,
                'the graph to empty',
            )
    finally:
        probe.close()
    assert not failures, '\n'.join(failures)


def test_a_teardown_stuck_after_the_signal_still_ends_with_exit_0_and_says_where(tmp_path):
    """The shutdown watchdog: a process whose main thread never returns after SIGTERM."""
    script = tmp_path / 'stuck.py'
    script.write_text(
        'import sys\n'
        f'sys.path.insert(0, {str(REPO)!r})\n'
        'from prs3_ros.entry import catch_signals\n'
        'catch_signals()\n'
        "print('ready', flush=True)\n"
        'while True:\n'
        '    pass\n'
    )
    proc = subprocess.Popen(
        [sys.executable, str(script)], stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True
    )
    assert proc.stdout.readline().strip() == 'ready'
    proc.send_signal(signal.SIGTERM)
    out, err = proc.communicate(timeout=30)
    assert proc.returncode == 0
    assert 'still running 4 s after the shutdown signal' in err
    assert 'stuck.py' in err  # the main thread's traceback


def test_a_teardown_stuck_holding_the_gil_still_ends_with_exit_0_and_says_where(tmp_path):
    """
    The watchdog when no Python thread can run: a C call that holds the GIL never returns.

    rclpy's destroy_node once stalled so in DDS under full load; faulthandler's timer then ended
    the process with exit code 1, and launch reported it dead. Here the process signals itself
    and stalls in C on the next line, so the watchdog thread (which needs the GIL after its
    wake-up) has no chance to arm the timers: the Python signal handler, run on the main thread
    before the stall, must have armed them.
    """
    script = tmp_path / 'stuck_in_c.py'
    script.write_text(
        'import ctypes, os, signal, sys\n'
        f'sys.path.insert(0, {str(REPO)!r})\n'
        'from prs3_ros.signals import catch_signals\n'
        'catch_signals()\n'
        'sleep = ctypes.PyDLL(None).sleep  # libc sleep(), called with the GIL held\n'
        "print('ready', flush=True)\n"
        'sys.stdin.readline()\n'
        'os.kill(os.getpid(), signal.SIGTERM); sleep(120)\n'
    )
    proc = subprocess.Popen(
        [sys.executable, str(script)],
        stdin=subprocess.PIPE,
        stdout=subprocess.PIPE,
        stderr=subprocess.PIPE,
        text=True,
    )
    assert proc.stdout.readline().strip() == 'ready'
    proc.stdin.write('go\n')
    proc.stdin.flush()
    try:
        out, err = proc.communicate(timeout=60)
    except subprocess.TimeoutExpired:
        proc.kill()
        proc.communicate()
        raise AssertionError('the process stuck in C after its signal was never ended') from None
    assert proc.returncode == 0, err
    assert 'still running' not in err  # the Python watchdog never got the GIL
    assert 'stuck_in_c.py' in err  # faulthandler's dump of the main thread


def test_defect_12_the_analysis_cli_is_a_command_after_the_set_up():
    exe = os.path.join(BIN, 'prs3-analyze')
    assert os.access(exe, os.X_OK), f'{exe} missing: scripts/env.sh installs the package'
    out = subprocess.run(
        [exe, 'table', '--mechanism', 'pm1', '--size-mm', '250', '--step-deg', '5', '--json'],
        capture_output=True,
        text=True,
        timeout=120,
    )
    assert out.returncode == 0, out.stderr
    rows = json.loads(out.stdout)['rows']
    assert any(r['range_deg'] == 30 and round(r['grid']['x_max_mm'], 4) == 30.9295 for r in rows)
