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
The bridge's end and its reports: the comparison, the summary, the exit codes, ``/diagnostics``.

Also its arguments, the INI's defaults, the head's refusals and what it takes from the node's
topics. The methods run on stand-ins for the bridge (no ROS graph), as in
test_linuxcnc_bridge_read.py; one test runs the bridge on an empty stdin for what its
constructor takes from the config.
"""

import json
import math
import subprocess
import sys
import threading
import types

import numpy as np
from prs3_ros import conversions as conv
from prs3_ros import linuxcnc_bridge as lb
from prs3_ros.linuxcnc import StreamStats
from prs3_ros.parameters import ConfigError
from prs3_ros.status import OK, WARN
import pytest

T0 = 5_000_000_000
COUNTS = {
    'samples': 10,
    'lost': 0,
    'published': 8,
    'backlog_dropped': 2,
    'unanchored_dropped': 0,
    'late_dropped': 0,
    'backstep_dropped': 0,
}


def ramp_samples(n=1001, *, head_xy=False):
    """Return n samples a millisecond apart: psi, theta ramps, the rest still."""
    stamps = T0 + np.arange(n, dtype=np.int64) * 1_000_000
    t = (stamps - T0) * 1e-9
    samples = {'stamp_ns': stamps, 'psi': 0.1 * t, 'theta': -0.05 * t, 'z': 0.3 + 0 * t}
    if head_xy:
        samples.update(tip_x=0 * t, tip_y=0 * t, tip_z=0.1 + 0 * t)
    else:
        samples.update(X=0 * t, Y=0 * t)
    return samples


def poses_at(p_ns, *, dpsi=0.0, shift_s=0.0, x=0.0, z=0.3, scale=1.0):
    """Return poses on the ramp of :func:`ramp_samples` (``shift_s`` late), psi off by dpsi."""
    t = (np.asarray(p_ns, np.int64) - T0) * 1e-9 - shift_s
    psi, theta = 0.1 * t + dpsi, -0.05 * t
    n = len(t)
    return {
        'stamp_ns': np.asarray(p_ns, np.int64),
        'x': np.broadcast_to(np.asarray(x, float), (n,)).copy(),
        'y': np.zeros(n),
        'z': np.full(n, z),
        'ax': scale * np.sin(theta) * np.cos(psi),
        'ay': scale * -np.sin(psi),
        'az': scale * np.cos(theta) * np.cos(psi),
    }


# ---------------------------------------------------------------------- the comparison
def test_the_rms_errors_are_root_mean_squares_and_the_worst_are_placed_at_their_pose():
    """
    Tilt errors of 1e-3 and 3e-3 rad by turns, 5e-3 at one pose; tip errors likewise.

    Their RMS is sqrt(5)e-3 (not the mean 2e-3); the worst tilt and the worst tip are at the
    poses that have them, on the poses' own stamps (with a delay too: the time is the pose's).
    """
    samples = ramp_samples(head_xy=True)
    p_ns = T0 + 20_000_000 + np.arange(800, dtype=np.int64) * 1_000_000 + 250_000
    n = len(p_ns)
    dpsi = np.where(np.arange(n) % 2 == 0, 1e-3, 3e-3)
    dpsi[37] = 5e-3
    tip = np.where(np.arange(n) % 2 == 0, 1e-5, 3e-5)
    tip[481] = 5e-5
    for delay in (0.0, 0.010):
        poses = poses_at(p_ns, dpsi=dpsi, shift_s=delay, x=tip, z=0.1)
        out = lb.tracking_errors(samples, poses, head_xy=True, tool_length_m=0.12, delay_s=delay)
        assert out['poses_compared'] == n
        rms = math.sqrt((5 * n + 25 - 9) / n)  # squares 1 and 9 by turns, one 9 made 25
        assert out['tilt_max_rad'] == pytest.approx(5e-3, rel=1e-6)
        assert out['tilt_rms_rad'] == pytest.approx(rms * 1e-3, rel=1e-6)
        assert out['tip_max_m'] == pytest.approx(5e-5, rel=1e-6)
        assert out['tip_rms_m'] == pytest.approx(rms * 1e-5, rel=1e-6)
        assert out['tilt_max_at_s'] == pytest.approx((p_ns[37] - T0) * 1e-9, abs=1e-12)
        assert out['tip_max_at_s'] == pytest.approx((p_ns[481] - T0) * 1e-9, abs=1e-12)


def test_the_parasitic_residual_is_reported_as_its_maximum_and_rms():
    """A parasitic x of 1e-5 and 3e-5 m by turns, no offsets: RMS sqrt(5)e-5, max 3e-5."""
    samples = ramp_samples()
    p_ns = T0 + np.arange(100, 900, dtype=np.int64) * 1_000_000
    x = np.where(np.arange(len(p_ns)) % 2 == 0, 1e-5, 3e-5)
    out = lb.tracking_errors(samples, poses_at(p_ns, x=x), head_xy=False, tool_length_m=0.12)
    assert out['xy_residual_max_m'] == pytest.approx(3e-5, rel=1e-9)
    assert out['xy_residual_rms_m'] == pytest.approx(math.sqrt(5) * 1e-5, rel=1e-9)


def test_poses_on_the_first_and_last_sample_are_compared_and_a_nanosecond_beyond_is_not():
    """With a delay the first pose compared is the one ``delay_s`` after the first sample."""
    samples = ramp_samples()
    first, last = T0, T0 + 1_000_000_000
    for delay in (0.0, 0.010):
        shift = round(delay * 1e9)
        p_ns = [first + shift - 1, first + shift, first + shift + 3_000_000, last, last + 1]
        poses = poses_at(p_ns, shift_s=delay)
        out = lb.tracking_errors(
            samples, poses, head_xy=False, tool_length_m=0.12, delay_s=delay
        )
        assert out['poses_compared'] == 3, (delay, out)
        assert out['tilt_max_rad'] < 1e-12
    # poses within the delay of the first sample have no setpoint that much earlier
    early = poses_at(T0 + np.arange(1, 10, dtype=np.int64) * 1_000_000)
    out = lb.tracking_errors(samples, early, head_xy=False, tool_length_m=0.12, delay_s=0.010)
    assert out['poses_compared'] == 0


def test_samples_in_any_order_are_interpolated_in_stamp_order():
    """The record holds samples as read: stamps a re-anchoring stepped back come unsorted."""
    samples = ramp_samples()
    p_ns = T0 + np.arange(100, 900, dtype=np.int64) * 1_000_000 + 400_000
    poses = poses_at(p_ns, dpsi=1e-3, x=2e-5)
    want = lb.tracking_errors(samples, poses, head_xy=False, tool_length_m=0.12)
    order = np.random.default_rng(3).permutation(len(samples['stamp_ns']))
    shuffled = {k: np.asarray(v)[order] for k, v in samples.items()}
    got = lb.tracking_errors(shuffled, poses, head_xy=False, tool_length_m=0.12)
    assert got == pytest.approx(want, rel=1e-12, abs=1e-15)


def test_the_tool_axis_is_a_direction_whatever_its_length():
    samples = ramp_samples()
    p_ns = T0 + np.arange(100, 900, dtype=np.int64) * 1_000_000 + 400_000
    unit = lb.tracking_errors(
        samples, poses_at(p_ns, dpsi=1e-3), head_xy=False, tool_length_m=0.12
    )
    long = lb.tracking_errors(
        samples, poses_at(p_ns, dpsi=1e-3, scale=2.5), head_xy=False, tool_length_m=0.12
    )
    at = ('tilt_max_at_s', 'tip_max_at_s')  # the error is the same everywhere: any pose
    assert {k: v for k, v in long.items() if k not in at} == pytest.approx(
        {k: v for k, v in unit.items() if k not in at}, rel=1e-12, abs=1e-15
    )
    # the tip of a 120 mm tool 1e-3 rad off: 2 L sin(e / 2)
    assert unit['tip_max_m'] == pytest.approx(2 * 0.12 * math.sin(0.5e-3), rel=1e-6)


# ---------------------------------------------------------------------- the summary line
def test_the_summary_line_gives_the_errors_in_rad_and_mm_and_the_tool_in_mm():
    errors = {
        'poses_compared': 700,
        'tilt_max_rad': 1.5e-3,
        'tilt_rms_rad': 5e-4,
        'tip_max_m': 2.5e-5,
        'tip_rms_m': 1e-5,
        'tool_length_m': 0.2,
    }
    counts = {**COUNTS, 'lost': 3, 'late_dropped': 4, 'backstep_dropped': 1}
    head = lb.summary_line('p.ngc', counts, errors, head_xy=False)
    assert head == (
        'prs3_linuxcnc: p.ngc: 10 samples, 3 lost, 8 published (2 backlog, 0 before the clock '
        'anchored, 4 late, 1 stamped before the last published: not published); tilt error max '
        '1.50e-03 rad, rms 5.00e-04 rad over 700 platform_pose; tip error max 0.0250 mm, rms '
        '0.0100 mm (tool 200 mm, X/Y as programmed)'
    )
    offsets = lb.summary_line(
        'p.ngc', {**counts, 'xy': 'with external offsets'}, errors, head_xy=False
    )
    assert offsets.endswith('(tool 200 mm, X/Y with external offsets)')
    xy = lb.summary_line('p.ngc', counts, errors, head_xy=True)
    assert xy.endswith('over 700 tcp_pose; tip error max 0.0250 mm, rms 0.0100 mm')


# ---------------------------------------------------------------------- the end
class Cnc:
    """What ``_finish`` and ``_publish_diagnostics`` use of a :class:`CncRun`."""

    def __init__(self, state='done'):
        self.state = state
        self.started_at = self.sampler_at = self.program_started_at = None
        self.reader_used = 'hal'

    def last_words(self):
        return 'run_program: error: A beyond its limit'


def stats(**given):
    """Return stream counters, all zero but ``given``."""
    values = dict.fromkeys(StreamStats._fields, 0)
    values.update(backlog_drained=True, anchored=True, period_s=1e-3, drift_ppm=0.0)
    values.update(latency_s=0.0, last_warning=None)
    values.update(given)
    return StreamStats(**values)


def finishing(*, refused=None, compensate=False, tool_length_m=0.12, poses=True):
    """Return a stand-in bridge at its end: 1001 samples, the node's poses on them."""
    bridge = types.SimpleNamespace()
    bridge.args = types.SimpleNamespace(
        pose_wait_s=3.0,
        max_latency_s=0.25,
        delay_s=0.0,
        compensate=compensate,
        program=None,
        stdin=True,
        record=None,
    )
    samples = ramp_samples()
    columns = ['stamp_ns', 'published', 'latency_s', 'psi', 'theta', 'z', 'X', 'Y']
    bridge._samples = lb._Columns(columns, {'stamp_ns': 'q', 'published': 'b'})
    for k, stamp in enumerate(samples['stamp_ns']):
        bridge._samples.add(
            int(stamp), 1, 0.001, samples['psi'][k], samples['theta'][k], 0.3, 0.0, 0.0
        )
    bridge._poses = lb._Columns(('stamp_ns', 'x', 'y', 'z', 'ax', 'ay', 'az'), {'stamp_ns': 'q'})
    if poses:
        p = poses_at(T0 + np.arange(0, 1001, 10, dtype=np.int64) * 1_000_000, dpsi=1e-3)
        for k in range(len(p['stamp_ns'])):
            bridge._poses.add(*(p[c][k] for c in ('stamp_ns', 'x', 'y', 'z', 'ax', 'ay', 'az')))
    bridge._pose_max_ns = int(samples['stamp_ns'][-1])
    bridge._pose_lock, bridge._refusal_lock = threading.Lock(), threading.Lock()
    bridge.refusals = lb.HeadRefusals('/')
    after = int(samples['stamp_ns'][-1]) + 1_000_000_000
    if refused is not None:
        name = '/prs3_kinematics: spindle head'
        bridge.refusals.take(T0, name, {'goals_rejected': '2'})
        bridge.refusals.take(
            after, name, {'goals_rejected': str(2 + refused), 'goal_rejected': 'leg 2 high'}
        )
    bridge.head_xy = False
    bridge.tool_length_m = tool_length_m
    bridge.settings = types.SimpleNamespace(axes='head')
    bridge.cnc = Cnc()
    bridge.node_seen_at = None
    bridge.started_at = 0.0
    bridge.program_state = 'stdin'
    bridge.exit_code = 0
    bridge.summary = {}
    bridge.stream = types.SimpleNamespace(stats=stats(samples=1001))
    for name in ('published', 'backlog_dropped', 'unanchored_dropped', 'late_dropped'):
        setattr(bridge, name, 0)
    bridge.published = 1001
    bridge.backstep_dropped = bridge.offsets_fed = 0
    bridge._latency_max = bridge._cost_s = 0.0
    bridge._counts = lambda: lb.LinuxCncBridge._counts(bridge)

    def fail(reason, code=lb.EXIT_FAILED):
        lb.LinuxCncBridge._fail(bridge, reason, code)

    bridge._fail = fail
    return bridge


