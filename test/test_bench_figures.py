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
The figures of ``bench/linuxcnc.py`` and ``bench/node.py``, on made-up records.

No process is started: the chain's processes, the probe, the stall watcher, the clocks and the
CPU counters are stand-ins that hand the bench's own arithmetic records made here, and each
figure is checked against a value computed here independently.
"""

from collections import namedtuple
import json
import math
import threading
import types

import numpy as np
import pytest
from scripts_under_test import load_script

bench = load_script('bench_linuxcnc', 'bench/linuxcnc.py')
node_bench = load_script('bench_node', 'bench/node.py')

Limits = namedtuple('Limits', 'max_velocity max_acceleration max_jerk')
MS = 1_000_000
S0 = 1_000_000_000_000  # the first sample's stamp, ns


class FakeClock:
    """``time`` for a bench: ``monotonic`` steps by ``step`` per call, ``sleep`` adds its time."""

    def __init__(self, step: float = 0.0, on_sleep=None) -> None:
        self.t = 0.0
        self.step = step
        self.on_sleep = on_sleep

    def monotonic(self) -> float:
        now = self.t
        self.t += self.step
        return now

    def sleep(self, seconds: float) -> None:
        self.t += seconds
        if self.on_sleep is not None:
            self.on_sleep(seconds)

    def time_ns(self) -> int:
        return int(self.t * 1e9)


class FakeProc:
    """A started process: its pid, a bridge that runs for one poll, then exits 0."""

    def __init__(self, pid: int) -> None:
        self.pid = pid
        self.polls = 0

    def poll(self):
        self.polls += 1
        return None if self.polls == 1 else 0

    def wait(self) -> int:
        return 0


def test_the_slider_ratios_are_each_derivative_over_its_own_limit_of_its_own_joint():
    """v, a and j over their limits per joint; a repeated stamp skipped; jerk only in step."""
    period = 2 * MS
    stamps = [0, period, 2 * period, 2 * period, 3 * period, 5 * period, 6 * period, 7 * period]
    vels = [
        (0.00, 0.0, 0.0),
        (0.01, 0.0, 0.0),
        (0.03, 0.0, -0.002),
        (9.99, 9.9, 9.99),  # the same stamp again: skipped
        (0.04, 0.0, -0.006),
        (0.02, 0.0, -0.010),  # after a lost message (two periods)
        (0.02, 0.0, -0.014),
        (0.00, 0.0, -0.014),
    ]
    joints = [(t, (0.0, 0.0, 0.0), v) for t, v in zip(stamps, vels)]
    limits = Limits((0.1, 1.0, 0.02), (2.0, 1.0, 5.0), (1000.0, 1.0, 500.0))
    got = bench.derivative_ratios(joints, limits, n_joints=3)
    kept = [(t, v) for k, (t, v) in enumerate(zip(stamps, vels)) if k != 3]
    v = max(abs(vel[i]) / limits.max_velocity[i] for _, vel in kept for i in range(3))
    acc = []
    for (t0, v0), (t1, v1) in zip(kept[:-1], kept[1:]):
        dt = (t1 - t0) * 1e-9
        acc.append((dt, [(b - a) / dt for a, b in zip(v0, v1)]))
    a = max(abs(x[i]) / limits.max_acceleration[i] for _, x in acc for i in range(3))
    j = 0.0
    for (dt0, a0), (dt1, a1) in zip(acc[:-1], acc[1:]):
        if dt0 == dt1 == period * 1e-9:  # both steps one period: the lost one's neighbours out
            j = max(j, *(abs(y - x) / dt1 / limits.max_jerk[i] for i, (x, y) in
                         enumerate(zip(a0, a1))))
    assert got == {'v': pytest.approx(v), 'a': pytest.approx(a), 'j': pytest.approx(j),
                   'joints': 3}
    assert got['v'] == pytest.approx(0.7)  # joint 2's 0.014 of 0.02, not joint 0's 0.04 of 0.1
    assert got['a'] == pytest.approx(5.0)  # joint 0's 10 m/s^2 of 2, not of joint 1's 1
    assert got['j'] > 0.0


def test_a_jerk_step_of_1_4_periods_counts_and_1_5_does_not():
    """A period of up to just under 1.5 of the median is consecutive for the jerk; 1.5 is not."""
    limits = Limits((1.0,), (1.0,), (1.0,))
    base = [0, 10 * MS, 20 * MS, 30 * MS]
    for last, counted in ((44 * MS, True), (45 * MS, False)):
        stamps = base + [last]
        vels = [0.0, 0.0, 0.0, 0.0, 1.0]
        joints = [(t, (0.0,), (v,)) for t, v in zip(stamps, vels)]
        got = bench.derivative_ratios(joints, limits, n_joints=1)
        dt = (last - 30 * MS) * 1e-9
        expected = (1.0 / dt) / (0.5 * (dt + 0.01)) if counted else 0.0
        assert got['j'] == pytest.approx(expected)


def _stream(delay_s: float = 0.0, moving: bool = False):
    """
    Return the stand-ins and the made-up records of one head run of ``run_once``.

    Samples every 1 ms for 1 s from ``S0``, two unpublished (a 3 ms step: no hole) and four
    (a 5 ms step: a hole); poses every 2 ms from 10 ms before to 11 ms after, with steps of
    3 ms, 20 ms, 25 ms and 3.5 ms; joint commands every 2 ms up to 1.2 s after the last sample,
    at rest on the end from 0.1 s after it (``moving``: the last command still moving).
    """
    params = bench.load_parameters(bench.HEAD)
    mech = bench.mechanism_from_params(params)
    n = 1000
    s_ns = S0 + np.arange(n, dtype=np.int64) * MS
    published = np.ones(n, dtype=np.int64)
    published[[200, 201, 500, 501, 502, 503]] = 0
    offs = [-50_000, -10_000]  # the poses, us from S0 (a 40 ms step before the samples)

    def go(step, until):
        while offs[-1] + step <= until:
            offs.append(offs[-1] + step)

    go(2000, 98_000)
    offs.append(101_000)  # 3 ms: not over 3 ms
    go(2000, 299_000)
    offs.append(319_000)  # 20 ms: over 3 ms, not a late cycle
    go(2000, 699_000)
    offs.append(724_000)  # 25 ms: a late cycle
    go(2000, 850_000)
    offs.append(853_500)  # 3.5 ms
    go(2000, 1_011_000)
    p_ns = S0 + np.asarray(offs, dtype=np.int64) * 1000
    record = {
        'summary': json.dumps({'samples': n, 'lost': 0, 'late_dropped': 4}),
        'sample_stamp_ns': s_ns,
        'sample_psi': np.zeros(n),
        'sample_theta': np.zeros(n),
        'sample_z': np.full(n, mech.home_z),
        'sample_published': published,
        'sample_latency_s': np.arange(1, n + 1) * 1e-3,
        'pose_stamp_ns': p_ns,
        'pose_ax': np.zeros(len(p_ns)),
        'pose_ay': np.zeros(len(p_ns)),
        'pose_az': np.ones(len(p_ns)),
    }
    last = int(s_ns[-1]) + round(delay_s * 1e9)
    end = np.asarray(mech.inverse(0.0, 0.0, mech.home_z), dtype=float)
    joints = []
    for k, t in enumerate(range(int(s_ns[0]), last + 1_200 * MS + 1, 2 * MS)):
        if t < last + 100 * MS:
            joints.append((t, tuple(end - 1e-3), (0.001, 0.001, 0.001)))
        else:
            joints.append((t, tuple(end + [2e-10, 0.0, 0.0]), (0.0, 0.0, 0.0)))
    if moving:
        joints[-1] = (joints[-1][0], joints[-1][1], (0.0, -1e-6, 0.0))
    stalls = [
        (S0 - 500 * MS, S0 - 400 * MS),  # before the run: left out
        (S0 - 100 * MS, S0),  # ends on the first sample: in
        (S0 + 600 * MS, S0 + 610 * MS),
        (S0 + 995 * MS, S0 + 2000 * MS),  # starts before the last sample: in
        (S0 + 1000 * MS, S0 + 1100 * MS),  # after the last sample: left out
    ]
    return params, record, joints, stalls, end


def _run_once(monkeypatch, delay_s=0.0, moving=False):
    """Run ``bench.run_once`` on ``_stream``'s records; return its figures and the records."""
    params, record, joints, stalls, end = _stream(delay_s, moving)
    calls = []

    def tracking_errors(samples, poses, *, head_xy, tool_length_m):
        calls.append((samples, poses, head_xy, tool_length_m))
        return {'poses_compared': len(poses['stamp_ns'])}

    def start(module, args, domain, log):
        log.write_text('')
        if module == 'prs3_ros.linuxcnc_bridge':
            np.savez(args[args.index('--record') + 1], **record)
            return FakeProc(22)
        return FakeProc(11 if module == 'prs3_ros.node' else 33)

    cpu = {11: [10.0, 12.5], 22: [3.0, 3.25]}

    class Probe:

        def __init__(self, domain):
            self.lock = threading.Lock()
            self.joints = joints
            self.first_joint_at = 7.0

        def wait_for(self, predicate, timeout, what):
            assert predicate(), what

        def close(self):
            pass

    class Watch:

        def __init__(self, prefix=()):
            pass

        def close(self):
            return list(stalls)

    monkeypatch.setattr(bench, 'tracking_errors', tracking_errors)
    monkeypatch.setattr(bench, 'start', start)
    monkeypatch.setattr(bench, 'stop', lambda proc: 0)
    monkeypatch.setattr(bench, 'domain_id', lambda offset: 0)
    monkeypatch.setattr(bench, 'BenchProbe', Probe)
    monkeypatch.setattr(bench, 'StallWatch', Watch)
    monkeypatch.setattr(bench, 'cpu_seconds', lambda pid: cpu[pid].pop(0))
    monkeypatch.setattr(bench, 'time', FakeClock(step=2.0))
    monkeypatch.setattr(bench.os, 'getloadavg', lambda: (1.5, 1.0, 0.5))
    r = bench.run_once(
        'cone', bench.HEAD, tracking='stream', rate_hz=500.0, offset=0, delay_s=delay_s
    )
    return r, calls, params, record, joints, stalls, end


