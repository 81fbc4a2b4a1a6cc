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
    LineParser,
    LinuxCncLineError,
    MM_M,
    parse_line,
    RESTART_BACKSTEP,
    SampleFormat,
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


def test_for_head_gives_the_head_mapping_only():
    with pytest.raises(TypeError):
        AxisMapping.for_head(pm1(), mode='head_xy')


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
        assert s.backlog is True and s.anchored is False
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
    samples = feed(stream, [-1, 0, 1], t0=2.0)
    assert [s.cycle for s in samples] == [3 * 2**32 - 1, 3 * 2**32, 3 * 2**32 + 1]
    assert stream.restarts == 0 and stream.out_of_order == 0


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
    assert samples[5].event.split('; ')[1] == (
        'clock reset (the sample index went back): stamps are arrival times until it settles'
    )
    assert stream.stats.backlog_drained is False


def test_a_new_sampler_s_index_zero_after_index_zero_is_a_restart():
    stream = SampleStream()
    samples = feed(stream, [0, 0, 1])
    assert samples[1] is not None
    assert stream.restarts == 1 and stream.out_of_order == 0
    assert [s.cycle for s in samples] == [0, 0, 1]


def test_a_plain_sample_has_its_index_and_no_event():
    stream = SampleStream()
    s = feed(stream, [7])[0]
    assert s.index == 7 and s.cycle == 7
    assert s.event is None
    assert s.anchored is False and s.backlog is True  # nothing has drained the backlog yet


def test_once_anchored_the_latency_is_a_measured_time():
    stream = SampleStream()
    for k in range(3000):  # paced 1 ms apart, 0.4 ms late: drained, then anchored on the floor
        s = stream.feed(line(k), k * 1e-3 + 4e-4)
    assert s.anchored is True
    s = stream.feed(line(3000), 3.0 + 4e-4 + 5e-4)  # 0.5 ms later than the floor
    assert stream.stats.latency_s == pytest.approx(5e-4, abs=1e-9)


# ---------------------------------------------------------------------- parsing's edges
def test_a_line_parser_starts_with_no_error_and_counts_every_blank_and_marker():
    parser = LineParser()
    assert parser.last_error is None
    for text in ('', '   ', 'overrun', 'overrun', 'overrun'):
        assert parser.feed(text) is None
    assert parser.blank == 2 and parser.overrun_markers == 3


def test_one_token_is_a_short_line_not_the_overrun_marker():
    with pytest.raises(LinuxCncLineError, match='^0 values, expected 6$'):
        parse_line('12')
    with pytest.raises(LinuxCncLineError, match='^1 values, expected 6$'):
        parse_line('overrun 5')


def test_a_line_without_an_index_counts_every_field_as_a_value():
    fmt = SampleFormat(indexed=False)
    with pytest.raises(LinuxCncLineError, match='^5 values, expected 6$'):
        parse_line('1 2 3 4 5', fmt)
    assert parse_line('1 2 3 4 5 0', fmt).index is None


def test_an_index_halsampler_would_not_print_is_refused_even_where_its_value_fits():
    # %d never pads: eleven digits are no index, even where they read as 1
    with pytest.raises(LinuxCncLineError, match='is not a 32-bit integer'):
        parse_line('00000000001 0 0 0 0 0 0')
    assert parse_line('0000000001 0 0 0 0 0 0').index == 1  # ten digits: the rule's edge


# ---------------------------------------------------------------------- settings that cannot work
def test_a_sample_format_needs_a_value_and_its_overruns_among_them():
    assert SampleFormat(values=1, overruns_column=None).tokens == 2
    assert SampleFormat(values=6, overruns_column=0).overruns_column == 0
    with pytest.raises(ValueError) as err:
        SampleFormat(values=0, overruns_column=None)
    assert str(err.value) == 'SampleFormat.values must be >= 1, got 0'
    for column in (6, -1):
        with pytest.raises(ValueError) as err:
            SampleFormat(values=6, overruns_column=column)
        assert str(err.value) == (
            f'SampleFormat.overruns_column {column} is not one of the 6 value columns'
        )


