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
``bench/replay.py``'s judge on made-up data, in milliseconds: what its verdicts are made of.

The transitions of a profile built here (their times are the profile's switches), the lag bound
of a step against the time-optimal follower (ruckig) mapped by a made-up sensitivity, the runs of
transitions at their gaps, and the verdicts of :func:`judge` on replays made up to meet or miss
each aim by a known margin (the replay itself is stubbed: a full one is
``test/test_tracking_linuxcnc.py``'s).
"""

import sys

import numpy as np
import pytest
from ros_probe import REPO
from scripts_under_test import load_script


replay = load_script('replay', 'bench/replay.py')

P = 1e-3  # LinuxCNC's servo period (s)


# ---------------------------------------------------------------------- transitions
def recording(phases, *, ends_in_rapid=False):
    """
    Return a recording of axis A (degrees) through ``(periods, acceleration deg/s^2)`` phases.

    Positions are the exact piecewise-quadratic motion at each sample's stamp, so every
    acceleration switches at a sample's stamp: the phases' starts.
    """
    x, v = [0.0], 0.0
    for n, a in phases:
        x0, v0 = x[-1], v
        x += [x0 + v0 * (i * P) + 0.5 * a * (i * P) ** 2 for i in range(1, n + 1)]
        v = v0 + a * n * P
    values = np.zeros((len(x), 5))
    values[:, 3] = x
    meta = replay.load_recording('lines').meta  # the machine's axis limits
    return replay.Recording(
        'made', values, P, meta, REPO / 'config' / 'pm1.yaml', ends_in_rapid=ends_in_rapid
    )


#: A move with a reversal (speed through zero at 0.6 s), a rest, and a last move.
PHASES = [
    (300, 0.0),
    (100, 100.0),  # 0.3 s: the start, to 10 deg/s
    (100, 0.0),
    (200, -100.0),  # 0.5 s: through zero at 0.6 s to -10 deg/s
    (100, 0.0),
    (100, 100.0),  # 0.8 s: to rest at 0.9 s
    (300, 0.0),  # a rest of 0.3 s: a stop, then a start
    (100, 100.0),  # 1.2 s
    (200, 0.0),
    (100, -100.0),  # 1.5 s: to rest at 1.6 s
    (300, 0.0),
]


def test_transitions_are_found_at_the_switches_of_the_acceleration_with_their_kinds():
    """Each acceleration switch at its own stamp; a rest before is a start, after a stop."""
    events = replay.transitions(recording(PHASES))
    times = [round(float(t) / P) * P for t, _ in events]
    assert [abs(float(t) - s) < 1e-9 for (t, _), s in zip(events, times)] == [True] * len(events)
    expected = [
        (0.3, 'start'),
        (0.4, 'accel step'),
        (0.5, 'accel step'),
        (0.6, 'reversal'),
        (0.7, 'accel step'),
        (0.8, 'accel step'),
        (0.9, 'stop'),
        (1.2, 'start'),
        (1.3, 'accel step'),
        (1.5, 'accel step'),
        (1.6, 'stop'),
    ]
    assert [k for _, k in events] == [k for _, k in expected]
    for (t, kind), (at, _) in zip(events, expected):
        # the reversal within a period of the zero crossing (its velocity's sign flips between
        # the periods around it); every acceleration switch at its stamp exactly
        assert abs(t - at) <= (1.5 * P if kind == 'reversal' else 1e-9), (t, kind, at)


def test_in_a_program_ending_in_a_rapid_only_the_last_moves_transitions_are_rapid():
    """From the rest before the last move to its end, and nothing of the move before."""
    plain = replay.transitions(recording(PHASES))
    rapid = replay.transitions(recording(PHASES, ends_in_rapid=True))
    assert [t for t, _ in rapid] == [t for t, _ in plain]
    last_move = [t >= 1.2 - 1e-9 for t, _ in plain]
    assert [k for _, k in rapid] == [
        'rapid' if last else k for (_, k), last in zip(plain, last_move)
    ]


@pytest.mark.parametrize(
    'text, expected',
    [
        ('G1 X1 F100\nG30\nM2\n', True),  # G30 homes at rapid rate, as G28 does
        ('G0 X1\nG1 X2 F100\nG30.1\nM2\n', False),  # G30.1 stores the position: no move
        ('G0 X0\nG1 F100\nG52 X5\nM2\n', True),  # G52's X is an offset, no move
        ('G0 X0\nG1 F100\nG43.1 Z0.5\nM2\n', True),  # G43.1's Z is a tool length
    ],
)
def test_the_home_and_setting_codes_are_read_as_linuxcnc_runs_them(text, expected):
    assert replay.ends_in_rapid(text) is expected


# ---------------------------------------------------------------------- the lag bound
def step_joints(stamps, steps):
    """Return one joint's positions with acceleration steps ``(time, da)``, from rest at 0."""
    acc = np.zeros(len(stamps))
    for at, da in steps:
        acc[stamps >= at - 1e-12] += da
    vel = np.concatenate([[0.0], np.cumsum(acc[:-1]) * P])
    return np.concatenate([[0.0], np.cumsum(vel[:-1] * P + 0.5 * acc[:-1] * P * P)])


def test_a_steps_bound_is_the_time_optimal_followers_lag_mapped_with_its_sign():
    """
    Two joints stepping opposite ways, a tilt gain adding them, a tip gain on one.

    Reference: ruckig's time-optimal follower (:func:`follower_lag`) of the same setpoints,
    its signed lags mapped by the same gains. The stamps start at 4 s, as a replay's span does.
    """
    j = 20.0
    stamps = (4000 + np.arange(600)) * P
    q = np.stack(
        [step_joints(stamps, [(4.1, 0.5)]), step_joints(stamps, [(4.1, -0.5)])], axis=1
    )
    tilt_g = np.array([[1.0, 0.5]])
    tip_g = np.array([[0.0, 0.0], [0.0, 0.0], [3.0, 0.0]])
    seen = []

    def sensitivity(k):
        seen.append(k)
        return tilt_g, tip_g

    bounds = replay.lag_bounds(q, stamps, [(4.1, 'accel step')], np.array([j, j]), sensitivity)
    lag = replay.follower_lag(q, stamps, np.array([j, j]))
    assert len(bounds) == 1 and bounds[0][:2] == (4.1, 'accel step')
    assert seen == [100]  # at the step's sample, counted from the first stamp
    tilt = np.abs(lag @ tilt_g[0]).max()  # the two lags partly cancel: half of one
    tip = np.linalg.norm(lag @ tip_g.T, axis=1).max()
    assert bounds[0][2] == pytest.approx(tilt, rel=0.02)
    assert bounds[0][3] == pytest.approx(tip, rel=0.02)
    assert tip == pytest.approx(6.0 * tilt, rel=0.02)


# ---------------------------------------------------------------------- runs of transitions
def one(k):
    """Return a made-up sensitivity: the tilt is the joint, the tip three times it."""
    return np.eye(1), np.array([[0.0], [0.0], [3.0]])


STAMPS = np.arange(2000) * P
QUIET = np.zeros((len(STAMPS), 1))  # a follower that never lags: the steps' own bounds count


def test_a_run_chains_transitions_each_within_the_gap_of_the_one_before(monkeypatch):
    """Three 0.08 s apart are one run (0.16 s from first to last); exactly the gap is within."""
    gap = replay.RUN_GAP_S
    chain = [
        (0.2, 'start', 1e-5, 3e-5),
        (0.2 + 0.8 * gap, 'accel step', 4e-5, 2e-5),
        (0.2 + 1.6 * gap, 'stop', 2e-5, 1e-5),
    ]
    runs = replay.lag_runs(chain, QUIET, STAMPS, one)
    assert len(runs) == 1
    start, end, kinds, tilt, tip = runs[0]
    assert start == 0.2 and end == pytest.approx(chain[-1][0] + replay.EVENT_WINDOW_S)
    # the largest own bound of the run (the second's tilt, the first's tip), every kind in it
    assert (kinds, tilt, tip) == ('start, accel step, stop', 4e-5, 3e-5)
    monkeypatch.setattr(replay, 'RUN_GAP_S', 0.125)  # exact in binary: a gap of exactly it
    exact = [(0.25, 'start', 1e-5, None), (0.375, 'stop', 1e-5, None)]
    assert len(replay.lag_runs(exact, QUIET, STAMPS, lambda k: (np.eye(1), None))) == 1


def test_overlapping_runs_share_the_largest_tip_bound_too():
    """Runs apart but each starting before the one before ends: the largest tip is each's."""
    gap, window = replay.RUN_GAP_S, replay.EVENT_WINDOW_S
    assert window > 1.1 * gap  # so that runs 1.1 gaps apart overlap
    chain = [
        (0.2, 'start', 1e-5, 1e-6),
        (0.2 + 1.1 * gap, 'accel step', 1e-5, 5e-6),
        (0.2 + 2.2 * gap, 'stop', 2e-5, 2e-6),
    ]
    runs = replay.lag_runs(chain, QUIET, STAMPS, one)
    assert [r[0] for r in runs] == [b[0] for b in chain]
    assert [(r[3], r[4]) for r in runs] == [(2e-5, 5e-6)] * 3


# ---------------------------------------------------------------------- measured against bounds
def made_replay(tilt, *, t=None, runs=(), bounds=(), use=None, at_rest=True, name='made'):
    """Return a Replay of the tilt errors given (2 ms cycles), its runs and bounds made up."""
    tilt = np.asarray(tilt, dtype=float)
    t = np.arange(len(tilt)) * 2e-3 if t is None else t
    labels = np.array(['cruise'] * len(tilt), dtype=object)
    return replay.Replay(
        name=name,
        tracking='stream',
        rate_hz=500.0,
        delay_s=0.0,
        t=t,
        tilt_error=tilt,
        tip_error=None,
        z_error=np.zeros(len(tilt)),
        labels=labels,
        use={'v': 0.5, 'a': 0.5, 'j': 0.5, 'finite': True, 'bounds': True, **(use or {})},
        final_error_m=0.0,
        at_rest=at_rest,
        counters={},
        submit_s=np.zeros(0),
        step_s=np.zeros(0),
        bounds=list(bounds),
        runs_of=lambda: list(runs),
    )


def peaks(t, spikes):
    """Return errors on cycles ``t``: a small floor and a spike ``(time, value)`` each."""
    tilt = np.full(len(t), 1e-7)
    for at, value in spikes:
        tilt[int(np.argmin(np.abs(t - at)))] = value
    return tilt


T = np.arange(500) * 2e-3  # a second of 2 ms cycles


def test_a_run_is_measured_by_its_largest_error_and_a_transition_until_the_next():
    spikes = [(0.15, 3e-4), (0.5, 2e-5)]
    runs = [(0.1, 0.25, 'start', 2e-4, None), (0.45, 0.6, 'stop', 1e-4, None)]
    r = made_replay(peaks(T, spikes), t=T, runs=runs)
    assert r.run_ratios() == [(0.1, 'start', 3e-4, 2e-4), (0.45, 'stop', 2e-5, 1e-4)]
    # a transition's window ends at the next one: the spike after it is the next one's
    bounds = [(0.1, 'start', 1e-4, None), (0.14, 'accel step', 1e-4, None)]
    r = made_replay(peaks(T, [(0.12, 5e-5), (0.2, 4e-4)]), t=T, bounds=bounds)
    assert r.event_ratios() == [(0.1, 'start', 5e-5, 1e-4), (0.14, 'accel step', 4e-4, 1e-4)]


# ---------------------------------------------------------------------- the verdicts
RUNS = ('stream', 'point', 'delay 20 ms', 'stream, late cycles', 'point, late cycles')
AIMS = (
    'every goal accepted',
    'limits held, at rest on the end',
    'stream at least 20 times below point',
    'every run of transitions within 2 times its lag bound',
    'with stream.delay_s 20 ms within 1e-4 rad',
)


def label_of(kwargs):
    """Return which of the judge's runs a replay's keyword arguments ask for."""
    late = ', late cycles' if kwargs.get('late_every') else ''
    if kwargs.get('delay_s'):
        return f'delay {kwargs["delay_s"] * 1e3:g} ms' + late
    return kwargs.get('tracking', 'stream') + late


def judged(monkeypatch, made):
    """Return the judge's verdicts and the runs it asked for, each replay ``made[label]``."""
    calls = []

    def fake(rec, **kwargs):
        calls.append(kwargs)
        return made[label_of(kwargs)]

    monkeypatch.setattr(replay, 'replay', fake)
    verdicts = replay.judge(replay.load_recording('lines'), 500.0)
    assert [aim for aim, _, _ in verdicts] == list(AIMS)
    return {aim: (ok, what) for aim, ok, what in verdicts}, calls


def good_runs(stream=None, point=None, delayed=None):
    """Return replays that meet every aim, or the ones given in their place."""
    stream = stream or made_replay(peaks(T, [(0.15, 1e-5)]), t=T)
    good = made_replay(peaks(T, [(0.15, 5e-6)]), t=T)
    point = point or made_replay(30.0 * stream.tilt_error, t=T)
    return {
        'stream': stream,
        'point': point,
        'delay 20 ms': delayed or good,
        'stream, late cycles': good,
        'point, late cycles': point,
    }


def test_the_judge_replays_the_five_runs_its_docstring_names(monkeypatch):
    verdicts, calls = judged(monkeypatch, good_runs())
    assert all(ok for ok, _ in verdicts.values()), verdicts
    asked = sorted(
        (
            c.get('tracking', 'stream'),
            c.get('delay_s', 0.0),
            c.get('late_every', 0),
            c.get('tail_s', 0.5),
            c['rate_hz'],
        )
        for c in calls
    )
    late = replay.LATE_EVERY
    assert asked == sorted(
        [
            ('point', 0.0, 0, 5.0, 500.0),
            ('point', 0.0, late, 5.0, 500.0),
            ('stream', 0.0, 0, 0.5, 500.0),
            ('stream', 0.0, late, 0.5, 500.0),
            ('stream', 0.02, 0, 0.5, 500.0),
        ]
    )


@pytest.mark.parametrize('label', RUNS)
@pytest.mark.parametrize(
    'fault, told',
    [
        ({'use': {'v': 1.01}}, 'v 1.010'),
        ({'use': {'a': 1.2}}, 'a 1.200'),
        ({'use': {'j': 1.05}}, 'j 1.050'),
        ({'use': {'finite': False}}, 'non-finite'),
        ({'use': {'bounds': False}}, 'outside the stroke'),
        ({'at_rest': False}, 'not at rest on the end'),
    ],
)
def test_a_limit_exceeded_or_no_rest_in_any_run_is_a_miss_that_names_it(
    monkeypatch, label, fault, told
):
    made = good_runs()
    made[label] = made_replay(made[label].tilt_error, t=T, **fault)
    verdicts, _ = judged(monkeypatch, made)
    ok, what = verdicts['limits held, at rest on the end']
    assert not ok and what == f'{label}: {told}'
    assert verdicts['every goal accepted'] == (True, 'every run')


def test_stream_below_point_needs_both_the_max_and_the_rms_20_times(monkeypatch):
    # a spike of 1 on a floor of 0.1: the rms (0.14) is not the max
    base = np.full(len(T), 0.1)
    base[100] = 1.0
    stream = made_replay(base * 1e-5, t=T)
    aim = AIMS[2]
    for factor_max, factor_rms, met in ((25.0, 25.0, True), (30.0, 10.0, False), (10, 30, False)):
        point = base * factor_rms
        point[100] = factor_max  # the same spike, scaled by its own factor
        made = good_runs(stream=stream, point=made_replay(point * 1e-5, t=T))
        verdicts, _ = judged(monkeypatch, made)
        ok, what = verdicts[aim]
        rms_ratio = np.sqrt(np.mean(point**2)) / np.sqrt(np.mean(base**2))
        assert bool(ok) is met, (factor_max, factor_rms, what)
        assert f'({factor_max:.1f} times), rms {rms_ratio:.1f} times' in what


def test_the_runs_verdict_takes_twice_the_bound_and_names_the_worst_ratio(monkeypatch):
    """The worst is the largest ratio: not the first run, nor the largest error."""
    runs = [
        (0.1, 0.25, 'start', 1e-3, None),  # 1.5 times: the largest error
        (0.4, 0.55, 'accel step, stop', 4e-4, None),  # 1.9 times: the worst
        (0.7, 0.85, 'reversal', 5e-4, None),  # 1 time
    ]
    spikes = [(0.2, 1.5e-3), (0.5, 7.6e-4), (0.8, 5e-4)]
    stream = made_replay(peaks(T, spikes), t=T, runs=runs)
    verdicts, _ = judged(monkeypatch, good_runs(stream=stream))
    ok, what = verdicts[AIMS[3]]
    assert ok, what
    assert what.startswith(
        '3 judged, 0 over; the worst (accel step, stop) at 0.400 s: 7.60e-04 rad, 1.90 times its '
        'bound 4.00e-04'
    ), what
    spikes[1] = (0.5, 1.04e-3)  # 2.6 times its bound
    stream = made_replay(peaks(T, spikes), t=T, runs=runs)
    verdicts, _ = judged(monkeypatch, good_runs(stream=stream))
    ok, what = verdicts[AIMS[3]]
    assert not ok and what.startswith('3 judged, 1 over; the worst (accel step, stop)'), what


def test_the_delay_verdict_is_the_delayed_runs_largest_error_against_1e4_rad(monkeypatch):
    stream = made_replay(peaks(T, [(0.3, 2e-4)]), t=T)  # the stream without delay: over
    for peak, met in ((9e-5, True), (1.5e-4, False), (5e-4, False)):
        delayed = made_replay(peaks(T, [(0.5, peak)]), t=T)
        made = good_runs(stream=stream, point=made_replay(30 * stream.tilt_error, t=T))
        made['delay 20 ms'] = delayed
        verdicts, _ = judged(monkeypatch, made)
        ok, what = verdicts[AIMS[4]]
        assert bool(ok) is met and what == f'max {peak:.2e} rad (cruise at 0.500 s)', (peak, what)


def test_the_judges_exit_code_is_1_where_an_aim_is_missed(monkeypatch, capsys):
    for verdicts, code in (([('an aim', True, 'fine')], 0), ([('an aim', False, 'off')], 1)):
        monkeypatch.setattr(replay, 'judge', lambda rec, rate, given=verdicts, **late: given)
        monkeypatch.setattr(
            sys, 'argv', ['replay.py', '--programs', 'lines', '--rates', '500', '--judge']
        )
        assert replay.main() == code
        out = capsys.readouterr().out
        assert out == f'lines      500 Hz {"met   " if code == 0 else "MISSED"} an aim: ' + (
            'fine\n' if code == 0 else 'off\n'
        )