def _outside(stamps, windows):
    """Return the stamps not within 5 ms before to 300 ms after any window (a loop, by hand)."""
    out = []
    for p in stamps:
        if not any(a - 5 * MS <= p <= b + 300 * MS for a, b in windows):
            out.append(int(p))
    return out


def test_clean_leaves_out_the_stalls_and_steady_also_the_holes_and_the_late_cycles(monkeypatch):
    """Clean: the stalls of the run; steady: also the 5 ms hole and the 25 ms pose gap."""
    r, calls, params, record, _, stalls, _ = _run_once(monkeypatch)
    assert len(calls) == 3
    (s_all, p_all, *_), (_, p_clean, *_), (_, p_steady, *_) = calls
    stamps = record['pose_stamp_ns']
    assert list(p_all['stamp_ns']) == list(stamps)
    in_run = stalls[1:4]
    assert r['stalls'] == 3
    assert list(p_clean['stamp_ns']) == _outside(stamps, in_run)
    hole = (S0 + 499 * MS, S0 + 504 * MS)
    late = (S0 + 699 * MS, S0 + 724 * MS)
    assert list(p_steady['stamp_ns']) == _outside(stamps, in_run + [hole, late])
    assert len(p_steady['stamp_ns']) < len(p_clean['stamp_ns']) < len(stamps)
    for kept in (p_clean, p_steady):  # every pose field cut alike
        assert all(len(v) == len(kept['stamp_ns']) for v in kept.values())
    assert r['errors'] == {'poses_compared': len(stamps)}
    assert r['steady'] == {'poses_compared': len(p_steady['stamp_ns'])}
    assert calls[0][2] is False and calls[0][3] == pytest.approx(
        float(params.get('machine.tool_length_m', bench.TOOL_M))
    )