def test_a_program_whose_goals_the_node_refused_ends_with_exit_code_3(capsys):
    bridge = finishing(refused=5)
    lb.LinuxCncBridge._finish(bridge, 0)
    assert bridge.exit_code == lb.EXIT_NOT_FOLLOWED == 3
    assert bridge.summary['goals_refused'] == 5 and bridge.program_state == 'error'
    out, err = capsys.readouterr()
    assert out.rstrip().endswith('; 5 goals refused by the node (leg 2 high)'), out
    assert 'tilt error max 1.00e-03 rad' in out
    assert err.strip() == (
        'prs3_linuxcnc: error: the head did not follow the program: the node refused 5 of its '
        'goals (leg 2 high)'
    )


def test_a_program_followed_ends_with_0_and_one_linuxcnc_failed_with_1(capsys):
    """Heard and nothing refused: 0; the head not heard: 0, the refusals unknown; LinuxCNC: 1."""
    followed = finishing(refused=0)
    lb.LinuxCncBridge._finish(followed, 0)
    assert followed.exit_code == 0 and followed.summary['goals_refused'] == 0
    assert 'refused' not in capsys.readouterr().out
    unheard = finishing()
    lb.LinuxCncBridge._finish(unheard, 0)
    assert unheard.exit_code == 0 and unheard.summary['goals_refused'] is None
    out = capsys.readouterr().out
    assert out.rstrip().endswith("; the head's status not heard (goals refused: unknown)"), out
    failed = finishing(refused=0)
    lb.LinuxCncBridge._finish(failed, 2)
    assert failed.exit_code == lb.EXIT_FAILED == 1
    assert failed.summary['linuxcnc_exit_code'] == 2
    out, err = capsys.readouterr()
    assert out == '' and err.strip() == (
        'prs3_linuxcnc: error: LinuxCNC failed (exit code 2): '
        'run_program: error: A beyond its limit'
    )


