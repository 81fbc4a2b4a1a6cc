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

"""The generic clock estimator on synthetic streams whose offset, drift and latency are known."""

import math
import random
import subprocess
import sys

from prs3_ros.clock_sync import ClockSync, ClockSyncSettings, SettleDetector
import pytest

PERIOD = 1e-3


def stream(
    *,
    seconds: float,
    offset: float = 12.5,
    rate: float = 1.0,
    floor: float = 0.002,
    jitter: float = 0.004,
    seed: int = 1,
    start: float = 0.0,
    period: float = PERIOD,
):
    """
    Yield ``(source, arrival, truth)`` of a stream: ``truth = offset + rate * source + floor``.

    Latency is the floor plus a uniform jitter, so ``truth`` is the lower envelope the estimator
    should find; every arrival is at or after it.
    """
    rng = random.Random(seed)
    n = int(round(seconds / period))
    for k in range(n):
        source = start + k * period
        truth = offset + rate * source + floor
        yield source, truth + rng.uniform(0.0, jitter), truth


def run(sync, pairs):
    """Feed pairs; return a list of ``(source, arrival, truth, update)``."""
    return [(s, a, t, sync.update(s, a)) for s, a, t in pairs]


def test_drift_and_offset_are_found_within_the_latency_jitter():
    true_rate = 1.0 + 80e-6  # the local clock runs 80 ppm fast
    sync = ClockSync()
    out = run(sync, stream(seconds=30.0, rate=true_rate, jitter=0.004))
    assert sync.anchored
    assert abs(sync.drift - 80e-6) < 5e-6
    # after the window has filled, every stamp is within 0.3 ms of the true lower envelope
    late = [(u.stamp_s - t) for s, a, t, u in out if s > 12.0]
    assert max(abs(e) for e in late) < 3e-4
    # stamps never pretend a sample arrived before its stamp by much
    assert min(a - u.stamp_s for s, a, t, u in out if s > 12.0) > -3e-4
    assert sync.reanchors == 0


def test_stamps_increase_smoothly_while_the_mapping_slews():
    sync = ClockSync()
    out = run(sync, stream(seconds=20.0, rate=1.0 - 300e-6, jitter=0.008, seed=3))
    stamps = [u.stamp_s for s, a, t, u in out if u.anchored]
    steps = [b - a for a, b in zip(stamps, stamps[1:])]
    assert min(steps) > PERIOD * (1 - 2e-3)
    assert max(steps) < PERIOD * (1 + 2e-3)


def test_a_backlog_burst_is_not_the_anchor():
    # the first 2000 samples (2 s of source time) arrive within 2 ms: a FIFO drained at once
    pairs = list(stream(seconds=8.0, jitter=0.001))
    t_burst = pairs[2000][2]  # the burst ends when the source reaches sample 2000
    burst = [(s, t_burst + k * 1e-6, t) for k, (s, a, t) in enumerate(pairs[:2000])]
    sync = ClockSync()
    out = run(sync, burst + pairs[2000:])
    assert not any(u.anchored for *_, u in out[:2000])
    first = next(i for i, (*_, u) in enumerate(out) if u.anchored)
    assert first > 2000
    assert 'anchored' in out[first][3].event
    s, a, t, u = out[first]
    assert abs(u.stamp_s - t) < 1.1e-3  # on the floor, not on a backlog arrival
    assert sync.reanchors == 0


def test_a_pause_of_the_source_is_not_a_jump():
    pairs = list(stream(seconds=6.0)) + list(stream(seconds=4.0, start=8.0, seed=2))
    sync = ClockSync()
    out = run(sync, pairs)
    assert sync.reanchors == 0
    assert max(abs(u.stamp_s - t) for s, a, t, u in out if s > 9.0) < 1.1e-3


