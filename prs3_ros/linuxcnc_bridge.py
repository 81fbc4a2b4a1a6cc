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
``prs3_linuxcnc``: LinuxCNC's servo-period setpoints as the head node's stamped goals.

Where the lines come from:

* ``--program PATH.ngc``: the bridge runs LinuxCNC itself: the sim machine in ``linuxcnc/``
  (``--machine``), in a private run directory, as the unprivileged ``$PRS3_CNC_USER``
  (``prs3cnc``, created) when started as root (LinuxCNC refuses root), one run per machine
  (``flock /tmp/prs3_run_sim.lock``, as ``linuxcnc/run_sim.sh``). It waits until the node
  publishes its pose (so the whole program is followed), starts LinuxCNC, attaches
  ``stdbuf -oL halsampler -t`` as soon as the sampler exists, and ends when LinuxCNC has run the
  program and shut down.
* neither: ``halsampler -t`` attached to a LinuxCNC already running (as ``$PRS3_CNC_USER`` when
  root); it ends when halsampler does.
* ``--stdin``: halsampler lines on standard input (``halsampler -t | prs3_linuxcnc --stdin``).

Every sample becomes one stamped goal, published as it is read: ``pose_goal`` (``axes: head``:
A, B the tilt, Z the height) or ``tool_goal`` (``axes: head_xy``: X, Y, Z the tool tip in the
machine frame, A, B the tool axis), per ``--config`` (the node's parameter YAML). Parsing, units,
the Z origin, lost samples, the backlog and the sample clock are
:class:`prs3_ros.linuxcnc.SampleStream`'s; arrival times are read on the node's ROS clock, so the
stamps are on the clock the node tracks by. Not published (counted): the backlog the FIFO held
when halsampler attached (old samples delivered at a million lines a second), samples before the
clock is anchored (their stamps would be arrival times), and samples that arrive later than
``--max-latency-s`` (0.25 s) after their stamp (a reader that fell that far behind: the node
would replace such stamps by arrival times, and by then it has ended the stream). Later samples
within that are published with their own stamps: after a stall the node gets what it missed.

``--compensate`` (``axes: head``, with ``--program``): the way back. The node's
``parasitic_offset`` is fed, negated, into LinuxCNC's X/Y external offsets through
``linuxcnc/eoffset_feeder.py`` (optionally predicted ``--lead-s`` ahead), and the sampler
records the applied offsets too, so the summary can tell the program's X/Y from the offset.

``/diagnostics`` (status ``<node>: linuxcnc``, 2 Hz): program state, sample rate, samples,
published, lost (index gaps, FIFO overruns), dropped (backlog, unanchored, late), clock drift
(ppm), latency, backlog drained, re-anchors, offsets fed. At the end one summary line (samples,
lost, the tilt error between the node's ``platform_pose`` (head) or ``tcp_pose`` (head_xy, and
the tip error) and LinuxCNC's own setpoint interpolated at the pose's stamp) and the exit code:
0 when the program has run (or the input ended), 1 with the reason when LinuxCNC failed, 2 for
a bad configuration or argument, 3 when the program ran but the node refused some of its goals
(the head's ``goals_rejected`` on ``/diagnostics`` rose during the run; the summary says how many
and the node's latest reason): LinuxCNC's axis limits are a box, and the head does not reach every
corner of it (at the ends of the Z range only a few degrees of tilt).
"""

from __future__ import annotations

import argparse
import array
import collections
import configparser
import dataclasses
import fcntl
import json
import math
import os
from pathlib import Path
import shutil
import signal
import subprocess
import sys
import tempfile
import threading
import time
from typing import Sequence

from diagnostic_msgs.msg import DiagnosticArray
from geometry_msgs.msg import PoseStamped
from rclpy.node import Node
from rclpy.qos import QoSProfile, ReliabilityPolicy

from . import conversions as conv
from .config import build_settings
from .linuxcnc import (
    AxisMapping,
    DEG_RAD,
    INCH_M,
    linuxcnc_missing,
    MM_M,
    SampleFormat,
    SampleStream,
    SampleStreamSettings,
)
from .parameters import ConfigError, load_parameters
from .realtime import make_realtime
from .runtime import EXIT_CONFIG, run, split_ros_args
from .signals import STOP
from .status import ERROR, OK, Status, WARN

NODE_NAME = 'prs3_linuxcnc'
LOCK_PATH = '/tmp/prs3_run_sim.lock'
"""The lock ``linuxcnc/run_sim.sh`` takes: LinuxCNC runs once per machine."""
MACHINE_FILES = ('prs3_head.ini', 'prs3_sampler.hal', 'prs3_head.tbl', 'run_program.py')
FEEDER = 'eoffset_feeder.py'
READER = 'sampler_reader.py'
"""The sampler FIFO reader polled every millisecond (halsampler waits 10 ms when it is empty)."""
#: Bytes one read of the samples takes at most (a pipe's default capacity): a read that fills
#: them had more waiting behind it.
READ_BYTES = 1 << 16
READERS = ('auto', 'hal', 'halsampler')
READER_TEXT = {'hal': f'{READER} every 1 ms', 'halsampler': 'halsampler -t (10 ms bursts)'}
DEFAULT_TOOL_LENGTH_M = 0.12
"""The tool the head-mode tip error is measured at when the config sets none (m)."""
EXIT_FAILED = 1
#: The program ran, but the node refused some of its goals (beyond the head's workspace or
#: limits, where LinuxCNC's axis box allows what the head cannot reach): the head did not
#: follow the program there.
EXIT_NOT_FOLLOWED = 3
HEAD_STATUS = ': spindle head'
#: The goals refused are taken from a head status stamped this long after the last sample
#: (plus ``--max-latency-s``): the head has taken and judged the last goals by then (s).
HEAD_STATUS_AFTER_S = 0.2


def default_machine_dir() -> Path | None:
    """Return the sim machine's folder: the installed share/prs3_ros/linuxcnc, else the repo's."""
    candidates = []
    try:
        from ament_index_python.packages import get_package_share_directory

        candidates.append(Path(get_package_share_directory('prs3_ros')) / 'linuxcnc')
    except (ImportError, LookupError, OSError):
        pass
    candidates.append(Path(__file__).resolve().parents[1] / 'linuxcnc')
    for path in candidates:
        if (path / 'prs3_head.ini').is_file():
            return path
    return None


def read_ini(path: Path) -> configparser.ConfigParser:
    """
    Read a LinuxCNC INI (repeated keys such as HALFILE: the last one wins).

    Raises :class:`ConfigError` (parameter ``--ini``) for a file that is no INI.
    """
    ini = configparser.ConfigParser(strict=False, interpolation=None, inline_comment_prefixes=None)
    ini.optionxform = str  # keys as written
    try:
        ini.read(path)
    except (configparser.Error, UnicodeDecodeError) as exc:
        raise ConfigError(f'{path}: not a LinuxCNC INI: {exc}', parameter='--ini') from None
    return ini


def ini_units(ini: configparser.ConfigParser) -> tuple[float, float, float]:
    """Return ``(servo period s, linear unit m, angular unit rad)`` of a LinuxCNC INI."""
    text = ini.get('EMCMOT', 'SERVO_PERIOD', fallback='1000000')
    try:
        period_ns = float(text)
    except ValueError:
        period_ns = math.nan
    if not (math.isfinite(period_ns) and period_ns > 0.0):
        raise ConfigError(
            f'[EMCMOT]SERVO_PERIOD {text!r} is not a positive number of nanoseconds',
            parameter='--ini',
        )
    linear = ini.get('TRAJ', 'LINEAR_UNITS', fallback='mm').strip().lower()
    angular = ini.get('TRAJ', 'ANGULAR_UNITS', fallback='degree').strip().lower()
    units = {'mm': MM_M, 'metric': MM_M, 'inch': INCH_M, 'in': INCH_M, 'imperial': INCH_M}
    if linear not in units:
        raise ConfigError(f'[TRAJ]LINEAR_UNITS {linear!r} is not mm or inch', parameter='--ini')
    if angular not in ('degree', 'deg', 'degrees'):
        raise ConfigError(f'[TRAJ]ANGULAR_UNITS {angular!r} is not degree', parameter='--ini')
    return period_ns * 1e-9, units[linear], DEG_RAD


# ---------------------------------------------------------------------- the comparison
def tracking_errors(
    samples: dict, poses: dict, *, head_xy: bool, tool_length_m: float, delay_s: float = 0.0
) -> dict[str, float]:
    """
    Compare the node's poses with LinuxCNC's setpoints at the same stamps (numpy, no ROS).

    ``samples``: arrays ``stamp_ns``, ``psi``, ``theta``, ``z`` (SI, the mapped setpoint), and
    for head_xy ``tip_x``, ``tip_y``, ``tip_z``; for head mode ``X``, ``Y`` (LinuxCNC's X/Y
    setpoints, m) and, when sampled, ``eoffset_x``, ``eoffset_y`` (the applied external
    offsets, m). ``poses``: arrays ``stamp_ns``, ``x``, ``y``, ``z`` (platform_pose position or
    tcp_pose tip) and ``ax``, ``ay``, ``az`` (the tool axis). Poses before the first and after
    the last sample are skipped; the setpoint is interpolated linearly between the samples'
    stamps. Returns the counts and max/rms of the tilt error (rad) and of the tip error (m): in
    head_xy the tip against the programmed tip; in head mode the tip of a tool of
    ``tool_length_m`` at LinuxCNC's X/Y plus the node's platform pose against the programmed
    tip (X/Y without the external offsets, the programmed tilt and height, no parasitic motion),
    and ``xy_residual_*``: the parasitic x, y the external offsets left uncorrected.
    ``delay_s``: the node's ``stream.delay_s``, by which it follows the stream late on purpose:
    the tilt (and in head_xy the tip, every joint being the node's) is compared with the
    setpoint that much before the pose's stamp; in head mode the tip is not (LinuxCNC moves X/Y
    on time: the head's lag is a tip error there).
    """
    import numpy as np

    out = {'poses_compared': 0}
    s_ns = np.asarray(samples['stamp_ns'], dtype=np.int64)
    shift = round(delay_s * 1e9)
    p_ns = np.asarray(poses['stamp_ns'], dtype=np.int64)
    if len(s_ns) < 2 or len(p_ns) == 0:
        return out
    order = np.argsort(s_ns, kind='stable')
    s_ns = s_ns[order]
    keep = (p_ns - shift >= s_ns[0]) & (p_ns <= s_ns[-1])
    if not keep.any():
        return out
    t0 = s_ns[0]
    ts = (s_ns - t0) * 1e-9
    tp = (p_ns[keep] - t0) * 1e-9
    th = tp - shift * 1e-9  # where the head's setpoint is followed

    def ref(name, at=None):
        at = tp if at is None else at
        return np.interp(at, ts, np.asarray(samples[name], dtype=float)[order])

    ax, ay, az = (np.asarray(poses[k], dtype=float)[keep] for k in ('ax', 'ay', 'az'))
    norm = np.sqrt(ax * ax + ay * ay + az * az)
    ax, ay, az = ax / norm, ay / norm, az / norm
    psi = np.arctan2(-ay, np.hypot(ax, az))
    theta = np.arctan2(ax, az)
    psi_ref, theta_ref = ref('psi', th), ref('theta', th)
    tilt = np.hypot(psi - psi_ref, theta - theta_ref)
    position = [np.asarray(poses[k], dtype=float)[keep] for k in ('x', 'y', 'z')]
    if head_xy:
        tip = np.stack(position, axis=1)
        tip_ref = np.stack([ref('tip_x', th), ref('tip_y', th), ref('tip_z', th)], axis=1)
    else:
        # the tip at each stamp against the programmed tip at that stamp, the delay included:
        # LinuxCNC moves X/Y on time, so a head that follows late puts the tip off by it
        length = float(tool_length_m)
        psi_tip, theta_tip = ref('psi'), ref('theta')
        axis_ref = np.stack(
            [
                np.sin(theta_tip) * np.cos(psi_tip),
                -np.sin(psi_tip),
                np.cos(theta_tip) * np.cos(psi_tip),
            ],
            axis=1,
        )
        X, Y = ref('X'), ref('Y')
        ex = ref('eoffset_x') if 'eoffset_x' in samples else 0.0
        ey = ref('eoffset_y') if 'eoffset_y' in samples else 0.0
        tip = np.stack(
            [X + position[0], Y + position[1], position[2]], axis=1
        ) - length * np.stack([ax, ay, az], axis=1)
        tip_ref = np.stack([X - ex, Y - ey, ref('z')], axis=1) - length * axis_ref
        # what is left of the parasitic x, y on the tool: the external offset LinuxCNC applied
        # plus the node's parasitic offset at that stamp (without offsets: the parasitic offset)
        residual = np.hypot(ex + position[0], ey + position[1])
        out.update(
            xy_residual_max_m=float(residual.max()),
            xy_residual_rms_m=float(np.sqrt(np.mean(residual * residual))),
        )
    tip_err = np.linalg.norm(tip - tip_ref, axis=1)
    worst = int(np.argmax(tilt))
    out.update(
        poses_compared=int(keep.sum()),
        tilt_max_rad=float(tilt.max()),
        tilt_rms_rad=float(np.sqrt(np.mean(tilt * tilt))),
        tilt_max_at_s=float(tp[worst]),
        tip_max_m=float(tip_err.max()),
        tip_rms_m=float(np.sqrt(np.mean(tip_err * tip_err))),
        tip_max_at_s=float(tp[int(np.argmax(tip_err))]),
    )
    return out


def summary_line(name: str, counts: dict, errors: dict, *, head_xy: bool) -> str:
    """Return the one-line summary: samples, lost, what was not published, the errors."""
    c = counts
    text = (
        f'{NODE_NAME}: {name}: {c["samples"]} samples, {c["lost"]} lost, '
        f'{c["published"]} published ({c["backlog_dropped"]} backlog, '
        f'{c["unanchored_dropped"]} before the clock anchored, {c["late_dropped"]} late, '
        f'{c["backstep_dropped"]} stamped before the last published: not published)'
    )
    if errors.get('poses_compared'):
        what = 'tcp_pose' if head_xy else 'platform_pose'
        text += (
            f'; tilt error max {errors["tilt_max_rad"]:.2e} rad, rms {errors["tilt_rms_rad"]:.2e}'
            f' rad over {errors["poses_compared"]} {what}; tip error max '
            f'{errors["tip_max_m"] * 1e3:.4f} mm, rms {errors["tip_rms_m"] * 1e3:.4f} mm'
        )
        if not head_xy:
            length = errors.get('tool_length_m', DEFAULT_TOOL_LENGTH_M)
            text += f' (tool {length * 1e3:g} mm, X/Y {c.get("xy", "as programmed")})'
        if errors.get('delay_s'):
            late = errors['delay_s'] * 1e3
            text += f'; against the setpoints {late:g} ms earlier (stream.delay_s)'
    else:
        text += '; no pose of the node to compare'
    if c.get('goals_refused'):
        text += f'; {c["goals_refused"]} goals refused by the node ({c.get("refusal") or "?"})'
    elif 'goals_refused' in c and c['goals_refused'] is None:
        text += "; the head's status not heard (goals refused: unknown)"
    return text


class HeadRefusals:
    """
    The goals the head in one namespace refused, from its ``/diagnostics`` status.

    The head's status (``<node>: spindle head``, the node in ``namespace``) counts its refused
    goals (``goals_rejected``) and names the latest reason (``goal_rejected``) for a while after
    it. Per status name, what the count rose by after the first count heard: what a node refused
    before is not the program's, a second head's old count is not added in, and a node that
    restarts (its count falls) counts from zero again.
    """

    def __init__(self, namespace: str) -> None:
        self.namespace = namespace.rstrip('/') or '/'
        self._last: dict[str, int] = {}  # per status name: its latest count
        self.count = 0
        self.reason = ''
        self.stamp_ns = 0  # of the newest head status heard

    @property
    def heard(self) -> bool:
        """Tell whether a head status in the namespace has been heard."""
        return bool(self._last)

    def take(self, stamp_ns: int, name: str, values: dict[str, str]) -> bool:
        """Take one status; True when it is the head's."""
        if not name.endswith(HEAD_STATUS):
            return False
        path = name[: -len(HEAD_STATUS)]
        if (path.rsplit('/', 1)[0] or '/') != self.namespace:
            return False
        try:
            count = int(values['goals_rejected'])
        except (KeyError, ValueError):
            return False
        last = self._last.get(name)
        self._last[name] = count
        if last is not None and count != last:
            self.count += count - last if count > last else count
        if self.count and 'goal_rejected' in values:
            self.reason = values['goal_rejected']
        self.stamp_ns = max(self.stamp_ns, stamp_ns)
        return True


class _Columns:
    """Named columns of numbers that grow without allocating a Python object per value."""

    def __init__(self, names: Sequence[str], typecodes: dict[str, str] | None = None) -> None:
        codes = typecodes or {}
        self.data = {name: array.array(codes.get(name, 'd')) for name in names}

    def add(self, *values) -> None:
        for column, value in zip(self.data.values(), values):
            column.append(value)

    def __len__(self) -> int:
        return len(next(iter(self.data.values())))

    def copy(self) -> dict:
        return {name: array.array(col.typecode, col) for name, col in self.data.items()}


# ---------------------------------------------------------------------- LinuxCNC's processes
class CncError(RuntimeError):
    """LinuxCNC or one of its helpers failed; the message says which and why."""


class CncRun:
    """
    LinuxCNC and its HAL helpers, as ``linuxcnc/run_sim.sh`` runs them (one run per machine).

    :param machine_dir: the sim machine's folder (``prs3_head.ini`` and its files).
    :param program: the G-code program (any readable path), None to attach to a running one.
    :param compensate: start the external-offset feeder, sample the applied offsets too.
    :param linear_unit_m: the machine's linear unit (``[TRAJ]LINEAR_UNITS``), m: the feeder
        scales its counts by it (inches on an inch machine).
    """

    def __init__(
        self,
        machine_dir: Path | None,
        program: Path | None,
        *,
        compensate: bool,
        realtime_priority: int = 0,
        reader: str = 'auto',
        linear_unit_m: float = MM_M,
    ) -> None:
        if reader not in READERS:
            raise ValueError(f'reader {reader!r}: one of {", ".join(READERS)}')
        self.reader = reader
        self.realtime_priority = realtime_priority
        self.machine_dir = machine_dir
        self.program = program
        self.compensate = compensate
        self.linear_unit_m = float(linear_unit_m)  # the machine's, for the offset feeder's scale
        self.state = 'not started'
        self.output: collections.deque[str] = collections.deque(maxlen=200)
        self.rundir: Path | None = None
        self.cnc: subprocess.Popen | None = None
        self.sampler: subprocess.Popen | None = None
        self.feeder: subprocess.Popen | None = None
        self._lock = None
        self._threads: list[threading.Thread] = []
        self.as_user: list[str] = []
        self.user = ''
        self.returncode: int | None = None
        self.started_at = self.sampler_at = None  # time.monotonic()
        self.reader_used = ''
        self._reader_dir: Path | None = None
        self.program_started_at = None

    # ------------------------------------------------------------------ who and where
    def _user(self) -> None:
        if os.geteuid() == 0:
            self.user = os.environ.get('PRS3_CNC_USER', 'prs3cnc')
            if subprocess.run(['id', '-u', self.user], capture_output=True).returncode != 0:
                made = subprocess.run(
                    [
                        'useradd',
                        '--system',
                        '--create-home',
                        '--shell',
                        '/usr/sbin/nologin',
                        self.user,
                    ],
                    capture_output=True,
                    text=True,
                )
                if made.returncode != 0:
                    raise CncError(f'cannot create user {self.user}: {made.stderr.strip()}')
            self.as_user = [
                'setpriv',
                f'--reuid={self.user}',
                f'--regid={self.user}',
                '--init-groups',
                '--',
            ]
        else:
            import pwd

            self.user = pwd.getpwuid(os.geteuid()).pw_name

    def _env(self) -> list[str]:
        home = str(self.rundir) if self.rundir is not None else '/tmp'
        env = [
            'env',
            '-i',
            'PATH=/usr/sbin:/usr/bin:/sbin:/bin',
            f'HOME={home}',
            f'USER={self.user}',
            f'LOGNAME={self.user}',
            'LANG=C.UTF-8',
        ]
        if self.rundir is not None:
            env += [
                f'PRS3_PROGRAM={self.rundir / "program.ngc"}',
                'PRS3_WAIT_READER_S=30',
                f'PRS3_TIMEOUT_S={os.environ.get("PRS3_TIMEOUT_S", "300")}',
                f'PRS3_SETTLE_S={os.environ.get("PRS3_SETTLE_S", "0.3")}',
                f'PRS3_PAUSE_S={os.environ.get("PRS3_PAUSE_S", "0.5")}',
            ]
        return env

    def lock(self, stop: threading.Event, wait_s: float) -> None:
        """Take the lock that lets one LinuxCNC run per machine (waiting up to ``wait_s``)."""
        handle = open(LOCK_PATH, 'a')
        try:
            os.chmod(LOCK_PATH, 0o666)
        except OSError:
            pass
        deadline = time.monotonic() + wait_s
        while True:
            try:
                fcntl.flock(handle, fcntl.LOCK_EX | fcntl.LOCK_NB)
                break
            except BlockingIOError:
                if stop.is_set() or time.monotonic() > deadline:
                    handle.close()
                    raise CncError(f'another LinuxCNC run holds {LOCK_PATH}') from None
                self.state = 'waiting for another LinuxCNC run'
                time.sleep(0.2)
        self._lock = handle
        # a LinuxCNC that is still shutting down (the last run's) is given a while to end
        settle = time.monotonic() + 15.0
        while os.path.exists('/tmp/linuxcnc.lock'):
            alive = subprocess.run(['pgrep', '-x', 'linuxcncsvr'], capture_output=True)
            if alive.returncode != 0:
                try:
                    os.remove('/tmp/linuxcnc.lock')  # stale, from a run that was killed
                except FileNotFoundError:
                    pass
                break
            if stop.is_set() or time.monotonic() > settle:
                raise CncError('another LinuxCNC is running (/tmp/linuxcnc.lock)')
            self.state = 'waiting for the last LinuxCNC to shut down'
            time.sleep(0.2)

    def _prepare(self) -> Path:
        """Copy the machine and the program into a fresh run directory LinuxCNC's user owns."""
        rundir = Path(tempfile.mkdtemp(prefix='prs3_cnc.', dir='/tmp'))
        self.rundir = rundir
        for name in MACHINE_FILES + ((FEEDER,) if self.compensate else ()):
            shutil.copy2(self.machine_dir / name, rundir / name)
        if (self.machine_dir / READER).is_file():
            shutil.copy2(self.machine_dir / READER, rundir / READER)
        shutil.copyfile(self.program, rundir / 'program.ngc')
        # the program's sibling .ngc files: the subroutines it may call by name (the INI's
        # SUBROUTINE_PATH); an unreadable one cannot be one
        subroutines = rundir / 'subroutines'
        subroutines.mkdir()
        for sibling in Path(self.program).resolve().parent.glob('*.ngc'):
            if sibling.is_file() and os.access(sibling, os.R_OK):
                shutil.copyfile(sibling, subroutines / sibling.name)
        os.chmod(rundir / 'run_program.py', 0o755)  # LinuxCNC execs its DISPLAY
        if self.compensate:
            # the applied external offsets, sampled beside the joints: the summary can then
            # tell the program's X/Y from the offset
            hal = rundir / 'prs3_sampler.hal'
            text = hal.read_text()
            if 'cfg=fffffs\n' not in text:
                raise CncError(f'{hal.name}: no "cfg=fffffs" line to add the offsets to')
            text = text.replace('cfg=fffffs\n', 'cfg=fffffsff\n')
            text += (
                'net prs3:eoffset-x-applied axis.x.eoffset => sampler.0.pin.6\n'
                'net prs3:eoffset-y-applied axis.y.eoffset => sampler.0.pin.7\n'
            )
            hal.write_text(text)
        if os.geteuid() == 0:
            for path in [rundir, *rundir.rglob('*')]:
                shutil.chown(path, self.user, self.user)
        os.chmod(rundir, 0o755)
        return rundir

    def _pump_output(self) -> None:
        """Keep LinuxCNC's output (the runner's progress lines set :attr:`state`)."""
        for raw in self.cnc.stdout:
            line = raw.decode(errors='replace').rstrip()
            self.output.append(line)
            if line.startswith('run_program: homed'):
                self.state = 'homed'
            elif line.startswith('run_program: running'):
                self.state = 'running'
                self.program_started_at = time.monotonic()
            elif line.startswith('run_program: paused'):
                self.state = 'paused'  # a program stop, resumed by the runner
            elif line.startswith('run_program: resumed'):
                self.state = 'running'
            elif line.startswith('run_program: done'):
                self.state = 'done'
            elif line.startswith('run_program: error'):
                self.state = 'error'

    def _start_thread(self, target) -> None:
        thread = threading.Thread(target=target, daemon=True)
        thread.start()
        self._threads.append(thread)

    # ------------------------------------------------------------------ start and end
    def start(self, stop: threading.Event, *, lock_wait_s: float = 600.0):
        """
        Start LinuxCNC (with a program) or only halsampler; return halsampler's stdout.

        Raises :class:`CncError` when anything fails (with LinuxCNC's last words).
        """
        self._user()
        env_prefix = []
        if self.program is not None:
            self.state = 'waiting for the LinuxCNC lock'
            self.lock(stop, lock_wait_s)
            self._prepare()
            env_prefix = self._env()
            self.state = 'starting LinuxCNC'
            self.started_at = time.monotonic()
            self.cnc = subprocess.Popen(
                [
                    *self._normal(),
                    *self.as_user,
                    *env_prefix,
                    'linuxcnc',
                    '-r',
                    str(self.rundir / MACHINE_FILES[0]),
                ],
                cwd=self.rundir,
                stdout=subprocess.PIPE,
                stderr=subprocess.STDOUT,
                stdin=subprocess.DEVNULL,
                start_new_session=True,
            )
            self._start_thread(self._pump_output)
            self._wait_for_sampler(stop)
            self._servo_thread_priority()
        else:
            env_prefix = self._env()
        reader = self._reader_command([*self.as_user, *env_prefix])
        self.sampler_at = time.monotonic()
        self.sampler = subprocess.Popen(
            [*self._chrt(), *self.as_user, *env_prefix, *reader],
            stdout=subprocess.PIPE,
            stderr=subprocess.PIPE,
            stdin=subprocess.DEVNULL,
            bufsize=0,
            start_new_session=True,
        )
        self._start_thread(self._pump_reader_errors)
        if self.compensate:
            self.feeder = subprocess.Popen(
                [
                    *self._normal(),
                    *self.as_user,
                    *env_prefix,
                    '/usr/bin/python3',
                    str(self.rundir / FEEDER),
                    # an inch machine's offsets are in inches: the counts' scale follows
                    f'--linear-unit-m={self.linear_unit_m!r}',
                ],
                stdin=subprocess.PIPE,
                stdout=subprocess.DEVNULL,
                stderr=subprocess.DEVNULL,
                text=True,
                bufsize=1,
                start_new_session=True,
            )
        if self.program is None:
            self.state = 'attached'
        return self.sampler.stdout

    def _pump_reader_errors(self) -> None:
        """Keep what the reader says on stderr (its refusals, a traceback) for the last words."""
        for raw in self.sampler.stderr:
            line = raw.decode(errors='replace').rstrip()
            if line:
                self.output.append(f'reader: {line}')

    def _reader_command(self, prefix: list[str]) -> list[str]:
        """
        Return the command that prints the sampler's lines: the 1 ms reader, else halsampler.

        ``auto`` takes :data:`READER` (LinuxCNC's ``hal`` module on the system Python) where it
        runs, halsampler (samples in 10 ms bursts) where it does not, and says which. The probe
        runs as the reader will (``prefix``: LinuxCNC's user and environment).
        """
        choice = self.reader
        script = None
        if choice != 'halsampler':
            script = self._reader_script()
            usable = script is not None and self._hal_importable(prefix)
            if not usable:
                if choice == 'hal':
                    raise CncError(
                        f'--reader hal: no {READER}, or no hal module in /usr/bin/python3'
                    )
            choice = 'hal' if usable else 'halsampler'
        self.reader_used = choice
        if choice == 'halsampler':
            self.output.append('reading the sampler with halsampler -t (10 ms bursts)')
            stdbuf = ['/usr/bin/stdbuf', '-oL'] if os.path.exists('/usr/bin/stdbuf') else []
            return [*stdbuf, 'halsampler', '-t']
        return ['/usr/bin/python3', '-u', str(script)]

    @staticmethod
    def _hal_importable(prefix: list[str]) -> bool:
        """Return whether ``/usr/bin/python3`` imports LinuxCNC's ``hal`` as ``prefix`` runs it."""
        try:
            done = subprocess.run(
                [*prefix, '/usr/bin/python3', '-c', 'import hal'],
                capture_output=True,
                stdin=subprocess.DEVNULL,
                timeout=30.0,
            )
        except (OSError, subprocess.SubprocessError):
            return False
        return done.returncode == 0

    def _reader_script(self) -> Path | None:
        """Return the reader where LinuxCNC's user can read it (the run directory), or None."""
        if self.rundir is not None and (self.rundir / READER).is_file():
            return self.rundir / READER
        source = self.machine_dir / READER if self.machine_dir is not None else None
        if source is None or not source.is_file():
            return None
        folder = Path(tempfile.mkdtemp(prefix='prs3_reader.', dir='/tmp'))
        os.chmod(folder, 0o755)
        shutil.copyfile(source, folder / READER)
        os.chmod(folder / READER, 0o644)
        self._reader_dir = folder
        return folder / READER

    def _normal(self) -> list[str]:
        """Return the prefix that starts a child at normal scheduling (it would inherit ours)."""
        return ['chrt', '-o', '0'] if self.realtime_priority else []

    def _chrt(self) -> list[str]:
        """Return the ``chrt`` prefix that runs halsampler at the bridge's priority, if allowed."""
        prio = self.realtime_priority
        if not prio or shutil.which('chrt') is None:
            return []
        allowed = subprocess.run(['chrt', '-f', str(prio), 'true'], capture_output=True)
        if allowed.returncode != 0:
            self.output.append(f'chrt -f {prio} refused: halsampler at normal scheduling')
            return []
        return ['chrt', '-f', str(prio)]

    def _servo_thread_priority(self) -> None:
        """
        With real-time priorities, put LinuxCNC's servo thread above ours, as an RT kernel would.

        Without a PREEMPT_RT kernel LinuxCNC runs its threads at normal scheduling ("POSIX
        non-realtime"): a bridge and a node at SCHED_FIFO would then starve the servo thread
        itself. Its threads (``rtapi_app:T#n`` of the one rtapi_app, ours: one LinuxCNC per
        machine) go to SCHED_FIFO 10 above the bridge's priority.
        """
        if not self.realtime_priority or shutil.which('chrt') is None:
            return
        prio = str(min(99, self.realtime_priority + 10))
        for entry in os.listdir('/proc'):
            try:
                if not entry.isdigit() or Path(f'/proc/{entry}/comm').read_text() != 'rtapi_app\n':
                    continue
                tasks = os.listdir(f'/proc/{entry}/task')
            except OSError:
                continue
            for tid in tasks:
                try:
                    comm = Path(f'/proc/{entry}/task/{tid}/comm').read_text().strip()
                except OSError:
                    continue
                if comm.startswith('rtapi_app:T#'):
                    done = subprocess.run(['chrt', '-f', '-p', prio, tid], capture_output=True)
                    what = 'at SCHED_FIFO ' + prio if done.returncode == 0 else 'not raised'
                    self.output.append(f'LinuxCNC thread {comm} ({tid}) {what}')

    def _wait_for_sampler(self, stop: threading.Event, timeout_s: float = 60.0) -> None:
        deadline = time.monotonic() + timeout_s
        while not stop.is_set():
            probe = subprocess.run(
                [
                    *self._normal(),
                    *self.as_user,
                    *self._env(),
                    'halcmd',
                    'getp',
                    'sampler.0.curr-depth',
                ],
                capture_output=True,
                stdin=subprocess.DEVNULL,
            )
            if probe.returncode == 0:
                self.state = 'LinuxCNC up'
                return
            if self.cnc.poll() is not None:
                self.returncode = self.cnc.returncode
                raise CncError(
                    f'LinuxCNC exited with code {self.cnc.returncode} before its sampler '
                    f'existed: {self.last_words()}'
                )
            if time.monotonic() > deadline:
                raise CncError(f'LinuxCNC did not bring up the sampler in {timeout_s:g} s')
            time.sleep(0.05)
        raise CncError('stopped while LinuxCNC started')

    def feed_offset(self, x_m: float, y_m: float) -> bool:
        """Hand one X/Y external offset (m) to the feeder; False once it is gone."""
        feeder = self.feeder
        if feeder is None or feeder.poll() is not None:
            return False
        try:
            feeder.stdin.write(f'{x_m:.9f} {y_m:.9f}\n')
        except (BrokenPipeError, ValueError, OSError):
            return False
        return True

    def finish(self, timeout_s: float = 30.0) -> int:
        """After halsampler's end: wait for LinuxCNC to exit; return its exit code (0: ran)."""
        if self.sampler is not None:
            try:
                self.sampler.wait(timeout=5.0)
            except subprocess.TimeoutExpired:
                self.sampler.terminate()
        if self.feeder is not None and self.feeder.poll() is None:
            try:
                self.feeder.stdin.close()
            except OSError:
                pass
        if self.cnc is None:
            rc = self.sampler.returncode if self.sampler is not None else 0
            self.returncode = 0 if rc in (0, None) else rc
            return self.returncode
        try:
            self.returncode = self.cnc.wait(timeout=timeout_s)
        except subprocess.TimeoutExpired:
            self.output.append(f'LinuxCNC still running {timeout_s:g} s after the sampler ended')
            self.cnc.terminate()
            self.returncode = self.cnc.wait(timeout=10.0)
        for thread in self._threads:
            thread.join(timeout=2.0)
        if self.returncode != 0:
            self.state = 'error'
        elif self.state != 'done':
            self.state = 'ended'
        return self.returncode

    def last_words(self, lines: int = 8) -> str:
        """Return the runner's error line, else the tail of LinuxCNC's output, as one string."""
        errors = [line for line in self.output if line.startswith('run_program: error')]
        if errors:
            return errors[-1]
        tail = [line for line in list(self.output)[-lines:] if line.strip()]
        return ' | '.join(tail) if tail else '(no output)'

    def _display_pids(self) -> list[int]:
        """Return the pids of LinuxCNC's DISPLAY (run_program.py) among our LinuxCNC's children."""
        if self.cnc is None:
            return []
        children: dict[int, list[int]] = {}
        for entry in os.listdir('/proc'):
            if not entry.isdigit():
                continue
            try:
                stat = Path(f'/proc/{entry}/stat').read_text()
            except OSError:
                continue
            ppid = int(stat.rsplit(')', 1)[1].split()[1])
            children.setdefault(ppid, []).append(int(entry))
        found, todo = [], [self.cnc.pid]
        while todo:
            pid = todo.pop()
            for child in children.get(pid, []):
                todo.append(child)
                try:
                    cmdline = Path(f'/proc/{child}/cmdline').read_bytes()
                except OSError:
                    continue
                if b'run_program.py' in cmdline:
                    found.append(child)
        return found

    def stop(self, timeout_s: float = 3.0) -> None:
        """
        End the run: halsampler and the feeder, then LinuxCNC the way it shuts down itself.

        The ``linuxcnc`` script runs its DISPLAY in the foreground and handles a signal only
        when that has ended, then cleans up (HAL, the real-time part, shared memory, its lock):
        so the DISPLAY is ended first, never the script killed (that would leave LinuxCNC's
        processes and HAL behind). The run directory goes once LinuxCNC has exited.
        """
        for proc in (self.sampler, self.feeder):
            if proc is not None and proc.poll() is None:
                try:
                    proc.terminate()
                except OSError:
                    pass
        cnc = self.cnc
        if cnc is not None and cnc.poll() is None:
            for pid in self._display_pids():
                try:
                    os.kill(pid, signal.SIGTERM)
                except OSError:
                    pass
            try:
                cnc.wait(timeout=timeout_s)
            except subprocess.TimeoutExpired:
                try:
                    cnc.terminate()  # handled once the DISPLAY has ended
                    cnc.wait(timeout=0.5)
                except (OSError, subprocess.TimeoutExpired):
                    pass
        for proc in (self.sampler, self.feeder):
            if proc is None:
                continue
            try:
                proc.wait(timeout=2.0)
            except subprocess.TimeoutExpired:
                proc.kill()
        if self.rundir is not None and os.environ.get('PRS3_KEEP_RUNDIR') != '1':
            if cnc is not None and cnc.poll() is None:
                # LinuxCNC still cleaning up (it needs its INI): remove the directory after it
                subprocess.Popen(
                    [
                        'sh',
                        '-c',
                        f'while kill -0 {cnc.pid} 2> /dev/null; do sleep 0.2; done; '
                        f'rm -rf "{self.rundir}"',
                    ],
                    start_new_session=True,
                    stdin=subprocess.DEVNULL,
                    stdout=subprocess.DEVNULL,
                    stderr=subprocess.DEVNULL,
                )
            else:
                shutil.rmtree(self.rundir, ignore_errors=True)
            self.rundir = None
        if self._reader_dir is not None:
            shutil.rmtree(self._reader_dir, ignore_errors=True)
            self._reader_dir = None
        if self._lock is not None:
            self._lock.close()  # releases the flock
            self._lock = None


# ---------------------------------------------------------------------- the node
class LinuxCncBridge(Node):
    """Publish one stamped goal per LinuxCNC servo sample; compare the node's poses at the end."""

    def __init__(self, args: argparse.Namespace, settings, params: dict) -> None:
        super().__init__(NODE_NAME)
        self.args = args
        self.settings = settings
        self.head_xy = settings.axes == 'head_xy'
        self.mech = settings.mechanism
        period_s, linear_m, angular_rad = args.units
        if self.head_xy:
            machine = settings.machine
            mapping = AxisMapping.for_head_xy(
                self.mech,
                tool_offset_m=machine.tool_offset,
                base_offset_m=machine.base_offset,
                linear_unit_m=linear_m,
                angular_unit_rad=angular_rad,
            )
        else:
            mapping = AxisMapping.for_head(
                self.mech, linear_unit_m=linear_m, angular_unit_rad=angular_rad
            )
        if args.z_origin_m is not None:
            mapping = dataclasses.replace(mapping, z_origin_m=args.z_origin_m)
        self.mapping = mapping
        self.linear_m = linear_m
        fmt = SampleFormat(values=8) if args.compensate else SampleFormat()
        self.stream = SampleStream(
            SampleStreamSettings(period_s=period_s, line_format=fmt, mapping=mapping)
        )
        self.tool_length_m = float(params.get('machine.tool_length_m', DEFAULT_TOOL_LENGTH_M))
        self.cnc = CncRun(
            args.machine,
            args.program,
            compensate=args.compensate,
            realtime_priority=args.realtime_priority if args.realtime_scheduled else 0,
            reader=args.reader,
            linear_unit_m=linear_m,
        )
        self.stop_event = threading.Event()
        self.done = False
        self.exit_code = 0
        self.summary: dict = {}
        # counters (the reader thread writes them, /diagnostics reads them)
        self.published = 0
        self.backlog_dropped = 0
        self.unanchored_dropped = 0
        self.late_dropped = 0
        self.backstep_dropped = 0
        self.offsets_fed = 0
        self.offset_feed_failed = False
        self._latency_max = 0.0
        self._cost_s = 0.0  # the reader thread's CPU time on lines (parse, map, publish)
        self._rate_mark = None  # (cycle, monotonic) at the last /diagnostics
        self._sample_rate = 0.0
        self.program_state = 'stdin' if args.stdin else 'waiting for the node'
        self.first_sample_at = None  # time.monotonic() of the first published sample
        self.started_at = time.monotonic()
        self.node_seen_at = None
        sample_columns = ['stamp_ns', 'published', 'latency_s', 'psi', 'theta', 'z']
        sample_columns += ['tip_x', 'tip_y', 'tip_z'] if self.head_xy else ['X', 'Y']
        if args.compensate:
            sample_columns += ['eoffset_x', 'eoffset_y']
        self._samples = _Columns(sample_columns, {'stamp_ns': 'q', 'published': 'b'})
        self._pose_lock = threading.Lock()
        self._poses = _Columns(('stamp_ns', 'x', 'y', 'z', 'ax', 'ay', 'az'), {'stamp_ns': 'q'})
        self._pose_max_ns = 0
        self._offset_last = None  # (stamp_ns, x, y) of the previous parasitic_offset
        goals = QoSProfile(depth=100, reliability=ReliabilityPolicy.RELIABLE)
        topic = 'tool_goal' if self.head_xy else 'pose_goal'
        self.goal_pub = self.create_publisher(PoseStamped, topic, goals)
        # every goal goes out as serialized bytes written into one image (rclpy's conversion of
        # a Python message cost more than the rest of the sample's path), and the node's poses
        # come in as bytes, decoded with struct: the bridge shares two cores with the node
        self.goal_frame = settings.machine_frame if self.head_xy else settings.base_frame
        self._goal_image = conv.pose_image(self.goal_frame)
        poses = QoSProfile(depth=100, reliability=ReliabilityPolicy.RELIABLE)
        self.create_subscription(
            PoseStamped,
            'tcp_pose' if self.head_xy else 'platform_pose',
            self._on_pose,
            poses,
            raw=True,
        )
        if args.compensate:
            self.create_subscription(
                PoseStamped, 'parasitic_offset', self._on_offset, poses, raw=True
            )
        diag_qos = QoSProfile(depth=10, reliability=ReliabilityPolicy.RELIABLE)
        self.diag_pub = self.create_publisher(DiagnosticArray, '/diagnostics', diag_qos)
        # the head's refused goals: a program that leaves the head's workspace is not followed
        self.refusals = HeadRefusals(self.get_namespace())
        self._refusal_lock = threading.Lock()
        self.create_subscription(DiagnosticArray, '/diagnostics', self._on_diagnostics, diag_qos)
        full = self.get_fully_qualified_name()
        self._diag = conv.DiagnosticsMessage(f'{full}: linuxcnc', full)
        self.create_timer(1.0 / args.diagnostics_rate_hz, self._publish_diagnostics)
        self._worker = threading.Thread(target=self._work, name='linuxcnc', daemon=True)
        self._worker.start()
        self.get_logger().info(
            f'{settings.axes} mode: LinuxCNC samples -> {self.resolve_topic_name(topic)} '
            f'({self.goal_frame}); '
            + (
                f'program {args.program}'
                if args.program is not None
                else 'halsampler lines on stdin'
                if args.stdin
                else 'attaching halsampler'
            )
            + (', X/Y external offsets from parasitic_offset' if args.compensate else '')
        )

    # ------------------------------------------------------------------ the node's side
    def _now_s(self) -> float:
        return self.get_clock().now().nanoseconds * 1e-9

    @staticmethod
    def _fields(msg: bytes | PoseStamped) -> tuple | None:
        """Return a pose's fields (:func:`~prs3_ros.conversions.pose_fields`); None for garbage."""
        try:
            return conv.pose_fields_of(msg)
        except conv.InvalidMessage:
            return None

    def _on_pose(self, msg: bytes | PoseStamped) -> None:
        """Keep the node's pose (serialized, as the raw subscription hands it over, or not)."""
        fields = self._fields(msg)
        if fields is None:
            return
        sec, nanosec, _, px, py, pz, x, y, z, w = fields
        stamp = sec * 1_000_000_000 + nanosec
        with self._pose_lock:
            self._poses.add(
                stamp,
                px,
                py,
                pz,
                2.0 * (x * z + w * y),
                2.0 * (y * z - w * x),
                1.0 - 2.0 * (x * x + y * y),
            )
            if stamp > self._pose_max_ns:
                self._pose_max_ns = stamp
        if self.node_seen_at is None:
            self.node_seen_at = time.monotonic()

    def _on_diagnostics(self, msg: DiagnosticArray) -> None:
        """Keep what the head's status says of its refused goals."""
        stamp = msg.header.stamp.sec * 1_000_000_000 + msg.header.stamp.nanosec
        for status in msg.status:
            if status.name.endswith(HEAD_STATUS):
                values = {kv.key: kv.value for kv in status.values}
                with self._refusal_lock:
                    self.refusals.take(stamp, status.name, values)

    def _on_offset(self, msg: bytes | PoseStamped) -> None:
        """Feed minus the parasitic x, y to LinuxCNC (predicted ``--lead-s`` past its arrival)."""
        fields = self._fields(msg)
        if fields is None:
            return
        stamp = fields[0] * 1_000_000_000 + fields[1]
        x, y = fields[3], fields[4]
        last, self._offset_last = self._offset_last, (stamp, x, y)
        lead = self.args.lead_s
        if lead > 0.0 and last is not None and stamp > last[0]:
            # to ``lead`` after now: the message's age on the node's clock plus the lead
            horizon = (self.get_clock().now().nanoseconds - stamp) * 1e-9 + lead
            dt = (stamp - last[0]) * 1e-9
            x += (x - last[1]) / dt * horizon
            y += (y - last[2]) / dt * horizon
        if self.cnc.feed_offset(-x, -y):
            self.offsets_fed += 1
        elif self.cnc.feeder is not None and not self.offset_feed_failed:
            self.offset_feed_failed = True
            self.get_logger().error('the external-offset feeder is gone: no more offsets')

    # ------------------------------------------------------------------ the reader
    def _work(self) -> None:
        """Start LinuxCNC (or attach), read every sample, end with the summary."""
        try:
            if self.args.stdin:
                source = sys.stdin.buffer
            else:
                self._wait_for_node()
                if self.stop_event.is_set():
                    return
                source = self.cnc.start(self.stop_event, lock_wait_s=self.args.lock_wait_s)
                self.get_logger().info(
                    f'sampler FIFO read by {READER_TEXT.get(self.cnc.reader_used, "?")}'
                )
            self._read(source)
            if self.stop_event.is_set():
                return
            code = 0
            if not self.args.stdin:
                code = self.cnc.finish()
            self._finish(code)
        except CncError as exc:
            if not self.stop_event.is_set():  # not a failure when we were asked to stop
                self._fail(str(exc))
        except Exception as exc:  # noqa: B902 - the bridge's own bug: say it, exit 1
            self._fail(f'{type(exc).__name__}: {exc}')
            raise
        finally:
            self.done = True

    def _wait_for_node(self) -> None:
        """Until the node listens on the goal topic and publishes its pose (it commands)."""
        timeout = self.args.wait_node_s
        if timeout <= 0.0:
            return
        deadline = time.monotonic() + timeout
        while not self.stop_event.is_set():
            if self.goal_pub.get_subscription_count() > 0 and self.node_seen_at is not None:
                return
            if time.monotonic() > deadline:
                what = 'tcp_pose' if self.head_xy else 'platform_pose'
                raise CncError(
                    f'no node listened on {self.goal_pub.topic_name} and published {what} '
                    f'within {timeout:g} s (is prs3_node running, with joint_states?)'
                )
            time.sleep(0.05)

    def _read(self, source) -> None:
        fd = source.fileno()
        pending = b''
        stream = self.stream
        columns = self._samples
        head_xy = self.head_xy
        publish = self.goal_pub.publish
        write = self._goal_image.write
        max_latency = self.args.max_latency_s
        compensate = self.args.compensate
        linear = self.linear_m
        logger = self.get_logger()
        quaternion = conv.quaternion_from_angles
        last_ns = -1  # the last published stamp
        while not self.stop_event.is_set():
            try:
                chunk = os.read(fd, READ_BYTES)
            except InterruptedError:
                continue
            now_s = self._now_s()
            started = time.thread_time()
            if not chunk:  # the end: a last line without its newline still counts
                if not pending.strip():
                    break
                lines, pending = [pending], b''
            else:
                pending += chunk
                *lines, pending = pending.split(b'\n')
            # a read that filled the buffer left more behind it: a backlog being read, however
            # far apart the reads (the reader's own work spaces them)
            more = len(chunk) >= READ_BYTES
            for raw in lines:
                sample = stream.feed(raw.decode(errors='replace'), now_s, more_waiting=more)
                if sample is None:
                    continue
                if sample.event is not None:
                    logger.info(sample.event)
                for warning in stream.pop_warnings():
                    logger.warning(warning)
                if sample.backlog:
                    self.backlog_dropped += 1
                    continue
                if not sample.anchored:
                    self.unanchored_dropped += 1
                    continue
                stamp_ns = round(sample.stamp_s * 1e9)
                latency = now_s - sample.stamp_s
                if latency > self._latency_max:
                    self._latency_max = latency
                late = latency > max_latency
                sp = sample.setpoint
                values = sample.values
                if head_xy:
                    extra = (sp.x, sp.y, sp.z)
                elif compensate:
                    extra = (
                        values[0] * linear,
                        values[1] * linear,
                        values[6] * linear,
                        values[7] * linear,
                    )
                else:
                    extra = (values[0] * linear, values[1] * linear)
                # a re-anchoring may step the stamps back: the node would take such a goal at its
                # arrival time, so it waits until the stamps pass the last published one
                back = stamp_ns <= last_ns
                columns.add(
                    stamp_ns, 0 if late or back else 1, latency, sp.psi, sp.theta, sp.z, *extra
                )
                if late:
                    self.late_dropped += 1
                    continue
                if back:
                    self.backstep_dropped += 1
                    continue
                last_ns = stamp_ns
                # the tool axis from Ry(theta) Rx(psi); in head mode x, y and the rotation about
                # the axis are the head's outputs, which the node ignores: 0
                sec, nanosec = divmod(stamp_ns, 1_000_000_000)
                if head_xy:
                    position = (sec, nanosec, sp.x, sp.y, sp.z)
                else:
                    position = (sec, nanosec, 0.0, 0.0, sp.z)
                publish(write(position + quaternion(sp.psi, sp.theta, 0.0)))
                self.published += 1
                if self.first_sample_at is None:
                    self.first_sample_at = time.monotonic()
            self._cost_s += time.thread_time() - started
            if not chunk:
                break

    # ------------------------------------------------------------------ the end
    def _counts(self) -> dict:
        st = self.stream.stats
        return {
            'samples': st.samples,
            'lost': st.lost_index_gaps + st.lost_overruns,
            'lost_index_gaps': st.lost_index_gaps,
            'lost_overruns': st.lost_overruns,
            'garbled': st.garbled,
            'restarts': st.restarts,
            'published': self.published,
            'backlog_dropped': self.backlog_dropped,
            'unanchored_dropped': self.unanchored_dropped,
            'late_dropped': self.late_dropped,
            'backstep_dropped': self.backstep_dropped,
            'reanchors': st.reanchors,
            'drift_ppm': st.drift_ppm,
            'offsets_fed': self.offsets_fed,
            'latency_max_s': self._latency_max,
            'reader_cpu_us_per_sample': self._cost_s / max(1, st.samples) * 1e6,
            'sampler_reader': self.cnc.reader_used,
            'process_cpu_s': time.process_time(),
        }

    def _finish(self, code: int) -> None:
        """Wait for the node's poses up to the last sample, compare, print, set the exit code."""
        if self._samples and len(self._samples):
            last = self._samples.data['stamp_ns'][-1]
            deadline = time.monotonic() + self.args.pose_wait_s
            while self._pose_max_ns < last and time.monotonic() < deadline:
                time.sleep(0.02)
            # and the head's status from a while after the last sample, where it has one: the
            # goals refused up to the end (the last goals taken and judged by then)
            after = last + int((self.args.max_latency_s + HEAD_STATUS_AFTER_S) * 1e9)
            while (
                self.refusals.heard
                and self.refusals.stamp_ns < after
                and time.monotonic() < deadline
            ):
                time.sleep(0.02)
        with self._pose_lock:
            poses = self._poses.copy()
        samples = self._samples.copy()
        errors = tracking_errors(
            samples,
            poses,
            head_xy=self.head_xy,
            tool_length_m=self.tool_length_m,
            delay_s=self.args.delay_s,
        )
        errors['tool_length_m'] = self.tool_length_m
        errors['delay_s'] = self.args.delay_s
        counts = self._counts()
        if self.args.compensate:
            counts['xy'] = 'with external offsets'
        with self._refusal_lock:
            counts['goals_refused'] = self.refusals.count if self.refusals.heard else None
            counts['refusal'] = self.refusals.reason
        name = (
            self.args.program.name
            if self.args.program is not None
            else 'stdin'
            if self.args.stdin
            else 'halsampler'
        )
        cnc = self.cnc
        timing = {}
        if cnc.started_at is not None:
            timing['sampler_up_s'] = (cnc.sampler_at or cnc.started_at) - cnc.started_at
            if cnc.program_started_at is not None:
                timing['program_start_s'] = cnc.program_started_at - cnc.started_at
        if self.node_seen_at is not None:
            timing['node_seen_s'] = self.node_seen_at - self.started_at
        self.summary = {
            'program': str(self.args.program) if self.args.program is not None else name,
            'axes': self.settings.axes,
            'linuxcnc_exit_code': code,
            **counts,
            **errors,
            **timing,
        }
        if self.args.record:
            self._record(samples, poses)
        if code != 0:
            self._fail(f'LinuxCNC failed (exit code {code}): {cnc.last_words()}')
            return
        self.program_state = cnc.state if not self.args.stdin else 'input ended'
        print(summary_line(name, counts, errors, head_xy=self.head_xy), flush=True)
        self.exit_code = 0
        if counts['goals_refused']:
            why = counts['refusal'] or 'no reason heard'
            self._fail(
                f'the head did not follow the program: the node refused '
                f'{counts["goals_refused"]} of its goals ({why})',
                EXIT_NOT_FOLLOWED,
            )

    def _record(self, samples: dict, poses: dict) -> None:
        import numpy as np

        np.savez_compressed(
            self.args.record,
            summary=json.dumps(self.summary),
            **{f'sample_{k}': np.asarray(v) for k, v in samples.items()},
            **{f'pose_{k}': np.asarray(v) for k, v in poses.items()},
        )

    def _fail(self, reason: str, code: int = EXIT_FAILED) -> None:
        self.program_state = 'error'
        self.exit_code = code
        self.summary.setdefault('error', reason)
        print(f'{NODE_NAME}: error: {reason}', file=sys.stderr, flush=True)

    def shutdown(self) -> None:
        """Stop reading and end LinuxCNC's processes (SIGINT/SIGTERM, or the end)."""
        self.stop_event.set()
        self.cnc.stop()

    # ------------------------------------------------------------------ /diagnostics
    def _publish_diagnostics(self) -> None:
        st = self.stream.stats
        now = time.monotonic()
        cycle = self.stream.parser.samples
        if self._rate_mark is not None and now > self._rate_mark[1]:
            self._sample_rate = (cycle - self._rate_mark[0]) / (now - self._rate_mark[1])
        self._rate_mark = (cycle, now)
        state = self.program_state
        if not self.args.stdin and state != 'error' and self.cnc.state != 'not started':
            state = self.cnc.state
        lost = st.lost_index_gaps + st.lost_overruns
        level, message = OK, f'{state}'
        if state == 'error':
            level = ERROR
            message = f'error: {self.summary.get("error", self.cnc.last_words())}'
        elif lost:
            level, message = WARN, f'{state}: {lost} samples lost'
        elif st.reanchors:
            level, message = WARN, f'{state}: sample clock re-anchored {st.reanchors} times'
        elif st.samples and not st.anchored and st.backlog_drained:
            level, message = WARN, f'{state}: sample clock not anchored yet'
        elif self.late_dropped:
            level, message = WARN, f'{state}: {self.late_dropped} late samples not published'
        elif st.garbled:
            level, message = WARN, f'{state}: {st.garbled} lines not read as samples'
        values = {
            'program state': state,
            'sample rate (Hz)': f'{self._sample_rate:.1f}',
            'samples': str(st.samples),
            'published': str(self.published),
            'lost samples': str(lost),
            'lost (index gaps)': str(st.lost_index_gaps),
            'lost (FIFO full)': str(st.lost_overruns),
            'garbled lines': str(st.garbled),
            'out of order, dropped': str(st.out_of_order),
            'backlog drained': str(st.backlog_drained).lower(),
            'backlog not published': str(self.backlog_dropped),
            'before anchoring, not published': str(self.unanchored_dropped),
            'late, not published': str(self.late_dropped),
            'stamped before the last, not published': str(self.backstep_dropped),
            'clock anchored': str(st.anchored).lower(),
            'clock drift (ppm)': f'{st.drift_ppm:.2f}',
            'latency (ms)': f'{st.latency_s * 1e3:.2f}',
            'latency max (ms)': f'{self._latency_max * 1e3:.2f}',
            're-anchors': str(st.reanchors),
            'restarts': str(st.restarts),
        }
        if self.cnc.reader_used:
            values['sampler reader'] = self.cnc.reader_used
        if self.args.compensate:
            values['offsets fed'] = str(self.offsets_fed)
        if st.last_warning:
            values['last warning'] = st.last_warning
        self.diag_pub.publish(
            self._diag.fill(Status(level, message, values), self.get_clock().now().nanoseconds)
        )


# ---------------------------------------------------------------------- command line
def build_parser() -> argparse.ArgumentParser:
    p = argparse.ArgumentParser(
        prog=NODE_NAME,
        description=__doc__,
        formatter_class=argparse.RawDescriptionHelpFormatter,
    )
    p.add_argument(
        '--config', default=None, help="the node's parameter YAML (axes, frames, mechanism)"
    )
    source = p.add_mutually_exclusive_group()
    source.add_argument(
        '--program', default=None, help='run LinuxCNC with this G-code program (any readable path)'
    )
    source.add_argument('--stdin', action='store_true', help='read halsampler -t lines on stdin')
    p.add_argument(
        '--machine', default=None, help='the LinuxCNC machine folder (default: linuxcnc/)'
    )
    p.add_argument(
        '--ini',
        default=None,
        help="LinuxCNC INI for the servo period and units (default: the machine's)",
    )
    p.add_argument(
        '--period-s', type=float, default=None, help='servo period (default: from the INI)'
    )
    p.add_argument(
        '--reader',
        choices=READERS,
        default='auto',
        help=f'what reads the sampler FIFO: {READER} every 1 ms (hal), halsampler -t (its '
        'samples come in 10 ms bursts), or the first where it runs (auto, the default)',
    )
    p.add_argument(
        '--z-origin-m',
        type=float,
        default=None,
        help='the height CNC Z = 0 stands for (default: head home, or the tip at home in head_xy)',
    )
    p.add_argument(
        '--compensate',
        action='store_true',
        help='head mode: feed minus parasitic_offset x, y into LinuxCNC X/Y external offsets',
    )
    p.add_argument(
        '--lead-s',
        type=float,
        default=0.0,
        help='--compensate: predict each offset this long past its arrival (plus its age) from '
        'its last two values; LinuxCNC applies it a servo period later and moves it in '
        'v / (2 a): a few ms',
    )
    p.add_argument(
        '--max-latency-s',
        type=float,
        default=0.25,
        help='a sample read this long after its stamp is not published (counted; default half '
        "the node's stream.stamp_tolerance_s, beyond which it would use the arrival time)",
    )
    p.add_argument(
        '--wait-node-s',
        type=float,
        default=120.0,
        help='wait this long for the node before LinuxCNC starts (0: do not wait)',
    )
    p.add_argument(
        '--lock-wait-s', type=float, default=600.0, help='wait this long for another LinuxCNC run'
    )
    p.add_argument(
        '--pose-wait-s',
        type=float,
        default=3.0,
        help="at the end, wait this long for the node's poses up to the last sample",
    )
    p.add_argument(
        '--realtime-priority',
        type=int,
        default=0,
        help='SCHED_FIFO priority (1-99) for the bridge and halsampler, 0 = normal scheduling; '
        'a refusal is a WARN',
    )
    p.add_argument('--diagnostics-rate-hz', type=float, default=2.0)
    p.add_argument(
        '--delay-s',
        type=float,
        default=None,
        help="the node's stream.delay_s, for the summary: each pose against the setpoint that "
        "much earlier (default: the config's)",
    )
    p.add_argument(
        '--record', default=None, help='write the samples, poses and summary to this .npz'
    )
    return p


def check_args(args: argparse.Namespace, parser: argparse.ArgumentParser) -> tuple:
    """Resolve paths and units; return ``(settings, params)``; ConfigError for a bad one."""
    params = load_parameters(args.config) if args.config else {}
    settings = build_settings(params)
    if args.program is not None:
        program = Path(args.program).expanduser()
        if not (program.is_file() and os.access(program, os.R_OK)):
            raise ConfigError(
                f'--program {args.program}: not a readable file', parameter='--program'
            )
        args.program = program.resolve()
    machine = Path(args.machine).expanduser().resolve() if args.machine else default_machine_dir()
    if args.program is not None:
        if machine is None or not (machine / MACHINE_FILES[0]).is_file():
            raise ConfigError(
                f'--machine {machine}: no {MACHINE_FILES[0]} there', parameter='--machine'
            )
    args.machine = machine
    ini = Path(args.ini) if args.ini else (machine / MACHINE_FILES[0] if machine else None)
    period, linear, angular = 1e-3, MM_M, DEG_RAD
    if ini is not None and ini.is_file():
        period, linear, angular = ini_units(read_ini(ini))
    elif args.ini:
        raise ConfigError(f'--ini {args.ini}: not a file', parameter='--ini')
    if args.period_s is not None:
        if not args.period_s > 0.0:
            parser.error('--period-s must be positive')
        period = args.period_s
    args.units = (period, linear, angular)
    if args.compensate:
        if settings.axes != 'head':
            raise ConfigError(
                "--compensate is for axes 'head' (in head_xy the node drives X/Y itself)",
                parameter='--compensate',
            )
        if args.program is None:
            raise ConfigError(
                '--compensate needs --program (the feeder runs beside the LinuxCNC it starts)',
                parameter='--compensate',
            )
    if args.delay_s is None:  # only the stream tracker follows late
        args.delay_s = settings.stream.delay_s if settings.tracking == 'stream' else 0.0
    elif not 0.0 <= args.delay_s <= 0.5:
        parser.error("--delay-s must be in [0, 0.5] s (the node's stream.delay_s range)")
    if not 0 <= args.realtime_priority <= 99:
        parser.error('--realtime-priority must be 0 (off) or 1-99')
    for name in ('max_latency_s', 'diagnostics_rate_hz'):
        if not getattr(args, name) > 0.0:
            parser.error(f'--{name.replace("_", "-")} must be positive')
    return settings, params


def main(argv: Sequence[str] | None = None) -> int:
    """Run ``prs3_linuxcnc``: 0 when the program ran (3: not followed), 1 when it failed."""
    own, ros_args = split_ros_args(sys.argv[1:] if argv is None else argv)
    parser = build_parser()
    args = parser.parse_args(own)
    try:
        settings, params = check_args(args, parser)
    except ConfigError as exc:
        print(f'{NODE_NAME}: error: {exc}', file=sys.stderr)
        return EXIT_CONFIG
    if not args.stdin:
        missing = linuxcnc_missing()
        if missing is not None:
            print(f'{NODE_NAME}: error: {missing}', file=sys.stderr)
            return EXIT_FAILED
    # before rclpy starts its threads: they inherit the scheduling (a reader that waits for the
    # GIL held by a thread of normal priority would gain nothing)
    realtime = make_realtime(args.realtime_priority) if args.realtime_priority else None
    args.realtime_scheduled = realtime is not None and realtime.scheduled
    if realtime is not None and realtime.problems:
        print(f'{NODE_NAME}: warning: --realtime-priority: {realtime.summary}', file=sys.stderr)
    holder: list[LinuxCncBridge] = []

    def make() -> LinuxCncBridge:
        holder.append(LinuxCncBridge(args, settings, params))
        return holder[0]

    try:
        code = run(
            NODE_NAME,
            ros_args,
            make,
            until=lambda node: node.done,
            on_stop=lambda node: node.shutdown(),
        )
    finally:
        for node in holder:
            node.shutdown()
    if code != 0 or not holder:
        return code
    if STOP.is_set():  # SIGINT/SIGTERM: ended on request
        return 0
    return holder[0].exit_code


if __name__ == '__main__':
    sys.exit(main())
