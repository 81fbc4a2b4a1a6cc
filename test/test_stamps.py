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
Goal stamps on the node's clock (prs3_ros.stamps), alone and through the node.

Each stream is built here with a known clock: its stamps, the true node-clock time each setpoint
belongs to, and arrivals later than that by a latency floor plus jitter. What the node may do is
judged against those known times.
"""

import math
import random

from node_harness import cycles, deliver, make_node
from prs3_ros.conversions import pose_goal_msg
from prs3_ros.stamps import GOAL_CLOCK, GoalStamps
import pytest

TOL = 0.5
FLOOR, JITTER = 3e-4, 2e-3  # latency: 0.3 ms at least, up to 2 ms more


def stream(count, *, offset_s=0.0, drift=0.0, period_s=1e-3, seed=1, start_s=100.0):
    """Yield ``(stamp, true node time, arrival)``: stamps on a clock ``offset_s`` off, drifting."""
    rng = random.Random(seed)
    for k in range(count):
        true = start_s + k * period_s
        stamp = (true - offset_s) / (1.0 + drift)  # the other clock's reading at that time
        yield stamp, true, true + FLOOR + rng.uniform(0.0, JITTER)


def test_stamps_within_the_tolerance_are_used_as_they_are():
    g = GoalStamps(tolerance_s=TOL)
    for stamp, true, arrival in stream(2000):
        t, problem = g.time_of(stamp, arrival)
        assert t == stamp and problem is None
    assert (g.fallbacks, g.corrected, g.foreign, g.offset_s) == (0, 0, False, None)


@pytest.mark.parametrize('side', [-1.0, 1.0])
def test_the_tolerance_holds_on_both_sides(side):
    """A stamp exactly tol from its arrival is the node's clock; a hair further is another."""
    g = GoalStamps(tolerance_s=0.25)  # a power of two: arrival + side * 0.25 is exact
    t, problem = g.time_of(10.0 + side * 0.25, 10.0)
    assert t == 10.0 + side * 0.25 and problem is None and not g.foreign
    g = GoalStamps(tolerance_s=0.25)
    t, problem = g.time_of(10.0 + side * (0.25 + 1e-9), 10.0)
    assert g.foreign and t == 10.0  # not yet learned: its arrival
    assert problem == f'{side * (0.25 + 1e-9):+.3f} s from its arrival: arrival time used'
    assert g.fallbacks == 1


def test_a_zero_stamp_takes_its_arrival_later_than_the_previous_goal():
    g = GoalStamps(tolerance_s=TOL)
    assert g.time_of(5.0, 5.001) == (5.0, None)
    t, problem = g.time_of(None, 4.0)  # arrived "before" the last goal's time
    assert t == 5.0 + 1e-6 and problem == 'zero: arrival time used'
    t, problem = g.time_of(None, 6.0)
    assert t == 6.0 and g.fallbacks == 2 and g.last_problem == (problem, 6.0)


@pytest.mark.parametrize('back', [0.0, -0.098])
def test_a_stamp_not_later_than_the_previous_is_replaced_and_the_next_one_is_not(back):
    """Only the bad stamp: one replaced stamp once made every later one look 'not later'."""
    g = GoalStamps(tolerance_s=TOL)
    assert g.time_of(10.0, 10.0005)[0] == 10.0
    t, problem = g.time_of(10.0 + back, 10.0015)
    assert t == 10.0015 and problem == (
        f'not later than the previous goal ({back:+.6f} s): arrival time used'
    )
    assert g.time_of(10.002, 10.0025) == (10.002, None)  # the stream's own clock again
    assert g.fallbacks == 1