def test_a_stalled_reader_catching_up_is_not_a_jump():
    pairs = list(stream(seconds=12.0, jitter=0.002))
    # 1.5 s of samples (6 blocks: more than jump_confirm_blocks) held back by a stalled reader,
    # then delivered in one burst
    stall_end = pairs[7500][1]
    pairs = [
        (s, stall_end + (k - 6000) * 2e-6, t) if 6000 <= k < 7500 else (s, a, t)
        for k, (s, a, t) in enumerate(pairs)
    ]
    sync = ClockSync()
    assert 1.5 > sync.settings.block_s * (sync.settings.jump_confirm_blocks + 1)
    out = run(sync, pairs)
    assert sync.reanchors == 0
    held = [u for k, (*_, u) in enumerate(out) if 6000 <= k < 7500]
    assert max(u.latency_s for u in held) > 1.0  # they did arrive late
    assert max(abs(u.stamp_s - t) for s, a, t, u in out[7600:]) < 1e-3


def test_a_late_start_is_slewed_down_to_the_floor():
    # the first second arrives 5 ms later than the floor (congestion), at the source's pace:
    # the anchor is 5 ms late and the mapping must slew down to the floor afterwards
    pairs = [(s, a + (0.005 if s < 1.0 else 0.0), t) for s, a, t in stream(seconds=20.0)]
    sync = ClockSync()
    out = run(sync, pairs)
    assert sync.reanchors == 0
    first = next(u for *_, u in out if u.anchored)
    assert first.stamp_s - out[100][2] > 0.004  # anchored late, as the arrivals were
    # 5 ms at max_slew (1e-3) takes 5 s: by 10 s every stamp is on the floor
    assert max(abs(u.stamp_s - t) for s, a, t, u in out if s > 10.0) < 2e-4


def test_a_sparse_stream_finds_the_floor_not_the_typical_minimum():
    # 100 Hz with 4 ms of jitter: block minima scatter by ~0.5 ms; the envelope touches the lowest
    sync = ClockSync()
    out = run(sync, stream(seconds=40.0, period=0.01, jitter=0.004, seed=9))
    errors = [u.stamp_s - t for s, a, t, u in out if s > 20.0]
    assert max(abs(e) for e in errors) < 2e-4
    assert sync.reanchors == 0


def test_a_later_offset_re_anchors_with_a_warning():
    before = list(stream(seconds=10.0))
    after = [(s, a + 0.5, t + 0.5) for s, a, t in stream(seconds=6.0, start=10.0, seed=4)]
    sync = ClockSync()
    out = run(sync, before + after)
    assert sync.reanchors == 1
    warned = [u for *_, u in out if u.warning]
    assert len(warned) == 1 and 're-anchored' in warned[0].event
    assert sync.last_warning == warned[0].event
    # the jump is confirmed within jump_confirm_blocks + 1 blocks of source time
    k = next(i for i, (*_, u) in enumerate(out) if u.warning)
    confirm = (sync.settings.jump_confirm_blocks + 1) * sync.settings.block_s
    assert out[k][0] - 10.0 < confirm + 1e-9
    later = k + 1000
    assert max(abs(u.stamp_s - t) for s, a, t, u in out[later:]) < 1.1e-3


def test_an_earlier_offset_re_anchors_at_once():
    before = list(stream(seconds=10.0))
    after = [(s, a - 0.1, t - 0.1) for s, a, t in stream(seconds=4.0, start=10.0, seed=5)]
    sync = ClockSync()
    out = run(sync, before + after)
    assert sync.reanchors == 1
    k = next(i for i, (*_, u) in enumerate(out) if u.warning)
    assert k == len(before)  # the first early arrival
    assert 'before its stamp' in out[k][3].event


def test_a_source_time_that_goes_back_resets_and_re_anchors():
    first = list(stream(seconds=6.0))
    second = [(s, a + 7.0, t + 7.0) for s, a, t in stream(seconds=4.0, seed=6)]
    sync = ClockSync()
    out = run(sync, first + second)
    k = len(first)
    assert out[k][3].warning and 'went back' in out[k][3].event
    assert not out[k][3].anchored
    assert sync.source_backsteps == 1 and sync.reanchors == 1
    assert sync.anchored
    later = k + 500
    assert max(abs(u.stamp_s - t) for s, a, t, u in out[later:]) < 1.1e-3


