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
The clock estimator's parts one by one, each against the rule its docstring states.

``test_clock_sync.py`` judges whole streams by the truth they were made from; these pin down what
those leave open (mutation testing found 110 survivors there): the settings' checks, the settle
window, the lower hull, the counters, the events and their words, the re-anchoring paths, and a
source clock whose nominal rate is not 1.
"""

import itertools
import random

from prs3_ros.clock_sync import ClockSync, ClockSyncSettings, envelope_slope, SettleDetector
import pytest


# ---------------------------------------------------------------- settings
POSITIVE = (
    'block_s',
    'nominal_rate',
    'max_drift',
    'max_slew',
    'jump_tolerance_s',
    'settle_window_s',
    'settle_ratio',
)


@pytest.mark.parametrize('name', POSITIVE)
def test_a_setting_that_must_be_positive_is_named_when_it_is_not(name):
    with pytest.raises(ValueError, match=rf'^ClockSyncSettings\.{name} must be positive'):
        ClockSyncSettings(**{name: 0.0})


def test_the_smallest_integer_settings_are_accepted():
    s = ClockSyncSettings(window_blocks=1, min_fit_blocks=1, jump_confirm_blocks=1)
    assert (s.window_blocks, s.min_fit_blocks, s.jump_confirm_blocks) == (1, 1, 1)
    assert ClockSyncSettings(window_blocks=4, min_fit_blocks=4).min_fit_blocks == 4


# ---------------------------------------------------------------- the settle window
def settled_by_rule(pairs, window_s, ratio):
    """Apply the rule: keep from the newest pair whose successor is under ``window_s`` old."""
    source, arrival = pairs[-1]
    first = 0
    while len(pairs) - first > 2 and source - pairs[first + 1][0] >= window_s:
        first += 1
    span = source - pairs[first][0]
    return span >= window_s and arrival - pairs[first][1] >= ratio * span


def test_the_settle_window_follows_its_rule_on_exact_ties():
    rng = random.Random(4)
    window, ratio = 8 / 64, 0.5  # dyadic: the ties are exact
    for _ in range(40):
        det = SettleDetector(window_s=window, ratio=ratio)
        pairs, source, arrival = [], 0.0, 0.0
        for _ in range(60):
            source += rng.choice((1, 1, 2, 4, 8, 12, 16)) / 64  # some gaps beyond the window
            arrival += rng.choice((0, 1, 2, 4)) / 128  # bursts and paced stretches
            pairs.append((source, arrival))
            assert det.update(source, arrival) == settled_by_rule(pairs, window, ratio), pairs
        assert det.floor(1.0) == min(a - c for c, a in det._pairs)


def test_a_gap_of_a_whole_window_leaves_the_two_newest_pairs():
    det = SettleDetector(window_s=8 / 64, ratio=0.5)
    assert not det.update(0.0, 0.0) and not det.update(1 / 64, 2 / 64)
    # a window-long gap: the first pair goes; the two left span the window, their arrivals
    # 3/64 apart, less than half of it (with the first kept: 5/64 over 9/64, settled)
    assert not det.update(9 / 64, 5 / 64)
    assert det.update(17 / 64, 10 / 64)  # the next two: 5/64 over 8/64


# ---------------------------------------------------------------- the lower envelope
def envelope_by_lp(points):
    """Return the slopes of the lines under every point with the least sum of heights."""
    best, slopes = None, set()
    for (x0, y0), (x1, y1) in itertools.combinations(points, 2):
        if x0 == x1:
            continue
        k = (y1 - y0) / (x1 - x0)
        if any(y - y0 - k * (x - x0) < -1e-12 for x, y in points):
            continue  # not under every point
        cost = sum(y - y0 - k * (x - x0) for x, y in points)
        if best is None or cost < best - 1e-12:
            best, slopes = cost, {k}
        elif abs(cost - best) <= 1e-12:
            slopes.add(k)
    return slopes


def test_the_envelope_slope_is_a_least_distance_line_under_all_points_with_repeated_x():
    rng = random.Random(11)
    for _ in range(300):
        n = rng.randint(2, 9)
        xs = [rng.randint(0, 6) for _ in range(n)]  # repeated x: several points a column
        points = [(float(x), rng.uniform(0.0, 1.0) + 0.3 * x) for x in xs]
        got = envelope_slope(points)
        if len(set(xs)) < 2:
            assert got is None
            continue
        assert any(got == pytest.approx(k, abs=1e-9) for k in envelope_by_lp(points)), points


def test_one_column_has_no_slope():
    assert envelope_slope([(1.0, 0.0), (1.0, 2.0), (1.0, -1.0)]) is None


# ---------------------------------------------------------------- counters and fields
def paced(sync, start, count, *, period=1e-3, latency=0.002, rate=1.0, offset=5.0):
    """Feed ``count`` pairs at constant latency from source time ``start``; return the updates."""
    out = []
    for k in range(count):
        source = start + k * period
        out.append((source, sync.update(source, offset + rate * source + latency)))
    return out


def test_a_fresh_estimator_is_unanchored_and_counts_nothing():
    sync = ClockSync()
    assert sync.anchored is False and sync.last_warning is None
    assert (sync.samples, sync.reanchors, sync.early_arrivals, sync.source_backsteps) == (0,) * 4
    with pytest.raises(RuntimeError, match=r'^ClockSync\.stamp: not anchored yet'):
        sync.stamp(0.0)


def test_the_settings_given_are_the_ones_used():
    settings = ClockSyncSettings(block_s=0.05, settle_window_s=0.02)
    sync = ClockSync(settings)
    assert sync.settings is settings
    out = paced(sync, 0.0, 30)
    # settled once the window of 20 ms is spanned (the default's 100 ms would still wait)
    assert next(k for k, (_, u) in enumerate(out) if u.anchored) == 20


def test_before_anchoring_a_stamp_is_its_arrival_with_no_latency():
    sync = ClockSync()
    source, update = paced(sync, 0.0, 1)[0]
    assert update.stamp_s == 5.0 + source + 0.002
    assert update.anchored is False and update.latency_s == 0.0 and update.event is None
    assert sync.samples == 1


def test_the_anchoring_update_reports_its_latency_above_the_floor():
    sync = ClockSync()
    out = paced(sync, 0.0, 101)
    k = next(k for k, (_, u) in enumerate(out) if u.anchored)
    assert k == 100  # the settle window (0.1 s) spanned
    source = out[k][0]
    jittered = sync.update(source + 1e-3, 5.0 + source + 1e-3 + 0.007)  # 5 ms above the floor
    assert jittered.latency_s == pytest.approx(0.005, abs=1e-12)
    assert out[k][1].latency_s == pytest.approx(0.0, abs=1e-12)  # on the floor itself
    assert out[k][1].event.startswith('clock anchored at source time')
    assert sync.samples == 102


def test_offset_is_the_stamp_less_the_nominal_mapping():
    sync = ClockSync(ClockSyncSettings(nominal_rate=2.0))
    paced(sync, 10.0, 200, rate=2.0)
    for source in (10.1, 10.15, 12.0):
        assert sync.offset_s(source) == pytest.approx(
            sync.stamp(source) - 2.0 * source, abs=1e-12
        )
    assert sync.offset_s(10.15) == pytest.approx(5.002, abs=1e-9)


def test_early_arrivals_are_counted_once_each():
    sync = ClockSync()
    paced(sync, 0.0, 200)
    floor_stamp = sync.stamp(0.2)
    early = [0.2, 0.201, 0.205]
    for source in early:
        sync.update(source, sync.stamp(source) - 0.001)  # 1 ms early: within the tolerance
    on_time = sync.update(0.206, sync.stamp(0.206))  # exactly on its stamp: not early
    assert sync.early_arrivals == len(early)
    assert on_time.latency_s == 0.0
    assert floor_stamp == sync.stamp(0.2)


def test_a_source_time_that_goes_back_beyond_the_tolerance_resets_and_counts_once():
    sync = ClockSync()
    paced(sync, 0.0, 200)
    assert sync.anchored
    tol = sync.settings.jump_tolerance_s
    back = sync.update(0.199 - tol, 5.0 + 0.2 + 0.002)  # back by exactly the tolerance: kept
    assert sync.source_backsteps == 0 and back.anchored
    reset = sync.update(0.1, 5.0 + 0.201 + 0.002)
    assert sync.source_backsteps == 1 and sync.reanchors == 1
    assert reset.warning and reset.event.startswith('clock reset (source time went back')
    assert sync.anchored is False and reset.latency_s == 0.0
    # the estimator starts over from that pair: it settles and anchors again
    out = paced(sync, 0.101, 200, offset=5.1)
    assert sync.anchored and sync.reanchors == 1
    assert out[-1][1].stamp_s == pytest.approx(5.1 + out[-1][0] + 0.002, abs=1e-9)


def test_a_reset_by_the_caller_is_followed_by_a_fresh_anchoring():
    sync = ClockSync()
    paced(sync, 0.0, 200)
    warning = sync.reset('restart')
    assert warning == sync.last_warning
    assert warning == 'clock reset (restart): stamps are arrival times until it settles'
    assert sync.anchored is False and sync.reanchors == 1
    sync.reset('again')  # unanchored: not another re-anchoring
    assert sync.reanchors == 1
    out = paced(sync, 0.0, 200, offset=7.0)  # the same source times again: no backstep
    assert sync.source_backsteps == 0 and sync.anchored
    assert out[-1][1].stamp_s == pytest.approx(7.0 + out[-1][0] + 0.002, abs=1e-9)


# ---------------------------------------------------------------- re-anchoring
def test_an_arrival_before_its_stamp_re_anchors_on_it_then_steps_down_once_to_earlier_ones():
    sync = ClockSync()
    paced(sync, 0.0, 300)  # latency 2 ms: anchored on it
    source = 0.3
    early = sync.stamp(source) - 0.05  # 50 ms before its stamp: beyond the 20 ms tolerance
    before = sync.stamp(source)
    update = sync.update(source, early)
    assert (update.stamp_s, update.anchored, update.latency_s, update.warning) == (
        early,
        True,
        0.0,
        True,
    )
    assert update.event == sync.last_warning
    assert update.event.startswith('clock re-anchored (arrival before its stamp): offset changed')
    assert f'{early - before:+.6f} s' in update.event and '(re-anchor 1)' in update.event
    assert sync.reanchors == 1
    # the next block has arrivals 3 ms earlier still: the estimate steps down to them once
    block = sync.settings.block_s
    out = paced(sync, source + 1e-3, int(round(block / 1e-3)) + 1, latency=0.002 - 0.053)
    assert sync.stamp(out[-1][0]) == pytest.approx(5.0 + out[-1][0] - 0.051, abs=1e-9)
    # and after that step it only slews: later, earlier arrivals make no further step
    stamps = [u.stamp_s for _, u in paced(sync, out[-1][0] + 1e-3, 600, latency=0.002 - 0.056)]
    steps = [b - a for a, b in zip(stamps, stamps[1:])]
    assert min(steps) > 0.5e-3 and max(steps) < 1.5e-3  # a step would be 3 ms
    assert sync.reanchors == 1


def test_a_refined_re_anchoring_does_not_step_up_for_a_later_block():
    sync = ClockSync()
    paced(sync, 0.0, 300)
    early = sync.stamp(0.3) - 0.05
    sync.update(0.3, early)
    anchored_at = sync.stamp(0.3)
    # the next blocks arrive 5 ms later than that early pair: within the tolerance
    out = paced(sync, 0.301, 1200, latency=0.002 - 0.05 + 0.005)
    stamps = [u.stamp_s for _, u in out]
    steps = [b - a for a, b in zip(stamps, stamps[1:])]
    assert min(steps) > 0.5e-3 and max(steps) < 1.5e-3  # a step up would be 5 ms
    assert sync.reanchors == 1 and anchored_at == early


def test_arrivals_later_for_a_while_re_anchor_on_the_lowest_late_block_without_refining():
    settings = ClockSyncSettings()
    sync = ClockSync(settings)
    paced(sync, 0.0, 1000)  # anchored, following at 2 ms latency
    per_block = int(round(settings.block_s / 1e-3))
    # from 1 s on, later by 100-108 ms (a jump), each block at its own latency, the lowest third
    levels = [0.110, 0.104, 0.102, 0.106, 0.108, 0.105]
    event, source = None, 1.0
    for level in levels:
        for _ in range(per_block):
            u = sync.update(source, 5.0 + source + level)
            source += 1e-3
            if u.event:
                event = (source - 1e-3, u)
                break
        if event:
            break
    assert event is not None and sync.reanchors == 1
    at, u = event
    assert u.warning and u.event.startswith('clock re-anchored (arrivals later for a while)')
    assert u.stamp_s == sync.stamp(at)
    assert u.latency_s == 5.0 + at + u_level(levels, at) - u.stamp_s
    # on the lowest block minimum of the late blocks seen: 102 ms
    assert sync.stamp(at) == pytest.approx(5.0 + at + 0.102, abs=1e-9)
    # arrivals 3 ms earlier than that floor next: slewed down to, not stepped (no refinement)
    stamps = [v.stamp_s for _, v in paced(sync, at + 1e-3, 3 * per_block, latency=0.099)]
    steps = [b - a for a, b in zip(stamps, stamps[1:])]
    assert min(steps) > 0.5e-3 and max(steps) < 1.5e-3


def u_level(levels, at):
    """Return the latency of the late block that source time ``at`` fell in."""
    return levels[int((at - 1.0) // 0.25)]


def test_every_re_anchoring_reset_and_backstep_is_counted():
    sync = ClockSync()
    paced(sync, 0.0, 200)
    sync.update(0.2, sync.stamp(0.2) - 0.05)  # early: re-anchor 1
    sync.update(0.201, sync.stamp(0.201) - 0.05)  # early again: re-anchor 2
    assert sync.reanchors == 2 and '(re-anchor 2)' in sync.last_warning
    sync.reset('one')  # anchored: 3
    paced(sync, 0.202, 200)
    sync.update(0.1, 7.0)  # back: reset, 4, backstep 1
    paced(sync, 0.101, 200)
    sync.update(0.0, 8.0)  # back again: 5, backstep 2
    assert (sync.reanchors, sync.source_backsteps) == (5, 2)


def test_the_anchoring_pair_is_the_first_blocks_minimum():
    """Anchored on the settle window's floor: later arrivals of the first block stay above it."""
    sync = ClockSync()
    out = []
    for k in range(700):
        source = k * 1e-3
        latency = 0.001 if k == 50 else 0.003  # one early arrival inside the settle window
        out.append((source, sync.update(source, 5.0 + source + latency)))
    anchored = [source for source, u in out if u.anchored]
    assert anchored[0] == pytest.approx(0.1)
    # two blocks on: still on the floor that early arrival set, nothing slewed up to 3 ms
    for source, u in out[-200:]:
        assert u.stamp_s == pytest.approx(5.0 + source + 0.001, abs=1e-9)


