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
The head's and the control loop's status policy as functions of constructed snapshots.

Every value is held to what the test computes from the numbers it put in (per-joint errors of
both signs and of different sizes, so a maximum, a minimum, an absolute value or a sign taken
wrongly shows), every level and message of every precedence rule word for word, and each
time-limited state at its exact edge. The snapshot gathered by a running node is
``test_node_values.py``'s.
"""

import dataclasses
import math
import random

from prs3_ros.datatypes import SliderState
from prs3_ros.status import (
    ERROR,
    head_status,
    HeadSnapshot,
    LATE_WARN_FRACTION,
    loop_status,
    LoopSnapshot,
    OK,
    Refusal,
    REFUSAL_HOLD_S,
    WARN,
)
from prs3_ros.timing import RingStats
import pytest

NOW = 50.0
SLIDERS = (0.1512345678912, 0.1623456789123, 0.1734567891234)


@dataclasses.dataclass(frozen=True)
class Output:
    """The fields of a controller's cycle output that the status reads."""

    state: SliderState
    psi: float = 0.1234567890123
    theta: float = -0.0987654321098
    z: float = 0.3448712345678
    x: float = 1.234567890123e-4
    y: float = -7.654321098765e-5
    phi: float = 2.345678901234e-3
    fk_iterations: int = 2
    moving: bool = False


def output(position=SLIDERS, **kw):
    return Output(SliderState(tuple(position), (0.0,) * 3, (0.0,) * 3), **kw)


def snapshot(**kw):
    base = {
        'now_s': NOW,
        'mode': 'running',
        'commanding': True,
        'joint_states_topic': '/head1/joint_states',
        'counters': {'pid': 4242, 'goals_accepted': 7, 'held': False, 'mechanism': 'pm1'},
    }
    base.update(kw)
    return HeadSnapshot(**base)


def status(**kw):
    return head_status(snapshot(**kw))


STREAM = {'tracking': 'stream', 'stream_active': True, 'stream_rate_hz': 200.0, 'stream_steps': 3}


# ---------------------------------------------------------------- the head: values
def test_every_value_of_a_resting_head_with_its_pose():
    st = status(
        output=output(),
        condition_number=12.3456,
        singular_above=20.0,
        stream=STREAM,
        stamp_fallbacks=4,
        refused_while_held=0,
    )
    assert (st.level, st.message) == (OK, 'at rest')
    # the goal-stamp figures are stamps.py's (test_stamps.py)
    assert st.values['stamp_fallbacks'] == '4'
    assert {k: v for k, v in st.values.items() if not k.startswith('stamp')} == {
        'mode': 'running',
        'pid': '4242',
        'goals_accepted': '7',
        'held': 'False',
        'mechanism': 'pm1',
        'psi_rad': '0.123456789',
        'theta_rad': '-0.0987654321',
        'z_m': '0.344871235',
        'parasitic_x_m': '0.000123456789',
        'parasitic_y_m': '-7.6543211e-05',
        'parasitic_phi_rad': '0.0023456789',
        'fk_iterations': '2',
        'sliders_m': '0.151234568 0.162345679 0.173456789',
        'condition_number': '12.35',
        'tracking': 'stream',
        'stream_active': 'True',
        'stream_rate_hz': '200.0',
        'stream_steps': '3',
        'goals_refused_while_held': '0',
    }


def test_a_moving_head_is_tracking_and_without_an_output_at_rest_with_no_pose():
    assert status(output=output(moving=True)).message == 'tracking'
    st = status(
        output=None,
        condition_number=99.0,
        singular_above=20.0,
        near_limits=('leg 1 near',),
        measured=SLIDERS,
    )
    # before the first cycle there is no pose: no pose values, no notes, no following error
    assert (st.level, st.message) == (OK, 'at rest')
    for key in ('psi_rad', 'sliders_m', 'condition_number', 'following_error_m', 'fk_iterations'):
        assert key not in st.values


@pytest.mark.parametrize(
    'errors, largest',
    [
        ((-3e-4, 6e-4, -1e-4), 6e-4),  # commanded minus measured: the largest one positive
        ((1e-4, -2e-4, -7e-4), 7e-4),  # the largest one negative
        ((0.0, 0.0, 0.0), 0.0),
    ],
)
def test_the_following_error_is_the_largest_distance_of_a_joint_from_its_command(errors, largest):
    measured = tuple(c - e for c, e in zip(SLIDERS, errors))
    st = status(output=output(), measured=measured)
    assert float(st.values['following_error_m']) == pytest.approx(largest, abs=1e-15)
    assert 'following_error_m' not in status(output=output(), measured=None).values