def test_an_unanchored_stamp_is_the_arrival_time():
    sync = ClockSync()
    update = sync.update(0.0, 5.0)
    assert (update.stamp_s, update.anchored) == (5.0, False)
    with pytest.raises(RuntimeError, match='not anchored'):
        sync.stamp(0.0)


def test_settle_detector_needs_a_full_paced_window():
    det = SettleDetector(window_s=0.1, ratio=0.5)
    assert not any(det.update(k * 1e-3, 100.0 + k * 1e-6) for k in range(500))
    det.reset()
    results = [det.update(k * 1e-3, 100.0 + k * 1e-3) for k in range(200)]
    assert not results[99] and results[101]


@pytest.mark.parametrize(
    'field, value',
    [
        ('block_s', 0.0),
        ('max_slew', -1.0),
        ('jump_tolerance_s', math.inf),
        ('window_blocks', 0),
        ('jump_confirm_blocks', 1.5),
    ],
)
def test_bad_settings_are_refused_by_name(field, value):
    with pytest.raises(ValueError, match=field):
        ClockSyncSettings(**{field: value})


def test_min_fit_blocks_beyond_the_window_is_refused():
    with pytest.raises(ValueError, match='min_fit_blocks'):
        ClockSyncSettings(window_blocks=3, min_fit_blocks=4)


def test_non_finite_times_are_refused():
    with pytest.raises(ValueError, match='non-finite'):
        ClockSync().update(math.nan, 1.0)


def test_clock_sync_is_a_leaf_on_the_standard_library():
    code = (
        'import sys, prs3_ros.clock_sync; '
        "bad = [m for m in ('numpy', 'rclpy', 'prs3_ros.kinematics') if m in sys.modules]; "
        'print(bad)'
    )
    out = subprocess.run([sys.executable, '-c', code], capture_output=True, text=True, check=True)
    assert out.stdout.strip() == '[]'


def test_the_envelope_slope_is_the_line_under_all_points_closest_to_them():
    """Against the brute force: every line through two points that stays under all of them."""
    from prs3_ros.clock_sync import envelope_slope

    rng = random.Random(4)
    for _ in range(200):
        n = rng.randint(2, 40)
        pts = [(k * 0.25 + rng.uniform(0, 0.01), rng.uniform(0.0, 1e-3)) for k in range(n)]
        best, best_sum = None, math.inf
        for i in range(n):
            for j in range(i + 1, n):
                (x0, y0), (x1, y1) = pts[i], pts[j]
                b = (y1 - y0) / (x1 - x0)
                gaps = [y - (y0 + b * (x - x0)) for x, y in pts]
                if min(gaps) >= -1e-15 and sum(gaps) < best_sum - 1e-15:
                    best, best_sum = b, sum(gaps)
        assert envelope_slope(pts) == pytest.approx(best, rel=1e-9, abs=1e-12)
    assert envelope_slope([(1.0, 0.0)]) is None
    assert envelope_slope([(1.0, 0.0), (1.0, 1.0)]) is None


def test_the_drift_is_followed_within_20_ppm_through_10_ms_of_reader_jitter():
    """
    Bursts of 10 ms as halsampler's, each read up to 10 ms later again, a clock 100 ppm fast.

    The slope through the lowest block of each half of the window had swung from 67 to 135 ppm.
    """
    from prs3_ros.linuxcnc import SampleStream

    rng = random.Random(1)
    stream = SampleStream()
    seen = []
    for i in range(60000):
        if i % 10 == 0:
            read = i * 1e-3 * (1 + 100e-6) + 0.010 + rng.uniform(0.0, 0.010)
        stream.feed(f'{i} 0 0 0 0 0 0', read)
        if i > 15000 and i % 500 == 0:
            seen.append(stream.stats.drift_ppm)
    assert max(abs(d - 100.0) for d in seen) < 20.0, (min(seen), max(seen))