# ---------------------------------------------------------------- a nominal rate of 2
def test_a_source_at_half_the_local_rate_with_drift_is_followed():
    """``nominal_rate`` 2: two local seconds per source second, 100 ppm fast besides."""
    settings = ClockSyncSettings(nominal_rate=2.0, block_s=0.1, window_blocks=20)
    sync = ClockSync(settings)
    rate = 2.0 * (1.0 + 100e-6)
    rng = random.Random(6)
    errors = []
    for k in range(12000):
        source = k * 1e-3
        truth = 3.0 + rate * source + 0.002
        u = sync.update(source, truth + rng.uniform(0.0, 0.002))
        if source > 8.0:
            errors.append(u.stamp_s - truth)
    assert sync.drift == pytest.approx(100e-6, abs=10e-6)
    assert sync.rate == pytest.approx(rate, rel=1e-5)
    assert max(map(abs, errors)) < 3e-4


def test_the_drift_is_fitted_from_the_first_block_the_window_needs():
    settings = ClockSyncSettings(block_s=0.05, min_fit_blocks=3, settle_window_s=0.02)
    sync = ClockSync(settings)
    rate = 1.0 + 500e-6  # within max_drift, no jitter
    fitted_at = None
    for k in range(2000):
        source = k * 1e-3
        sync.update(source, 1.0 + rate * source + 0.002)
        if fitted_at is None and sync.rate != 1.0:
            fitted_at = len(sync._minima)
    assert fitted_at == settings.min_fit_blocks
    # (the anchor's floor, the window's least latency, is put at its newest source time: the
    # first minimum sits low by the drift over the settle window, which the later ones outweigh)
    assert sync.drift == pytest.approx(500e-6, abs=10e-6)


