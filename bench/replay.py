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
Replay LinuxCNC's recorded servo setpoints into the controller the node builds, in process.

    python bench/replay.py [--programs cone lines] [--rates 500 1000] [--delays 0 0.002]
    python bench/replay.py --batch-s 0.01 --latency-s 0.001 --delays 0.02   # as over DDS
    python bench/replay.py --programs my.ngc [--config config/pm1_xy.yaml] --judge

A program given as a path (any ``.ngc``) is run once on LinuxCNC's sim head
(``linuxcnc/run_sim.sh``; LinuxCNC must be installed) and its servo samples kept under
``$PRS3_REPLAY_CACHE`` (default ``/tmp/prs3_replay_recordings``, one recording per program text
and machine), then replayed like the recordings, with ``--config`` (default ``config/pm1.yaml``:
head mode; ``config/pm1_xy.yaml`` for tool-tip programs). ``--judge`` adds per program the
verdict on the issue's aims: every goal accepted (the controller refuses what the head cannot
reach, as the node does, and the replay counts it); every limit held and at rest on the end in
every run (also with late cycles); stream at
least 20 times below point (max and rms); every run of transitions within twice the lag a
jerk-limited follower cannot avoid there (:func:`lag_runs`); with ``stream.delay_s`` 20 ms,
1e-4 rad.

Deterministic and ROS-free. Each recording of ``test/data/linuxcnc/`` (1 kHz, X Y Z A B in mm
and degrees) is mapped as the node maps it (:class:`prs3_ros.linuxcnc.AxisMapping`: ``cone`` and
``lines`` in head mode with ``config/pm1.yaml``, ``rtcp`` and ``chamfer`` in head_xy with
``config/pm1_xy.yaml``, tool-tip coordinates), stamped exactly by its sample index (1 ms), and
submitted to the controller ``from_settings`` builds, each setpoint just before the first
control cycle at or after its stamp (no transport latency; ``--batch-s``, ``--latency-s``: as
halsampler and DDS deliver them, in 10 ms bursts and later). Per cycle the commanded pose (the
controller's forward kinematics of the commanded joints: psi, theta, and in head_xy the tool tip)
is compared with LinuxCNC's own setpoint at the cycle's time (linear interpolation of the
samples), less ``stream.delay_s`` where one is set (a delay is a time shift of the whole
command); the joints' velocity, acceleration and jerk (differences of consecutive commanded
accelerations, and second differences of the commanded velocities) against their limits; each
cycle is labelled with the setpoint transition it follows (:func:`transitions`), so the table
says where the errors peak.

The tests import this module (``test/test_tracking_linuxcnc.py``) for the same figures.
"""

from __future__ import annotations

import argparse
import configparser
from dataclasses import dataclass, field, replace
import functools
import gzip
import hashlib
import json
import math
import os
from pathlib import Path
import re
import subprocess
import sys
import time

import numpy as np

REPO = Path(__file__).resolve().parents[1]
if str(REPO) not in sys.path:
    sys.path.insert(0, str(REPO))

from prs3_ros.config import build_settings, load_parameters  # noqa: E402
from prs3_ros.controller import GoalRejected, SpindleHeadController  # noqa: E402
from prs3_ros.five_axis import FiveAxisController  # noqa: E402
from prs3_ros.linuxcnc import AxisMapping  # noqa: E402

DATA = REPO / 'test' / 'data' / 'linuxcnc'
#: The recordings and the configuration each belongs to.
PROGRAMS = {
    'cone': 'config/pm1.yaml',
    'lines': 'config/pm1.yaml',
    'rtcp': 'config/pm1_xy.yaml',
    'chamfer': 'config/pm1_xy.yaml',
    'steps': 'config/pm1.yaml',
    'helix': 'config/pm1_xy.yaml',
    'indexing': 'config/pm1.yaml',
    'corners': 'config/pm1_xy.yaml',
    'pocket': 'config/pm1_xy.yaml',
}
#: Where programs given as paths are recorded (one recording per program text and machine).
CACHE = Path(os.environ.get('PRS3_REPLAY_CACHE', '/tmp/prs3_replay_recordings'))
MACHINE = REPO / 'linuxcnc'
#: The G codes of the motion group (modal group 1) and the two that move home at rapid rate.
MOTION_CODES = {0, 1, 2, 3, 5, 5.1, 5.2, 33, 33.1, 38.2, 38.3, 38.4, 38.5, 73, 76, 80, 81, 82, 83}
MOTION_CODES |= {84, 85, 86, 87, 88, 89}
HOME_CODES = {28, 30}
#: G codes whose axis words are no move (offsets, coordinate systems, tool length).
SETTING_CODES = {10, 43.1, 52, 92}
#: The machine's files and the scripts a recording of a program depends on.
RECORDING_INPUTS = (
    'prs3_head.ini',
    'prs3_sampler.hal',
    'prs3_head.tbl',
    'run_program.py',
    'run_sim.sh',
    'record.py',
)
#: The transitions a cycle can follow, in the table's order.
KINDS = ('start', 'accel step', 'exact stop', 'reversal', 'stop', 'rapid', 'cruise', 'rest')
#: A cycle follows the latest transition within this long before it (s).
EVENT_WINDOW_S = 0.15
#: The judge's runs with late cycles: every this many cycles one is late
LATE_EVERY = 7
#: Transitions this close or closer are one run: the lag one leaves is still there at the next,
#: so a run is judged as a whole (s; a catch-up takes ``2 da / j``, 0.1 s at PM I's 1 m/s^2)
RUN_GAP_S = 0.1
#: An acceleration change of the setpoints larger than this (CNC units/s^2, per servo period)
#: is a transition (the samples' second differences are quantised to 1 unit/s^2).
ACCEL_STEP = 5.0
#: The setpoints rest where every axis moved less than this in a period (CNC units).
REST_MOVE = 1e-9
#: A rest at least this long is a stop (or the start's rest before the motion); shorter is an
#: exact stop inside the motion (s).
REST_S = 0.05


@dataclass
class Recording:
    """
    One recording's samples.

    :param name: the program's name.
    :param values: ``(N, 5)`` X Y Z A B per servo period, CNC units (mm, degrees).
    :param period_s: the servo period; sample ``k`` is stamped ``k * period_s``.
    :param meta: the recording's JSON description (the INI's axis limits among it).
    :param config: the parameter file the program is meant for.
    """

    name: str
    values: np.ndarray
    period_s: float
    meta: dict
    config: Path
    #: the program's last move is a rapid (G0, G28, G30): its transitions are labelled ``rapid``
    ends_in_rapid: bool = False

    @property
    def times(self) -> np.ndarray:
        """Return each sample's stamp (s)."""
        return np.arange(len(self.values)) * self.period_s

    def at(self, t: float) -> np.ndarray:
        """Return the setpoint at time ``t``, linearly interpolated (held outside the samples)."""
        x = t / self.period_s
        k = int(math.floor(x))
        if k < 0:
            return self.values[0]
        if k >= len(self.values) - 1:
            return self.values[-1]
        f = x - k
        return self.values[k] + f * (self.values[k + 1] - self.values[k])

    def motion(self) -> tuple[float, float]:
        """Return the times of the first and the last moving sample (s)."""
        moving = np.flatnonzero(np.any(np.abs(np.diff(self.values, axis=0)) > REST_MOVE, axis=1))
        return moving[0] * self.period_s, (moving[-1] + 1) * self.period_s


