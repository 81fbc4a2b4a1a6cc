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
    # by the node's own stamps: most cycles one period apart (a late one skips, never bunches)
    assert np.median(gaps) == pytest.approx(1.0 / rate, rel=0.02)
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