def test_pose_gaps_over_3_ms_are_counted_between_the_first_and_last_sample(monkeypatch):
    """The 20, 25 and 3.5 ms gaps are over 3 ms; the 3 ms one is not; the max is 25 ms."""
    r = _run_once(monkeypatch)[0]
    assert r['pose_gaps_over_3ms'] == 3
    assert r['pose_gap_max_ms'] == pytest.approx(25.0)


def test_the_stream_end_is_the_last_commands_distance_and_its_rest(monkeypatch):
    """End error 2e-10 m (within 1e-9: at rest on the end), at rest from 101 ms after the end."""
    r, _, _, _, joints, _, end = _run_once(monkeypatch)
    assert r['end_error_m'] == pytest.approx(2e-10, rel=1e-3)
    assert r['end_at_rest'] is True
    assert r['rest_after_s'] == pytest.approx(0.101)  # the first command at rest: 1.1 s in
    limits = bench.motion_limits_from_params(bench.load_parameters(bench.HEAD))
    assert r['ratios'] == bench.derivative_ratios(joints, limits, n_joints=3)
    assert r['ratios']['v'] == pytest.approx(0.001 / 0.1)


def test_a_stream_ending_in_motion_is_not_at_rest(monkeypatch):
    """The last command moving: not at rest, and no time from which it rests."""
    r = _run_once(monkeypatch, moving=True)[0]
    assert r['end_at_rest'] is False
    assert r['rest_after_s'] is None