def _clean_block(raw: str) -> str:
    """Return a G-code line without comments, spaces, line number, named parameters: upper."""
    line = re.sub(r'\([^)]*\)', '', raw).split(';')[0].upper().replace(' ', '')
    line = re.sub(r'#<[^>]*>', '#', line).lstrip('/')
    return re.sub(r'^N\d+', '', line)


_O_WORD = re.compile(r'^O(<[^>]*>|\d+)(SUB|ENDSUB|CALL)')


def _split_subroutines(lines: list[str]) -> tuple[list[str], dict[str, list[str]]]:
    """Return the cleaned lines outside subroutine definitions, and each definition's body."""
    main: list[str] = []
    subs: dict[str, list[str]] = {}
    body: list[str] | None = None
    for line in lines:
        o = _O_WORD.match(line)
        if o and o.group(2) == 'SUB':
            body = subs.setdefault(o.group(1), [])
        elif o and o.group(2) == 'ENDSUB':
            body = None
        elif body is not None:
            body.append(line)
        else:
            main.append(line)
    return main, subs


def _executed_blocks(
    lines: list[str], subroutine_dir: Path | None, known: dict, depth: int = 0
) -> list[str]:
    """
    Return cleaned lines in the order they run, each subroutine call replaced by the body.

    A call runs a subroutine the text defined (``o<name> sub`` ... ``endsub``, which runs only
    where called) or else the one in ``<subroutine_dir>/<name>.ngc``, where LinuxCNC looks
    for it. Loops and conditions are taken in text order.
    """
    main, subs = _split_subroutines(lines)
    known = {**known, **subs}
    out: list[str] = []
    for line in main:
        o = _O_WORD.match(line)
        if not (o and o.group(2) == 'CALL'):
            out.append(line)
            continue
        name = o.group(1)
        if name not in known and subroutine_dir is not None:
            path = Path(subroutine_dir) / f'{name.strip("<>").lower()}.ngc'
            if path.is_file():
                text = path.read_text().splitlines()
                known.update(_split_subroutines([_clean_block(raw) for raw in text])[1])
        if name in known and depth < 8:  # deeper: a recursion
            out.extend(_executed_blocks(known[name], subroutine_dir, known, depth + 1))
    return out


def ends_in_rapid(program: str, subroutine_dir: Path | None = None) -> bool:
    """
    Tell whether a G-code program's last move is a rapid, from its text.

    The motion mode (modal group 1) in force at the last line with an axis word, or a G28 / G30
    (home at rapid rate) after it; up to the program's end (M2, M30, a closing ``%``).
    Comments, named parameters, line numbers, o-word lines and the axis words of G10, G43.1, G52
    and G92 (no move) are skipped. A called subroutine's moves are where it is called (defined
    in the text, or in ``subroutine_dir``); otherwise the text's order is taken for the order of
    execution (a loop's last move is its last line).
    """
    mode = None
    rapid = False
    body = False
    lines = [_clean_block(raw) for raw in program.splitlines()]
    for line in _executed_blocks(lines, subroutine_dir, {}):
        if line.startswith('%'):
            if body:
                break
            body = True
            continue
        body = True
        if not line or line.startswith('O'):
            continue
        codes = [float(g) for g in re.findall(r'G(\d+(?:\.\d+)?)', line)]
        for code in codes:
            if code in MOTION_CODES:
                mode = code
        if any(code in HOME_CODES for code in codes):
            rapid = True
        elif not any(code in SETTING_CODES for code in codes) and re.search(
            r'(?<![A-Z#\[])[XYZABCUVW][-+.\d\[#]', line
        ):
            rapid = mode == 0
        if re.search(r'M0*(2|30)(?!\d)', line):
            break
    return rapid


def _recording(
    name: str, rows, meta: dict, config: Path, program: str, program_dir: Path | None = None
) -> Recording:
    """
    Return the recording of lines ``<arrival> TAB <index> X Y Z A B <overruns>``.

    ``program``: the G-code that ran, its subroutine files in ``program_dir``.
    """
    columns = np.array(
        [[float(v) for v in row.rstrip('\n').partition('\t')[2].split()] for row in rows]
    )
    if not np.all(np.diff(columns[:, 0]) == 1):
        raise ValueError(f'{name}: the recording has index gaps')
    return Recording(
        name,
        columns[:, 1:6].copy(),
        float(meta['servo_period_s']),
        meta,
        Path(config),
        ends_in_rapid(program, program_dir),
    )


def load_recording(name: str) -> Recording:
    """Load ``test/data/linuxcnc/NAME.txt.gz`` (the arrival times are not used: exact stamps)."""
    meta = json.loads((DATA / f'{name}.json').read_text())
    with gzip.open(DATA / f'{name}.txt.gz', 'rt') as f:
        rows = f.readlines()
    program = REPO / meta['program']
    return _recording(
        name, rows, meta, REPO / PROGRAMS[name], program.read_text(), program.parent
    )