def test_the_summary_says_the_tool_and_the_external_offsets_it_compared_with(capsys):
    bridge = finishing(refused=0, compensate=True, tool_length_m=0.15)
    lb.LinuxCncBridge._finish(bridge, 0)
    out = capsys.readouterr().out
    assert '(tool 150 mm, X/Y with external offsets)' in out, out
    assert bridge.summary['tool_length_m'] == 0.15 and bridge.summary['poses_compared'] == 101
    assert bridge.summary['xy'] == 'with external offsets'


def test_the_counts_report_each_loss_and_each_drop_apart():
    bridge = finishing()
    bridge.stream = types.SimpleNamespace(
        stats=stats(samples=900, lost_index_gaps=3, lost_overruns=4, garbled=5, reanchors=6)
    )
    bridge.published, bridge.backlog_dropped, bridge.unanchored_dropped = 700, 11, 12
    bridge.late_dropped, bridge.backstep_dropped, bridge.offsets_fed = 13, 14, 15
    counts = lb.LinuxCncBridge._counts(bridge)
    assert {k: counts[k] for k in (
        'samples', 'lost', 'lost_index_gaps', 'lost_overruns', 'garbled', 'reanchors',
        'published', 'backlog_dropped', 'unanchored_dropped', 'late_dropped',
        'backstep_dropped', 'offsets_fed',
    )} == {
        'samples': 900, 'lost': 7, 'lost_index_gaps': 3, 'lost_overruns': 4, 'garbled': 5,
        'reanchors': 6, 'published': 700, 'backlog_dropped': 11, 'unanchored_dropped': 12,
        'late_dropped': 13, 'backstep_dropped': 14, 'offsets_fed': 15,
    }