def test_cpu_latency_start_up_and_load_of_a_run(monkeypatch):
    """CPU over the bridge's run (2 s here), latency p50/p99/max in ms, start-up, load."""
    r, _, _, record, _, _, _ = _run_once(monkeypatch)
    assert r['cpu'] == {'node': pytest.approx(1.25), 'bridge': pytest.approx(0.125)}
    lat = sorted(record['sample_latency_s'] * 1e3)  # 1..1000 ms: linear percentiles by hand
    assert r['latency_ms'] == pytest.approx([500.5, lat[989] + 0.01 * (lat[990] - lat[989]),
                                             1000.0])
    assert r['node_first_command_s'] == pytest.approx(7.0)
    assert r['load'] == 1.5
    assert r['summary']['late_dropped'] == 4


def test_with_a_delay_the_setpoints_are_the_ones_that_much_earlier(monkeypatch):
    """stream.delay_s 20 ms: the samples' stamps 20 ms later, the hole and gaps with them."""
    r, calls, _, record, _, _, _ = _run_once(monkeypatch, delay_s=0.02)
    for samples, *_ in calls:
        assert list(samples['stamp_ns']) == list(record['sample_stamp_ns'] + 20 * MS)
    assert r['delay_s'] == 0.02


def test_the_tilt_trace_is_from_the_first_motion_and_only_over_the_samples():
    """Time from the first sample that moves; poses outside the samples out; error by hand."""
    s_ns = S0 + np.arange(5) * 10 * MS
    samples = {
        'stamp_ns': s_ns,
        'psi': np.array([0.0, 0.0, 0.01, 0.02, 0.03]),
        'theta': np.array([0.0, 0.0, 0.0, -0.01, -0.02]),
    }
    p_ns = np.array([S0 - MS, S0 + 15 * MS, S0 + 25 * MS, S0 + 40 * MS, S0 + 41 * MS])
    psi_p, theta_p = 0.004, 0.001
    ax, az = math.sin(theta_p) * math.cos(psi_p), math.cos(theta_p) * math.cos(psi_p)
    ay = -math.sin(psi_p)
    poses = {'stamp_ns': p_ns, 'ax': [ax] * 5, 'ay': [ay] * 5, 'az': [az] * 5}
    tp, err, stalls = bench.error_trace(samples, poses, [(S0 + 30 * MS, S0 + 35 * MS)])
    assert tp == pytest.approx([-0.005, 0.005, 0.02])  # from the third sample, 20 ms in
    want = [(0.005, 0.0), (0.015, -0.005), (0.03, -0.02)]  # setpoints at 15, 25, 40 ms
    assert err == pytest.approx([math.hypot(psi_p - a, theta_p - b) for a, b in want])
    assert stalls == [pytest.approx((0.01, 0.015))]