def machine_meta() -> dict:
    """Return what a recording's JSON says of the sim machine: servo period, axis limits."""
    ini = configparser.ConfigParser(strict=False, inline_comment_prefixes=('#',))
    ini.optionxform = str
    ini.read(MACHINE / 'prs3_head.ini')
    axes = {f'AXIS_{a}': {k: float(v) for k, v in ini[f'AXIS_{a}'].items()} for a in 'XYZAB'}
    return {'servo_period_s': int(ini['EMCMOT']['SERVO_PERIOD']) * 1e-9, 'axes': axes}


def record_program(path: Path, config: Path) -> Recording:
    """
    Run ``path`` on LinuxCNC's sim head once and return its recording (kept in :data:`CACHE`).

    The key is the program's text and the machine's files, so an edited program is run again.
    RuntimeError with LinuxCNC's words where the run fails (an interpreter error, no LinuxCNC).
    """
    path = Path(path).resolve()
    text = path.read_text()
    digest = hashlib.sha256(text.encode())
    # what makes the run: the machine, the scripts, the subroutine files beside the program
    # (run_sim.sh copies them) and the runner's settings from the environment
    files = [MACHINE / n for n in RECORDING_INPUTS] + sorted(path.parent.glob('*.ngc'))
    for f in files:
        digest.update(f.name.encode() + b'\0' + f.read_bytes())
    for var in ('PRS3_SETTLE_S', 'PRS3_PAUSE_S', 'PRS3_TIMEOUT_S'):
        digest.update(f'{var}={os.environ.get(var, "")}'.encode())
    out = CACHE / f'{path.stem}.{digest.hexdigest()[:16]}.txt'
    if not out.is_file():
        CACHE.mkdir(parents=True, exist_ok=True)
        part = out.with_suffix(f'.{os.getpid()}.part')
        run = subprocess.run(
            [
                'bash',
                str(MACHINE / 'run_sim.sh'),
                str(path),
                str(part.with_suffix('.raw')),
                str(part),
            ],
            capture_output=True,
            text=True,
        )
        part.with_suffix('.raw').unlink(missing_ok=True)
        if run.returncode != 0:
            part.unlink(missing_ok=True)
            raise RuntimeError(
                f'{path.name}: LinuxCNC run failed:\n{(run.stdout + run.stderr)[-2000:]}'
            )
        part.rename(out)
    meta = {'program': str(path), **machine_meta()}
    return _recording(path.stem, out.read_text().splitlines(), meta, config, text, path.parent)


# ---------------------------------------------------------------------- transitions
def transitions(rec: Recording) -> list[tuple[float, str]]:
    """
    Return ``(time, kind)`` of the setpoints' transitions, from the samples alone.

    A servo period where the setpoints' acceleration changes by more than :data:`ACCEL_STEP`
    (the changes within four periods are one transition) is a ``start`` (the motion leaves a
    rest of at least :data:`REST_S`), a ``stop`` (it reaches one), an ``exact stop`` (the speed
    passes through zero within 20 ms, with no rest or a shorter one), else an ``accel step``
    (acceleration or braking starts or ends within the motion, a blend); but every transition of
    the program's final move (from the last time the speed passed near zero to the rest) is a
    ``rapid`` where the program ends in one (:func:`ends_in_rapid`). Where an axis's velocity
    changes sign inside the motion is a ``reversal``.
    """
    p = rec.period_s
    q = rec.values
    limits = np.array(
        [rec.meta['axes'][f'AXIS_{a}']['MAX_VELOCITY'] for a in 'XYZAB'], dtype=float
    )
    vel = np.diff(q, axis=0) / p  # vel[k]: from sample k to k + 1
    acc = np.diff(vel, axis=0) / p  # acc[k]: at sample k + 1
    speed = np.max(np.abs(vel) / limits, axis=1)
    moving = np.any(np.abs(np.diff(q, axis=0)) > REST_MOVE, axis=1)
    rest_len = np.zeros(len(moving), dtype=int)  # per period: the length of its rest
    k = 0
    while k < len(moving):
        j = k
        while j < len(moving) and moving[j] == moving[k]:
            j += 1
        if not moving[k]:
            rest_len[k:j] = j - k
        k = j
    rapid = np.zeros(len(speed), dtype=bool)  # the final move: from its exact stop to rest
    still = np.flatnonzero(moving)
    if still.size and rec.ends_in_rapid:
        end = still[-1]
        fast = np.flatnonzero(speed[: end + 1] > 0.05)
        slow = np.flatnonzero(speed[: fast[-1] if fast.size else end] < 0.02)
        begin = slow[-1] if slow.size else 0
        while begin > 0 and speed[begin - 1] < speed[begin]:  # back to the speed's minimum
            begin -= 1
        first, last = max(0, begin - 3), end + 2
        rapid[first:last] = True
    window = int(round(0.02 / p))
    found = []
    steps = np.flatnonzero(np.any(np.abs(np.diff(acc, axis=0)) > ACCEL_STEP, axis=1)) + 1
    for s in steps:  # the acceleration changes at sample s + 1
        if found and s - found[-1][0] <= 4:
            continue
        near_lo, near_hi = max(0, s - window), s + window
        before = range(max(0, s - 4), s)
        after = range(s + 1, min(len(moving), s + 5))
        if rapid[min(s, len(rapid) - 1)]:
            kind = 'rapid'
        elif any(not moving[i] and rest_len[i] * p >= REST_S for i in before):
            kind = 'start'
        elif any(not moving[i] and rest_len[i] * p >= REST_S for i in after):
            kind = 'stop'
        elif speed[near_lo:near_hi].min() < 1e-3:
            kind = 'exact stop'
        else:
            kind = 'accel step'
        found.append((s, kind))
    signs = np.sign(np.where(np.abs(vel) > 1e-9, vel, 0.0))
    for axis in range(q.shape[1]):
        nonzero = np.flatnonzero(signs[:, axis])
        flips = nonzero[1:][np.diff(signs[nonzero, axis]) != 0]
        for s in flips:
            if rest_len[s - 1] * p < REST_S and not rapid[s]:
                found.append((int(s), 'reversal'))
    found.sort()
    events = []
    for s, kind in found:
        t = (s + 1) * p
        if events and t - events[-1][0] <= 4 * p and events[-1][1] == kind:
            continue
        events.append((t, kind))
    return events


