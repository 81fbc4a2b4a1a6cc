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
from pathlib import Path
import platform
import statistics
import sys
import tempfile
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


def in_process(rate_hz: float, cycles: int) -> None:
    params = load_parameters(CONFIG)
    mech = mechanism_from_params(params)
    limits = motion_limits_from_params(params)
    dt = 1.0 / rate_hz
    every = max(1, int(round(rate_hz / 200.0)))  # a goal every `every` cycles: 200 goals/s

    ctl = SpindleHeadController(mech, limits, cycle_time_s=dt)
    ctl.submit(*circle_goal(0, rate_hz, mech.home_z))
    step_s, goal_s = [], []
    for k in range(cycles):
        if k % every == 0:
            t0 = time.perf_counter()
            ctl.submit(*circle_goal(k, rate_hz, mech.home_z))
            goal_s.append(time.perf_counter() - t0)
        t0 = time.perf_counter()
        ctl.step()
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

    context = Context()
    rclpy.init(context=context, domain_id=domain_id(40))
    node = Prs3Node(
        context=context,
        parameter_overrides=[
            rclpy.parameter.Parameter(k, value=v)
            for k, v in params.items()
            if k not in ('control_rate_hz', 'start_from')
        ]
        + [
            rclpy.parameter.Parameter('control_rate_hz', value=rate_hz),
            rclpy.parameter.Parameter('start_from', value='home'),  # no drive in this bench
        ],
    )
    node.destroy_timer(node._timer)  # we call the control step ourselves
    node_s = []
    for k in range(cycles):
        if k % every == 0:
            node._on_goal(
                pose_goal_msg(*circle_goal(k, rate_hz, mech.home_z), frame_id='prs3_base')
            )
        t0 = time.perf_counter()
        node._on_cycle()
        node_s.append(time.perf_counter() - t0)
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
    print(f'  goal handling (IK + ruckig plan, 200/s)  {stats_us(goal_s)}')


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


def over_dds(rate_hz: float, seconds: float) -> None:
    params = load_parameters(CONFIG)
    mech = mechanism_from_params(params)
    domain = domain_id(41 + int(rate_hz))
    log = Path(tempfile.mkdtemp()) / 'node.log'
    proc = start(
        'prs3_ros.node',
        [
            '--ros-args',
            '--params-file',
            str(CONFIG),
            '-p',
            f'control_rate_hz:={rate_hz}',
            '-p',
            'start_from:=home',
        ],
        domain,
        log,
    )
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
        latencies = []
        for t_sent, sign in sent:
            later = np.nonzero((recv > t_sent) & np.any(np.sign(vel) * sign > 0, axis=1))[0]
            if later.size:
                latencies.append(recv[later[0]] - t_sent)
        joints, _, _, diags = probe.snapshot()
        stamps = np.array([j[0] for j in joints]) * 1e-9
        gaps = np.diff(stamps)
        last = [d for d in diags if 'period_p99_us' in d[3]][-1][3]
        print(
            f"  node's own: compute p50 {last['compute_p50_us']} us "
            f'p99 {last["compute_p99_us"]} us max {last["compute_max_us"]} us | '
            f'period p50 {last["period_p50_us"]} us p99 {last["period_p99_us"]} us'
            f' | missed cycles {last["missed_cycles"]} of {last["cycles"]}'
        )
        dev = np.abs(gaps - 1.0 / rate_hz)
        print(
            '  joint_commands stamps seen here: period jitter p99 '
            f'{np.percentile(dev, 99) * 1e6:.0f} us, '
            f'{int(np.sum(gaps > 1.5 / rate_hz))} gaps > 1.5 periods in {len(gaps)}'
        )
        lat = np.asarray(latencies) * 1e3
        print(
            f'  goal -> first joint command moving towards it ({len(lat)} goals): '
            f'p50 {np.percentile(lat, 50):.2f}'
            f' ms  p99 {np.percentile(lat, 99):.2f} ms  (one period = {1e3 / rate_hz:.1f} ms)'
        )
    finally:
        probe.close()
        stop(proc)


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument('--cycles', type=int, default=5000)
    parser.add_argument('--seconds', type=float, default=8.0, help='DDS part: seconds per rate')
    args = parser.parse_args()
    print(
        f'machine: {platform.machine()}, '
        f'{platform.python_implementation()} {platform.python_version()}, '
        f'{__import__("os").cpu_count()} cores'
    )
    for rate in (500.0, 1000.0):
        print(
            f'\n== {rate:g} Hz, in process, {args.cycles} cycles under a 200 Hz circle-goal stream'
        )
        in_process(rate, args.cycles)
    for rate in (500.0, 1000.0):
        print(
            f'\n== {rate:g} Hz, five-axis controller, {args.cycles} cycles '
            'under a 200 Hz RTCP stream'
        )
        five_axis(rate, args.cycles)
    for rate in (500.0, 1000.0):
        print(f'\n== {rate:g} Hz, node process over DDS, {args.seconds:g} s of step goals')
        over_dds(rate, args.seconds)
    return 0


if __name__ == '__main__':
    sys.exit(main())