def _row(**over):
    r = {
        'program': 'cone', 'label': 'stream', 'rate_hz': 500.0, 'axes': 'head',
        'errors': {'tilt_max_rad': 1e-4, 'tilt_rms_rad': 2e-5, 'poses_compared': 1000},
        'clean': {'tilt_max_rad': 5e-5, 'tilt_rms_rad': 1e-5},
        'steady': {'tilt_max_rad': 3e-5, 'tilt_rms_rad': 6e-6, 'poses_compared': 400},
        'summary': {'samples': 1000, 'lost': 3, 'late_dropped': 7},
        'ratios': {'v': 0.5, 'a': 0.25, 'j': 1.2},
        'end_error_m': 2e-10, 'end_at_rest': True, 'pose_gaps_over_3ms': 2,
        'pose_gap_max_ms': 25.0, 'cpu': {'node': 1.25, 'bridge': 0.125}, 'stalls': 3,
        'load': 1.5,
    }
    r.update(over)
    return r


def test_a_table_row_has_every_figure_in_its_column():
    """The README's row: the steady share, samples / lost / late, v / a / j, gaps, CPU."""
    cells = [c.strip() for c in bench.fmt_row(_row()).split('|')[1:-1]]
    assert cells == [
        'cone', 'stream', '500',
        '1.0e-04 / 2.0e-05', '5.0e-05 / 1.0e-05', '3.0e-05 / 6.0e-06 (40%)',
        '—', '—', '0.50 / 0.25 / 1.20', '1000 / 3 / 7', '2.0e-10 m at rest',
        '2 (25 ms)', '1.25 / 0.12', '3', '1.5',
    ]
    moving = bench.fmt_row(_row(end_at_rest=False, axes='head_xy', errors={
        'tilt_max_rad': 1e-4, 'tilt_rms_rad': 2e-5, 'poses_compared': 1000,
        'tip_max_m': 1.5e-5, 'tip_rms_m': 5e-6}, steady={'tip_max_m': 1e-5, 'tip_rms_m': 2e-6}))
    cells = [c.strip() for c in moving.split('|')[1:-1]]
    assert cells[5] == 'nan / nan (0%)'
    assert cells[6:8] == ['0.0150 / 0.0050', '0.0100 / 0.0020']
    assert cells[10] == '2.0e-10 m MOVING'


class NodeProbe:
    """``bench/node.py``'s probe: the joint commands and loop statuses given, a clock on ``t``."""

    def __init__(self, clock, joints, diags, later=()):
        self.lock = threading.Lock()
        self.joints = joints
        self.loop_diagnostics = list(diags)
        self.later = list(later)
        self.diagnostics = [(0, 0, 0, {'goals_accepted': '12'})]
        self.node = types.SimpleNamespace(get_clock=lambda: types.SimpleNamespace(
            now=lambda: types.SimpleNamespace(nanoseconds=S0 + int(round(clock.t * 1e9)))))
        self.goal_pub = types.SimpleNamespace(publish=lambda msg: None)

    def wait_connected(self):
        pass

    def clear(self):
        pass

    def snapshot(self):
        return list(self.joints), {}, {}, []

    def wait_for(self, predicate, timeout, what):
        pass

    def settled(self, target, tol=1e-6, cycles=20):
        return True

    def close(self):
        pass