def test_only_the_window_of_blocks_is_fitted():
    settings = ClockSyncSettings(block_s=0.05, window_blocks=6, min_fit_blocks=3)
    sync = ClockSync(settings)
    for k in range(6000):  # 3 s at +500 ppm, then 3 s at -300 ppm (no jitter)
        source = k * 1e-3
        if source < 3.0:
            arrival = 1.0 + (1.0 + 500e-6) * source
        else:
            arrival = 1.0 + (1.0 + 500e-6) * 3.0 + (1.0 - 300e-6) * (source - 3.0)
        sync.update(source, arrival)
    # the window (0.3 s) holds only blocks after the change: the old drift has left the fit
    assert len(sync._minima) == settings.window_blocks
    assert sync.drift == pytest.approx(-300e-6, abs=1e-6)


def test_a_late_start_on_a_source_at_half_the_local_rate_slews_to_the_floor_without_overshoot():
    """
    Close the gap over a block in local seconds.

    At ``nominal_rate`` 2 the slew had closed twice the gap a block, overshooting below the
    floor (stamps after their arrivals).
    """
    settings = ClockSyncSettings(nominal_rate=2.0, block_s=0.1, max_slew=0.05)
    sync = ClockSync(settings)
    out = []
    for k in range(6000):
        source = k * 1e-3
        floor = 3.0 + 2.0 * source + 0.002
        late = 0.005 if source < 0.3 else 0.0  # the anchor 5 ms above the floor
        out.append((source, floor, sync.update(source, floor + late)))
    assert sync.reanchors == 0
    kept = [(source, u.stamp_s - floor) for source, floor, u in out if u.anchored and source > 0.3]
    late_sources, errors = [k for k, _ in kept], [e for _, e in kept]
    assert min(errors) > -1e-6  # never below the floor: no overshoot
    # on it within a few blocks of the first that saw it (0.3 s: the gap closes in one block)
    assert max(abs(e) for source, e in zip(late_sources, errors) if source > 1.0) < 1e-6


def test_a_late_stretch_slower_than_the_pace_is_a_reader_catching_up_at_any_nominal_rate():
    """
    Judge a late block's pace in local seconds: ``settle_ratio * nominal_rate`` of its span.

    At ``nominal_rate`` 2 a stretch arriving at 0.6 local seconds per source second (far below
    the pace of 2) is a held-back reader delivering, not a later offset: no re-anchoring.
    """
    settings = ClockSyncSettings(nominal_rate=2.0)
    sync = ClockSync(settings)
    for k in range(1000):  # anchored at 2 ms latency
        source = k * 1e-3
        sync.update(source, 3.0 + 2.0 * source + 0.002)
    held = 3.0 + 2.0 * 1.0 + 2.5  # 2.5 s late at source 1 s, then 0.6 s per source second
    for k in range(1500):  # six blocks
        source = 1.0 + k * 1e-3
        sync.update(source, held + 0.6 * (source - 1.0))
    assert sync.reanchors == 0
