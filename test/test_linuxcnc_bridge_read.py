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
The bridge's read loop (``LinuxCncBridge._read``) on a pipe, and its reading of the INI.

The loop runs on a stand-in for the bridge (no ROS graph): what it publishes is collected, its
clock is the test's. ROS-free apart from the goal message type.
"""

import math
import os
from pathlib import Path
import shutil
import threading
import types

from geometry_msgs.msg import PoseStamped
import numpy as np
from prs3_ros import conversions as conv
from prs3_ros import linuxcnc_bridge as lb
from prs3_ros.kinematics import rotation
from prs3_ros.linuxcnc import AxisMapping, SampleStream, SampleStreamSettings
from prs3_ros.parameters import ConfigError
import pytest


def line(index):
    return f'{index} 0.000000 0.000000 0.000000 1.000000 2.000000 0 '


class Log:
    """A logger that keeps what it is told."""

    def __init__(self):
        self.infos, self.warnings = [], []

    def info(self, message):
        self.infos.append(message)

    def warning(self, message):
        self.warnings.append(message)


def stand_in(clock):
    """Return what ``_read`` uses of a bridge (head mode, no compensation)."""
    bridge = types.SimpleNamespace()
    bridge.stop_event = threading.Event()
    bridge.stream = SampleStream()
    names = ['stamp_ns', 'published', 'latency_s', 'psi', 'theta', 'z', 'X', 'Y']
    bridge._samples = lb._Columns(names, {'stamp_ns': 'q', 'published': 'b'})
    bridge.head_xy = False
    bridge.sent = []
    bridge.goal_pub = types.SimpleNamespace(publish=lambda msg: bridge.sent.append(msg))
    bridge._goal_image = conv.pose_image('prs3_base')
    bridge.args = types.SimpleNamespace(max_latency_s=0.25, compensate=False)
    bridge.linear_m = 1e-3
    log = Log()
    bridge.get_logger = lambda: log
    bridge.log = log
    bridge._now_s = clock
    for name in (
        'published',
        'backlog_dropped',
        'unanchored_dropped',
        'late_dropped',
        'backstep_dropped',
    ):
        setattr(bridge, name, 0)
    bridge._latency_max = bridge._cost_s = 0.0
    bridge.first_sample_at = None
    return bridge


def read_through_a_pipe(bridge, data: bytes) -> None:
    """Write ``data`` into a pipe from a thread (blocking while it is full); read it all."""
    r, w = os.pipe()

    def write():
        with os.fdopen(w, 'wb') as out:
            out.write(data)

    writer = threading.Thread(target=write)
    writer.start()
    with os.fdopen(r, 'rb') as source:
        lb.LinuxCncBridge._read(bridge, source)
    writer.join()


def read_paced(chunks, steps, *, text=line, prepare=None):
    """
    Run the read loop on ``chunks`` of line numbers, each written when the last was read.

    The clock, read once a read, advances ``steps(k)`` seconds at the k-th read (from 1);
    ``text(i)`` is line i (without its newline); ``prepare(bridge)`` sets the stand-in up.
    """
    now = [1_700_000_000.0]
    reads = [0]
    read = threading.Semaphore(0)

    def clock():
        reads[0] += 1
        now[0] += steps(reads[0])
        read.release()
        return now[0]

    bridge = stand_in(clock)
    if prepare is not None:
        prepare(bridge)
    r, w = os.pipe()

    def write():
        with os.fdopen(w, 'wb', buffering=0) as out:
            for chunk in chunks:
                out.write(''.join(text(i) + '\n' for i in chunk).encode())
                read.acquire()

    writer = threading.Thread(target=write)
    writer.start()
    with os.fdopen(r, 'rb') as source:
        lb.LinuxCncBridge._read(bridge, source)
    writer.join()
    return bridge


def test_a_backlog_read_slowly_in_full_buffers_is_not_published():
    """
    A reader whose work spaces its reads 60 ms apart, through a 30 000-sample backlog.

    Each full read had about 1100 lines at one arrival time; two reads 60 ms apart looked paced,
    and backlog samples up to 30 s old went out as current goals, freshly stamped.
    """
    now = [100.0]

    def clock():
        now[0] += 0.060  # per read: the loop reads the clock once a read
        return now[0]

    bridge = stand_in(clock)
    read_through_a_pipe(bridge, ''.join(line(i) + '\n' for i in range(30000)).encode())
    assert bridge.stream.stats.samples == 30000
    assert bridge.published == 0 and not bridge.sent
    assert bridge.backlog_dropped == 30000 and bridge.stream.clock.reanchors == 0


def test_the_last_line_without_its_newline_is_read():
    now = [0.0]

    def clock():
        now[0] += 0.001
        return now[0]

    bridge = stand_in(clock)
    read_through_a_pipe(bridge, ''.join(line(i) + '\n' for i in range(5)).encode() + b'5 0 0 0')
    stats = bridge.stream.stats
    assert stats.lines == 6 and stats.samples == 5 and stats.garbled == 1  # short: counted
    bridge = stand_in(clock)
    read_through_a_pipe(bridge, ''.join(line(i) + '\n' for i in range(6)).encode()[:-1])
    assert bridge.stream.stats.samples == 6  # a whole line, its newline missing


@pytest.mark.parametrize('head_xy', [False, True])
def test_each_sample_goes_out_as_the_stamped_goal_message_of_its_setpoint(head_xy):
    """
    The bytes published are the PoseStamped of the setpoint: its stamp, frame, height and tilt.

    The bridge writes its goals into one serialized image instead of filling a message; what
    rclpy decodes from them is judged, so an image that wrote a value into the wrong place, or
    a stamp split wrongly into seconds and nanoseconds, fails here.
    """
    from rclpy.serialization import deserialize_message

    def values(i):  # X Y Z A B of sample i, as the line prints them (%f)
        return tuple(float(f'{c * i:f}') for c in (0.3, -0.4, -0.5, 0.1, -0.2))

    def prepare(bridge):
        if head_xy:  # X, Y, Z the tip (its own origin), A, B the tool axis
            mapping = AxisMapping(mode='head_xy', z_origin_m=0.25, xy_origin_m=(0.01, -0.02))
            bridge.stream = SampleStream(SampleStreamSettings(mapping=mapping))
            bridge.head_xy = True

    # one line a millisecond, as the servo thread makes them, each read at once
    bridge = read_paced(
        [[i] for i in range(400)],
        lambda k: 0.001,
        text=lambda i: f'{i} ' + ' '.join(f'{v:f}' for v in values(i)) + ' 0 ',
        prepare=prepare,
    )
    assert bridge.published == len(bridge.sent) > 100
    columns = bridge._samples.copy()
    stamps = [s for s, p in zip(columns['stamp_ns'], columns['published']) if p]
    mapping = bridge.stream.settings.mapping
    first = 400 - len(bridge.sent)  # the samples before are the backlog's, not published
    for k, data in enumerate(bridge.sent):
        msg = deserialize_message(data, PoseStamped)
        i = first + k
        want = mapping.convert((*values(i), 0.0))
        assert msg.header.frame_id == 'prs3_base'
        assert msg.header.stamp.sec * 1_000_000_000 + msg.header.stamp.nanosec == stamps[k]
        assert 0 <= msg.header.stamp.nanosec < 1_000_000_000
        p, q = msg.pose.position, msg.pose.orientation
        if head_xy:  # the tip as it is
            assert (p.x, p.y, p.z) == (want.x, want.y, want.z), (i, p, want)
        else:  # the height; x, y are the head's outputs, which the node ignores
            assert (p.x, p.y) == (0.0, 0.0) and p.z == want.z, (i, p, want)
        psi, theta = conv.tilt_from_quaternion(q.x, q.y, q.z, q.w)
        assert math.isclose(psi, want.psi, abs_tol=1e-12), (i, psi, want.psi)
        assert math.isclose(theta, want.theta, abs_tol=1e-12), (i, theta, want.theta)
        assert math.isclose(q.x * q.x + q.y * q.y + q.z * q.z + q.w * q.w, 1.0, abs_tol=1e-15)


def test_samples_read_later_than_the_latency_bound_are_dropped_and_the_rest_go_out_in_order():
    """
    After the reader stood still for 0.4 s, what it finds at once is its own age apart.

    Each sample older than ``--max-latency-s`` (0.25 s) when read is counted late and not
    published (the node would take it at its arrival, the stream long gone by then); the
    younger ones of the same read go out, and every published stamp is later than the last.
    """
    chunks = [[i] for i in range(300)]  # one line a millisecond, each read at once
    chunks.append(list(range(300, 700)))  # the reader stands still while 400 more are written
    chunks += [[i] for i in range(700, 900)]
    bridge = read_paced(chunks, lambda k: 0.4 if k == 301 else 0.001)
    columns = bridge._samples.copy()
    late = [lat > 0.25 for lat in columns['latency_s']]
    assert bridge.late_dropped == sum(late) > 100  # 0.4 s back to 0.25 s: 150 of them
    assert all(not p for p, is_late in zip(columns['published'], late) if is_late)
    assert bridge.published == len(bridge.sent) == sum(columns['published'])
    published = [s for s, p in zip(columns['stamp_ns'], columns['published']) if p]
    assert all(b > a for a, b in zip(published, published[1:]))
    assert published[-1] == columns['stamp_ns'][-1]  # on time again by the end
    # the stall's younger samples went out too, not only those read on time after it
    young = [
        p for p, lat in zip(columns['published'], columns['latency_s']) if 0.005 < lat <= 0.25
    ]
    assert len(young) > 200 and all(young)


def test_stamps_a_re_anchoring_steps_back_are_held_until_they_pass_the_last_published():
    """
    100 samples lost, the one after them 3 ms late: the clock re-anchors on it, then steps down.

    The samples after it arrive on the servo thread's pace again, so at the end of the next
    block the anchor steps down to the earliest arrival, 3 ms: stamps step back behind ones
    already published. The node would take such goals at their arrival time; the bridge holds
    them back, counted, until the stamps pass the last published one.
    """
    chunks = [[i] for i in [*range(600), *range(700, 1600)]]  # 600..699 lost

    def steps(k):  # the line after the gap 3 ms late, the two after it in the same instant
        return 0.004 if k == 601 else (0.0 if k in (602, 603) else 0.001)

    bridge = read_paced(chunks, steps)
    assert bridge.stream.clock.reanchors >= 1 and bridge.stream.stats.lost_index_gaps == 100
    columns = bridge._samples.copy()
    stamps, sent = list(columns['stamp_ns']), list(columns['published'])
    assert any(b <= a for a, b in zip(stamps, stamps[1:]))  # the clock did step back
    assert bridge.backstep_dropped > 0
    published = [t for t, p in zip(stamps, sent) if p]
    assert all(b > a for a, b in zip(published, published[1:]))
    assert bridge.published == len(published) == len(bridge.sent)
    # held back only while behind: each one not published is at or before the last that was
    last = -1
    for t, p, lat in zip(stamps, sent, columns['latency_s']):
        if p:
            last = t
        elif lat <= 0.25 and last >= 0:
            assert t <= last


def test_a_stamp_equal_to_the_last_published_is_held_as_one_behind_it():
    """
    A re-anchoring that lands a sample exactly on the last published stamp holds it back.

    The node takes a goal not later than the one before at its arrival time, so a tie is as
    much a step back as an earlier stamp: the stream's clock is made to give line 500 the stamp
    line 499 went out with.
    """
    stamps_s = {}

    def prepare(bridge):
        feed = bridge.stream.feed

        def tied(text, arrival_s, **kw):
            sample = feed(text, arrival_s, **kw)
            if sample is not None and sample.anchored:
                if sample.index == 500:
                    sample = sample._replace(stamp_s=stamps_s[499])
                stamps_s[sample.index] = sample.stamp_s
            return sample

        bridge.stream.feed = tied

    bridge = read_paced([[i] for i in range(800)], lambda k: 0.001, prepare=prepare)
    columns = bridge._samples.copy()
    stamps, sent = list(columns['stamp_ns']), list(columns['published'])
    assert 499 in stamps_s and 500 in stamps_s  # both anchored: the tie was made
    tie = stamps.index(round(stamps_s[499] * 1e9))
    assert stamps[tie + 1] == stamps[tie] and sent[tie] and not sent[tie + 1]
    assert bridge.backstep_dropped == 1
    published = [t for t, p in zip(stamps, sent) if p]
    assert all(b > a for a, b in zip(published, published[1:]))
    assert bridge.published == len(published) == len(stamps) - 1


def test_the_nodes_poses_are_kept_from_bytes_as_from_messages():
    """The raw subscription's bytes and a message give the same row; garbage is ignored."""
    from rclpy.serialization import serialize_message

    msg = conv.pose_msg(
        (0.001, -0.002, 0.3),
        conv.quaternion_from_angles(0.05, -0.03, 0.001),
        frame_id='prs3_base',
    )
    conv.set_stamp(msg.header.stamp, 1_700_000_000_123_456_789)
    rows = []
    for given in (msg, serialize_message(msg), b'\x00\x01\x00\x00garbage'):
        bridge = types.SimpleNamespace(node_seen_at=None, _pose_max_ns=0)
        bridge._pose_lock = threading.Lock()
        bridge._poses = lb._Columns(
            ('stamp_ns', 'x', 'y', 'z', 'ax', 'ay', 'az'), {'stamp_ns': 'q'}
        )
        bridge._fields = lb.LinuxCncBridge._fields
        lb.LinuxCncBridge._on_pose(bridge, given)
        rows.append(bridge._poses.copy())
    assert rows[0] == rows[1] and rows[0]['stamp_ns'][0] == 1_700_000_000_123_456_789
    assert [rows[1][k][0] for k in ('x', 'y', 'z')] == [0.001, -0.002, 0.3]
    # the tool axis: the third column of T = Ry(theta) Rx(psi) Rz(phi)
    want = rotation(0.05, -0.03, 0.001)[:, 2]
    axis = [rows[1][k][0] for k in ('ax', 'ay', 'az')]
    assert np.allclose(axis, want, rtol=0.0, atol=1e-15), (axis, want)
    assert len(rows[2]['stamp_ns']) == 0