def label_cycles(rec: Recording, times: np.ndarray, events) -> np.ndarray:
    """Return per cycle the kind of the latest transition within :data:`EVENT_WINDOW_S`."""
    labels = np.empty(len(times), dtype=object)
    ev_t = np.array([t for t, _ in events]) if events else np.zeros(0)
    moving = np.any(np.abs(np.diff(rec.values, axis=0)) > REST_MOVE, axis=1)
    for i, t in enumerate(times):
        j = np.searchsorted(ev_t, t, side='right') - 1
        if j >= 0 and t - ev_t[j] <= EVENT_WINDOW_S:
            labels[i] = events[j][1]
        else:
            k = min(max(int(t / rec.period_s), 0), len(moving) - 1)
            lo, hi = max(0, k - 1), k + 1
            labels[i] = 'cruise' if moving[lo:hi].any() else 'rest'
    return labels


# ---------------------------------------------------------------------- the replay
@dataclass
class Replay:
    """What one replay measured (SI units; per control cycle unless said)."""

    name: str
    tracking: str
    rate_hz: float
    delay_s: float
    t: np.ndarray
    tilt_error: np.ndarray  # rad
    tip_error: np.ndarray | None  # m (head_xy)
    z_error: np.ndarray  # head height (head) or tip height (head_xy) error, m
    labels: np.ndarray
    use: dict  # largest fraction of each joint limit used: v, a, j
    final_error_m: float  # joints' distance from the last setpoint's at the end (m)
    at_rest: bool
    counters: dict
    submit_s: np.ndarray
    step_s: np.ndarray
    events: list = field(default_factory=list)
    #: per transition ``(time, kind, tilt lag bound rad, tip lag bound m or None)``
    bounds: list = field(default_factory=list)
    #: what :attr:`runs` is made by, when first asked (the time-optimal follower it needs takes
    #: about half a second a replay, and most replays never ask)
    runs_of: object = field(default=None, repr=False)
    #: goals the controller refused (beyond the head's reach or limits), and the first reason
    rejected: int = 0
    rejection: str = ''

    def event_ratios(self, least: float = 0.2) -> list[tuple[float, str, float, float]]:
        """
        Return ``(time, kind, measured, bound)`` per transition, tilt errors (rad).

        Measured: the largest tilt error of the cycles that follow it (:func:`label_cycles`);
        only the transitions whose bound is at least ``least`` of the largest bound.
        """
        top = max((b for _, _, b, _ in self.bounds), default=0.0)
        ev_t = np.array([t for t, _, _, _ in self.bounds])
        out = []
        for i, (t, kind, b, _) in enumerate(self.bounds):
            if b < least * top or b <= 0.0:
                continue
            end = min(t + EVENT_WINDOW_S, ev_t[i + 1] if i + 1 < len(ev_t) else math.inf)
            keep = (self.t >= t) & (self.t < end)
            if keep.any():
                out.append((t, kind, float(self.tilt_error[keep].max()), b))
        return out

    @functools.cached_property
    def runs(self) -> list:
        """Per run of transitions (:func:`lag_runs`): ``(start, end, kinds, tilt, tip)``."""
        return self.runs_of() if self.runs_of is not None else []

    def run_ratios(self, least: float = 0.2) -> list[tuple[float, str, float, float]]:
        """
        Return ``(time, kinds, measured, bound)`` per run of transitions, tilt errors (rad).

        Measured: the largest tilt error from the run's first transition to its end
        (:func:`lag_runs`); only the runs whose bound is at least ``least`` of the largest.
        """
        top = max((b for *_, b, _ in self.runs), default=0.0)
        out = []
        for start, end, kinds, b, _ in self.runs:
            keep = (self.t >= start) & (self.t < end)
            if b >= least * top and b > 0.0 and keep.any():
                out.append((start, kinds, float(self.tilt_error[keep].max()), b))
        return out

    def by_kind(self, values: np.ndarray | None = None) -> dict[str, float]:
        """Return the largest error (default: tilt) per transition kind."""
        values = self.tilt_error if values is None else values
        return {
            k: float(values[self.labels == k].max()) for k in KINDS if np.any(self.labels == k)
        }

    def peak(self, values: np.ndarray | None = None) -> tuple[float, float, str]:
        """Return the time, value and label of the largest error (default: tilt)."""
        values = self.tilt_error if values is None else values
        i = int(np.argmax(values))
        return float(self.t[i]), float(values[i]), str(self.labels[i])


def settings_for(config: Path, *, tracking: str, rate_hz: float, **stream):
    """Return the node's settings of ``config`` with the tracking, rate and ``stream.*`` given."""
    params = load_parameters(config)
    params['tracking'] = tracking
    params['control_rate_hz'] = float(rate_hz)
    settings = build_settings(params)
    if stream:
        settings = replace(settings, stream=replace(settings.stream, **stream))
    return settings