@pytest.mark.parametrize('offset_s, drift', [(5.0, 0.0), (-5.0, 50e-6), (0.7, -80e-6)])
def test_a_stream_on_another_clock_is_mapped_onto_the_nodes(offset_s, drift):
    """
    Stamps 5 s ahead, 5 s behind (a CNC on another host), or 0.7 s off (a lagging sample clock).

    After the estimate settles every goal's time is its true time plus the latency floor, to
    the floor's own spread: no arrival-time jitter, no cascade of fallbacks, always increasing.
    """
    g = GoalStamps(tolerance_s=TOL)
    times, errors = [], []
    for k, (stamp, true, arrival) in enumerate(stream(6000, offset_s=offset_s, drift=drift)):
        t, _ = g.time_of(stamp, arrival)
        times.append(t)
        if k >= 1000:  # one second to settle and find the drift
            errors.append(t - true)
    assert g.foreign and g.corrected > 4900
    assert g.fallbacks < 200  # arrival times only while the estimate settled
    assert all(b > a for a, b in zip(times, times[1:]))
    assert FLOOR - 1e-4 < min(errors) and max(errors) < FLOOR + 2e-4, (min(errors), max(errors))
    assert g.offset_s == pytest.approx(offset_s + FLOOR, abs=3e-4 + abs(drift) * 110.0)
    assert g.drift_ppm == pytest.approx(drift * 1e6, abs=15.0)


def test_back_on_the_nodes_clock_the_stamps_are_used_as_they_are_again():
    g = GoalStamps(tolerance_s=TOL)
    for stamp, _, arrival in stream(3000, offset_s=3.0):
        g.time_of(stamp, arrival)
    assert g.foreign
    # the CNC's host syncs its clock: its stamps jump onto the node's
    for stamp, true, arrival in stream(3000, start_s=103.5):
        t, _ = g.time_of(stamp, arrival)
    assert not g.foreign and t == stamp


def test_fresh_goal_stamps_know_no_problem_and_learn_on_the_goal_clock():
    g = GoalStamps(tolerance_s=TOL)
    assert g.last_problem is None and g.foreign is False
    assert (g.fallbacks, g.corrected, g.offset_s, g.drift_ppm) == (0, 0, None, None)
    assert g._clock.settings is GOAL_CLOCK  # 0.1 s blocks: the drift within 0.4 s


def test_a_goal_without_a_stamp_is_strictly_later_than_the_one_before_even_at_its_time():
    g = GoalStamps(tolerance_s=TOL)
    assert g.time_of(5.0, 5.0) == (5.0, None)
    assert g.time_of(None, 5.0)[0] == 5.0 + 1e-6
    assert g.time_of(None, 7.0)[0] == 7.0
    assert g.time_of(None, 7.0)[0] == 7.0 + 1e-6  # after a fallback too
    assert g.fallbacks == 3


def test_a_foreign_stream_says_once_that_its_offset_is_learned_and_counts_every_goal():
    g = GoalStamps(tolerance_s=TOL)
    learned = 'another clock, its offset learned'
    said, first_corrected = [], None
    for stamp, _, arrival in stream(2000, offset_s=5.0):
        before = g.corrected
        t, problem = g.time_of(stamp, arrival)
        if g.corrected > before:
            if first_corrected is None:
                first_corrected = (stamp, arrival)
                assert problem == f'{stamp - arrival:+.3f} s from its arrival: {learned}'
            else:
                assert problem is None
        else:
            assert t == arrival or t > arrival  # its arrival, kept later than the one before
            assert problem == f'{stamp - arrival:+.3f} s from its arrival: arrival time used'
        said.append(problem)
    assert first_corrected is not None
    # every goal was either mapped from the other clock or given its arrival: each counted
    assert g.corrected + g.fallbacks == 2000
    assert g.fallbacks == sum(p is not None and p.endswith('arrival time used') for p in said)
    assert sum(p is not None and p.endswith(learned) for p in said) == 1
    # the latest stamp not used as it is: the first one mapped (none went wrong after it)
    assert g.last_problem == (
        f'{first_corrected[0] - first_corrected[1]:+.3f} s from its arrival: {learned}',
        first_corrected[1],
    )