def test_the_parasitic_offset_is_fed_negated_from_bytes_as_from_messages():
    """``parasitic_offset``'s x, y go to LinuxCNC's external offsets, negated; garbage does not."""
    from rclpy.serialization import serialize_message

    msg = conv.pose_msg((2.5e-5, -4e-6, 0.0), (0.0, 0.0, 0.0, 1.0), frame_id='prs3_base')
    conv.set_stamp(msg.header.stamp, 1_700_000_000_000_000_000)
    for given, fed in (
        (msg, [(-2.5e-5, 4e-6)]),
        (serialize_message(msg), [(-2.5e-5, 4e-6)]),
        (b'\x00\x01\x00\x00garbage', []),
    ):
        sent = []
        bridge = types.SimpleNamespace(_offset_last=None, offsets_fed=0)
        bridge.args = types.SimpleNamespace(lead_s=0.0)
        bridge.cnc = types.SimpleNamespace(
            feed_offset=lambda x, y: sent.append((x, y)) or True, feeder=None
        )
        bridge._fields = lb.LinuxCncBridge._fields
        lb.LinuxCncBridge._on_offset(bridge, given)
        assert sent == fed and bridge.offsets_fed == len(fed)


@pytest.mark.parametrize(
    'text, words',
    [
        ('[EMCMOT]\nSERVO_PERIOD = 1ms\n', "SERVO_PERIOD '1ms' is not a positive number"),
        ('[EMCMOT]\nSERVO_PERIOD = 0\n', "SERVO_PERIOD '0' is not a positive number"),
        ('[EMCMOT]\nSERVO_PERIOD = nan\n', "SERVO_PERIOD 'nan' is not a positive number"),
        ('SERVO_PERIOD = 1000000\n', 'not a LinuxCNC INI'),
    ],
)
def test_an_ini_the_bridge_cannot_use_is_a_config_error(tmp_path, text, words):
    path = tmp_path / 'machine.ini'
    path.write_text(text)
    with pytest.raises(ConfigError, match=words) as err:
        lb.ini_units(lb.read_ini(path))
    assert err.value.parameter == '--ini'