# ---------------------------------------------------------------------- /diagnostics
def diagnostics(monkeypatch, **given):
    """Publish the stand-in's /diagnostics once; return (level, message, values)."""
    bridge = finishing()
    bridge.stream = types.SimpleNamespace(
        stats=stats(samples=900, **given), parser=types.SimpleNamespace(samples=1000)
    )
    bridge.late_dropped = 0
    bridge.cnc = Cnc('running')
    bridge.args.stdin = False
    sent = []
    bridge.diag_pub = types.SimpleNamespace(publish=sent.append)
    bridge._diag = conv.DiagnosticsMessage('/prs3_linuxcnc: linuxcnc', '/prs3_linuxcnc')
    clock = types.SimpleNamespace(now=lambda: types.SimpleNamespace(nanoseconds=T0))
    bridge.get_clock = lambda: clock
    monkeypatch.setattr(lb.time, 'monotonic', lambda: 102.0)
    bridge._rate_mark = (500, 100.0)  # 500 samples 2 s ago
    bridge._sample_rate = 0.0
    return bridge, sent


def status_of(sent):
    (status,) = sent[-1].status
    return ord(status.level), status.message, {kv.key: kv.value for kv in status.values}


def test_diagnostics_count_every_loss_and_warn_of_it(monkeypatch):
    bridge, sent = diagnostics(monkeypatch, lost_index_gaps=2, lost_overruns=3)
    lb.LinuxCncBridge._publish_diagnostics(bridge)
    level, message, values = status_of(sent)
    assert (level, message) == (WARN, 'running: 5 samples lost')
    assert values['lost samples'] == '5' and values['lost (FIFO full)'] == '3'
    assert values['sample rate (Hz)'] == '250.0'  # 500 samples in 2 s
    bridge, sent = diagnostics(monkeypatch, lost_overruns=3)
    lb.LinuxCncBridge._publish_diagnostics(bridge)
    assert status_of(sent)[:2] == (WARN, 'running: 3 samples lost')


