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
The whole LinuxCNC chain over DDS, with LinuxCNC running short programs (skipped without it).

Without LinuxCNC too: a recording replayed into ``prs3_linuxcnc --stdin`` at its recorded pace,
the comparison the bridge's summary makes (:func:`tracking_errors`) on made-up poses, and the
refusals of bad arguments.

LinuxCNC runs a program, the bridge streams its servo samples, the node follows them, a mock
drive closes the loop.

Everything is judged by stamps, never by wall-clock timing: the goals the bridge published
(its record: stamped on the sample clock, the node's clock) against the node's stamped
``platform_pose`` or ``tcp_pose``, and the joint commands' velocities and accelerations over
their stamps. Where the machine stalled the processes (a loaded machine; a VM throttled by its
host stalls every process, real-time ones too, for 100 ms), the error is the stall's, not the
chain's: a watcher process records them (:class:`StallWatch`), and poses from a stall's
start to 0.2 s after its end do not count, nor those after a hole in the goal stream itself (the
bridge dropped late samples, as in test_processes_stream.py), after goals that arrived late (the
bridge or DDS held them up: the bridge records each sample's latency, the node warns of a
flood; a stream held up beyond ``stream.timeout_s`` has ended for the node, which then
catches up from rest) or in the node's poses (it ran late). The limits, the samples and the
stream's end are checked everywhere.
"""

import gzip
import math
import re
import subprocess
import sys

from geometry_msgs.msg import PoseStamped
import numpy as np
from prs3_ros.config import (
    five_axis_limits_from_params,
    load_parameters,
    machine_from_params,
    mechanism_from_params,
    motion_limits_from_params,
)
from prs3_ros.conversions import tilt_from_quaternion
from prs3_ros.linuxcnc_bridge import linuxcnc_missing, summary_line, tracking_errors
import pytest
from ros_probe import (
    assert_command_limits,
    domain_id,
    pose_from_cdr,
    Probe,
    REPO,
    ros_env,
    StallWatch,
    start,
    stop,
)

MISSING = linuxcnc_missing()
needs_linuxcnc = pytest.mark.skipif(MISSING is not None, reason=str(MISSING))

DATA = REPO / 'test' / 'data' / 'linuxcnc'
#: A goal stamp gap beyond this is a hole in the stream (the servo period is 1 ms).
HOLE_NS = 3_000_000
#: Bounds that hold on a loaded 2-core machine, on the poses left after the stalls: most poses
#: (90 %) close, none far (a wrong axis, sign or unit is far everywhere). The bench measures the
#: real figures (about 1e-3 rad at the programs' transitions with a free CPU).
TILT_P90_RAD = 2.0e-3
TILT_MAX_RAD = 5.0e-2
TIP_P90_M = 2.0e-4
TIP_MAX_M = 1.0e-2


#: Poses this long after a stall or a hole do not count (the node's stream re-engages). Measured
#: on both chain programs (2026-12-24, the probe's poses with no window excluded against 0.2 s
#: after each): the largest tilt error 1.5e-2 and 1.9e-3 rad with none, 2.8e-4 and 7.2e-4 rad
#: from 0.2 s after each window on; 0.5 s left fewer than JUDGEABLE_POSES poses on most runs.
#: The tip and height bounds, judged on the same poses, held on every run since (CI, two busy
#: loops).
SETTLE_NS = 200_000_000
#: A sample the bridge reads this much after its stamp was held up: the node could not follow it
#: on time (the node's own late poses use the same bound).
LATE_NS = 20_000_000
#: A flood of goals at a cycle was held up for at most about this long before it (the bridge
#: publishes samples up to 0.25 s late; a stream longer held up has ended for the node).
FLOOD_BEFORE_NS = 300_000_000


class ChainProbe(Probe):
    """A probe that records the node's joint commands and its pose (platform or tool tip)."""

    def __init__(self, domain: int, pose_topic: str) -> None:
        super().__init__(domain, poses=False)
        self.pose_list: list[tuple[int, tuple]] = []  # (stamp, (psi, theta, x, y, z))
        self.node.create_subscription(
            PoseStamped, pose_topic, self._on_pose_msg, 1000, raw=True
        )

    def _on_pose_msg(self, data: bytes) -> None:
        stamp, position, q = pose_from_cdr(data)
        value = (*tilt_from_quaternion(*q), *position)
        with self.lock:
            if not self.fresh(stamp):
                return
            self.pose_list.append((stamp, value))


def run_chain(tmp_path, config, program, offset, bridge_args=()):
    """
    Run node, drive and bridge (LinuxCNC with ``program``, ``bridge_args``) and a probe.

    Returns ``(probe, bridge log, parameters, goals, stalls)``: ``goals`` are what the bridge
    published, from its record, ``[(stamp_ns, (psi, theta, x, y, z))]`` (head mode: x = y = 0,
    z the height; head_xy: the tip), the reference the node's poses are judged against; ``stalls``
    the windows in which the machine stalled this process, and those in which goals were held
    up (:func:`late_windows`).
    """
    domain = domain_id(offset)
    params = load_parameters(config)
    head_xy = params.get('axes') == 'head_xy'
    node = start(
        'prs3_ros.node',
        ['--ros-args', '--params-file', str(config)],
        domain,
        tmp_path / 'node.log',
    )
    drive = start('prs3_ros.mock_drive', ['--config', str(config)], domain, tmp_path / 'drive.log')
    probe = ChainProbe(domain, 'tcp_pose' if head_xy else 'platform_pose')
    watch = StallWatch()
    bridge_log, record = tmp_path / 'bridge.log', tmp_path / 'record.npz'
    try:
        bridge = start(
            'prs3_ros.linuxcnc_bridge',
            ['--config', str(config), '--program', str(program), '--record', str(record)]
            + list(bridge_args),
            domain,
            bridge_log,
        )
        try:
            code = bridge.wait(timeout=900)  # it may wait for another LinuxCNC run first
        finally:
            stop(bridge)
        log = bridge_log.read_text()
        assert code == 0, (
            f'the bridge exited with {code}:\n{log[-3000:]}\n'
            + ((tmp_path / 'node.log').read_text()[-2000:])
        )
        data = np.load(record)
        sent = data['sample_published'] == 1
        stamps = data['sample_stamp_ns'][sent]
        if head_xy:
            columns = ('psi', 'theta', 'tip_x', 'tip_y', 'tip_z')
        else:
            columns = ('psi', 'theta', 'z', 'z', 'z')
        values = np.stack([data[f'sample_{c}'][sent] for c in columns], axis=1)
        if not head_xy:
            values[:, 2:4] = 0.0
        goals = [(int(t), tuple(v)) for t, v in zip(stamps, values)]
        # the stream has ended: the node brings the head to rest on its last goal
        probe.wait_for(
            lambda: probe.commands_through(goals[-1][0] + 500_000_001),
            30.0,
            'joint commands 0.5 s past the last goal',
        )
        node_log = (tmp_path / 'node.log').read_text()
        held_up = late_windows(stamps, data['sample_latency_s'][sent], node_log)
        return probe, log, params, goals, watch.close() + held_up
    finally:
        watch.close()
        probe.close()
        for proc, name in ((node, 'node'), (drive, 'drive')):
            assert stop(proc) == 0, (tmp_path / f'{name}.log').read_text()[-3000:]


def holes(stamps):
    """Return ``(start, end)`` of every hole in a goal stream's stamps (ns)."""
    s = np.asarray(stamps, dtype=np.int64)
    gap = np.diff(s)
    return [(a, b) for a, b, g in zip(s[:-1], s[1:], gap) if g > HOLE_NS]


def late_windows(stamps, latency_s, node_log):
    """
    Return the windows ``(start, end)`` (ns) in which goals reached the node late.

    A goal the node got late it could not follow on time. Two records say so: the bridge's
    (``stamps``, ``latency_s``: it read the sample that long after its stamp; one later than
    :data:`LATE_NS` is held up from its stamp to then) and the node's log (a cycle that found more
    goals than it takes, the WARN ``goal flood``: they were held up on the way, by DDS or the
    node's executor; from :data:`FLOOD_BEFORE_NS` before the WARN to it).
    """
    out = [
        (int(s), int(s + round(lat * 1e9)))
        for s, lat in zip(stamps, latency_s)
        if lat * 1e9 > LATE_NS
    ]
    for found in re.finditer(r'\[WARN\] \[(\d+)\.(\d{9})\] \[\S+\]: goal flood', node_log):
        warned = int(found.group(1)) * 1_000_000_000 + int(found.group(2))
        out.append((warned - FLOOD_BEFORE_NS, warned))
    merged: list[tuple[int, int]] = []
    for a, b in sorted(out):  # a burst of late goals is one window
        if merged and a <= merged[-1][1]:
            merged[-1] = (merged[-1][0], max(merged[-1][1], b))
        else:
            merged.append((a, b))
    return merged


def compare(goals, poses, stalls):
    """
    Return ``(tilt errors, tip errors, poses excluded, their stamps)`` of poses against the goals.

    Poses from a stall's or a hole's start to :data:`SETTLE_NS` after its end are excluded: holes
    in the goal stream, stalls of this process, and gaps over 20 ms between the poses heard (the
    node's cycles ran late: a starved node is the machine's, its throughput another test's).
    """
    g = sorted(goals)
    gs = np.array([s for s, _ in g], dtype=np.int64)
    gv = np.array([v for _, v in g])
    ps = np.array(sorted(t for t, _ in poses), dtype=np.int64)
    late = [(a, b) for a, b in zip(ps[:-1], ps[1:]) if b - a > 20_000_000]
    excluded = [(a - 5_000_000, b + SETTLE_NS) for a, b in holes(gs) + list(stalls) + late]
    t0 = gs[0]
    tilt, tip, skipped, judged = [], [], 0, []
    for stamp, value in poses:
        if not gs[0] <= stamp <= gs[-1]:
            continue
        if any(a <= stamp <= b for a, b in excluded):
            skipped += 1
            continue
        t = (stamp - t0) * 1e-9
        ref = [np.interp(t, (gs - t0) * 1e-9, gv[:, k]) for k in range(5)]
        tilt.append(math.hypot(value[0] - ref[0], value[1] - ref[1]))
        tip.append(math.dist(value[2:], ref[2:]))
        judged.append(stamp)
    return np.array(tilt), np.array(tip), skipped, np.array(judged, dtype=np.int64)


def worst(errors, stamps, goals, stalls, tmp_path):
    """Say where the largest error was, what was excluded, and the node's log."""
    k = int(np.argmax(errors))
    t0 = goals[0][0]
    windows = ', '.join(f'{(a - t0) * 1e-9:.3f}-{(b - t0) * 1e-9:.3f}' for a, b in stalls[:20])
    return (
        f'largest error {errors[k]:.3g} at {(stamps[k] - t0) * 1e-9:.3f} s into the goals '
        f'(of {(goals[-1][0] - t0) * 1e-9:.3f} s); excluded windows (s): {windows or "none"}; '
        f'node log:\n{(tmp_path / "node.log").read_text()[-3000:]}'
    )


#: fewer poses outside the stalls than this leave the tracking error unjudged in a run
JUDGEABLE_POSES = 200


def judged_run(tmp_path, run):
    """
    Return what ``run(directory)`` measured, in a run with enough poses to judge the errors by.

    ``run`` runs the chain, asserts what holds however often the machine stalls (the summary,
    the limits, the rest on the end) and returns ``(tilt, other, skipped, judged, goals,
    stalls)`` (:func:`compare`'s, and what it compared). Where the machine stalled or held up
    goals so often that fewer than :data:`JUDGEABLE_POSES` poses are left, the chain runs once
    more; the error bounds are skipped only when the second run cannot be judged either.
    """
    for attempt in (1, 2):
        where = tmp_path / f'run{attempt}'
        where.mkdir()
        measured = run(where)
        tilt, _, skipped, _, _, stalls = measured
        if len(tilt) >= JUDGEABLE_POSES:
            return where, measured
    pytest.skip(
        f'the machine stalled or held up goals {len(stalls)} times in the second run too: '
        f'{len(tilt)} poses left to judge the tracking error by ({skipped} excluded)'
    )


def check_summary(log, program):
    """Check the bridge's summary line: every sample, none lost, most of them published."""
    found = re.search(
        rf'prs3_linuxcnc: {re.escape(program.name)}: (\d+) samples, (\d+) lost, (\d+) published '
        r'\((\d+) backlog, (\d+) before the clock anchored, (\d+) late, (\d+) stamped before '
        r'the last published: not published\); '
        r'tilt error max (\S+) rad',
        log,
    )
    assert found, log[-3000:]
    samples, lost, published, backlog, unanchored, late, back = (
        int(v) for v in found.groups()[:7]
    )
    assert lost == 0
    assert samples > 3000  # a program of seconds at 1 kHz
    assert published + backlog + unanchored + late + back == samples
    assert published > samples / 2
    return published


def head_chain(tmp_path):
    """Run ``chain_head.ngc`` in head mode; check all but the errors; return them."""
    config = REPO / 'config' / 'pm1.yaml'
    program = DATA / 'chain_head.ngc'
    probe, log, params, goals, stalls = run_chain(tmp_path, config, program, 44)
    assert check_summary(log, program) == len(goals)
    # linuxcnc-uspace brings the hal module: the FIFO is read every millisecond, not in
    # halsampler's 10 ms bursts
    assert 'sampler FIFO read by sampler_reader.py every 1 ms' in log, log[-3000:]
    mech = mechanism_from_params(params)
    limits = motion_limits_from_params(params)
    stamps = [s for s, _ in goals]
    assert np.all(np.diff(stamps) > 0)
    # the limits and the stroke, every command, by stamps
    assert_command_limits(probe.joints, limits, [mech.stroke] * 3)
    # at rest on the program's last setpoint (A0 B0 Z0: the home)
    psi, theta, _, _, z = goals[-1][1]
    assert (psi, theta, z) == pytest.approx((0.0, 0.0, mech.home_z), abs=1e-9)
    target = mech.inverse(psi, theta, z)
    probe.wait_for(lambda: probe.settled(target, tol=1e-9), 10.0, 'the head at rest on the end')
    # the tracking error against LinuxCNC's own setpoints at the poses' stamps (x, y are the
    # parasitic motion, not an error here: only the height counts)
    poses = [(t, (v[0], v[1], 0.0, 0.0, v[4])) for t, v in probe.pose_list]
    return (*compare(goals, poses, stalls), goals, stalls)


@needs_linuxcnc
def test_a_head_program_runs_through_the_whole_chain(tmp_path):
    where, (tilt, height, _, judged, goals, stalls) = judged_run(tmp_path, head_chain)
    assert np.percentile(tilt, 90) < TILT_P90_RAD and tilt.max() < TILT_MAX_RAD, worst(
        tilt, judged, goals, stalls, where
    )
    assert np.percentile(height, 90) < TIP_P90_M and height.max() < TIP_MAX_M, worst(
        height, judged, goals, stalls, where
    )


def five_axis_chain(tmp_path):
    """Run ``chain_xy.ngc`` in head_xy mode; check all but the errors; return them."""
    config = REPO / 'config' / 'pm1_xy.yaml'
    program = DATA / 'chain_xy.ngc'
    # read by halsampler, the reader where LinuxCNC's Python module is missing: its 10 ms
    # bursts must lose nothing either
    probe, log, params, goals, stalls = run_chain(
        tmp_path, config, program, 45, ('--reader', 'halsampler')
    )
    assert check_summary(log, program) == len(goals)
    assert 'sampler FIFO read by halsampler -t (10 ms bursts)' in log, log[-3000:]
    machine = machine_from_params(params)
    joint_limits, _ = five_axis_limits_from_params(params)
    assert_command_limits(probe.joints, joint_limits, machine.bounds)
    # the tip held at X10 Y-5 Z0 while the tool axis swings: one tip for every tilted goal
    tilted = {
        tuple(round(v, 9) for v in value[2:])
        for _, value in goals
        if abs(value[0]) + abs(value[1]) > 1e-6
    }
    assert len(tilted) == 1 and next(iter(tilted))[:2] == pytest.approx((0.010, -0.005))
    psi, theta, *tip = goals[-1][1]
    assert (psi, theta) == pytest.approx((0.0, 0.0), abs=1e-9)
    target = machine.inverse(tuple(tip), psi, theta)
    probe.wait_for(lambda: probe.settled(target, tol=1e-9), 10.0, 'the head at rest on the end')
    return (*compare(goals, list(probe.pose_list), stalls), goals, stalls)


@needs_linuxcnc
def test_a_five_axis_program_holds_the_tip_through_the_whole_chain(tmp_path):
    where, (tilt, tip_error, _, judged, goals, stalls) = judged_run(tmp_path, five_axis_chain)
    assert np.percentile(tilt, 90) < TILT_P90_RAD and tilt.max() < TILT_MAX_RAD, worst(
        tilt, judged, goals, stalls, where
    )
    assert np.percentile(tip_error, 90) < TIP_P90_M and tip_error.max() < TIP_MAX_M, worst(
        tip_error, judged, goals, stalls, where
    )


def run_program_to_its_end(tmp_path, program, offset):
    """Run node, drive and bridge (head mode) on ``program``; return the bridge's code and log."""
    config = REPO / 'config' / 'pm1.yaml'
    domain = domain_id(offset)
    node = start(
        'prs3_ros.node', ['--ros-args', '--params-file', str(config)], domain, tmp_path / 'n.log'
    )
    drive = start('prs3_ros.mock_drive', ['--config', str(config)], domain, tmp_path / 'd.log')
    try:
        bridge = start(
            'prs3_ros.linuxcnc_bridge',
            ['--config', str(config), '--program', str(program)],
            domain,
            tmp_path / 'b.log',
        )
        try:
            code = bridge.wait(timeout=900)
        finally:
            stop(bridge)
    finally:
        stop(node)
        stop(drive)
    return code, (tmp_path / 'b.log').read_text()


@needs_linuxcnc
def test_a_program_linuxcnc_refuses_fails_the_bridge_with_the_reason(tmp_path):
    program = tmp_path / 'too_far.ngc'
    program.write_text('G21 G90\nG1 A45 F600\nM2\n')  # beyond A's +-30 deg
    code, log = run_program_to_its_end(tmp_path, program, 46)
    assert code == 1, log[-3000:]
    assert re.search(
        r'prs3_linuxcnc: error: LinuxCNC failed \(exit code 1\): run_program: '
        r'error: .*limit',
        log,
    ), log[-3000:]


@needs_linuxcnc
def test_a_program_beyond_the_heads_reach_ends_with_the_goals_the_node_refused(tmp_path):
    # LinuxCNC's axis limits are a box; at the end of its Z range the head tilts a few degrees
    # only: LinuxCNC runs the program, the node refuses what its sliders cannot reach, and the
    # bridge must not call that a program followed (it exited 0 with a 0.68 rad tilt error)
    program = tmp_path / 'corner.ngc'
    program.write_text('G21 G90 G94\nG1 Z-40 F3000\nG1 A20 B20 F3000\nG1 A0 B0 Z0\nM2\n')
    code, log = run_program_to_its_end(tmp_path, program, 47)
    assert code == 3, log[-3000:]
    found = re.search(r'; (\d+) goals refused by the node \((.*)\)$', log, re.MULTILINE)
    assert found and int(found[1]) > 100 and 'stroke' in found[2], log[-3000:]
    assert re.search(
        r'prs3_linuxcnc: error: the head did not follow the program: the node refused '
        + found[1] + r' of its goals \(.*stroke.*\)',
        log,
    ), log[-3000:]


# ---------------------------------------------------------------------- without LinuxCNC
def test_goals_held_up_on_the_way_exclude_their_window_and_nothing_else():
    t0 = 1_798_000_000_000_000_000
    stamps = t0 + np.arange(1000, dtype=np.int64) * 1_000_000
    latency = np.full(1000, 0.001)
    latency[400:420] = np.linspace(0.150, 0.131, 20)  # a burst the bridge read 150 ms late
    latency[700] = 0.019  # late, but within LATE_NS
    log = (
        '[INFO] [1798000000.100000000] [prs3_kinematics]: goal flood: not a WARN\n'
        f'[WARN] [{(t0 + 900_000_000) // 10**9}.{(t0 + 900_000_000) % 10**9:09d}] '
        '[prs3_kinematics]: goal flood: 30 goals dropped in one cycle\n'
        '[WARN] [1798000000.950000000] [prs3_kinematics]: goal stamp in the future\n'
    )
    windows = late_windows(stamps, latency, log)
    burst = (int(stamps[400]), int(stamps[400]) + 150_000_000)
    flood = (t0 + 900_000_000 - FLOOD_BEFORE_NS, t0 + 900_000_000)
    assert windows == [burst, flood]
    assert late_windows(stamps, np.full(1000, 0.001), '') == []


def test_tracking_errors_compare_at_the_stamps_and_skip_outside_the_samples():
    stamps = np.arange(0, 1_000_000_001, 1_000_000, dtype=np.int64) + 5_000_000_000
    t = (stamps - stamps[0]) * 1e-9
    samples = {
        'stamp_ns': stamps,
        'psi': 0.1 * t,
        'theta': -0.05 * t,
        'z': 0.3 + 0.0 * t,
        'X': 0.0 * t,
        'Y': 0.0 * t,
    }
    # poses at stamps between the samples, and some outside them: the head exactly on the
    # interpolated setpoint but 1e-3 rad off in psi, its platform 2e-4 m off in x
    p_ns = np.array([stamps[0] - 10_000_000, *(stamps[:-1] + 500_000), stamps[-1] + 1], np.int64)
    tp = (p_ns - stamps[0]) * 1e-9
    psi, theta = 0.1 * tp + 1e-3, -0.05 * tp
    axis = np.stack(
        [np.sin(theta) * np.cos(psi), -np.sin(psi), np.cos(theta) * np.cos(psi)], axis=1
    )
    poses = {
        'stamp_ns': p_ns,
        'x': np.full(len(tp), 2e-4),
        'y': np.zeros(len(tp)),
        'z': np.full(len(tp), 0.3),
        'ax': axis[:, 0],
        'ay': axis[:, 1],
        'az': axis[:, 2],
    }
    out = tracking_errors(samples, poses, head_xy=False, tool_length_m=0.12)
    assert out['poses_compared'] == len(stamps) - 1  # the two outside are skipped
    assert out['tilt_max_rad'] == pytest.approx(1e-3, rel=1e-6)
    assert out['tilt_rms_rad'] == pytest.approx(1e-3, rel=1e-6)
    # the tip: 2e-4 m of parasitic x left, and 1e-3 rad at 120 mm mostly along y
    assert 1.2e-4 < out['tip_max_m'] < 2e-4 + 1.2e-4
    assert out['xy_residual_max_m'] == pytest.approx(2e-4)
    # an external offset that cancels the parasitic x leaves the tilt's part alone
    samples.update(X=np.full(len(t), -2e-4), eoffset_x=np.full(len(t), -2e-4))
    samples['eoffset_y'] = np.zeros(len(t))
    out = tracking_errors(samples, poses, head_xy=False, tool_length_m=0.12)
    assert out['xy_residual_max_m'] == pytest.approx(0.0, abs=1e-15)
    assert out['tip_max_m'] == pytest.approx(0.12 * 1e-3, rel=1e-2)


def test_with_a_delay_each_pose_is_judged_against_the_setpoint_that_much_earlier():
    """A head exactly 10 ms behind a ramp: 10 ms of the ramp off without the delay, 0 with it."""
    stamps = np.arange(0, 2_000_000_001, 1_000_000, dtype=np.int64) + 7_000_000_000
    t = (stamps - stamps[0]) * 1e-9
    samples = {
        'stamp_ns': stamps,
        'psi': 0.1 * t,
        'theta': 0.2 * t,
        'z': 0.3 + 0.0 * t,
        'tip_x': 0.01 * t,
        'tip_y': 0.0 * t,
        'tip_z': 0.1 + 0.0 * t,
    }
    p_ns = stamps[100:-100] + 250_000  # between the samples
    tp = (p_ns - stamps[0]) * 1e-9 - 0.010  # where the stream was 10 ms before each stamp
    psi, theta = 0.1 * tp, 0.2 * tp
    poses = {
        'stamp_ns': p_ns,
        'x': 0.01 * tp,
        'y': np.zeros(len(tp)),
        'z': np.full(len(tp), 0.1),
        'ax': np.sin(theta) * np.cos(psi),
        'ay': -np.sin(psi),
        'az': np.cos(theta) * np.cos(psi),
    }
    late = tracking_errors(samples, poses, head_xy=True, tool_length_m=0.12)
    assert late['tilt_max_rad'] == pytest.approx(0.010 * math.hypot(0.1, 0.2), rel=1e-6)
    assert late['tip_max_m'] == pytest.approx(0.010 * 0.01, rel=1e-6)
    judged = tracking_errors(samples, poses, head_xy=True, tool_length_m=0.12, delay_s=0.010)
    assert judged['poses_compared'] == late['poses_compared'] == len(p_ns)
    assert judged['tilt_max_rad'] < 1e-12 and judged['tip_max_m'] < 1e-12
    counts = dict.fromkeys(
        ('samples', 'lost', 'published', 'backlog_dropped', 'unanchored_dropped'), 0
    )
    counts.update(late_dropped=0, backstep_dropped=0)
    line = summary_line('x.ngc', counts, {**judged, 'delay_s': 0.01}, head_xy=True)
    assert line.endswith('; against the setpoints 10 ms earlier (stream.delay_s)'), line
    assert 'stream.delay_s' not in summary_line('x.ngc', counts, judged, head_xy=True)


def test_in_head_mode_a_delay_is_intended_for_the_tilt_and_a_tip_error_all_the_same():
    """A head 10 ms late tilts as intended and puts the tip off: LinuxCNC moves X/Y on time."""
    stamps = np.arange(0, 2_000_000_001, 1_000_000, dtype=np.int64) + 3_000_000_000
    t = (stamps - stamps[0]) * 1e-9
    samples = {
        'stamp_ns': stamps,
        'psi': 0.1 * t,
        'theta': 0.0 * t,
        'z': 0.3 + 0.0 * t,
        'X': 0.05 * t,
        'Y': 0.0 * t,
    }
    p_ns = stamps[100:-100] + 500_000
    late = (p_ns - stamps[0]) * 1e-9 - 0.010
    psi = 0.1 * late
    poses = {
        'stamp_ns': p_ns,
        'x': np.zeros(len(p_ns)),
        'y': np.zeros(len(p_ns)),
        'z': np.full(len(p_ns), 0.3),
        'ax': np.zeros(len(p_ns)),
        'ay': -np.sin(psi),
        'az': np.cos(psi),
    }
    out = tracking_errors(samples, poses, head_xy=False, tool_length_m=0.12, delay_s=0.010)
    assert out['tilt_max_rad'] < 1e-12  # the intended lag
    # the tool tip: 10 ms of 0.1 rad/s at 120 mm, against the programmed tip at the same stamp
    assert out['tip_max_m'] == pytest.approx(0.12 * 0.1 * 0.010, rel=1e-3)


def test_bad_arguments_are_one_line_and_exit_code_2(tmp_path):
    def bridge(*args):
        return subprocess.run(
            [sys.executable, '-m', 'prs3_ros.linuxcnc_bridge', *args],
            capture_output=True,
            text=True,
            cwd=REPO,
            timeout=60,
        )

    missing = bridge('--program', str(tmp_path / 'none.ngc'))
    assert missing.returncode == 2
    assert 'none.ngc: not a readable file' in missing.stderr
    xy = bridge('--config', str(REPO / 'config' / 'pm1_xy.yaml'), '--stdin', '--compensate')
    assert xy.returncode == 2 and "--compensate is for axes 'head'" in xy.stderr
    bad = tmp_path / 'bad.yaml'
    bad.write_text('/**/prs3_kinematics:\n  ros__parameters:\n    control_rate_hs: 500.0\n')
    typo = bridge('--config', str(bad), '--stdin')
    assert typo.returncode == 2 and 'control_rate_hz' in typo.stderr
    delay = bridge('--stdin', '--delay-s', '0.6')
    assert delay.returncode == 2 and '--delay-s must be in [0, 0.5] s' in delay.stderr


PACER = """
import gzip, sys, time
rows = [r.rstrip('\\n').split('\\t', 1) for r in gzip.open(sys.argv[1], 'rt')]
t0, w0 = float(rows[0][0]), time.monotonic()
out = sys.stdout
for arrival, line in rows:
    wait = w0 + float(arrival) - t0 - time.monotonic()
    if wait > 0:
        out.flush()
        time.sleep(wait)
    out.write(line + '\\n')
out.flush()
"""


def test_a_recording_on_stdin_is_streamed_to_the_node_and_summarised(tmp_path):
    # what halsampler printed for lines.ngc, at the pace it arrived (a backlog burst, then ten
    # lines every 10 ms): the node follows it, the bridge ends with the input and its summary
    config = REPO / 'config' / 'pm1.yaml'
    domain = domain_id(48)
    node = start(
        'prs3_ros.node', ['--ros-args', '--params-file', str(config)], domain, tmp_path / 'n.log'
    )
    drive = start('prs3_ros.mock_drive', ['--config', str(config)], domain, tmp_path / 'd.log')
    probe = ChainProbe(domain, 'platform_pose')
    try:
        probe.wait_for(lambda: len(probe.pose_list) > 10, 60.0, 'the node commanding')
        record = tmp_path / 'record.npz'
        pacer = subprocess.Popen(
            [sys.executable, '-c', PACER, str(DATA / 'lines.txt.gz')], stdout=subprocess.PIPE
        )
        with open(tmp_path / 'b.log', 'w') as log:
            bridge = subprocess.Popen(
                [
                    sys.executable,
                    '-m',
                    'prs3_ros.linuxcnc_bridge',
                    '--stdin',
                    '--config',
                    str(config),
                    '--record',
                    str(record),
                ],
                stdin=pacer.stdout,
                stdout=log,
                stderr=subprocess.STDOUT,
                env=ros_env(domain),
                cwd=REPO,
            )
            pacer.stdout.close()
            code = bridge.wait(timeout=120)
        pacer.wait(timeout=10)
    finally:
        probe.close()
        stop(node)
        stop(drive)
    text = (tmp_path / 'b.log').read_text()
    assert code == 0, text[-3000:]
    lines = len(gzip.open(DATA / 'lines.txt.gz', 'rt').readlines())
    found = re.search(
        r'prs3_linuxcnc: stdin: (\d+) samples, 0 lost, (\d+) published \((\d+) backlog', text
    )
    assert found, text[-2000:]
    samples, published, backlog = (int(v) for v in found.groups())
    assert samples == lines
    # the recording's reader attached 1.5 s late (about 1600 samples of backlog); a loaded
    # machine that delays the replay makes its catching up look like more
    assert 1000 < backlog < lines / 2
    data = np.load(record)
    sent = data['sample_stamp_ns'][data['sample_published'] == 1]
    assert len(sent) == published > lines / 3
    assert np.all(np.diff(sent) > 0)
    # the stamps are on the sample clock: one servo period apart, within the clock's drift
    # (ClockSyncSettings.max_drift) and slew (max_slew) allowances, 1e-3 each
    assert np.median(np.diff(sent)) == pytest.approx(1_000_000, rel=2.5e-3)