def test_the_following_error_pairs_each_measured_joint_with_its_own_command():
    """The same errors in another joint order give another figure when paired wrongly."""
    commanded = (0.15, 0.16, 0.17)
    measured = (0.1501, 0.1585, 0.1702)  # 0.1, 1.5 and 0.2 mm
    st = status(output=output(commanded), measured=measured)
    assert float(st.values['following_error_m']) == pytest.approx(1.5e-3, abs=1e-12)


def test_the_condition_number_warns_only_above_its_threshold():
    at = status(output=output(), condition_number=20.0, singular_above=20.0)
    assert (at.level, at.message, at.values['condition_number']) == (OK, 'at rest', '20')
    above = status(output=output(), condition_number=20.00061, singular_above=20.0)
    assert above.level == WARN
    assert above.message == 'near a singularity: condition number 20 > 20'
    st = status(output=output(), condition_number=123.456, singular_above=20.0)
    assert (st.level, st.message) == (WARN, 'near a singularity: condition number 123 > 20')
    assert st.values['condition_number'] == '123.5'
    assert 'condition_number' not in status(output=output(), condition_number=None).values


def test_near_limit_notes_come_first_and_the_singularity_after_them():
    notes = ('leg 1 at 0.1051 m within 0.0018 m of stroke min 0.105 m', 'tilt psi 0.52 rad')
    st = status(output=output(), near_limits=notes)
    assert (st.level, st.message) == (WARN, '; '.join(notes))
    st = status(output=output(), near_limits=notes, condition_number=31.0, singular_above=20.0)
    assert st.message == '; '.join(notes) + '; near a singularity: condition number 31 > 20'


# ---------------------------------------------------------------- the head: timed warnings
@pytest.mark.parametrize(
    'cause, expected',
    [
        ('limits', 'stream braked, leg 2 cannot follow (5 times)'),
        (
            'stroke',
            'stream braked to stay inside the stroke, leg 2 cannot follow (5 times): without '
            'look-ahead a stream running into the stroke end is stopped short',
        ),
    ],
)
def test_a_stream_brake_warns_for_one_second(cause, expected):
    brake = (5, cause, 'leg 2 cannot follow', NOW - 0.999)
    st = status(output=output(), brake=brake)
    assert (st.level, st.message) == (WARN, expected)
    old = status(output=output(), brake=brake[:3] + (NOW - REFUSAL_HOLD_S,))
    assert (old.level, old.message) == (OK, 'at rest')
    # a near-limit note keeps its message: the brake does not replace a WARN
    st = status(output=output(), brake=brake, near_limits=('tilt psi near',))
    assert (st.level, st.message) == (WARN, 'tilt psi near')


def test_a_goal_stamp_problem_warns_for_one_second_after_a_brake():
    problem = Refusal('zero', NOW - 0.999)
    st = status(output=output(), stamp_problem=problem, stamp_fallbacks=1)
    assert st.level == WARN and st.message.startswith('goal stamp zero')
    assert st.values['stamp_fallbacks'] == '1'
    old = status(output=output(), stamp_problem=Refusal('zero', NOW - 1.0))
    assert (old.level, old.message) == (OK, 'at rest')
    both = status(output=output(), stamp_problem=problem, brake=(1, 'limits', 'why', NOW))
    assert both.message == 'stream braked, why (1 times)'


def test_staged_parameters_are_a_value_always_and_the_message_when_nothing_else_warns():
    st = status(output=output(), pending_reason='waiting for the head to come to rest')
    assert (st.level, st.message) == (
        WARN,
        'parameters staged: waiting for the head to come to rest',
    )
    assert st.values['pending_parameters'] == 'waiting for the head to come to rest'
    st = status(output=output(), pending_reason='later', near_limits=('tilt theta near',))
    assert (st.level, st.message, st.values['pending_parameters']) == (
        WARN,
        'tilt theta near',
        'later',
    )
    st = status(output=output(), pending_reason='later', stamp_problem=Refusal('zero', NOW))
    assert st.message.startswith('goal stamp zero')
    assert 'pending_parameters' not in status(output=output()).values


def test_five_axis_figures_are_values():
    five = {'interpolation': 'tool', 'moves_completed': 3, 'last_tool_limit_scale': '0.5'}
    st = status(output=output(), five_axis=five)
    assert {k: st.values[k] for k in five} == {
        'interpolation': 'tool',
        'moves_completed': '3',
        'last_tool_limit_scale': '0.5',
    }
    assert (st.level, st.message) == (OK, 'at rest')


