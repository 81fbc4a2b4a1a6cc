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

import os
import threading
import types

from geometry_msgs.msg import PoseStamped
from prs3_ros import linuxcnc_bridge as lb
from prs3_ros.linuxcnc import SampleStream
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
    bridge._goal = PoseStamped()
    bridge._goal.header.frame_id = 'prs3_base'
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