def test_a_usable_ini_gives_its_period_and_units(tmp_path):
    path = tmp_path / 'machine.ini'
    path.write_text('[EMCMOT]\nSERVO_PERIOD = 500000\n[TRAJ]\nLINEAR_UNITS = inch\n')
    period, linear, angular = lb.ini_units(lb.read_ini(path))
    assert (period, linear) == (5e-4, 0.0254) and angular == pytest.approx(0.017453292519943295)


@pytest.mark.parametrize('unit', [lb.MM_M, 0.0254])
def test_the_offset_feeder_is_told_the_machines_linear_unit(monkeypatch, tmp_path, unit):
    """An inch machine's external offsets are inches: with mm assumed they were 25.4 times."""
    started = []

    class Child:
        stdout = stderr = stdin = None

        def __init__(self, command, **kwargs):
            started.append(command)

    run = lb.CncRun(None, None, compensate=True, linear_unit_m=unit)
    run.rundir = tmp_path
    monkeypatch.setattr(run, '_user', lambda: None)
    monkeypatch.setattr(run, '_env', lambda: [])
    monkeypatch.setattr(run, '_reader_command', lambda prefix: ['true'])
    monkeypatch.setattr(run, '_start_thread', lambda target: None)
    monkeypatch.setattr(lb.subprocess, 'Popen', Child)
    run.start(threading.Event())
    feeder = [c for c in started if str(tmp_path / lb.FEEDER) in c]
    assert len(feeder) == 1 and f'--linear-unit-m={unit!r}' in feeder[0]