# ---------------------------------------------------------------- the head: precedence
def test_holding_is_a_warn_that_counts_the_goals_it_refused_never_an_error():
    st = status(output=output(), held=True, last_hold='hold service')
    assert (st.level, st.message) == (WARN, 'holding: hold service')
    assert st.values['last_hold'] == 'hold service'
    assert st.values['goals_refused_while_held'] == '0'
    st = status(output=output(), held=True, last_hold='hold service', refused_while_held=12)
    assert (st.level, st.message) == (WARN, 'holding: hold service (12 goals refused while held)')
    assert st.values['goals_refused_while_held'] == '12'
    # it says why it holds over every weaker reason
    st = status(
        output=output(),
        held=True,
        last_hold='home: goals refused until resume',
        near_limits=('tilt psi near',),
        pending_reason='later',
        brake=(1, 'stroke', 'why', NOW),
    )
    assert (st.level, st.message) == (WARN, 'holding: home: goals refused until resume')
    # a hold that ended leaves its reason as a value, and the status is what else it is
    st = status(output=output(), held=False, last_hold='hold service', refused_while_held=2)
    assert (st.level, st.message) == (OK, 'at rest')
    assert st.values['last_hold'] == 'hold service'
    assert st.values['goals_refused_while_held'] == '2'
    assert 'last_hold' not in status(output=output()).values


def test_an_inactive_managed_node_is_ok_whatever_else_it_would_warn_about():
    st = status(
        output=output(),
        commanding=False,
        held=True,
        last_hold='deactivate',
        near_limits=('tilt psi near',),
        mode='waiting for joint_states',
    )
    assert (st.level, st.message) == (OK, 'inactive (managed node): nothing commanded')


def test_waiting_for_joint_states_names_the_topic_over_every_warning():
    st = status(
        output=None,
        mode='waiting for joint_states',
        held=True,
        last_hold='hold service',
        pending_reason='later',
    )
    assert (st.level, st.message) == (
        WARN,
        'waiting for joint_states on /head1/joint_states: nothing commanded',
    )
    assert st.values['mode'] == 'waiting for joint_states'


def test_a_refused_goal_is_an_error_for_one_second_with_its_limit_and_leg():
    goal = Refusal('leg 2 slider 0.2 m above stroke max 0.195 m', NOW - 0.999, 'stroke', 2)
    st = status(output=output(), rejection=goal)
    assert (st.level, st.message) == (
        ERROR,
        'goal rejected: leg 2 slider 0.2 m above stroke max 0.195 m',
    )
    assert (
        st.values['goal_rejected'],
        st.values['rejected_limit'],
        st.values['rejected_leg'],
    ) == (
        goal.reason,
        'stroke',
        '2',
    )
    no_leg = status(output=output(), rejection=Refusal('bad frame', NOW, 'frame'))
    assert (no_leg.values['rejected_limit'], no_leg.values['rejected_leg']) == ('frame', '')
    old = status(output=output(), rejection=dataclasses.replace(goal, at_s=NOW - REFUSAL_HOLD_S))
    assert (old.level, old.message) == (OK, 'at rest')
    assert not {'goal_rejected', 'rejected_limit', 'rejected_leg'} & set(old.values)


def test_a_refused_measurement_is_an_error_for_one_second():
    bad = Refusal('joint_states lacks slider_2', NOW - 0.5)
    st = status(output=output(), measurement_refusal=bad)
    assert (st.level, st.message) == (ERROR, 'joint_states refused: joint_states lacks slider_2')
    assert st.values['measurement_refused'] == 'joint_states lacks slider_2'
    old = status(output=output(), measurement_refusal=Refusal('x', NOW - REFUSAL_HOLD_S))
    assert (old.level, 'measurement_refused' in old.values) == (OK, False)


def test_both_refusals_are_named_together_over_held_waiting_and_inactive():
    goal = Refusal('tilt psi 0.6 rad beyond 0.5236 rad', NOW, 'tilt')
    bad = Refusal('non-finite measured position', NOW)
    expected = 'goal rejected: tilt psi 0.6 rad beyond 0.5236 rad; joint_states refused: ' + (
        'non-finite measured position'
    )
    for extra in (
        {},
        {'held': True, 'last_hold': 'hold service', 'refused_while_held': 3},
        {'mode': 'waiting for joint_states'},
        {'commanding': False},
    ):
        st = status(output=output(), rejection=goal, measurement_refusal=bad, **extra)
        assert (st.level, st.message) == (ERROR, expected), extra
        assert st.values['goal_rejected'] == goal.reason
        assert st.values['measurement_refused'] == bad.reason


def test_another_publisher_is_an_error_over_everything():
    st = status(
        output=output(),
        mode='command conflict',
        conflict='/joint_commands has 2 publishers (/a, /b)',
        rejection=Refusal('r', NOW, 'conflict'),
        held=True,
        last_hold='h',
    )
    assert (st.level, st.message) == (
        ERROR,
        'not commanding, another publisher: /joint_commands has 2 publishers (/a, /b) '
        '(resume when gone)',
    )
    assert st.values['mode'] == 'command conflict'