def test_a_re_anchored_stamp_half_the_tolerance_off_is_still_another_clock():
    g = GoalStamps(tolerance_s=TOL)
    for stamp, _, arrival in stream(3000, offset_s=3.0):
        g.time_of(stamp, arrival)
    # arrived before the mapping's stamp: the clock re-anchors on the arrival itself, exactly
    # half the tolerance from the stamp; only nearer than that do the clocks agree
    t, problem = g.time_of(200.0, 200.0 + 0.5 * TOL)
    assert t == 200.0 + 0.5 * TOL and g.foreign is True
    assert problem == f'{-0.5 * TOL:+.3f} s from its arrival: another clock, its offset learned'


def test_the_goal_that_finds_the_clocks_agreeing_again_keeps_its_stamp():
    g = GoalStamps(tolerance_s=TOL)
    for stamp, _, arrival in stream(3000, offset_s=3.0):
        g.time_of(stamp, arrival)
    assert g.foreign is True
    times, back = [], None
    for stamp, _, arrival in stream(3000, start_s=103.5):
        t, _ = g.time_of(stamp, arrival)
        times.append(t)
        if back is None and g.foreign is False:
            back = (t, stamp)
    assert g.foreign is False
    assert back is not None and back[0] == back[1]
    assert all(b > a for a, b in zip(times, times[1:]))


def test_a_stream_stamped_on_another_clock_is_tracked_through_the_node(context):
    """Stamps 5 s in the future: tracked as a stream, the offset on /diagnostics."""
    node = make_node(context)
    try:
        home_z = node.controller.mechanism.home_z
        period = node._period_ns
        for k in range(1500):  # 3 s at 500 Hz, a goal every other cycle (250 Hz)
            if k % 2 == 0:
                t = k * period * 1e-9
                msg = pose_goal_msg(
                    0.05 * math.sin(t), 0.05 * (1.0 - math.cos(t)), home_z, frame_id='prs3_base'
                )
                stamp_ns = node.sim_clock.ns + 5_000_000_000
                msg.header.stamp.sec, msg.header.stamp.nanosec = divmod(stamp_ns, 1_000_000_000)
                deliver(node, msg)
            cycles(node)
        values = {kv.key: kv.value for kv in node.diagnostics_msg().status[0].values}
        assert values['stream_active'] == 'True'
        assert int(values['stamps_corrected']) > 600
        assert int(values['stamp_fallbacks']) < 60  # only while the estimate settled
        # the sim clock has no latency: the stamps are exactly 5 s ahead
        assert float(values['stamp_clock_offset_s']) == pytest.approx(-5.0, abs=1e-6)
        assert float(values['stamp_clock_drift_ppm']) == pytest.approx(0.0, abs=1.0)
    finally:
        node.destroy_node()


def test_a_stamp_under_a_second_is_a_stamp_and_an_unstamped_goal_keeps_its_arrival(context):
    """
    On a clock that started near 0 (a simulator's), a stamp of 0 s and some nanoseconds is used.

    Only a stamp of exactly zero is unset. And an unstamped goal is taken at its arrival, not
    at the later cycle that works it off.
    """
    start = 200_000_000  # the node starts at 0.2 s
    node = make_node(context, clock_start_ns=start)
    try:
        home_z = node.controller.mechanism.home_z
        ref = node.controller.tracker.reference
        msg = pose_goal_msg(0.01, 0.0, home_z, frame_id='prs3_base')
        msg.header.stamp.sec, msg.header.stamp.nanosec = 0, 300_000_000  # 0.1 s ahead of it
        deliver(node, msg)
        assert ref.newest_t == pytest.approx(0.1, abs=1e-12)
        assert node._stamps.fallbacks == 0
        # unstamped, arriving at 0.4 s, taken by a cycle 3.5 periods later
        node.sim_clock.ns = 400_000_000
        unstamped = pose_goal_msg(0.02, 0.0, home_z, frame_id='prs3_base')
        node._on_goal(unstamped)
        node.sim_clock.ns += 7_000_000
        node._on_cycle()
        assert ref.newest_t == pytest.approx(0.2, abs=1e-12)
        assert node._stamps.fallbacks == 1
    finally:
        node.destroy_node()