def test_the_programs_state_follows_the_runners_lines_through_a_program_stop():
    """A program stop (M0) the runner resumes reads as paused, then running again."""
    run = lb.CncRun(None, None, compensate=False)
    lines = [
        'run_program: homed',
        'task: main loop took 0.02 seconds',
        'run_program: running /tmp/x/program.ngc',
        'run_program: paused at line 3 (a program stop; no operator here)',
        'run_program: resumed after 0.5 s',
        'run_program: done: program.ngc ran in 2.2 s (1 program stops resumed), at rest at X=0',
    ]
    seen = []

    def stdout():
        for text in lines:
            yield (text + '\n').encode()
            seen.append(run.state)

    run.cnc = types.SimpleNamespace(stdout=stdout())
    run._pump_output()
    assert seen == ['homed', 'homed', 'running', 'paused', 'running', 'done']
    assert list(run.output) == lines and run.program_started_at is not None


def test_a_run_holds_the_program_and_its_sibling_subroutine_files(monkeypatch, tmp_path):
    """``o<name> call`` finds ``name.ngc`` on the machine's SUBROUTINE_PATH, in the run."""
    repo = Path(__file__).resolve().parents[1]
    folder = tmp_path / 'job'
    folder.mkdir()
    (folder / 'main.ngc').write_text('o<nudge> call [1]\nM2\n')
    (folder / 'nudge.ngc').write_text('o<nudge> sub\no<nudge> endsub\nM2\n')
    (folder / 'notes.txt').write_text('not G-code')
    (folder / 'old.ngc').mkdir()  # a folder, not a subroutine
    monkeypatch.setattr(lb.os, 'geteuid', lambda: 1000)  # no chown to LinuxCNC's user
    run = lb.CncRun(repo / 'linuxcnc', folder / 'main.ngc', compensate=False)
    rundir = run._prepare()
    try:
        assert (rundir / 'program.ngc').read_text() == 'o<nudge> call [1]\nM2\n'
        held = sorted(p.name for p in (rundir / 'subroutines').iterdir())
        assert held == ['main.ngc', 'nudge.ngc']
        assert (rundir / 'subroutines' / 'nudge.ngc').read_text().startswith('o<nudge> sub')
        ini = (rundir / 'prs3_head.ini').read_text()
        assert 'SUBROUTINE_PATH = ./subroutines' in ini.splitlines()
    finally:
        shutil.rmtree(rundir)