def test_diagnostics_warn_of_late_samples_and_say_how_many(monkeypatch):
    bridge, sent = diagnostics(monkeypatch)
    lb.LinuxCncBridge._publish_diagnostics(bridge)
    assert status_of(sent)[:2] == (OK, 'running')
    bridge.late_dropped, bridge.backstep_dropped = 7, 2
    lb.LinuxCncBridge._publish_diagnostics(bridge)
    level, message, values = status_of(sent)
    assert (level, message) == (WARN, 'running: 7 late samples not published')
    assert values['late, not published'] == '7'
    assert values['stamped before the last, not published'] == '2'


# ---------------------------------------------------------------------- the arguments
def checked(*argv, config=None):
    parser = lb.build_parser()
    args = parser.parse_args([*argv, *(('--config', str(config)) if config else ())])
    lb.check_args(args, parser)
    return args


def test_the_period_argument_overrides_the_ini_and_the_delay_may_be_half_a_second():
    assert checked('--stdin').units[0] == 1e-3  # the machine's INI: 1 ms
    assert checked('--stdin', '--period-s', '0.002').units[0] == 0.002
    assert checked('--stdin', '--delay-s', '0.5').delay_s == 0.5
    assert checked('--stdin', '--delay-s', '0').delay_s == 0.0
    with pytest.raises(SystemExit):
        checked('--stdin', '--delay-s', '0.5001')


def test_the_delay_defaults_to_the_stream_trackers_own(tmp_path):
    """``stream.delay_s`` is the stream tracker's: a node that plans every goal has none."""
    for tracking, want in (('stream', 0.04), ('point', 0.0)):
        config = tmp_path / f'{tracking}.yaml'
        config.write_text(
            '/**/prs3_kinematics:\n  ros__parameters:\n'
            f'    tracking: {tracking}\n    stream:\n      delay_s: 0.04\n'
        )
        assert checked('--stdin', config=config).delay_s == want, tracking


def test_compensation_needs_a_program_to_run_the_feeder_beside():
    with pytest.raises(ConfigError, match='--compensate needs --program') as err:
        checked('--compensate')
    assert err.value.parameter == '--compensate'


def test_an_ini_without_period_or_units_is_a_1_ms_mm_and_degree_machine(tmp_path):
    path = tmp_path / 'machine.ini'
    path.write_text('[EMC]\nMACHINE = bare\n')
    assert lb.ini_units(lb.read_ini(path)) == (1e-3, lb.MM_M, lb.DEG_RAD)
    for unit, metres in (('metric', lb.MM_M), ('imperial', lb.INCH_M), ('in', lb.INCH_M)):
        path.write_text(f'[TRAJ]\nLINEAR_UNITS = {unit}\n')
        assert lb.ini_units(lb.read_ini(path))[1] == metres, unit


def test_the_head_mode_tip_is_measured_at_the_configs_tool(tmp_path):
    """The bridge on an empty stdin records the tool its summary measures the tip at."""
    config = tmp_path / 'tool.yaml'
    config.write_text(
        '/**/prs3_kinematics:\n  ros__parameters:\n    machine:\n      tool_length_m: 0.2\n'
    )
    record = tmp_path / 'record.npz'
    done = subprocess.run(
        [sys.executable, '-m', 'prs3_ros.linuxcnc_bridge', '--stdin', '--config', str(config),
         '--record', str(record), '--wait-node-s', '0'],
        stdin=subprocess.DEVNULL,
        capture_output=True,
        text=True,
        timeout=120,
    )
    assert done.returncode == 0, done.stderr[-2000:]
    assert 'prs3_linuxcnc: stdin: 0 samples' in done.stdout
    summary = json.loads(str(np.load(record)['summary']))
    assert summary['tool_length_m'] == 0.2 and summary['axes'] == 'head'