def replay(
    name: str | Recording,
    *,
    tracking: str = 'stream',
    rate_hz: float = 500.0,
    delay_s: float = 0.0,
    phase_s: float = 0.0,
    lead_s: float = 0.3,
    span: tuple[float, float] | None = None,
    tail_s: float = 0.5,
    stream: dict | None = None,
    timing: bool = False,
    on_controller=None,
    batch_s: float = 0.0,
    latency_s: float = 0.0,
    late_every: int = 0,
    late_by: float = 0.75,
) -> Replay:
    """
    Replay one recording; return what was measured.

    :param tracking: ``'stream'`` or ``'point'``.
    :param rate_hz: the control rate.
    :param delay_s: ``stream.delay_s``.
    :param phase_s: the control cycles' offset from the servo periods (0: every cycle at a
        sample's stamp).
    :param lead_s: setpoints fed before the motion starts and after it ends (LinuxCNC streams
        its setpoints at rest too).
    :param span: ``(start, end)`` of the samples fed (s); default from ``lead_s`` before the
        motion to ``lead_s`` after it. The controller starts at rest on the first one.
    :param tail_s: control cycles run after the last setpoint (the stream ends, the head rests).
    :param stream: further ``stream.*`` settings (``StreamSettings`` field names).
    :param timing: measure each submit and step (perf_counter).
    :param on_controller: called with the controller once it is built (a test's probe).
    :param batch_s: setpoints arrive in batches this far apart (halsampler is read in 10 ms
        bursts), each setpoint with the first batch at or after its stamp (0: each at its stamp).
    :param latency_s: and this much later again (the transport).
    :param late_every: every this many control cycles one comes ``late_by`` periods late
        (the next on time again, as a timer's are: the periods it overran are skipped; 0:
        none): the cycles' own times are what the
        controller advances by, and the jerk is then judged from the commanded velocities over
        the real spacing (as a drive differentiating them sees it).
    """
    rec = load_recording(name) if isinstance(name, str) else name
    settings = settings_for(
        rec.config, tracking=tracking, rate_hz=rate_hz, delay_s=delay_s, **(stream or {})
    )
    head_xy = settings.axes == 'head_xy'
    if head_xy:
        machine = settings.machine
        mech = machine.head
        mapping = AxisMapping.for_head_xy(
            mech, tool_offset_m=machine.tool_offset, base_offset_m=machine.base_offset
        )
        ctl = FiveAxisController.from_settings(settings)
        limits = settings.five_axis_limits[0]
    else:
        mech = settings.mechanism
        mapping = AxisMapping.for_head(mech)
        ctl = SpindleHeadController.from_settings(settings)
        limits = settings.limits
    p = rec.period_s
    if span is None:
        first, last = rec.motion()
        span = (max(0.0, first - lead_s), last + lead_s)
    k0 = int(round(span[0] / p))
    k1 = min(len(rec.values), int(round(span[1] / p)) + 1)
    goals = [mapping.convert(v) for v in rec.values[k0:k1]]
    stamps = np.arange(k0, k1) * p
    arrivals = stamps + 0.0
    if batch_s > 0.0:
        arrivals = np.ceil(stamps / batch_s - 1e-9) * batch_s
    arrivals = arrivals + latency_s

    def target(g):
        return (
            machine.inverse((g.x, g.y, g.z), g.psi, g.theta)
            if head_xy
            else (mech.inverse_tuple(g.psi, g.theta, g.z))
        )

    ctl.start_at(target(goals[0]))
    if on_controller is not None:
        on_controller(ctl)
    dt = 1.0 / rate_hz
    n_cycles = int(math.floor((stamps[-1] - stamps[0] + tail_s) / dt))
    t_, tilt_, tip_, z_, q_, v_, a_, submit_, step_ = ([] for _ in range(9))
    rejected, rejection = 0, ''
    nxt = 1
    overrun = -1  # the last period a late cycle overran
    for c in range(1, n_cycles + 1):
        t = stamps[0] + c * dt + phase_s
        if late_every and c % late_every == 0:
            t += late_by * dt
            overrun = c + math.floor(late_by + 1e-9)
        elif c <= overrun:  # the periods a late cycle overran are skipped, as a timer's are
            continue
        while nxt < len(goals) and arrivals[nxt] <= t + 1e-12:
            g = goals[nxt]
            t0 = time.perf_counter() if timing else 0.0
            try:
                if head_xy:
                    ctl.submit((g.x, g.y, g.z), g.psi, g.theta, stamp_s=float(stamps[nxt]))
                else:
                    ctl.submit(g.psi, g.theta, g.z, stamp_s=float(stamps[nxt]))
            except GoalRejected as exc:  # as the node does: counted, the motion goes on
                rejected += 1
                rejection = rejection or str(exc)
            if timing:
                submit_.append(time.perf_counter() - t0)
            nxt += 1
        t0 = time.perf_counter() if timing else 0.0
        out = ctl.step(now_s=t)
        if timing:
            step_.append(time.perf_counter() - t0)
        ref = mapping.convert(rec.at(t - delay_s))
        t_.append(t)
        tilt_.append(math.hypot(out.psi - ref.psi, out.theta - ref.theta))
        if head_xy:
            tip_.append(math.dist(out.tip, (ref.x, ref.y, ref.z)))
            z_.append(abs(out.tip[2] - ref.z))
        else:
            z_.append(abs(out.z - ref.z))
        q_.append(out.state.position)
        v_.append(out.state.velocity)
        a_.append(out.state.acceleration)
    t_ = np.array(t_)
    q_, v_, a_ = np.array(q_), np.array(v_), np.array(a_)
    dt_ = np.diff(t_)
    jerk = np.diff(a_, axis=0) / dt_[:, None]
    # and as a drive that differentiates the commanded velocities sees it (bench/linuxcnc.py
    # does so over DDS): a command whose velocity and acceleration no jerk-limited motion joins
    # shows there, not in the accelerations
    mean_a = np.diff(v_, axis=0) / dt_[:, None]
    jerk_v = np.diff(mean_a, axis=0) / (0.5 * (dt_[1:] + dt_[:-1]))[:, None]
    use = {
        'v': float(np.max(np.abs(v_) / np.array(limits.max_velocity))),
        'a': float(np.max(np.abs(a_) / np.array(limits.max_acceleration))),
        'j': float(
            max(
                0.0 if late_every else np.max(np.abs(jerk) / np.array(limits.max_jerk)),
                np.max(np.abs(jerk_v) / np.array(limits.max_jerk)),
            )
        ),
        'finite': bool(np.isfinite(q_).all() and np.isfinite(v_).all() and np.isfinite(a_).all()),
    }
    lo = np.array([b[0] for b in ctl.joints.bounds])
    hi = np.array([b[1] for b in ctl.joints.bounds])
    use['bounds'] = bool(np.all(q_ >= lo) and np.all(q_ <= hi))
    tr = ctl.tracker
    counters = {
        'steps': tr.steps,
        'stream_ends': tr.stream_ends,
        'brakes': tr.brakes,
        'fallbacks': tr.fallbacks,
        'linear': tr.linear_cycles,
        'damped': tr.damped_cycles,
        'ruckig': tr.ruckig_cycles,
    }
    for extra in ('settles',):  # what newer trackers count, where they do
        if hasattr(tr, extra):
            counters[extra] = getattr(tr, extra)
    if hasattr(tr.reference, 'kinks'):
        counters['kinks'] = tr.reference.kinks
    events = [(t, k) for t, k in transitions(rec) if span[0] <= t <= span[1]]
    # the setpoints' joints, where the head reaches them or not (the lag bounds only need their
    # accelerations)
    if head_xy:
        joints = np.array(
            [machine.inverse((g.x, g.y, g.z), g.psi, g.theta, check=False) for g in goals]
        )
    else:
        joints = mech.inverse_batch(
            [g.psi for g in goals], [g.theta for g in goals], [g.z for g in goals]
        ).d
    if head_xy:

        def sensitivity(k):
            q = joints[k]
            base = machine.forward(q)
            cols = []
            for i in range(len(q)):
                h = 1e-7
                qh = np.array(q)
                qh[i] += h
                moved = machine.forward(qh, (base.psi, base.theta, base.z))
                cols.append(
                    (
                        np.array((*moved.tip, moved.psi, moved.theta))
                        - np.array((*base.tip, base.psi, base.theta))
                    )
                    / h
                )
            g = np.array(cols).T
            return g[3:5], g[0:3]

    else:

        def sensitivity(k):
            g = goals[k]
            inv = np.linalg.inv(mech.jacobian(g.psi, g.theta, g.z))
            return inv[0:2], None

    jerk_limits = np.array(limits.max_jerk)
    bounds = lag_bounds(joints, stamps, events, jerk_limits, sensitivity)

    def runs_of():
        return lag_runs(bounds, follower_lag(joints, stamps, jerk_limits), stamps, sensitivity)

    final = np.array(target(goals[-1]))
    return Replay(
        name=rec.name,
        tracking=tracking,
        rate_hz=rate_hz,
        delay_s=delay_s,
        t=t_,
        tilt_error=np.array(tilt_),
        tip_error=np.array(tip_) if head_xy else None,
        z_error=np.array(z_),
        labels=label_cycles(rec, t_, events),
        use=use,
        final_error_m=float(np.max(np.abs(q_[-1] - final))),
        at_rest=bool(np.all(v_[-1] == 0.0) and not ctl.moving),
        counters=counters,
        submit_s=np.array(submit_),
        step_s=np.array(step_),
        events=events,
        bounds=bounds,
        runs_of=runs_of,
        rejected=rejected,
        rejection=rejection,
    )