# ---------------------------------------------------------------- the control loop
def test_the_loop_values_and_their_formats():
    st = loop_status(
        LoopSnapshot(
            cycles=12345,
            late_recent=3,
            window=2000,
            rate_hz=500.0,
            realtime='off (normal scheduling)',
            timing={'compute_p50_us': 61.26, 'period_max_us': 2950.04, 'missed_cycles': 7},
        )
    )
    assert (st.level, st.message) == (OK, 'on time')
    assert st.values == {
        'compute_p50_us': '61.3',
        'period_max_us': '2950.0',
        'missed_cycles': '7',
        'cycles': '12345',
        'late_cycles_recent': '3 of 2000',
        'rate_hz': '500',
        'realtime': 'off (normal scheduling)',
    }
    assert loop_status(LoopSnapshot(1, 0, 0, 333.5, 'x')).values['rate_hz'] == '333.5'


@pytest.mark.parametrize('window', [100, 2000, 1234])
def test_the_loop_warns_above_one_percent_late(window):
    edge = math.floor(LATE_WARN_FRACTION * window + 1e-9)  # the most that is still on time
    assert edge == window // 100
    ok = loop_status(LoopSnapshot(5000, edge, window, 1000.0, 'SCHED_FIFO 80'))
    assert (ok.level, ok.message) == (OK, 'on time')
    late = loop_status(LoopSnapshot(5000, edge + 1, window, 1000.0, 'SCHED_FIFO 80'))
    assert late.level == WARN
    assert late.message == (
        f'{edge + 1} of the last {window} cycles late (> 1.5 periods): see realtime_priority'
    )
    assert late.values['late_cycles_recent'] == f'{edge + 1} of {window}'


def test_an_empty_window_counts_as_one_cycle():
    st = loop_status(
        LoopSnapshot(cycles=0, late_recent=0, window=0, rate_hz=500.0, realtime='off')
    )
    assert (st.level, st.values['late_cycles_recent']) == (OK, '0 of 1')
    st = loop_status(
        LoopSnapshot(cycles=1, late_recent=1, window=0, rate_hz=500.0, realtime='off')
    )
    assert (st.level, st.message) == (
        WARN,
        '1 of the last 1 cycles late (> 1.5 periods): see realtime_priority',
    )


# ---------------------------------------------------------------- the percentiles the loop reports
def reference_summary(values):
    """p50, p99 as the sample of rank floor(p / 100 (n - 1)) of the sorted samples; the max."""
    s = sorted(values)
    n = len(s)
    return {'p50': s[(50 * (n - 1)) // 100], 'p99': s[(99 * (n - 1)) // 100], 'max': s[-1]}


@pytest.mark.parametrize('count', [1, 2, 3, 99, 100, 101, 199, 200, 201, 457, 2000, 2001, 5000])
def test_ring_percentiles_are_the_ranked_samples_of_the_last_size(count):
    rng = random.Random(count)
    ring = RingStats(2000)
    values = [rng.expovariate(1.0 / 2e-3) for _ in range(count)]
    for v in values:
        ring.add(v)
    kept = values[-2000:]
    assert len(ring) == len(kept)
    assert ring.summary() == reference_summary(kept)
    assert list(ring.values()) == kept
    threshold = sorted(kept)[len(kept) // 3]
    assert ring.count_above(threshold) == sum(v > threshold for v in kept)
    assert ring.count_above(max(kept)) == 0


def test_an_empty_ring_has_no_summary_and_clear_forgets():
    ring = RingStats(3)
    assert ring.summary() == {} and len(ring) == 0 and ring.count_above(-1.0) == 0
    for v in (5.0, 1.0, 3.0, 4.0):
        ring.add(v)
    assert list(ring.values()) == [1.0, 3.0, 4.0]
    assert ring.summary() == {'p50': 3.0, 'p99': 3.0, 'max': 4.0}
    ring.clear()
    assert ring.summary() == {} and list(ring.values()) == []
    with pytest.raises(ValueError, match='size must be >= 1, got 0'):
        RingStats(0)


def test_a_stream_on_another_clock_shows_its_offset_drift_and_corrections():
    """The learned clock: offset to the microsecond, drift to a hundredth of a ppm, the count."""
    values = head_status(
        snapshot(stamps_corrected=7, stamp_fallbacks=2, stamp_clock=(-0.0123456, 37.5))
    ).values
    assert values['stamps_corrected'] == '7'
    assert values['stamp_fallbacks'] == '2'
    assert values['stamp_clock_offset_s'] == '-0.012346'  # offset and drift not swapped
    assert values['stamp_clock_drift_ppm'] == '37.50'
    plain = head_status(snapshot(stamps_corrected=0)).values
    assert plain['stamps_corrected'] == '0'
    assert 'stamp_clock_offset_s' not in plain and 'stamp_clock_drift_ppm' not in plain