def test_a_mapping_refuses_columns_signs_and_origins_it_cannot_use():
    for columns in ({'z': 2, 'a': -1, 'b': 4}, {'z': 2, 'a': 1.5, 'b': 4}):
        with pytest.raises(ValueError) as err:
            AxisMapping(columns=columns)
        assert str(err.value) == f'AxisMapping.columns must be non-negative integers: {columns}'
    for key in ('q', 'X'):
        with pytest.raises(ValueError, match=r'^AxisMapping.signs: unknown axes'):
            AxisMapping(signs={key: 1.0})
    for origin in ((1.0, 2.0, 3.0), (math.nan, 0.0)):
        with pytest.raises(ValueError) as err:
            AxisMapping(mode='head_xy', xy_origin_m=origin)
        assert str(err.value) == 'AxisMapping: z_origin_m and xy_origin_m must be finite'


def test_a_mapping_keeps_its_fields_normalised():
    mapping = AxisMapping(
        mode='head_xy',
        columns={'b': 4, 'a': 3, 'z': 2, 'y': 1, 'x': 0},
        signs={'y': -1.0},
        xy_origin_m=[1, 2],
        z_origin_m=3,
    )
    assert mapping.columns == (('a', 3), ('b', 4), ('x', 0), ('y', 1), ('z', 2))
    assert mapping.signs == (('a', 1.0), ('b', 1.0), ('x', 1.0), ('y', -1.0), ('z', 1.0))
    assert mapping.xy_origin_m == (1.0, 2.0) and type(mapping.xy_origin_m[0]) is float
    assert mapping.z_origin_m == 3.0 and type(mapping.z_origin_m) is float


def test_a_mapping_names_a_column_the_sample_does_not_have():
    mapping = AxisMapping(columns={'z': 2, 'a': 3, 'b': 5})
    with pytest.raises(ValueError) as err:
        mapping.head((0.0, 0.0, 0.0, 0.0, 0.0))
    assert str(err.value) == 'AxisMapping: axis b is column 5, the sample has 5'


@pytest.mark.parametrize('period', [0.0, -1e-3, math.inf, math.nan])
def test_stream_settings_need_a_positive_finite_period(period):
    with pytest.raises(ValueError) as err:
        SampleStreamSettings(period_s=period)
    assert str(err.value) == f'SampleStreamSettings.period_s must be positive: {period!r}'


@pytest.mark.parametrize('window, ratio', [(0.0, 0.5), (-0.1, 0.5), (0.1, 0.0), (0.1, 1.5)])
def test_stream_settings_need_a_backlog_test_that_can_work(window, ratio):
    with pytest.raises(ValueError) as err:
        SampleStreamSettings(backlog_window_s=window, backlog_ratio=ratio)
    assert str(err.value) == (
        'SampleStreamSettings: backlog_window_s must be > 0 and backlog_ratio in (0, 1]'
    )
    assert SampleStreamSettings(backlog_window_s=0.1, backlog_ratio=1.0).backlog_ratio == 1.0


def test_stream_settings_check_only_the_axes_the_mode_uses():
    # head mode reads no X: its column may hold the overrun count
    head = AxisMapping(columns={'x': 5, 'y': 1, 'z': 2, 'a': 3, 'b': 4})
    assert SampleStreamSettings(mapping=head).mapping is head
    xy = AxisMapping(mode='head_xy', columns={'x': 5, 'y': 1, 'z': 2, 'a': 3, 'b': 4})
    with pytest.raises(ValueError) as err:
        SampleStreamSettings(mapping=xy)
    assert str(err.value) == (
        'SampleStreamSettings: axis x in column 5, which the line format (6 values, overruns '
        'in 5) has no setpoint in'
    )
