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
The parts of :mod:`prs3_ros.linuxcnc` one at a time, against the rules their docstrings state.

Written for what mutation testing found the whole-recording tests of ``test_linuxcnc.py`` leave
open: the mappings' constructors passing their arguments on, the external offset's counts at their
32-bit ends, the error's words without a line number, and the stream's counters: single and
repeated losses, the counter's wrap, restarts and the edges between a restart and a repeated line.
"""

import math

from prs3_ros.clock_sync import ClockSyncSettings
from prs3_ros.kinematics import pm1
from prs3_ros.linuxcnc import (
    AxisMapping,
    eoffset_counts,
    home_tip_z_m,
    INCH_M,
    LinuxCncLineError,
    MM_M,
    RESTART_BACKSTEP,
    SampleStream,
    SampleStreamSettings,
)
import pytest

S32 = 2**31 - 1


# ---------------------------------------------------------------------- the mappings' constructors
def test_for_head_is_head_mode_in_the_unit_given_with_z_zero_at_home():
    head = pm1()
    mapping = AxisMapping.for_head(head, linear_unit_m=INCH_M)
    assert mapping.mode == 'head'
    assert mapping.linear_unit_m == INCH_M
    assert mapping.z_origin_m == head.home_z
    goal = mapping.convert((7.0, 8.0, 2.0, 3.0, -4.0))  # X Y Z A B: inches and degrees
    assert goal.z == pytest.approx(head.home_z + 2.0 * 0.0254, abs=1e-15)
    assert goal.psi == pytest.approx(math.radians(3.0), abs=1e-15)
    assert goal.theta == pytest.approx(math.radians(-4.0), abs=1e-15)


def test_for_head_passes_the_columns_and_signs_on():
    mapping = AxisMapping.for_head(pm1(), columns={'z': 0, 'a': 1, 'b': 2}, signs={'a': -1.0})
    goal = mapping.head((1.0, 2.0, 3.0))
    assert goal.psi == pytest.approx(-math.radians(2.0), abs=1e-15)
    assert goal.theta == pytest.approx(math.radians(3.0), abs=1e-15)
    assert goal.z == pytest.approx(pm1().home_z + 1.0 * MM_M, abs=1e-15)


def test_for_head_xy_puts_z_zero_at_the_home_tip_with_the_base_offset():
    head = pm1()
    tool, base = (0.0, 0.0, -0.12), (0.01, -0.02, 0.3)
    mapping = AxisMapping.for_head_xy(head, tool_offset_m=tool, base_offset_m=base)
    assert mapping.mode == 'head_xy'
    z0 = home_tip_z_m(head, tool_offset_m=tool, base_offset_m=base)
    assert z0 == pytest.approx(0.3 + head.home_z - 0.12, abs=1e-15)
    assert mapping.z_origin_m == z0
    assert AxisMapping.for_head_xy(head, tool_offset_m=tool).z_origin_m == pytest.approx(
        z0 - 0.3, abs=1e-15
    )


def test_for_head_xy_passes_the_unit_and_the_rest_on():
    head = pm1()
    mapping = AxisMapping.for_head_xy(
        head,
        tool_offset_m=(0.0, 0.0, -0.1),
        linear_unit_m=INCH_M,
        xy_origin_m=(0.5, -0.25),
        signs={'x': -1.0},
    )
    assert mapping.linear_unit_m == INCH_M
    tip = mapping.tip((1.0, 2.0, -3.0, 0.0, 0.0))
    assert tip.x == pytest.approx(0.5 - 0.0254, abs=1e-15)
    assert tip.y == pytest.approx(-0.25 + 2.0 * 0.0254, abs=1e-15)
    assert tip.z == pytest.approx(mapping.z_origin_m - 3.0 * 0.0254, abs=1e-15)


# ---------------------------------------------------------------------- external offset counts
def test_eoffset_counts_reach_both_ends_of_s32_and_no_further():
    count = 1e-7
    assert eoffset_counts(S32 * count, count_m=count) == S32
    assert eoffset_counts(-S32 * count, count_m=count) == -S32
    for beyond in (S32 + 1, S32 + 2, -(S32 + 1), 2**32):
        with pytest.raises(ValueError, match='beyond s32 counts'):
            eoffset_counts(beyond * count, count_m=count)


@pytest.mark.parametrize(
    'offset, count',
    [(math.nan, 1e-7), (math.inf, 1e-7), (-math.inf, 1e-7), (1e-3, 0.0), (1e-3, -1e-7)],
)
def test_eoffset_counts_refuse_a_non_finite_offset_or_a_count_that_is_not_positive(offset, count):
    with pytest.raises(ValueError) as err:
        eoffset_counts(offset, count_m=count)
    assert str(err.value) == f'eoffset_counts: offset {offset!r} m, count {count!r} m'


def test_eoffset_counts_are_in_the_count_given_whatever_the_machine_unit():
    # the count is metres; the machine unit only sets the HAL scale, not the counts
    assert eoffset_counts(2.54e-3, count_m=1e-6, linear_unit_m=INCH_M) == 2540
    assert eoffset_counts(2.54e-3, count_m=1e-6) == 2540


# ---------------------------------------------------------------------- the line error
def test_a_line_error_names_its_line_only_where_it_has_one():
    err = LinuxCncLineError('empty line', line_number=None, text='')
    assert str(err) == 'empty line'
    assert err.line_number is None and err.text == ''
    err = LinuxCncLineError('empty line', line_number=12, text=' ')
    assert str(err) == 'line 12: empty line'
    assert err.line_number == 12 and err.text == ' '


# ---------------------------------------------------------------------- the stream's counters
def line(index, overruns=0, a=0.0):
    """Return a halsampler -t line of the sim machine: index X Y Z A B overruns."""
    return f'{index} 0.000000 0.000000 0.000000 {a:.6f} 0.000000 {overruns}'


def feed(stream, indices, *, t0=0.0, overruns=None):
    """Feed lines with these indices 1 ms apart; return the samples (None: dropped)."""
    overruns = overruns or [0] * len(indices)
    return [
        stream.feed(line(i, o), t0 + k * 1e-3) for k, (i, o) in enumerate(zip(indices, overruns))
    ]


def test_a_fresh_stream_reports_nothing_read():
    st = SampleStream().stats
    assert st.backlog_drained is False and st.anchored is False
    assert st.latency_s == 0.0
    assert st.last_warning is None
    assert (st.lost_index_gaps, st.lost_overruns, st.restarts, st.out_of_order) == (0, 0, 0, 0)


def test_the_stream_clock_has_the_settings_given():
    clock = ClockSyncSettings(block_s=0.5, max_slew=2e-4)
    stream = SampleStream(SampleStreamSettings(clock=clock))
    assert stream.clock.settings == clock


def test_before_the_backlog_drains_a_sample_is_stamped_with_its_arrival():
    stream = SampleStream()
    samples = [stream.feed(line(i), 10.0, more_waiting=True) for i in range(5)]
    for s in samples:
        assert s.backlog and not s.anchored
        assert s.stamp_s == 10.0
    assert stream.stats.latency_s == 0.0


def test_every_lost_index_counts_one_gap_at_a_time_and_in_sum():
    stream = SampleStream()
    samples = feed(stream, [0, 1, 3, 4, 8])
    assert stream.lost_index_gaps == 1 + 3
    assert [s.cycle for s in samples] == [0, 1, 3, 4, 8]
    assert samples[2].event == '1 samples lost: index 1 -> 3'
    assert samples[4].event == '3 samples lost: index 4 -> 8'


def test_overruns_count_what_each_rise_lost():
    stream = SampleStream()
    samples = feed(stream, [0, 1, 2, 3], overruns=[0, 2, 2, 5])
    assert stream.lost_overruns == 5
    full = 'samples lost: the sampler FIFO was full'
    assert samples[1].event.startswith(f'2 {full} (overruns 0 -> 2)')
    assert samples[3].event.startswith(f'3 {full} (overruns 2 -> 5)')
    # the samples the full FIFO refused have no index: the cycle counts them
    assert [s.cycle for s in samples] == [0, 3, 4, 8]


def test_halsampler_s_counter_wraps_on_without_a_restart():
    stream = SampleStream()
    # printed signed (%d): -2, -1 are 2**32 - 2, 2**32 - 1; then 1 (index 0 lost)
    samples = feed(stream, [-2, -1, 1, 2])
    assert [s.cycle for s in samples] == [2**32 - 2, 2**32 - 1, 2**32 + 1, 2**32 + 2]
    assert stream.restarts == 0 and stream.lost_index_gaps == 1
    # and a second time: the base grows by 2**32 per wrap
    samples = feed(stream, [-1, 0], t0=1.0)
    assert [s.cycle for s in samples] == [2 * 2**32 - 1, 2 * 2**32]
    assert stream.restarts == 0


def test_a_step_back_of_half_the_counter_is_a_restart_not_a_wrap():
    stream = SampleStream()
    feed(stream, [2**31 + 10])
    s = stream.feed(line(10), 0.5)
    assert stream.restarts == 1 and s.cycle == 10


def test_a_line_repeated_high_in_the_count_is_dropped_not_wrapped():
    stream = SampleStream()
    samples = feed(stream, [2**31 + 5, 2**31 + 6, 2**31 + 1, 2**31 + 7])
    assert samples[2] is None
    assert stream.out_of_order == 1 and stream.restarts == 0 and stream.lost_index_gaps == 0


def test_a_step_back_of_restart_backstep_is_a_restart_and_less_is_out_of_order():
    stream = SampleStream()
    feed(stream, [5000])
    assert stream.feed(line(5000 - RESTART_BACKSTEP + 1), 0.1) is None
    assert stream.out_of_order == 1 and stream.restarts == 0
    s = stream.feed(line(5000 - RESTART_BACKSTEP), 0.2)
    assert s is not None and stream.restarts == 1 and s.cycle == 5000 - RESTART_BACKSTEP


def test_every_restart_counts_resets_the_clock_and_counts_on_from_the_new_index():
    stream = SampleStream()
    samples = feed(stream, [0, 1, 2, 3000, 3001, 0, 1, 2, 0, 1])
    assert stream.restarts == 2
    assert stream.lost_index_gaps == 2997  # 2 -> 3000 only; a restart loses nothing
    assert [s.cycle for s in samples] == [0, 1, 2, 3000, 3001, 0, 1, 2, 0, 1]
    assert samples[5].event.startswith(
        'sample index went back from 3001 to 0: LinuxCNC restarted?; '
    )
    assert 'the sample index went back' in samples[5].event.split('; ')[1]
    assert stream.stats.backlog_drained is False


def test_a_new_sampler_s_index_zero_after_index_zero_is_a_restart():
    stream = SampleStream()
    samples = feed(stream, [0, 0, 1])
    assert samples[1] is not None
    assert stream.restarts == 1 and stream.out_of_order == 0
    assert [s.cycle for s in samples] == [0, 0, 1]
