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

"""The control loop as a process: its rate, real-time priority, QoS parameters, loop status."""

import os
from pathlib import Path

import numpy as np
import pytest
from rclpy.qos import ReliabilityPolicy
from ros_probe import domain_id, Probe, REPO, start, stop

CONFIG = REPO / 'config' / 'pm1.yaml'


def run_node(tmp_path, offset, *params):
    domain = domain_id(offset)
    args = ['--ros-args', '--params-file', str(CONFIG), '-p', 'start_from:=home']
    for p in params:
        args += ['-p', p]
    proc = start('prs3_ros.node', args, domain, tmp_path / 'node.log')
    return proc, Probe(domain), tmp_path / 'node.log'


def thread_policy(pid: int) -> tuple[int, int]:
    """Return (scheduling policy, real-time priority) of a process's main thread (/proc)."""
    fields = Path(f'/proc/{pid}/task/{pid}/stat').read_text().rsplit(')', 1)[1].split()
    return int(fields[38]), int(fields[37])  # policy (41st field), rt_priority (40th)


@pytest.mark.parametrize('rate', [500.0, 1000.0])
def test_cycles_come_at_the_control_rate_and_the_loop_reports_itself(tmp_path, rate):
    proc, probe, log = run_node(tmp_path, 21 + int(rate) // 500, f'control_rate_hz:={rate}')
    try:
        probe.wait_connected()
        probe.wait_for(lambda: len(probe.joints) > 2000, 30.0, '2000 joint commands')
        probe.wait_for(lambda: probe.loop_diagnostics, 10.0, 'the control loop status')
        with probe.lock:
            stamps = np.array([j[0] for j in probe.joints], dtype=np.int64)
            loop = probe.loop_diagnostics[-1]
    finally:
        probe.close()
        assert stop(proc) == 0, log.read_text()[-2000:]
    gaps = np.diff(stamps) * 1e-9
    # by the node's own stamps: the loop runs at the rate's order and never faster, every stamp
    # later than the one before. How close to the rate it keeps is bench/node.py's: on a loaded
    # 2-core machine the 1 kHz loop averaged 1.56 ms and its median gap was 1.21 ms once (CI
    # beside a second job), a late cycle followed by quick ones.
    mean = (stamps[-1] - stamps[0]) * 1e-9 / (len(stamps) - 1)
    assert 0.98 / rate <= mean < 3.0 / rate
    assert gaps.min() > 0.0
    values = loop[3]
    for key in ('compute_p50_us', 'compute_p99_us', 'period_p99_us', 'diagnostics_p99_us'):
        assert float(values[key]) > 0.0, key
    assert values['realtime'] == 'off (normal scheduling)' and values['rate_hz'] == f'{rate:g}'
    assert int(values['cycles']) > 0 and ' of ' in values['late_cycles_recent']


@pytest.mark.skipif(os.geteuid() != 0, reason='SCHED_FIFO is granted here only to root')
def test_realtime_priority_puts_the_control_thread_under_fifo(tmp_path):
    proc, probe, log = run_node(tmp_path, 24, 'realtime_priority:=70')
    try:
        probe.wait_connected()
        probe.wait_for(lambda: probe.loop_diagnostics, 10.0, 'the control loop status')
        policy, priority = thread_policy(proc.pid)
        realtime = probe.loop_diagnostics[-1][3]['realtime']
    finally:
        probe.close()
        assert stop(proc) == 0, log.read_text()[-2000:]
    assert (policy, priority) == (os.SCHED_FIFO, 70)
    assert realtime == 'SCHED_FIFO 70, memory locked'


def test_the_per_cycle_topics_take_their_qos_from_parameters(tmp_path):
    override = 'qos_overrides./joint_commands.publisher.reliability:=best_effort'
    proc, probe, log = run_node(tmp_path, 25, override)
    try:
        probe.wait_for(
            lambda: (
                probe.node.get_publishers_info_by_topic('/joint_commands')
                and probe.node.get_publishers_info_by_topic('/platform_pose')
            ),
            20.0,
            'the publishers',
        )
        joints = probe.node.get_publishers_info_by_topic('/joint_commands')[0].qos_profile
        pose = probe.node.get_publishers_info_by_topic('/platform_pose')[0].qos_profile
    finally:
        probe.close()
        assert stop(proc) == 0, log.read_text()[-2000:]
    assert joints.reliability == ReliabilityPolicy.BEST_EFFORT
    assert pose.reliability == ReliabilityPolicy.RELIABLE  # the default: ros2_control's


def test_a_goal_flood_never_stalls_the_loop_and_the_last_goal_is_reached(tmp_path):
    """
    Bursts of valid step goals faster than any cycle can plan them, over DDS.

    What holds on a loaded 2-core machine too: the node's own cycle counter keeps advancing at a
    good part of the rate through the flood (goals once queued in front of the timer and stalled
    it for 0.6 s), it counts the goals it dropped, every command is finite, and the head comes
    to rest exactly on the last goal sent. The tight figures are bench/node.py's.
    """
    import math
    import random
    import time

    from prs3_ros.config import load_parameters, mechanism_from_params
    from prs3_ros.conversions import pose_goal_msg

    mech = mechanism_from_params(load_parameters(CONFIG))
    proc, probe, log = run_node(tmp_path, 26)
    rng = random.Random(5)
    try:
        probe.wait_connected()
        probe.wait_for(lambda: probe.loop_diagnostics, 20.0, 'the control loop status')

        def loop_value(key):
            with probe.lock:
                return int(float(probe.loop_diagnostics[-1][3][key]))

        cycles_before, stamp_before = loop_value('cycles'), probe.loop_diagnostics[-1][4]
        msg = pose_goal_msg(0.0, 0.0, mech.home_z, frame_id='prs3_base')
        last = None
        for burst in range(40):  # bursts of 250: more than a cycle takes, more than DDS queues
            for _ in range(250):
                last = (rng.uniform(-0.2, 0.2), rng.uniform(-0.2, 0.2), mech.home_z)
                pose_goal_msg(*last, frame_id='prs3_base', out=msg)
                msg.header.stamp = probe.node.get_clock().now().to_msg()
                probe.goal_pub.publish(msg)
            time.sleep(0.01)
        target = mech.inverse(*last)
        try:
            # ruckig ends a plan within about 1e-8 m of its target (1.3e-9 m seen in CI after a
            # flood: the last plan's final phase, not a goal missed)
            probe.wait_for(lambda: probe.settled(target, tol=1e-8), 60.0, 'the last goal, at rest')
        except AssertionError as exc:  # once in CI: say where the head was and what the node said
            with probe.lock:
                tail = list(probe.joints)[-1:]
                status = probe.loop_diagnostics[-1][3] if probe.loop_diagnostics else {}
            raise AssertionError(
                f'{exc}; target {target}, last command {tail}, loop status {status}, '
                f'node log: {log.read_text()[-1500:]}'
            ) from None
        seen = probe.loop_diagnostics[-1][4]
        probe.wait_for(
            lambda: probe.loop_diagnostics[-1][4] > seen, 20.0, 'a loop status after the flood'
        )
        with probe.lock:
            loop = probe.loop_diagnostics[-1]
            joints = list(probe.joints)
    finally:
        probe.close()
        assert stop(proc) == 0, log.read_text()[-2000:]
    values = loop[3]
    elapsed_s = (loop[4] - stamp_before) * 1e-9  # by the node's own stamps
    ran = int(values['cycles']) - cycles_before
    assert ran > 0.3 * 500.0 * elapsed_s, (ran, elapsed_s)  # no stall: it kept cycling
    assert int(values['goals_dropped']) > 0 and int(values['goals_superseded']) > 0
    assert int(values['goals_taken']) + int(values['goals_dropped']) == int(
        values['goals_received']
    )
    assert all(math.isfinite(v) for j in joints for v in j[1] + j[2])
