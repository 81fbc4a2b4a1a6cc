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
Node speed at 500 Hz and 1 kHz, each figure against a baseline measured in the same run.

    bash scripts/bench.sh        (or: python bench/node.py in the project's venv, from the repo
    root)

A. Per-cycle compute, in process: the controller's step (ruckig sample + seeded forward
kinematics), the node's whole control callback (that plus message conversion and four publishes),
against a bare ``Ruckig.update`` + ``pass_to_input`` cycle, all under a 200 Hz stream of circle
goals. Five-axis (axes: head_xy): the controller's step in tool interpolation (inverse of all five
joints and its derivative every cycle) against joint interpolation (ruckig in joint space + forward
kinematics), under a 200 Hz RTCP stream (tip held, tool axis on a circle). B. The node as its own
process over DDS: control-period jitter and missed cycles (the node's own measurements on
/diagnostics, and the joint_commands stamps seen here), and the latency from a goal published by
this process to the first joint command that moves towards it.
"""

from __future__ import annotations

import argparse
import math
import os
from pathlib import Path
import platform
import statistics
import sys
import tempfile
import threading
import time

import numpy as np

REPO = Path(__file__).resolve().parents[1]
sys.path[:0] = [str(REPO), str(REPO / 'test')]  # the package and the tests' DDS helpers

from prs3_ros.config import (  # noqa: E402
    five_axis_limits_from_params,
    load_parameters,
    machine_from_params,
    mechanism_from_params,
    motion_limits_from_params,
)
from prs3_ros.controller import SpindleHeadController  # noqa: E402
from prs3_ros.conversions import pose_goal_msg  # noqa: E402
from prs3_ros.five_axis import FiveAxisController  # noqa: E402
from prs3_ros.node import Prs3Node  # noqa: E402
import rclpy  # noqa: E402
from rclpy.context import Context  # noqa: E402
from ros_probe import domain_id, Probe, start, stop  # noqa: E402
from ruckig import InputParameter, OutputParameter, Ruckig  # noqa: E402

CONFIG = REPO / 'config' / 'pm1.yaml'


def stats_us(samples) -> str:
    a = np.asarray(samples) * 1e6
    return (
        f'p50 {np.percentile(a, 50):7.1f} us  p99 {np.percentile(a, 99):7.1f} us  '
        f'max {a.max():8.1f} us'
    )


def circle_goal(k: int, rate_hz: float, z: float) -> tuple[float, float, float]:
    t = k / rate_hz
    return 0.2 * math.sin(2 * math.pi * t / 4.0), 0.2 * math.cos(2 * math.pi * t / 4.0), z


def node_in_process(params: dict, rate_hz: float, domain: int):
    """
    Return ``(context, node, clock)``: a node whose control step the bench calls itself.

    ``clock`` is the node's clock, ``[ns]``, for the bench to advance; the node commands from
    home (no drive in these benches) and has no timer.
    """
    context = Context()
    rclpy.init(context=context, domain_id=domain)
    clock = [1_000_000_000_000]
    node = Prs3Node(
        context=context,
        now_ns=lambda: clock[0],
        parameter_overrides=[
            rclpy.parameter.Parameter(k, value=v)
            for k, v in params.items()
            if k not in ('control_rate_hz', 'start_from')
        ]
        + [
            rclpy.parameter.Parameter('control_rate_hz', value=rate_hz),
            rclpy.parameter.Parameter('start_from', value='home'),
        ],
    )
    node.destroy_timer(node._timer)
    return context, node, clock


def in_process(rate_hz: float, cycles: int) -> None:
    params = load_parameters(CONFIG)
    mech = mechanism_from_params(params)
    limits = motion_limits_from_params(params)
    dt = 1.0 / rate_hz
    every = max(1, int(round(rate_hz / 200.0)))  # a goal every `every` cycles: 200 goals/s

    ctl = SpindleHeadController(mech, limits, cycle_time_s=dt)  # tracking: stream
    ctl.submit(*circle_goal(0, rate_hz, mech.home_z), stamp_s=0.0)
    step_s, goal_s = [], []
    for k in range(cycles):
        if k % every == 0:
            t0 = time.perf_counter()
            ctl.submit(*circle_goal(k, rate_hz, mech.home_z), stamp_s=k * dt)
            goal_s.append(time.perf_counter() - t0)
        t0 = time.perf_counter()
        ctl.step(now_s=k * dt)
        step_s.append(time.perf_counter() - t0)

    otg = Ruckig(dofs=3, delta_time=dt)
    inp, out = InputParameter(3), OutputParameter(3)
    inp.current_position = list(mech.inverse_tuple(*mech.home))
    inp.max_velocity, inp.max_acceleration = (
        list(limits.max_velocity),
        list(limits.max_acceleration),
    )
    inp.max_jerk = list(limits.max_jerk)
    bare_s = []
    for k in range(cycles):
        if k % every == 0:
            inp.target_position = list(mech.inverse_tuple(*circle_goal(k, rate_hz, mech.home_z)))
        t0 = time.perf_counter()
        otg.update(inp, out)
        out.pass_to_input(inp)
        bare_s.append(time.perf_counter() - t0)

    context, node, clock = node_in_process(params, rate_hz, domain_id(40))
    period_ns = round(1e9 / rate_hz)
    node_s = []
    for k in range(cycles):
        clock[0] += period_ns
        if k % every == 0:
            msg = pose_goal_msg(*circle_goal(k, rate_hz, mech.home_z), frame_id='prs3_base')
            msg.header.stamp.sec, msg.header.stamp.nanosec = divmod(clock[0], 1_000_000_000)
            node._on_goal(msg)
        t0 = time.perf_counter()
        node._on_cycle()
        node_s.append(time.perf_counter() - t0)
    diag = node._diag_cost.values()
    node.destroy_node()
    rclpy.try_shutdown(context=context)

    base = statistics.median(bare_s)
    print(f'  bare ruckig update      {stats_us(bare_s)}')
    print(
        f'  controller step         {stats_us(step_s)}   '
        f'p50 ratio {statistics.median(step_s) / base:5.1f}x'
    )
    print(
        f'  node control callback   {stats_us(node_s)}   '
        f'p50 ratio {statistics.median(node_s) / base:5.1f}x'
        f'   (p99 = {np.percentile(node_s, 99) * rate_hz * 100:.1f} % of the period)'
    )
    print(f'  goal handling (IK + stream fit, 200/s)  {stats_us(goal_s)}')
    print(f'  /diagnostics (build + publish, {len(diag)} in the run)  {stats_us(diag)}')


def servo_stream(rate_hz: float, cycles: int) -> None:
    """
    Goals at LinuxCNC's servo rate, 1 kHz, as the raw subscription hands them over (bytes).

    The node's goal handling per cycle (decode, checks, inverse kinematics, the stream fit of
    every setpoint since the last cycle) divided by the setpoints it took, and its whole
    control callback, against the bare ruckig cycle of the same run.
    """
    from rclpy.serialization import serialize_message

    params = load_parameters(CONFIG)
    mech = mechanism_from_params(params)
    context, node, clock = node_in_process(params, rate_hz, domain_id(42))
    t0_ns = clock[0]
    period_ns = round(1e9 / rate_hz)
    msg = pose_goal_msg(0.0, 0.0, mech.home_z, frame_id='prs3_base')
    k_goal = 0
    callback_s, per_goal_s = [], []
    warm = cycles // 10
    for k in range(cycles + warm):
        clock[0] += period_ns
        taken = 0
        while (k_goal + 1) * 1_000_000 <= clock[0] - t0_ns:  # the setpoints due by now
            k_goal += 1
            stamp_ns = t0_ns + k_goal * 1_000_000
            pose_goal_msg(*circle_goal(k_goal, 1000.0, mech.home_z), frame_id='prs3_base', out=msg)
            msg.header.stamp.sec, msg.header.stamp.nanosec = divmod(stamp_ns, 1_000_000_000)
            node._on_goal(serialize_message(msg))
            taken += 1
        node._goal_cost.clear()  # this cycle's goal handling alone
        t0 = time.perf_counter()
        node._on_cycle()
        elapsed = time.perf_counter() - t0
        if k >= warm:
            callback_s.append(elapsed)
            if taken and len(node._goal_cost):
                per_goal_s.append(node._goal_cost.values()[0] / taken)
    status = node.controller.stream_status()
    node.destroy_node()
    rclpy.try_shutdown(context=context)
    assert status['stream_active'] and not status['stream_steps'], status
    print(f'  node control callback   {stats_us(callback_s)}')
    print(f'  goal handling per setpoint (decode, checks, IK, fit)  {stats_us(per_goal_s)}')


def five_axis(rate_hz: float, cycles: int) -> None:
    params = load_parameters(REPO / 'config' / 'pm1_xy.yaml')
    machine = machine_from_params(params)
    joint_limits, tool_limits = five_axis_limits_from_params(params)
    tip = machine.tip_of(0.0, 0.0, 0.0, 0.0, machine.head.home_z, 0.0, 0.0, 0.0)
    every = max(1, int(round(rate_hz / 200.0)))
    results = {}
    for mode in ('joint', 'tool'):
        ctl = FiveAxisController(
            machine, joint_limits, tool_limits, cycle_time_s=1.0 / rate_hz, interpolation=mode
        )
        step_s, goal_s = [], []
        for k in range(cycles):
            if k % every == 0:
                psi, theta, _ = circle_goal(k, rate_hz, 0.0)
                t0 = time.perf_counter()
                ctl.submit(tip, 0.5 * psi, 0.5 * theta)
                goal_s.append(time.perf_counter() - t0)
            t0 = time.perf_counter()
            ctl.step()
            step_s.append(time.perf_counter() - t0)
        results[mode] = (step_s, goal_s)
    base = statistics.median(results['joint'][0])
    for mode in ('joint', 'tool'):
        step_s, goal_s = results[mode]
        print(
            f'  {mode:5s} interpolation step  {stats_us(step_s)}   p50 ratio to joint '
            f'{statistics.median(step_s) / base:4.2f}x | goal handling {stats_us(goal_s)}'
        )


def cpu_seconds(pid: int) -> float:
    """Return the CPU time (user + system, all threads) a process has used so far."""
    fields = Path(f'/proc/{pid}/stat').read_text().rsplit(')', 1)[1].split()
    return (int(fields[11]) + int(fields[12])) / os.sysconf('SC_CLK_TCK')


def stream_goals(probe, mech, stop_event, goal_rate_hz: float = 200.0) -> None:
    """Publish a stamped circle of pose goals until ``stop_event`` (the CNC's stream)."""
    k = 0
    t0 = time.monotonic()
    msg = pose_goal_msg(0.0, 0.0, mech.home_z, frame_id='prs3_base')
    while not stop_event.is_set():
        psi, theta, _ = circle_goal(k, goal_rate_hz, mech.home_z)
        pose_goal_msg(psi, theta, mech.home_z, frame_id='prs3_base', out=msg)
        msg.header.stamp = probe.node.get_clock().now().to_msg()
        probe.goal_pub.publish(msg)
        k += 1
        time.sleep(max(0.0, t0 + k / goal_rate_hz - time.monotonic()))


def over_dds(
    target: str,
    rate_hz: float,
    seconds: float,
    priority: int,
    loop='events-timer',
    goal_rate_hz: float = 200.0,
    switch_interval_s: float = 0.0,
):
    """
    Run ``target`` (``node`` or ``floor``) as its own process; measure it from here.

    This process is the one subscriber (joint_commands, parasitic_offset, platform_pose,
    /diagnostics) and the CNC (a stamped circle on pose_goal at ``goal_rate_hz``). Returns the
    figures.
    """
    mech = mechanism_from_params(load_parameters(CONFIG))
    domain = domain_id(41 + int(rate_hz) % 50 + (7 if target == 'floor' else 0))
    log = Path(tempfile.mkdtemp()) / f'{target}.log'
    if target == 'node':
        args = ['--ros-args', '--params-file', str(CONFIG), '-p', f'control_rate_hz:={rate_hz}']
        args += ['-p', 'start_from:=home', '-p', f'realtime_priority:={priority}']
        proc = start('prs3_ros.node', args, domain, log)
    else:
        args = ['--rate-hz', str(rate_hz), '--realtime', str(priority), '--loop', loop]
        args += ['--switch-interval', str(switch_interval_s)]
        proc = start('bench.floor_node', args, domain, log)
    probe = Probe(domain)
    stop_goals = threading.Event()
    cnc = threading.Thread(
        target=stream_goals, args=(probe, mech, stop_goals, goal_rate_hz), daemon=True
    )
    try:
        probe.wait_connected()
        cnc.start()
        time.sleep(1.0)  # warm-up: the stream engaged, the caches warm
        probe.clear()
        cpu0, t0 = cpu_seconds(proc.pid), time.monotonic()
        time.sleep(seconds)
        cpu1, t1 = cpu_seconds(proc.pid), time.monotonic()
        joints, _, _, _ = probe.snapshot()
        with probe.lock:
            diags = list(probe.loop_diagnostics)
    finally:
        stop_goals.set()
        cnc.join()
        probe.close()
        code = stop(proc)
    if code != 0:
        raise RuntimeError(f'{target} exited {code}: {log.read_text()[-2000:]}')
    stamps = np.array([j[0] for j in joints], dtype=np.int64)
    gaps = np.diff(stamps) * 1e-9
    own = [d[3] for d in diags if 'compute_p99_us' in d[3]][-1]
    return {
        'compute_p50': float(own['compute_p50_us']),
        'compute_p99': float(own['compute_p99_us']),
        'cpu': 100.0 * (cpu1 - cpu0) / (t1 - t0),
        'jitter_p99': float(np.percentile(np.abs(gaps - 1.0 / rate_hz), 99)) * 1e6,
        'late': int(np.sum(gaps > 1.5 / rate_hz)),
        'cycles': len(gaps),
        'diag_p99': float(own['diagnostics_p99_us']) if 'diagnostics_p99_us' in own else None,
        'realtime': own.get('realtime', 'floor'),
    }


def flood(rate_hz: float, goal_rate_hz: float, seconds: float, target: str = 'node') -> dict:
    """
    Send valid random goals at ``goal_rate_hz`` for ``seconds`` into ``target`` at ``rate_hz``.

    Each goal is a step (a tilt up to 0.2 rad anywhere in the square, stamped as sent): what a
    misbehaving controller's burst looks like; ``target`` is ``node`` or ``floor`` (which takes
    the goals and drops them). Measured by the joint_commands stamps: how many cycles ran during
    the flood against the rate, the longest period; by the process's own count: cycles it
    missed; for the node whether the head came to rest exactly on the last goal sent, and its
    count of goals it took, superseded and dropped.
    """
    import random

    params = load_parameters(CONFIG)
    mech = mechanism_from_params(params)
    domain = domain_id(20 + int(rate_hz) % 10 + (5 if target == 'floor' else 0))
    log = Path(tempfile.mkdtemp()) / f'{target}.log'
    if target == 'node':
        args = ['--ros-args', '--params-file', str(CONFIG), '-p', f'control_rate_hz:={rate_hz}']
        proc = start('prs3_ros.node', args + ['-p', 'start_from:=home'], domain, log)
    else:
        proc = start('bench.floor_node', ['--rate-hz', str(rate_hz)], domain, log)
    probe = Probe(domain, poses=False)
    rng = random.Random(7)
    try:
        probe.wait_connected()
        time.sleep(0.5)
        # the goals made beforehand, so that this sender keeps the rate on a 2-core machine
        # (made one by one it reached 2 kHz of the 5); each stamped as sent, by the system
        # clock that is the node's ROS time
        count = int(goal_rate_hz * seconds)
        goals = [
            (rng.uniform(-0.2, 0.2), rng.uniform(-0.2, 0.2), mech.home_z) for _ in range(count)
        ]
        msgs = [pose_goal_msg(*g, frame_id='prs3_base') for g in goals]
        with probe.lock:
            missed0 = [d[3] for d in probe.loop_diagnostics if 'missed_cycles' in d[3]]
        sent = 0
        t0 = time.monotonic()
        cpu0 = cpu_seconds(proc.pid)
        start_ns = probe.node.get_clock().now().nanoseconds
        while sent < count and time.monotonic() - t0 < seconds:
            msg = msgs[sent]
            msg.header.stamp.sec, msg.header.stamp.nanosec = divmod(time.time_ns(), 1_000_000_000)
            probe.goal_pub.publish(msg)
            sent += 1
            time.sleep(max(0.0, t0 + sent / goal_rate_hz - time.monotonic()))
        end_ns = probe.node.get_clock().now().nanoseconds
        cpu = 100.0 * (cpu_seconds(proc.pid) - cpu0) / (time.monotonic() - t0)
        if target == 'node':
            target_q = mech.inverse(*goals[sent - 1])
            probe.wait_for(lambda: probe.settled(target_q, tol=1e-9), 30.0, 'the last goal')
        time.sleep(1.5)  # the loop status of after the flood
        with probe.lock:
            joints = list(probe.joints)
            diags = [d[3] for d in probe.loop_diagnostics if 'missed_cycles' in d[3]]
            head = list(probe.diagnostics)
    finally:
        probe.close()
        code = stop(proc)
    if code != 0:
        raise RuntimeError(f'{target} exited {code}: {log.read_text()[-2000:]}')
    stamps = np.array([j[0] for j in joints if start_ns <= j[0] <= end_ns], dtype=np.int64)
    gaps = np.diff(stamps) * 1e-9
    loop = diags[-1] if diags else {}
    values = head[-1][3] if head else {}
    before = int(missed0[-1]['missed_cycles']) if missed0 else 0
    return {
        'target': target,
        'sent': sent,
        'sent_rate': sent / seconds,
        'cycles': len(stamps),
        'expected': (end_ns - start_ns) * 1e-9 * rate_hz,
        'longest_periods': float(gaps.max() * rate_hz) if gaps.size else float('nan'),
        'missed': int(loop.get('missed_cycles', 0)) - before,
        'cpu': cpu,
        'taken': loop.get('goals_taken', values.get('goals_accepted', '?')),
        'dropped': loop.get('goals_dropped', '?'),
        'superseded': loop.get('goals_superseded', '?'),
        'deferred': loop.get('goal_cycles_deferred', '?'),
        'compute_max_us': float(loop.get('compute_max_us', 'nan')),
        'goals_max_us': float(loop.get('goals_max_us', 'nan')),
    }


def flood_report(rate_hz: float, goal_rate_hz: float, seconds: float) -> None:
    for target in ('floor', 'node'):
        r = flood(rate_hz, goal_rate_hz, seconds, target)
        line = (
            f'  {target:5s}: {r["sent"]} goals in {seconds:g} s ({r["sent_rate"]:.0f}/s) into '
            f'{rate_hz:g} Hz: {r["cycles"]} cycles of {r["expected"]:.0f} '
            f'({100 * r["cycles"] / r["expected"]:.1f} %), longest period '
            f'{r["longest_periods"]:.2f} periods, {r["missed"]} late by its own clock, '
            f'CPU {r["cpu"]:.0f} %'
        )
        if target == 'node':
            line += (
                f'; at rest on the last goal; goals taken {r["taken"]}, superseded '
                f'{r["superseded"]}, dropped {r["dropped"]}, cycles that deferred goals '
                f'{r["deferred"]}; longest cycle {r["compute_max_us"] / 1e3:.1f} ms (goal '
                f'handling {r["goals_max_us"] / 1e3:.1f} ms)'
            )
        print(line)


def stream_1k(seconds: float) -> None:
    """Measure a 1 kHz goal stream (LinuxCNC's servo rate) into 1 kHz control, with the floor."""
    priorities = [0, 80] if realtime_allowed() else [0]
    for prio in priorities:
        floor = over_dds('floor', 1000.0, seconds, prio, goal_rate_hz=1000.0)
        node = over_dds('node', 1000.0, seconds, prio, goal_rate_hz=1000.0)
        label = f'SCHED_FIFO {prio}' if prio else 'normal scheduling'
        print(f'\n  -- 1 kHz goals, 1 kHz control, {label}')
        print(row('floor', floor, 1000.0))
        print(row('node', node, 1000.0))
        print(
            f'  node/floor: compute p50 {node["compute_p50"] / floor["compute_p50"]:.2f}, '
            f'CPU {node["cpu"] / floor["cpu"]:.2f}; '
            f'late {100 * node["late"] / node["cycles"]:.2f} % '
            f'against {100 * floor["late"] / floor["cycles"]:.2f} %'
        )


def soak(seconds: float) -> None:
    """Run 1 kHz control long under a 200 Hz stream, normal scheduling, with the floor."""
    floor = over_dds('floor', 1000.0, seconds, 0)
    node = over_dds('node', 1000.0, seconds, 0)
    print(row('floor', floor, 1000.0))
    print(row('node', node, 1000.0))
    share = [100.0 * r['late'] / max(1, r['cycles']) for r in (node, floor)]
    print(
        f"  late {share[0]:.2f} % against the floor's {share[1]:.2f} % "
        f'({share[0] / max(share[1], 1e-9):.2f}x)'
    )


def latency(rate_hz: float, seconds: float) -> None:
    """Goal published here -> first joint command moving towards it (step goals from rest)."""
    params = load_parameters(CONFIG)
    mech = mechanism_from_params(params)
    domain = domain_id(30 + int(rate_hz) % 20)
    log = Path(tempfile.mkdtemp()) / 'node.log'
    args = ['--ros-args', '--params-file', str(CONFIG), '-p', f'control_rate_hz:={rate_hz}']
    proc = start('prs3_ros.node', args + ['-p', 'start_from:=home'], domain, log)
    probe = Probe(domain)
    try:
        probe.wait_connected()
        goals = [(0.06, 0.0, mech.home_z), (-0.06, 0.0, mech.home_z)]
        probe.clear()
        sent = []  # (time sent, direction of the move per slider)
        end = time.monotonic() + seconds
        k = 0
        while time.monotonic() < end:
            goal = goals[k % 2]
            probe.wait_for(
                lambda: probe.joints and max(map(abs, probe.joints[-1][2])) == 0.0, 5.0, 'rest'
            )
            with probe.lock:
                here = probe.joints[-1][1]
            sent.append((time.monotonic(), np.sign(mech.inverse(*goal) - np.asarray(here))))
            probe.goal_pub.publish(pose_goal_msg(*goal, frame_id='prs3_base'))
            time.sleep(0.5)  # no busy polling here: it would steal a core from the node
            k += 1
        with probe.lock:
            recv = np.array(probe.recv_times)
            vel = np.array([j[2] for j in probe.joints])
    finally:
        probe.close()
        stop(proc)
    latencies = []
    for t_sent, sign in sent:
        later = np.nonzero((recv > t_sent) & np.any(np.sign(vel) * sign > 0, axis=1))[0]
        if later.size:
            latencies.append(recv[later[0]] - t_sent)
    lat = np.asarray(latencies) * 1e3
    print(
        f'  {rate_hz:g} Hz: goal -> first joint command moving towards it ({len(lat)} goals): '
        f'p50 {np.percentile(lat, 50):.2f} ms  p99 {np.percentile(lat, 99):.2f} ms'
        f'  (one period = {1e3 / rate_hz:.1f} ms)'
    )


def realtime_allowed() -> bool:
    """Tell whether this user may use SCHED_FIFO here (tried in a child thread's process)."""
    try:
        os.sched_setscheduler(0, os.SCHED_FIFO, os.sched_param(1))
    except (AttributeError, PermissionError, OSError):
        return False
    os.sched_setscheduler(0, os.SCHED_OTHER, os.sched_param(0))
    return True


def row(name: str, r: dict, rate_hz: float) -> str:
    return (
        f'  {name:<5} compute p50 {r["compute_p50"]:6.1f} us p99 {r["compute_p99"]:6.1f} us | '
        f'CPU {r["cpu"]:5.1f} % | jitter p99 {r["jitter_p99"]:6.0f} us | late '
        f'{r["late"]:3d} of {r["cycles"]} ({100.0 * r["late"] / max(1, r["cycles"]):.2f} %)'
        + (f' | /diagnostics p99 {r["diag_p99"]:.0f} us' if r['diag_p99'] is not None else '')
    )


def floor_comparison(seconds: float) -> None:
    """Compare the node with the floor, 500 Hz and 1 kHz, with and without real-time priority."""
    priorities = [0, 80] if realtime_allowed() else [0]
    if len(priorities) == 1:
        print('  (SCHED_FIFO refused to this user: real-time rows skipped)')
    for rate in (500.0, 1000.0):
        for prio in priorities:
            floor = over_dds('floor', rate, seconds, prio)
            node = over_dds('node', rate, seconds, prio)
            label = f'SCHED_FIFO {prio}' if prio else 'normal scheduling'
            print(f'\n  -- {rate:g} Hz, {label} (node: realtime {node["realtime"]})')
            print(row('floor', floor, rate))
            print(row('node', node, rate))
            late_ratio = (node['late'] + 1) / (floor['late'] + 1)
            print(
                f'  node/floor: compute p50 {node["compute_p50"] / floor["compute_p50"]:.2f}, '
                f'p99 {node["compute_p99"] / floor["compute_p99"]:.2f}, '
                f'CPU {node["cpu"] / floor["cpu"]:.2f}, late cycles (n+1)/(f+1) {late_ratio:.2f}'
            )


#: The designs the executors part compares: (label, floor --loop, sys.setswitchinterval s).
DESIGNS = (
    ('events-timer', 'events-timer', 0.0),
    ('deadline', 'deadline', 0.0),
    ('timer', 'timer', 0.0),
    ('groups', 'callback-groups', 0.0),
    ('groups 0.1ms', 'callback-groups', 1e-4),
    ('thread', 'thread', 0.0),
    ('thread 0.1ms', 'thread', 1e-4),
)


def executors(seconds: float) -> None:
    """
    Run the floor under each way of running cycles: 1 kHz control, a 1 kHz goal stream.

    With and without SCHED_FIFO; the thread designs also with ``sys.setswitchinterval(1e-4)``.
    """
    for prio in [0, 80] if realtime_allowed() else [0]:
        print(f'  -- {"SCHED_FIFO 80" if prio else "normal scheduling"}, 1 kHz goals')
        for label, loop, switch in DESIGNS:
            r = over_dds(
                'floor', 1000.0, seconds, prio, loop=loop, goal_rate_hz=1000.0,
                switch_interval_s=switch,
            )
            print(row(label.ljust(12), r, 1000.0))


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument('--cycles', type=int, default=5000)
    parser.add_argument('--seconds', type=float, default=8.0, help='DDS part: seconds per run')
    parser.add_argument(
        '--only',
        choices=(
            'in-process',
            'five-axis',
            'floor',
            'executors',
            'latency',
            'flood',
            'stream1k',
            'soak',
        ),
    )
    parser.add_argument('--soak-seconds', type=float, default=40.0)
    args = parser.parse_args()
    print(
        f'machine: {platform.machine()}, '
        f'{platform.python_implementation()} {platform.python_version()}, '
        f'{os.cpu_count()} cores'
    )
    if args.only in (None, 'in-process'):
        for rate in (500.0, 1000.0):
            print(
                f'\n== {rate:g} Hz, in process, {args.cycles} cycles under a 200 Hz stamped '
                'circle-goal stream'
            )
            in_process(rate, args.cycles)
            print(f'\n== {rate:g} Hz, in process, {args.cycles} cycles, a 1 kHz setpoint stream')
            servo_stream(rate, args.cycles)
    if args.only in (None, 'five-axis'):
        for rate in (500.0, 1000.0):
            print(
                f'\n== {rate:g} Hz, five-axis controller, {args.cycles} cycles '
                'under a 200 Hz RTCP stream'
            )
            five_axis(rate, args.cycles)
    if args.only in (None, 'floor'):
        print(
            f'\n== over DDS, {args.seconds:g} s each: prs3_node against the floor of rclpy '
            '(bench/floor_node.py), one subscriber process, a 200 Hz goal stream'
        )
        floor_comparison(args.seconds)
    if args.only in (None, 'executors'):
        print(f'\n== executors: the floor at 1 kHz, {args.seconds:g} s each')
        executors(args.seconds)
    if args.only in (None, 'flood'):
        print('\n== a flood of valid step goals over DDS, 5 kHz for 2 s into 500 Hz control')
        for _ in range(3):
            flood_report(500.0, 5000.0, 2.0)
    if args.only in (None, 'stream1k'):
        print(f'\n== a 1 kHz goal stream over DDS, {args.seconds:g} s each')
        stream_1k(args.seconds)
    if args.only in (None, 'soak'):
        print(f'\n== a {args.soak_seconds:g} s soak over DDS: 1 kHz control, a 200 Hz goal stream')
        soak(args.soak_seconds)
    if args.only in (None, 'latency'):
        print('\n== latency over DDS, step goals')
        for rate in (500.0, 1000.0):
            latency(rate, args.seconds)
    return 0


if __name__ == '__main__':
    sys.exit(main())
