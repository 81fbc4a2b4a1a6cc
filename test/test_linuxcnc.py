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
The LinuxCNC reader (prs3_ros.linuxcnc) on recorded halsampler output, and once for real.

The recordings in test/data/linuxcnc/ were made by linuxcnc/make_recordings.sh: each line is
``<arrival_s>``, a tab, and the halsampler -t line. Every figure is checked against a reference
computed here from the columns, not by the code under test.
"""

import gzip
import json
import math
import os
from pathlib import Path
import random
import subprocess
import sys

import numpy as np
from prs3_ros.kinematics import pm1, tilt_from_axis
from prs3_ros.linuxcnc import (
    AxisMapping,
    eoffset_counts,
    INCH_M,
    LineParser,
    linuxcnc_missing,
    LinuxCncLineError,
    parse_line,
    SampleFormat,
    SampleStream,
    SampleStreamSettings,
    TipSetpoint,
)
import pytest

REPO = Path(__file__).resolve().parents[1]
DATA = REPO / 'test' / 'data' / 'linuxcnc'
PROGRAMS = (
    'cone',
    'lines',
    'rtcp',
    'chamfer',
    'steps',
    'helix',
    'indexing',
    'corners',
    'pocket',
)
PERIOD = 1e-3


def load(name: str) -> tuple[list[float], list[str]]:
    """Return the arrival times and halsampler lines of a recording."""
    arrivals, lines = [], []
    with gzip.open(DATA / f'{name}.txt.gz', 'rt') as f:
        for row in f:
            stamp, _, line = row.rstrip('\n').partition('\t')
            arrivals.append(float(stamp))
            lines.append(line)
    return arrivals, lines


@pytest.fixture(scope='module', params=PROGRAMS)
def recording(request):
    """Return ``(name, arrivals, lines, columns)`` with the columns parsed here by split()."""
    arrivals, lines = load(request.param)
    columns = np.array([[float(v) for v in line.split()] for line in lines])
    return request.param, arrivals, lines, columns


def feed_all(lines, arrivals, settings=None):
    """Feed every line; return the stream and the list of samples (None for non-samples)."""
    stream = SampleStream(settings)
    return stream, [stream.feed(line, t) for line, t in zip(lines, arrivals)]


def envelope_drift(index, arrival, block=250):
    """Return the slope of a line through per-block minima of arrival - index * period."""
    offset = np.asarray(arrival) - np.asarray(index) * PERIOD
    n = len(offset) // block
    blocks = offset[: n * block].reshape(n, block)
    where = blocks.argmin(axis=1) + np.arange(n) * block
    return np.polyfit(np.asarray(index)[where] * PERIOD, offset[where], 1)[0]


# ---------------------------------------------------------------------- the recordings
def test_recordings_have_their_provenance_beside_them():
    for name in PROGRAMS:
        meta = json.loads((DATA / f'{name}.json').read_text())
        assert meta['program'] == f'linuxcnc/programs/{name}.ngc'
        assert (REPO / meta['program']).exists()
        assert meta['servo_period_s'] == PERIOD
        assert meta['axes']['AXIS_A']['MAX_ACCELERATION'] == 100.0
        assert meta['linuxcnc_version'].startswith('2.9')
        assert (DATA / f'{name}.txt.gz').stat().st_size < 1_000_000


def test_recordings_lost_nothing_and_the_stream_agrees(recording):
    name, arrivals, lines, columns = recording
    index = columns[:, 0]
    assert np.all(np.diff(index) == 1), 'the recording itself has index gaps'
    assert np.all(columns[:, 6] == 0), 'the recording itself has overruns'
    stream, samples = feed_all(lines, arrivals)
    st = stream.stats
    assert (st.samples, st.garbled, st.lost_index_gaps, st.lost_overruns) == (len(lines), 0, 0, 0)
    assert [s.cycle for s in samples] == index.astype(int).tolist()


def test_the_backlog_is_detected_where_the_arrivals_slow_down(recording):
    name, arrivals, lines, columns = recording
    meta = json.loads((DATA / f'{name}.json').read_text())
    stream, samples = feed_all(lines, arrivals)
    n = stream.backlog_lines
    # the reader attached reader_delay_s after the sampler existed: about that much backlog
    assert meta['reader_delay_s'] * 0.9 / PERIOD < n < (meta['reader_delay_s'] + 0.5) / PERIOD
    # reference: the backlog arrived at least 10 times faster than the servo rate ...
    assert n / (arrivals[n - 1] - arrivals[0]) > 10.0 / PERIOD
    # ... and a second after it, arrivals keep pace with the samples (within 5 %)
    k = n + 1000
    assert abs((arrivals[k + 1000] - arrivals[k]) - 1000 * PERIOD) < 0.05 * 1000 * PERIOD
    assert all(s.backlog for s in samples[:n]) and not any(s.backlog for s in samples[n:])
    assert not any(s.anchored for s in samples[:n])


def test_the_sample_clock_follows_the_servo_clock(recording):
    name, arrivals, lines, columns = recording
    stream, samples = feed_all(lines, arrivals)
    st = stream.stats
    assert st.anchored and st.reanchors == 0
    n = stream.backlog_lines
    reference = envelope_drift(columns[n:, 0], arrivals[n:])
    assert abs(st.drift_ppm - reference * 1e6) < 10.0
    assert abs(st.period_s - PERIOD) < 2e-8  # 20 ppm
    stamped = [(s.stamp_s, t) for s, t in zip(samples, arrivals) if s.anchored]
    late = [t - stamp for stamp, t in stamped]
    assert min(late) > -1e-3  # a stamp is never much after the arrival
    assert max(late) < 0.025  # halsampler polls every 10 ms: latency up to ~20 ms here
    # the mapping runs at the fitted rate (at most max_drift off the nominal one) plus a slew of
    # at most max_slew: every stamp steps by a period within their sum, never back. The first
    # fit (four 0.25 s blocks of halsampler's bursts) is rough: 431 ppm on the corners, which
    # the next block slews by 950 ppm; from 2 s after the anchor every step is within max_slew
    steps = np.diff([stamp for stamp, _ in stamped])
    cs = stream.clock.settings
    assert np.all(np.abs(steps - PERIOD) < PERIOD * (cs.max_drift + cs.max_slew))
    assert np.all(np.abs(steps[2000:] - PERIOD) < PERIOD * cs.max_slew)


def test_deleted_lines_are_counted_and_the_stamps_bridge_them():
    arrivals, lines = load('lines')
    cut = slice(6000, 6037)
    del arrivals[cut], lines[cut]
    stream, samples = feed_all(lines, arrivals)
    assert stream.lost_index_gaps == 37 and stream.lost_overruns == 0
    assert any('37 samples lost' in w for w in stream.pop_warnings())
    before, after = samples[5999], samples[6000]
    assert after.cycle - before.cycle == 38
    # the mapping's rate is the servo period's, within the slew allowance (max_slew)
    slew = stream.clock.settings.max_slew
    assert after.stamp_s - before.stamp_s == pytest.approx(38 * PERIOD, rel=slew + 1e-4)


def test_a_full_fifo_shows_in_the_overrun_column_and_keeps_the_clock():
    # what a full FIFO does: 500 samples are never written, the later ones are numbered on
    # without a gap, and sampler.0.overruns (the last column) rises by 500
    arrivals, lines = load('cone')
    original = [int(line.split()[0]) for line in lines]
    k, lost = 7000, 500
    kept = list(range(k)) + list(range(k + lost, len(lines)))
    edited = []
    for i in kept:
        fields = lines[i].split()
        if i >= k + lost:
            fields[0] = str(int(fields[0]) - lost)
            fields[6] = str(int(fields[6]) + lost)
        edited.append(' '.join(fields))
    stream, samples = feed_all(edited, [arrivals[i] for i in kept])
    assert (stream.lost_index_gaps, stream.lost_overruns) == (0, lost)
    assert [s.cycle for s in samples] == [original[i] for i in kept]
    assert stream.clock.reanchors == 0
    gap = samples[k].stamp_s - samples[k - 1].stamp_s
    assert gap == pytest.approx((lost + 1) * PERIOD, rel=stream.clock.settings.max_slew + 1e-4)


@pytest.mark.parametrize('jump_s', [0.3, -0.1])
def test_a_jump_of_the_arrivals_re_anchors_with_a_warning(jump_s):
    arrivals, lines = load('lines')
    k = 8000
    arrivals = arrivals[:k] + [t + jump_s for t in arrivals[k:]]
    stream, samples = feed_all(lines, arrivals)
    assert stream.clock.reanchors == 1
    warnings = stream.pop_warnings()
    assert len(warnings) == 1 and 're-anchored' in warnings[0]
    settle = k + 2000
    late = [t - s.stamp_s for s, t in zip(samples[settle:], arrivals[settle:])]
    assert -1e-3 < min(late) and max(late) < 0.025


def test_a_restart_of_linuxcnc_resets_the_clock_and_finds_the_new_backlog():
    a1, l1 = load('cone')
    a2, l2 = load('lines')
    shift = a1[-1] + 2.0 - a2[0]
    stream, samples = feed_all(l1 + l2, a1 + [t + shift for t in a2])
    assert stream.restarts == 1
    warnings = stream.pop_warnings()
    assert any('went back' in w for w in warnings) and any('clock reset' in w for w in warnings)
    assert stream.stats.anchored and stream.backlog_drained
    first = len(l1)
    second = samples[first:]
    assert sum(s.backlog for s in second) > 1000  # the second run's backlog, found again
    tail = [t + shift - s.stamp_s for s, t in zip(second[-3000:], a2[-3000:])]
    assert -1e-3 < min(tail) and max(tail) < 0.025


def test_garbled_and_partial_lines_are_counted_never_raised():
    arrivals, lines = load('rtcp')
    rng = random.Random(7)
    mixed, times, bad = [], [], 0
    for line, t in zip(lines[:4000], arrivals[:4000]):
        mixed.append(line)
        times.append(t)
        if rng.random() < 0.02:
            garbage = rng.choice(
                [
                    line[: rng.randrange(1, len(line) - 2)],  # a partial line
                    line.replace('.', ',', 1),
                    '\x00\xff' + line,
                    'nan ' + line,
                    line + ' 1.0',
                ]
            )
            mixed.append(garbage)
            times.append(t)
            bad += 1
    mixed.insert(100, 'overrun')
    times.insert(100, times[100])
    stream, samples = feed_all(mixed, times)
    st = stream.stats
    assert st.samples == 4000
    assert st.overrun_markers == 1
    # a partial line can still parse when cut at a field boundary with 7 fields: count both
    assert st.garbled + st.samples == len(mixed) - 1
    assert st.garbled >= bad - 5
    assert st.lost_index_gaps == 0


@pytest.mark.parametrize(
    'text, message',
    [
        ('12 0.0 0.0 0.0 0.0 0.0', 'line 3: 5 values, expected 6'),
        ('12 0.0 0.0 0.0 0.0 0.0 0 7', 'line 3: 7 values, expected 6'),
        ('12 0.0 0.0 x 0.0 0.0 0', 'line 3: non-numeric'),
        ('12 0.0 0.0 nan 0.0 0.0 0', 'line 3: non-finite'),
        ('1.5 0.0 0.0 0.0 0.0 0.0 0', 'line 3: index'),
        ('4294967296 0.0 0.0 0.0 0.0 0.0 0', 'line 3: index'),
        ('-2147483649 0.0 0.0 0.0 0.0 0.0 0', 'line 3: index'),
        ('1' * 400 + ' 0.0 0.0 0.0 0.0 0.0 0', 'line 3: index'),
        ('\u00b2 0.0 0.0 0.0 0.0 0.0 0', 'line 3: characters'),
        ('\u0661\u0662 0.0 0.0 0.0 0.0 0.0 0', 'line 3: characters'),
        ('12 1_000.5 0.0 0.0 0.0 0.0 0', 'line 3: characters'),
        ('12 0.0 0.0 0.0 0.0 0.0 0.5', 'line 3: overrun count'),
        ('   ', 'line 3: empty'),
        ('overrun', 'line 3: halsampler overrun marker'),
    ],
)
def test_parse_line_names_the_line_and_the_fault(text, message):
    with pytest.raises(LinuxCncLineError, match=message) as err:
        parse_line(text, line_number=3)
    assert err.value.line_number == 3 and err.value.text == text


def test_parse_line_reads_values_index_and_overruns():
    sample = parse_line('1234 1.500000 -2.000000 3.250000 10.000000 -5.500000 7 ')
    assert sample.index == 1234 and sample.overruns == 7
    assert sample.values == (1.5, -2.0, 3.25, 10.0, -5.5, 7.0)
    plain = parse_line(
        '1.0 2.0 3.0 4.0 5.0', SampleFormat(indexed=False, values=5, overruns_column=None)
    )
    assert plain.index is None and plain.overruns is None and plain.values[4] == 5.0


def test_lines_without_index_count_as_consecutive():
    fmt = SampleFormat(indexed=False, values=5, overruns_column=None)
    parser_lines = [f'{k * 0.001:.6f} 0 0 0 0' for k in range(300)]
    settings = SampleStreamSettings(line_format=fmt)
    stream, samples = feed_all(parser_lines, [k * PERIOD for k in range(300)], settings)
    assert [s.cycle for s in samples] == list(range(300))
    assert samples[0].index is None


def test_line_parser_counts_blank_lines_apart():
    parser = LineParser()
    assert parser.feed('') is None and parser.feed('1 2') is None
    assert (parser.blank, parser.garbled, parser.lines) == (1, 1, 2)
    assert parser.last_error == 'line 2: 1 values, expected 6'


# ---------------------------------------------------------------------- axes and units
def test_head_mapping_puts_cnc_zero_at_the_head_home():
    head = pm1()
    mapping = AxisMapping.for_head(head)
    goal = mapping.convert((0.0, 0.0, 0.0, 0.0, 0.0, 0.0))
    # reference: at the home the sliders sit at mid-stroke (the definition of home_z)
    d = head.inverse(goal.psi, goal.theta, goal.z)
    assert np.allclose(d, 0.5 * (head.stroke[0] + head.stroke[1]), atol=1e-12)
    lower = mapping.convert((0.0, 0.0, -10.0, 0.0, 0.0))
    assert np.allclose(head.inverse(lower.psi, lower.theta, lower.z), d - 0.010, atol=1e-12)


def test_a_and_b_are_psi_and_theta_of_the_node_tool_axis():
    mapping = AxisMapping.for_head(pm1())
    a_deg, b_deg = 12.0, -7.5
    goal = mapping.head((0.0, 0.0, 0.0, a_deg, b_deg))
    # reference: the tool axis the node's convention gives for those angles, back to tilts
    psi, theta = math.radians(a_deg), math.radians(b_deg)
    axis = (math.sin(theta) * math.cos(psi), -math.sin(psi), math.cos(theta) * math.cos(psi))
    assert tilt_from_axis(axis) == pytest.approx((goal.psi, goal.theta), abs=1e-12)


def test_head_xy_mapping_puts_cnc_zero_at_the_tip_of_the_home_pose():
    head = pm1()
    tool = np.array([0.0, 0.0, -0.12])
    mapping = AxisMapping.for_head_xy(head, tool_offset_m=tool)
    goal = mapping.convert((20.0, -10.0, 0.0, 0.0, 0.0))
    assert isinstance(goal, TipSetpoint)
    # reference: the tip of the head at home, platform pose (parasitic motion included) plus
    # the tool turned with the platform
    position, rotation = head.pose(0.0, 0.0, head.home_z)
    assert goal.z == pytest.approx((position + rotation @ tool)[2], abs=1e-12)
    assert (goal.x, goal.y) == pytest.approx((0.020, -0.010), abs=1e-15)


def test_inch_units_columns_and_signs():
    mapping = AxisMapping(
        mode='head_xy',
        columns={'x': 4, 'y': 3, 'z': 2, 'a': 1, 'b': 0},
        linear_unit_m=INCH_M,
        signs={'b': -1.0},
        z_origin_m=0.5,
        xy_origin_m=(0.1, 0.2),
    )
    goal = mapping.tip((10.0, 20.0, 1.0, 2.0, 3.0))
    assert goal == pytest.approx(
        (
            0.1 + 3.0 * 0.0254,
            0.2 + 2.0 * 0.0254,
            0.5 + 0.0254,
            math.radians(20.0),
            -0.17453292519943295,
        )
    )


def test_the_recordings_mean_what_their_programs_say():
    head = pm1()
    mapping = AxisMapping.for_head(head)
    stream, samples = feed_all(*reversed(load('cone')), SampleStreamSettings(mapping=mapping))
    cone = [
        math.degrees(math.acos(math.cos(s.setpoint.theta) * math.cos(s.setpoint.psi)))
        for s in samples
    ]
    # the cone's vertices are at 3 deg, its chords' midpoints at 3 cos(11.25 deg): the
    # parabolic blends cut the corners (by 0.05 deg, more than G64 P0.001 asks)
    assert 3.0 * math.cos(math.radians(11.25)) < max(cone) < 3.0 - 0.01
    assert samples[-1].setpoint == pytest.approx((0.0, 0.0, head.home_z), abs=1e-12)
    xy = AxisMapping.for_head_xy(head, tool_offset_m=(0.0, 0.0, -0.12))
    stream, samples = feed_all(*reversed(load('rtcp')), SampleStreamSettings(mapping=xy))
    swinging = [s.setpoint for s in samples if abs(s.values[3]) + abs(s.values[4]) > 1e-6]
    assert len(swinging) > 5000
    tips = {(round(t.x, 9), round(t.y, 9), round(t.z, 9)) for t in swinging}
    assert tips == {(0.02, -0.01, round(xy.z_origin_m, 9))}  # the tip held while A, B swing


def test_bad_mappings_are_refused():
    with pytest.raises(ValueError, match='mode'):
        AxisMapping(mode='xyz')
    with pytest.raises(ValueError, match="lacks \\['x', 'y'\\]"):
        AxisMapping(mode='head_xy', columns={'z': 0, 'a': 1, 'b': 2})
    with pytest.raises(ValueError, match='signs'):
        AxisMapping(signs={'a': 2.0})
    with pytest.raises(ValueError, match='linear_unit_m'):
        AxisMapping(linear_unit_m=0.0)
    with pytest.raises(ValueError, match='column 7'):
        AxisMapping(columns={'z': 7, 'a': 0, 'b': 1}).head((0.0, 0.0))


def test_eoffset_counts():
    assert eoffset_counts(1.234e-3, count_m=1e-7) == 12340
    assert eoffset_counts(-2.5e-7, count_m=1e-7) in (-2, -3)
    with pytest.raises(ValueError, match='s32'):
        eoffset_counts(1000.0, count_m=1e-7)


def test_linuxcnc_module_is_ros_free():
    code = 'import sys, prs3_ros.linuxcnc; print([m for m in sys.modules if "rclpy" in m])'
    out = subprocess.run([sys.executable, '-c', code], capture_output=True, text=True, check=True)
    assert out.stdout.strip() == '[]'


# ---------------------------------------------------------------------- LinuxCNC for real
LINUXCNC_MISSING = linuxcnc_missing()


@pytest.mark.skipif(LINUXCNC_MISSING is not None, reason=str(LINUXCNC_MISSING))
def test_linuxcnc_runs_a_program_and_every_sample_arrives(tmp_path):
    program = tmp_path / 'short.ngc'
    program.write_text('G21 G90 G94\nG1 A5 B-3 Z-2 F600\nG4 P0.2\nG1 A-4 F900\nM2\n')
    out, arrivals_path = tmp_path / 'out.txt', tmp_path / 'arrivals.txt'
    env = {**os.environ, 'PRS3_READER_DELAY_S': '0.5', 'PRS3_TIMEOUT_S': '60'}
    run = subprocess.run(
        [
            'bash',
            str(REPO / 'linuxcnc' / 'run_sim.sh'),
            str(program),
            str(out),
            str(arrivals_path),
        ],
        capture_output=True,
        text=True,
        env=env,
        timeout=180,
    )
    assert run.returncode == 0, run.stdout + run.stderr
    assert 'run_program: done' in run.stdout
    rows = [r.split('\t', 1) for r in arrivals_path.read_text().splitlines()]
    arrivals = [float(a) for a, _ in rows]
    lines = [b for _, b in rows]
    assert lines == out.read_text().splitlines()
    index = [int(line.split()[0]) for line in lines]
    assert index == list(range(index[0], index[0] + len(index)))  # no lost sample
    assert all(line.split()[6] == '0' for line in lines)
    last = [float(v) for v in lines[-1].split()[1:6]]
    assert last == pytest.approx([0.0, 0.0, -2.0, -4.0, -3.0], abs=1e-6)  # the program's end
    stream, samples = feed_all(lines, arrivals)
    assert stream.backlog_lines > 300  # half a second of FIFO, delivered in a burst
    assert stream.stats.anchored and stream.stats.lost_overruns == 0


def run_sim(program, out, **env):
    """Run ``program`` through ``linuxcnc/run_sim.sh`` into ``out`` (30 s allowed), ``env`` set."""
    return subprocess.run(
        ['bash', str(REPO / 'linuxcnc' / 'run_sim.sh'), str(program), str(out)],
        capture_output=True,
        text=True,
        env={**os.environ, 'PRS3_TIMEOUT_S': '30', **env},
        timeout=180,
    )


@pytest.mark.skipif(LINUXCNC_MISSING is not None, reason=str(LINUXCNC_MISSING))
def test_a_program_stop_is_resumed_after_the_pause_and_the_program_runs_to_its_end(tmp_path):
    # M0 and M1 wait for an operator's cycle start; headless there is none: without the resume
    # the run hung until its timeout and failed
    program = tmp_path / 'stops.ngc'
    program.write_text('G21 G90 G94\nG1 A2 F600\nM0\nG1 B2\nM1\nM0\nG1 A0 B0\nM2\n')
    out = tmp_path / 'out.txt'
    run = run_sim(program, out, PRS3_PAUSE_S='0.4')
    assert run.returncode == 0, run.stdout + run.stderr
    said = [line for line in run.stdout.splitlines() if line.startswith('run_program: ')]
    assert [line for line in said if line.split()[1] in ('paused', 'resumed')] == [
        'run_program: paused at line 3 (a program stop; no operator here)',
        'run_program: resumed after 0.4 s',
        'run_program: paused at line 5 (a program stop; no operator here)',
        'run_program: resumed after 0.4 s',
        # right after the M1: LinuxCNC still reports line 5 executing (no motion between)
        'run_program: paused at line 5 (a program stop; no operator here)',
        'run_program: resumed after 0.4 s',
    ]
    assert '(3 program stops resumed)' in said[-1] and said[-1].startswith('run_program: done')
    ab = np.array([[float(v) for v in line.split()[4:6]] for line in out.read_text().splitlines()])
    assert ab[-1] == pytest.approx([0.0, 0.0], abs=1e-6)  # the moves after both stops ran
    # each stop held the head where the move before it ended, for at least the pause (1 ms
    # samples; the last of each hold is where the next move starts)
    for where, stops in (([2.0, 0.0], 1), ([2.0, 2.0], 2)):
        held = np.all(np.abs(ab - where) < 1e-9, axis=1)
        assert held.sum() >= 400 * stops, (where, int(held.sum()))


@pytest.mark.skipif(LINUXCNC_MISSING is not None, reason=str(LINUXCNC_MISSING))
def test_a_program_calls_a_subroutine_file_beside_it(tmp_path):
    # o<name> call finds name.ngc on the INI's SUBROUTINE_PATH: the run copies the program's
    # sibling files there (the program alone was copied, and LinuxCNC failed with "EOF ...
    # seeking o-word")
    (tmp_path / 'nudge.ngc').write_text(
        'o<nudge> sub\n  G91 G1 A#1 F900\n  G1 B#1\n  G90\no<nudge> endsub\nM2\n'
    )
    program = tmp_path / 'main.ngc'
    program.write_text('G21 G90 G94\no<nudge> call [1.5]\no<nudge> call [-0.5]\nM2\n')
    out = tmp_path / 'out.txt'
    run = run_sim(program, out)
    assert run.returncode == 0, run.stdout + run.stderr
    last = [float(v) for v in out.read_text().splitlines()[-1].split()[4:6]]
    assert last == pytest.approx([1.0, 1.0], abs=1e-6)  # both calls ran


# ---------------------------------------------------------------- adversarial streams
def line(index, overruns=0):
    """Return a halsampler line of sample ``index``, every axis at 0."""
    return f'{index} 0.000000 0.000000 0.000000 0.000000 0.000000 {overruns} '


def test_a_backlog_read_in_full_buffers_by_a_slow_reader_is_never_anchored():
    """
    Reads of a full buffer 60 ms apart (the reader's own work) carry a backlog, not a stream.

    Judged by arrival times alone, two such reads had looked paced: 18000 of 20000 backlog
    samples were anchored, published as current setpoints with 805 re-anchorings.
    """
    stream = SampleStream()
    out = [
        stream.feed(line(i), 100.0 + (i // 1000) * 0.060, more_waiting=True) for i in range(20000)
    ]
    assert not stream.backlog_drained and not any(s.anchored for s in out)
    assert all(s.backlog for s in out) and stream.clock.reanchors == 0
    # then the reads come back short: the stream is paced, drained after the window
    t0 = 100.0 + 20 * 0.060
    paced = [stream.feed(line(i), t0 + (i - 20000) * 1e-3) for i in range(20000, 21000)]
    assert stream.backlog_drained and paced[-1].anchored
    assert sum(s.backlog for s in paced) < 150


def test_a_repeated_line_is_dropped_not_a_restart_and_a_restart_from_zero_still_is():
    stream = SampleStream()
    for i in range(2000):
        stream.feed(line(i), 100 + i * 1e-3)
    assert stream.feed(line(1999), 101.9995) is None  # a repeat
    assert stream.feed(line(1500), 101.9996) is None  # a little back
    assert stream.restarts == 0 and stream.stats.anchored and stream.stats.out_of_order == 2
    assert stream.feed(line(2000), 102.0).anchored  # goes on
    # a short run that restarts: back to 0 is a restart however near
    short = SampleStream()
    for i in range(300):
        short.feed(line(i), i * 1e-3)
    assert short.feed(line(0), 1.0) is not None and short.restarts == 1


def test_the_index_past_2_31_and_its_wrap_at_2_32_go_on_as_the_counter_does():
    stream = SampleStream()
    start = 2**31 - 500
    cycles = []
    for k in range(2000):
        counter = (start + k) % 2**32
        printed = counter - 2**32 if counter >= 2**31 else counter  # halsampler's %d
        cycles.append(stream.feed(line(printed), k * 1e-3).cycle)
    assert cycles == list(range(start, start + 2000)) and stream.restarts == 0
    wrap = SampleStream()
    start = 2**32 - 500
    cycles = [wrap.feed(line((start + k) % 2**32 - 2**32 * ((start + k) % 2**32 >= 2**31)),
                        k * 1e-3).cycle for k in range(2000)]
    assert cycles == list(range(start, start + 2000)) and wrap.restarts == 0
    assert wrap.stats.lost_index_gaps == 0


def test_the_last_warning_outlives_the_queue_the_bridge_empties():
    stream = SampleStream()
    for i in list(range(100)) + list(range(110, 200)):
        stream.feed(line(i), i * 1e-3)
        stream.pop_warnings()  # as the bridge does after every sample
    assert stream.stats.lost_index_gaps == 10
    assert '10 samples lost' in stream.stats.last_warning


def test_the_backlog_message_counts_this_runs_backlog():
    stream = SampleStream()
    drained = []
    for t0 in (0.0, 10.0):
        for i in range(3000):
            sample = stream.feed(line(i), t0 + (0.5 if i < 500 else i * 1e-3))
            if sample.event and 'backlog drained' in sample.event:
                drained.append(int(sample.event.split('after ')[1].split()[0]))
    assert len(drained) == 2 and drained[0] == drained[1] and 500 <= drained[0] < 650


def test_a_mapping_that_cannot_work_is_refused_when_made():
    with pytest.raises(ValueError, match='unknown axes'):
        AxisMapping(signs={'A': -1.0})  # upper case: had been ignored, A kept +1
    with pytest.raises(ValueError, match='axis b in column 4'):
        SampleStreamSettings(line_format=SampleFormat(values=4, overruns_column=None))
    with pytest.raises(ValueError, match='axis b in column 4'):
        SampleStreamSettings(line_format=SampleFormat(values=5, overruns_column=4))