def _node_stubs(monkeypatch, probe_of, cpu):
    clock = FakeClock()
    monkeypatch.setattr(node_bench, 'time', clock)
    monkeypatch.setattr(node_bench, 'start', lambda *a: FakeProc(5))
    monkeypatch.setattr(node_bench, 'stop', lambda proc: 0)
    monkeypatch.setattr(node_bench, 'domain_id', lambda offset: 0)
    monkeypatch.setattr(node_bench, 'cpu_seconds', lambda pid: cpu.pop(0))
    monkeypatch.setattr(node_bench, 'Probe', lambda domain, **kw: probe_of(clock))
    fake_thread = types.SimpleNamespace(start=lambda: None, join=lambda: None)
    monkeypatch.setattr(node_bench, 'threading', types.SimpleNamespace(
        Event=threading.Event, Thread=lambda **kw: fake_thread))
    return clock


def test_over_dds_counts_a_period_over_1_5_as_late_and_takes_the_last_own_figures(monkeypatch):
    """500 Hz: steps of 2.5 and 3 ms are not late, 3.5 ms is; jitter p99; CPU over the run."""
    steps = [2 * MS] * 96 + [2_500_000, 3 * MS, 3_500_000, 2 * MS]
    stamps = np.cumsum([S0] + steps)
    joints = [(int(t), (0.0,), (0.0,)) for t in stamps]
    diags = [
        (0, 0, 0, {'compute_p50_us': '1', 'compute_p99_us': '2'}),
        (0, 0, 0, {'compute_p50_us': '40.5', 'compute_p99_us': '90', 'realtime': 'yes',
                   'diagnostics_p99_us': '300'}),
        (0, 0, 0, {'missed_cycles': '3'}),
    ]
    _node_stubs(monkeypatch, lambda clock: NodeProbe(clock, joints, diags), [5.0, 5.8])
    r = node_bench.over_dds('node', 500.0, 2.0, 0)
    assert r['late'] == 1 and r['cycles'] == 100
    dev = sorted(abs(s * 1e-9 - 0.002) for s in steps)
    assert r['jitter_p99'] == pytest.approx((dev[98] + 0.01 * (dev[99] - dev[98])) * 1e6)
    assert r['cpu'] == pytest.approx(40.0)  # 0.8 s of CPU in 2 s
    assert (r['compute_p50'], r['compute_p99'], r['diag_p99']) == (40.5, 90.0, 300.0)
    assert r['realtime'] == 'yes'


def test_the_flood_counts_the_cycles_inside_it_its_longest_period_and_the_misses(monkeypatch):
    """10 goals in 0.1 s into 500 Hz: 50 cycles expected; cycles inside counted; misses new."""
    inside = [S0 + k * 2 * MS for k in range(30)]
    inside += [S0 + 66 * MS + k * 2 * MS for k in range(18)]
    joints = [(S0 - MS, (0.0,), (0.0,))] + [(t, (0.0,), (0.0,)) for t in inside]
    joints += [(S0 + 101 * MS, (0.0,), (0.0,))]
    after = {'missed_cycles': '9', 'goals_taken': '10', 'goals_dropped': '0',
             'goals_superseded': '8', 'goal_cycles_deferred': '1', 'compute_max_us': '1500',
             'goals_max_us': '250'}
    probes = []

    def probe_of(clock):
        probe = NodeProbe(clock, joints, [(0, 0, 0, {'missed_cycles': '4'})])
        probes.append(probe)
        return probe

    clock = _node_stubs(monkeypatch, probe_of, [1.0, 1.05])
    clock.on_sleep = lambda s: s == 1.5 and probes[0].loop_diagnostics.append((0, 0, 0, after))
    clock.t = -0.5  # the flood starts at S0 after its 0.5 s wait
    r = node_bench.flood(500.0, 100.0, 0.1, 'node')
    assert r['sent'] == 10 and r['sent_rate'] == pytest.approx(100.0)
    assert r['cycles'] == len(inside)
    assert r['expected'] == pytest.approx(50.0)
    assert r['longest_periods'] == pytest.approx((66 - 58) * 1e-3 * 500.0)
    assert r['missed'] == 5
    assert r['cpu'] == pytest.approx(50.0)
    assert (r['taken'], r['superseded'], r['dropped']) == ('10', '8', '0')
    assert (r['compute_max_us'], r['goals_max_us']) == (1500.0, 250.0)