# ---------------------------------------------------------------------- the node's topics
def test_a_reason_heard_before_the_program_is_not_given_for_later_refusals():
    refusals = lb.HeadRefusals('/')
    name = '/prs3_kinematics: spindle head'
    refusals.take(10, name, {'goals_rejected': '4', 'goal_rejected': 'an old one'})
    refusals.take(30, name, {'goals_rejected': '6'})
    refusals.take(20, name, {'goals_rejected': '6'})  # an older status, delivered late
    assert (refusals.count, refusals.reason, refusals.stamp_ns) == (2, '', 30)


def test_the_newest_pose_stamp_is_kept_and_the_node_is_seen_at_its_first_pose():
    bridge = types.SimpleNamespace(node_seen_at=None, _pose_max_ns=0)
    bridge._pose_lock = threading.Lock()
    bridge._poses = lb._Columns(('stamp_ns', 'x', 'y', 'z', 'ax', 'ay', 'az'), {'stamp_ns': 'q'})
    bridge._fields = lb.LinuxCncBridge._fields
    for stamp in (T0 + 2_000_000, T0 + 1_000_000):
        msg = conv.pose_msg((0.0, 0.0, 0.3), (0.0, 0.0, 0.0, 1.0), frame_id='prs3_base')
        conv.set_stamp(msg.header.stamp, stamp)
        lb.LinuxCncBridge._on_pose(bridge, msg)
        assert bridge.node_seen_at is not None
    assert bridge._pose_max_ns == T0 + 2_000_000 and len(bridge._poses) == 2


def test_with_a_lead_the_offset_of_a_ramp_is_fed_where_the_ramp_will_be():
    """A ramp x = v t is fed at ``lead`` past now (the message's age on the node's clock too)."""
    v, lead, age = 2e-3, 0.05, 0.004
    sent = []
    bridge = types.SimpleNamespace(_offset_last=None, offsets_fed=0, offset_feed_failed=False)
    bridge.args = types.SimpleNamespace(lead_s=lead)
    bridge.cnc = types.SimpleNamespace(
        feed_offset=lambda x, y: sent.append((x, y)) or True, feeder=None
    )
    bridge._fields = lb.LinuxCncBridge._fields
    now = [0]
    clock = types.SimpleNamespace(now=lambda: types.SimpleNamespace(nanoseconds=now[0]))
    bridge.get_clock = lambda: clock
    for k in range(3):
        stamp = T0 + k * 2_000_000
        t = (stamp - T0) * 1e-9 + 1.0
        msg = conv.pose_msg((v * t, -v * t, 0.0), (0.0, 0.0, 0.0, 1.0), frame_id='prs3_base')
        conv.set_stamp(msg.header.stamp, stamp)
        now[0] = stamp + round(age * 1e9)
        lb.LinuxCncBridge._on_offset(bridge, msg)
    first = 1.0  # the first has nothing to predict from: fed as it is
    assert sent[0] == pytest.approx((-v * first, v * first), rel=1e-12)
    for k in (1, 2):
        ahead = (k * 2e-3 + 1.0) + age + lead
        assert sent[k] == pytest.approx((-v * ahead, v * ahead), rel=1e-9), k
    assert bridge.offsets_fed == 3


def test_the_summary_names_the_goals_the_node_refused():
    """A refusal count, its reason, an unheard head and none: each its own ending."""
    quiet = lb.summary_line('p.ngc', COUNTS, {}, head_xy=False)
    assert 'refused' not in quiet
    loud = lb.summary_line(
        'p.ngc', {**COUNTS, 'goals_refused': 3, 'refusal': 'leg 2 high'}, {}, head_xy=False
    )
    assert loud == quiet + '; 3 goals refused by the node (leg 2 high)'
    unheard = lb.summary_line('p.ngc', {**COUNTS, 'goals_refused': None}, {}, head_xy=False)
    assert unheard == quiet + "; the head's status not heard (goals refused: unknown)"
    none = lb.summary_line('p.ngc', {**COUNTS, 'goals_refused': 0}, {}, head_xy=False)
    assert none == quiet