def lag_bounds(joints, stamps, events, jerk, sensitivity):
    """
    Return per transition the lag a jerk-limited follower cannot avoid: ``(t, kind, tilt, tip)``.

    At an acceleration step ``da`` of a joint's setpoints (mean acceleration over 3 to 8 servo
    periods after the transition less that before it), a follower limited to the jerk ``j`` that
    learns of the step when it happens can raise its own acceleration no faster than ``j t``:
    its velocity falls behind by ``da t - j t^2 / 2`` and its position by
    ``da t^2 / 2 - j t^3 / 6``
    until the velocity has caught up at ``t = 2 da / j``, where the lag peaks at
    ``2 da^3 / (3 j^2)`` (twice ``da^3 / (3 j^2)``, the lag at ``t = da / j`` when its acceleration
    has reached the step, and then it still lags in velocity by ``da^2 / (2 j)``). No causal
    follower does better; ruckig's time-optimal plan of the error to zero reaches this bound.
    The joints' lags (signed: against the step) are mapped to the tilt and, in head_xy, the tool
    tip through ``sensitivity(k)`` (the derivatives of psi, theta and of the tip with respect to
    the joints at sample ``k``), as if they peaked together.
    """
    p = float(stamps[1] - stamps[0])
    acc = np.diff(joints, 2, axis=0) / (p * p)  # acc[k] at sample k + 1
    out = []
    for t, kind in events:
        k = int(round((t - stamps[0]) / p))
        lo, hi = max(0, k - 9), min(len(acc), k + 8)
        if k - 4 <= lo or hi <= k + 3:
            continue
        start, end = k + 2, k - 3
        after, before = acc[start:hi], acc[lo:end]
        da = after.mean(axis=0) - before.mean(axis=0)
        lag = -np.sign(da) * 2.0 * np.abs(da) ** 3 / (3.0 * jerk**2)
        tilt_g, tip_g = sensitivity(k)
        tilt = float(np.linalg.norm(tilt_g @ lag))
        tip = None if tip_g is None else float(np.linalg.norm(tip_g @ lag))
        out.append((t, kind, tilt, tip))
    return out


def follower_lag(joints: np.ndarray, stamps: np.ndarray, jerk: np.ndarray) -> np.ndarray:
    """
    Return per sample the joints' lag (commanded less setpoint) of a time-optimal follower.

    Each servo period it takes the setpoint's state (position; velocity and acceleration from
    the neighbouring samples) and commands the first period of a ruckig plan of its error to
    zero at the jerk limit ``jerk`` (no velocity or acceleration limit, no control period of
    its own, no fit; where the setpoints jump so far that no plan is found, it is put back on
    them): a follower that learns of each acceleration step when it comes and answers
    it as fast as the jerk allows. At a step alone its lag peaks at :func:`lag_bounds`'
    ``2 da^3 / (3 j^2)``; where steps follow each other within a catch-up it lags as the
    steps together make it, which no formula of one step says.
    """
    import ruckig

    p = float(stamps[1] - stamps[0])
    n = joints.shape[1]
    otg = ruckig.Ruckig(n, p)
    inp, out = ruckig.InputParameter(n), ruckig.OutputParameter(n)
    inp.max_velocity = [1e3] * n
    inp.max_acceleration = [1e4] * n
    inp.max_jerk = [float(j) for j in jerk]
    inp.synchronization = ruckig.Synchronization.No
    inp.target_position = inp.target_velocity = inp.target_acceleration = [0.0] * n
    vel = np.gradient(joints, p, axis=0)
    acc = np.zeros_like(joints)
    acc[1:-1] = (joints[2:] - 2.0 * joints[1:-1] + joints[:-2]) / (p * p)
    lag = np.zeros_like(joints)
    f, fv, fa = joints[0].copy(), vel[0].copy(), acc[0].copy()
    for k in range(len(joints) - 1):
        e, ev, ea = f - joints[k], fv - vel[k], fa - acc[k]
        lag[k] = e
        if np.abs(e).max() > 1e-15 or np.abs(ev).max() > 1e-12 or np.abs(ea).max() > 1e-9:
            inp.current_position, inp.current_velocity = list(e), list(ev)
            inp.current_acceleration = list(ea)
            try:
                otg.update(inp, out)
            except ruckig.RuckigError:  # the setpoints jump (joints of poses beyond reach)
                e = ev = ea = np.zeros(n)  # no follower: on the setpoint again
            else:
                e = np.array(out.new_position)
                ev, ea = np.array(out.new_velocity), np.array(out.new_acceleration)
        f = joints[k] + p * (vel[k] + 0.5 * p * acc[k]) + e
        fv, fa = vel[k] + p * acc[k] + ev, acc[k] + ea
    lag[-1] = f - joints[-1]
    return lag