def test_the_heads_refusals_are_counted_from_its_status_in_the_bridges_namespace():
    """Only heads beside the bridge count, each from the first count heard on."""
    root = lb.HeadRefusals('/')
    ns = lb.HeadRefusals('/head1')
    head = '/prs3_kinematics: spindle head'
    status = [
        (head, {'goals_rejected': '4'}),  # what it refused before the program
        ('/head1/prs3_kinematics: spindle head', {'goals_rejected': '0'}),
        ('/prs3_kinematics: control loop', {'goals_rejected': '99'}),  # not the head's
        ('/prs3_linuxcnc: linuxcnc', {'goals_rejected': '99'}),
        (head, {'goals_rejected': '4'}),
        (head, {'goals_rejected': '7', 'goal_rejected': 'leg 2 high'}),  # 3 more
        (head, {'goals_rejected': 'seven'}),  # not a count
        ('/other: spindle head', {'goals_rejected': '50'}),  # a second head: its old count
        (head, {'goals_rejected': '9', 'goal_rejected': 'leg 1 low'}),  # 2 more
        (head, {'goals_rejected': '9'}),  # the reason has aged out: the last one is kept
        ('/other: spindle head', {'goals_rejected': '51', 'goal_rejected': 'leg 3 low'}),
        (head, {'goals_rejected': '1'}),  # restarted: counts from zero
        ('/head1/prs3_kinematics: spindle head', {'goals_rejected': '0'}),
    ]
    assert not root.heard and not ns.heard
    taken = [
        (root.take(k, name, values), ns.take(k, name, values))
        for k, (name, values) in enumerate(status)
    ]
    assert taken == [
        (True, False),
        (False, True),
        (False, False),
        (False, False),
        (True, False),
        (True, False),
        (False, False),
        (True, False),
        (True, False),
        (True, False),
        (True, False),
        (True, False),
        (False, True),
    ]
    assert (root.count, root.reason, root.stamp_ns, root.heard) == (7, 'leg 3 low', 11, True)
    assert (ns.count, ns.reason, ns.stamp_ns, ns.heard) == (0, '', 12, True)