def test_a_flood_line_gives_the_cycles_as_a_percentage_of_the_expected(monkeypatch, capsys):
    """40 cycles of 50 expected: 80.0 %; the longest period in periods; the misses."""
    r = {'sent': 10, 'sent_rate': 100.0, 'cycles': 40, 'expected': 50.0,
         'longest_periods': 4.0, 'missed': 5, 'cpu': 50.0, 'taken': '10', 'dropped': '0',
         'superseded': '8', 'deferred': '1', 'compute_max_us': 1500.0, 'goals_max_us': 250.0}
    monkeypatch.setattr(node_bench, 'flood', lambda *a: dict(r, target=a[3]))
    node_bench.flood_report(500.0, 100.0, 0.1)
    floor, node = capsys.readouterr().out.splitlines()
    assert '40 cycles of 50 (80.0 %), longest period 4.00 periods, 5 late' in floor
    assert 'longest cycle 1.5 ms (goal handling 0.2 ms)' in node


def _dds(late, cycles, p50=10.0, cpu=20.0):
    return {'compute_p50': p50, 'compute_p99': 2 * p50, 'cpu': cpu, 'jitter_p99': 50.0,
            'late': late, 'cycles': cycles, 'diag_p99': None, 'realtime': 'no'}


def test_a_row_gives_the_late_cycles_and_their_share(capsys):
    """3 late of 1200: 0.25 %."""
    line = node_bench.row('node', _dds(3, 1200), 1000.0)
    assert 'late   3 of 1200 (0.25 %)' in line
    assert 'compute p50   10.0 us p99   20.0 us' in line and 'CPU  20.0 %' in line


def test_the_floor_comparison_gives_the_ratios_and_late_cycles_plus_one(monkeypatch, capsys):
    """node/floor: compute p50 and p99, CPU, and (late + 1) over (floor's late + 1)."""
    runs = {'floor': _dds(1, 1000, p50=8.0, cpu=10.0), 'node': _dds(5, 1000, p50=12.0, cpu=25.0)}
    monkeypatch.setattr(node_bench, 'realtime_allowed', lambda: False)
    monkeypatch.setattr(node_bench, 'over_dds', lambda target, *a, **k: runs[target])
    node_bench.floor_comparison(1.0)
    out = capsys.readouterr().out
    assert out.count('node/floor: compute p50 1.50, p99 1.50, CPU 2.50, '
                     'late cycles (n+1)/(f+1) 3.00') == 2


def test_the_soak_and_the_1k_stream_give_the_late_share_against_the_floors(monkeypatch, capsys):
    """4 late of 2000 against 1 of 1000: 0.20 % against 0.10 % (2.00x)."""
    runs = {'floor': _dds(1, 1000), 'node': _dds(4, 2000, p50=15.0, cpu=30.0)}
    monkeypatch.setattr(node_bench, 'realtime_allowed', lambda: False)
    monkeypatch.setattr(node_bench, 'over_dds', lambda target, *a, **k: runs[target])
    node_bench.soak(1.0)
    assert "late 0.20 % against the floor's 0.10 % (2.00x)" in capsys.readouterr().out
    node_bench.stream_1k(1.0)
    assert 'compute p50 1.50, CPU 1.50; late 0.20 % against 0.10 %' in capsys.readouterr().out