def lag_runs(bounds, lag: np.ndarray, stamps: np.ndarray, sensitivity) -> list:
    """
    Return the runs of transitions with the lag no jerk-limited follower avoids in each.

    A run is a chain of transitions each within :data:`RUN_GAP_S` of the one before; it lasts
    until :data:`EVENT_WINDOW_S` after its last. Its bound is the larger of its transitions'
    own (:func:`lag_bounds`, each step as if alone) and the largest lag of the time-optimal
    follower (:func:`follower_lag`) over the run, both mapped to the tilt and the tip by the
    sensitivity at the run's first transition; where the next run starts before it ends, the
    larger of the two runs' bounds is both's, since either's error is in the other's window
    (``g93.ngc`` at 1 kHz had a small run judged on the next one's error, 2.22 times its own
    bound): ``(start, end, kinds, tilt, tip or None)``.
    Judged per transition, a step's window held the lag its predecessor left, against its own
    bound alone (``steps.ngc``: six times its bound where the time-optimal follower is just as far
    off).
    """
    p = float(stamps[1] - stamps[0])
    chains: list[list] = []
    for b in bounds:
        if chains and b[0] - chains[-1][-1][0] <= RUN_GAP_S:
            chains[-1].append(b)
        else:
            chains.append([b])
    out = []
    for chain in chains:
        start, end = chain[0][0], chain[-1][0] + EVENT_WINDOW_S
        k = int(round((start - stamps[0]) / p))
        keep = (stamps >= start) & (stamps < end)
        tilt_g, tip_g = sensitivity(k)

        def bound(gain, column):  # the steps' own, or the follower's largest, mapped by gain
            follower = float(np.linalg.norm(lag[keep] @ gain.T, axis=1).max())
            return max(max(b[column] for b in chain), follower)

        tilt = bound(tilt_g, 2)
        tip = None if tip_g is None else bound(tip_g, 3)
        kinds = ', '.join(dict.fromkeys(b[1] for b in chain))
        out.append((start, end, kinds, tilt, tip))
    # overlapping runs share the larger bound, through a chain of overlaps (only neighbours
    # can overlap: a run starts RUN_GAP_S after the last transition of the one before)
    groups: list[list[int]] = []
    for i, run in enumerate(out):
        if groups and run[0] < out[groups[-1][-1]][1]:
            groups[-1].append(i)
        else:
            groups.append([i])
    for group in groups:
        tilt = max(out[i][3] for i in group)
        tip = None if out[group[0]][4] is None else max(out[i][4] for i in group)
        for i in group:
            out[i] = out[i][:3] + (tilt, tip)
    return out


# ---------------------------------------------------------------------- the table
def rms(x: np.ndarray) -> float:
    """Return the root mean square."""
    return float(np.sqrt(np.mean(np.square(x))))


def describe(r: Replay) -> str:
    """Return one table row and the per-transition maxima of a replay."""
    use = r.use
    held = (
        use['v'] <= 1 + 1e-9 and use['a'] <= 1 + 1e-9 and use['j'] <= 1 + 1e-9 and use['finite']
    ) and use['bounds']
    tip = (
        ''
        if r.tip_error is None
        else (f' | tip max {r.tip_error.max() * 1e3:8.4f} mm rms {rms(r.tip_error) * 1e3:8.4f} mm')
    )
    t_peak, _, where = r.peak()
    line = (
        f'{r.name:8s} {r.tracking:6s} {r.rate_hz:5.0f} Hz delay {r.delay_s * 1e3:3.1f} ms | '
        f'tilt max {r.tilt_error.max():8.2e} rms {rms(r.tilt_error):8.2e} rad{tip} | '
        f'v {use["v"]:.3f} a {use["a"]:.3f} j {use["j"]:.3f} {"held" if held else "EXCEEDED"} | '
        f'end {r.final_error_m:.1e} m {"rest" if r.at_rest else "MOVING"} | '
        f'peak {where} at {t_peak:.3f} s | '
        + ' '.join(f'{k}={v}' for k, v in r.counters.items())
        + (f' | {r.rejected} goals refused ({r.rejection})' if r.rejected else '')
    )
    kinds = r.by_kind()
    line += (
        '\n'
        + ' ' * 10
        + 'tilt max by transition: '
        + ', '.join(f'{k} {v:.1e}' for k, v in kinds.items())
    )
    if r.tip_error is not None:
        line += (
            '\n'
            + ' ' * 10
            + 'tip max by transition (mm): '
            + ', '.join(f'{k} {v * 1e3:.4f}' for k, v in r.by_kind(r.tip_error).items())
        )
    return line


def judge(rec: Recording, rate_hz: float, delay_s: float = 0.02, **late) -> list:
    """
    Return the verdicts on the issue's aims for one recording at one rate: ``(aim, ok, what)``.

    The runs: ``stream``, ``point`` (given 5 s after the last setpoint to arrive), ``stream``
    with ``stream.delay_s`` ``delay_s``, and ``stream`` and ``point`` with every
    :data:`LATE_EVERY`-th cycle three quarters of a period late (goals and limits judged).
    """
    stream = replay(rec, rate_hz=rate_hz, **late)
    # point's tool-space limits can be below LinuxCNC's axis limits: it may arrive later
    point = replay(rec, tracking='point', rate_hz=rate_hz, tail_s=5.0, **late)
    delayed = replay(rec, rate_hz=rate_hz, delay_s=delay_s, **late)
    # as a loaded machine runs them: every LATE_EVERY-th cycle late (live, a jerk check that
    # took the cycles as a period apart refused the goals of point mode; exact cycles hid it)
    late_cycles = dict(late, late_every=LATE_EVERY)
    stream_late = replay(rec, rate_hz=rate_hz, **late_cycles)
    point_late = replay(rec, tracking='point', rate_hz=rate_hz, tail_s=5.0, **late_cycles)
    out = []
    runs = (
        ('stream', stream),
        ('point', point),
        (f'delay {delay_s * 1e3:g} ms', delayed),
        ('stream, late cycles', stream_late),
        ('point, late cycles', point_late),
    )
    bad = [
        f'{label}: {k} {v:.3f}'
        for label, r in runs
        for k, v in r.use.items()
        if k in ('v', 'a', 'j') and v > 1 + 1e-9
    ]
    bad += [f'{label}: non-finite' for label, r in runs if not r.use['finite']]
    bad += [f'{label}: outside the stroke' for label, r in runs if not r.use['bounds']]
    bad += [f'{label}: not at rest on the end' for label, r in runs if not r.at_rest]
    refused = [f'{label}: {r.rejected} ({r.rejection})' for label, r in runs if r.rejected]
    out.append(('every goal accepted', not refused, '; '.join(refused) or 'every run'))
    out.append(('limits held, at rest on the end', not bad, '; '.join(bad) or 'every run'))
    ratio_max = point.tilt_error.max() / max(stream.tilt_error.max(), 1e-300)
    ratio_rms = rms(point.tilt_error) / max(rms(stream.tilt_error), 1e-300)
    out.append(
        (
            'stream at least 20 times below point',
            ratio_max >= 20.0 and ratio_rms >= 20.0,
            f'max {stream.tilt_error.max():.2e} against {point.tilt_error.max():.2e} rad '
            f'({ratio_max:.1f} times), rms {ratio_rms:.1f} times',
        )
    )
    ratios = stream.run_ratios()
    worst = max(ratios, key=lambda e: e[2] / e[3], default=None)
    over = [e for e in ratios if e[2] > 2.0 * e[3]]
    alone = max((m / b for _, _, m, b in stream.event_ratios()), default=0.0)
    out.append(
        (
            'every run of transitions within 2 times its lag bound',
            not over,
            'no transition judged'
            if worst is None
            else f'{len(ratios)} judged, {len(over)} over; the worst ({worst[1]}) at '
            f'{worst[0]:.3f} s: {worst[2]:.2e} rad, {worst[2] / worst[3]:.2f} times its bound '
            f'{worst[3]:.2e} (each transition against its own step alone: up to {alone:.2f})',
        )
    )
    peak_t, peak, where = delayed.peak()
    out.append(
        (
            f'with stream.delay_s {delay_s * 1e3:g} ms within 1e-4 rad',
            peak <= 1e-4,
            f'max {peak:.2e} rad ({where} at {peak_t:.3f} s)'
            + (
                ''
                if delayed.tip_error is None
                else f', tip max {delayed.tip_error.max() * 1e3:.4f} mm'
            ),
        )
    )
    return out


def load(name: str, config: Path | None = None) -> Recording:
    """Return a recording by name (test/data) or record a program given as a path."""
    path = Path(name)
    if name in PROGRAMS and not path.is_file():
        return load_recording(name)
    if not path.is_file():
        raise SystemExit(
            f'replay: {name}: neither a recording ({", ".join(PROGRAMS)}) nor a program file'
        )
    return record_program(path, config or REPO / 'config' / 'pm1.yaml')


def main() -> int:
    """Print the replay table, or the aims' verdicts (exit code 1 where one is missed)."""
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[1])
    parser.add_argument(
        '--programs',
        nargs='*',
        default=list(PROGRAMS),
        help='recordings by name, or programs (.ngc paths) to run on LinuxCNC first',
    )
    parser.add_argument(
        '--config',
        type=Path,
        default=None,
        help='the parameter file for programs given as paths (default config/pm1.yaml)',
    )
    parser.add_argument('--rates', nargs='*', type=float, default=[500.0, 1000.0])
    parser.add_argument('--modes', nargs='*', default=['stream', 'point'])
    parser.add_argument('--delays', nargs='*', type=float, default=[0.0, 0.002])
    parser.add_argument('--events', action='store_true', help='list the transitions found')
    parser.add_argument(
        '--judge', action='store_true', help="the aims' verdicts per program and rate"
    )
    parser.add_argument(
        '--batch-s',
        type=float,
        default=0.0,
        help='setpoints arrive in bursts this far apart (halsampler: 0.01), 0: each at its stamp',
    )
    parser.add_argument('--latency-s', type=float, default=0.0, help='and this much later again')
    args = parser.parse_args()
    late = {'batch_s': args.batch_s, 'latency_s': args.latency_s}
    missed = 0
    for name in args.programs:
        try:
            rec = load(name, args.config)
        except RuntimeError as exc:
            print(f'replay: {exc}', file=sys.stderr)
            return 1
        if args.events:
            for t, kind in transitions(rec):
                print(f'  {rec.name} {t:8.3f} s {kind}')
        if args.judge:
            for rate in args.rates:
                for aim, ok, what in judge(rec, rate, **late):
                    missed += not ok
                    verdict = 'met   ' if ok else 'MISSED'
                    print(f'{rec.name:8s} {rate:5.0f} Hz {verdict} {aim}: {what}', flush=True)
            continue
        for rate in args.rates:
            for mode in args.modes:
                for delay in args.delays if mode == 'stream' else [0.0]:
                    r = replay(rec, tracking=mode, rate_hz=rate, delay_s=delay, **late)
                    print(describe(r))
    return 1 if missed else 0


if __name__ == '__main__':
    sys.exit(main())
