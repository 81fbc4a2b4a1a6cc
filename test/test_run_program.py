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
linuxcnc/run_program.py, the headless DISPLAY, against a stand-in ``linuxcnc`` module.

It runs on LinuxCNC's system Python; here its ``linuxcnc`` module is a fake machine that only
starts a program once it is out of estop, on, homed in joint mode and back in teleop, and in
auto mode, holds at each program stop until an ``AUTO_RESUME`` (reporting the stop a few polls
after the resume, as LinuxCNC does) and reaches rest a few polls after its interpreter goes
idle. Its clock is virtual: the runner's sleeps advance it, no test waits. What the runner
prints, its exit code and the commands it sent are checked; the real LinuxCNC runs are
test_linuxcnc.py's.
"""

import sys
import types

import pytest
from scripts_under_test import load_script

ESTOP, ESTOP_RESET, OFF, ON = 1, 2, 3, 4
MANUAL, AUTO = 1, 2
IDLE, READING, PAUSED = 1, 2, 3
AUTO_RUN, AUTO_PAUSE, AUTO_RESUME, AUTO_STEP = 0, 1, 2, 3
NML_ERROR, NML_TEXT, OPERATOR_ERROR = 1, 2, 11
END = (1.0, 2.0, -3.0, 4.0, -5.0)
RESUME_LAG = 3
"""Polls a resumed program still reports itself paused (LinuxCNC's status lags a command)."""


class Clock:
    """A virtual monotonic clock: ``sleep`` advances it."""

    def __init__(self):
        """Start at 1000 s."""
        self.now = 1000.0

    def monotonic(self):
        """Return the virtual time."""
        return self.now

    def sleep(self, seconds):
        """Advance the virtual time."""
        self.now += max(seconds, 1e-3)


class Machine:
    """The fake LinuxCNC: a program of steps ('move', 'stop'), each taking one stat poll."""

    def __init__(self, program=('move', 'move', 'move'), joints=5, settle_polls=4, ini=None):
        """Start in estop, unhomed, in manual mode, at 0."""
        self.program = list(program)
        self.joints = joints
        self.settle_polls = settle_polls
        self.ini = ini or {}
        self.task_state, self.task_mode = ESTOP, MANUAL
        self.teleop = True
        self.homed = [0] * 9
        self.interp_state, self.paused = IDLE, False
        self.queue, self.inpos = 0, True
        self.current_line = 0
        self.actual_position = (0.0,) * 9
        self.step = None  # index in the program while it runs
        self.resume_lag = 0
        self.to_rest = 0
        self.errors = []
        self.sent = []
        self.opened = None
        self.depth_at_run = None
        self.hal_depth = []

    def poll(self):
        """Advance the machine one poll."""
        if self.step is None:
            return
        if self.paused:
            if self.resume_lag:
                self.resume_lag -= 1
                if not self.resume_lag:
                    self.paused, self.interp_state = False, READING
            return
        if self.step < len(self.program):
            kind = self.program[self.step]
            self.current_line = self.step + 1  # 0-based, as LinuxCNC's current_line
            self.step += 1
            if kind == 'stop':
                self.paused, self.interp_state = True, PAUSED
            elif kind == 'error':
                self.errors.append((OPERATOR_ERROR, 'A beyond its limit'))
            elif kind == 'estop':
                self.task_state = ESTOP
            return
        if self.interp_state != IDLE:  # the interpreter is done; the motion still moving
            self.interp_state, self.queue, self.inpos = IDLE, 0, False
            self.to_rest = self.settle_polls
            return
        if self.to_rest:
            self.to_rest -= 1
            if not self.to_rest:
                self.inpos, self.actual_position = True, END + (0.0,) * 4

    # the command channel
    def state(self, state):
        """Estop reset from estop; on only from estop reset or off."""
        self.sent.append(('state', state))
        if state == ESTOP_RESET and self.task_state == ESTOP:
            self.task_state = ESTOP_RESET
        elif state == ON and self.task_state in (ESTOP_RESET, OFF):
            self.task_state = ON

    def mode(self, mode):
        """Change the task mode."""
        self.sent.append(('mode', mode))
        self.task_mode = mode

    def teleop_enable(self, value):
        """Joint mode (0) or teleop (1)."""
        self.sent.append(('teleop', value))
        self.teleop = bool(value)

    def home(self, joint):
        """Home one joint or, for -1, all: only when on, in manual and joint mode."""
        self.sent.append(('home', joint))
        if self.task_state != ON or self.task_mode != MANUAL or self.teleop:
            self.errors.append((OPERATOR_ERROR, 'cannot home now'))
            return
        for j in range(self.joints) if joint == -1 else [joint]:
            self.homed[j] = 1

    def program_open(self, path):
        """Open the program."""
        self.sent.append(('open', path))
        self.opened = path

    def auto(self, kind, *line):
        """Run the open program (only when ready for it), or resume it."""
        self.sent.append(('auto', kind))
        if kind == AUTO_RUN:
            ready = (
                self.task_state == ON
                and self.task_mode == AUTO
                and all(self.homed[: self.joints])
                and self.teleop
                and self.opened
            )
            if not ready:
                self.errors.append((OPERATOR_ERROR, 'cannot run the program now'))
                return
            self.depth_at_run = self.hal_depth[0] if self.hal_depth else None
            self.step, self.interp_state, self.queue, self.inpos = 0, READING, 1, False
        elif kind == AUTO_RESUME and self.paused and not self.resume_lag:
            self.resume_lag = RESUME_LAG

    def module(self):
        """Return a stand-in ``linuxcnc`` module driving this machine."""
        machine = self
        fake = types.ModuleType('linuxcnc')
        for name, value in {
            'STATE_ESTOP': ESTOP, 'STATE_ESTOP_RESET': ESTOP_RESET, 'STATE_OFF': OFF,
            'STATE_ON': ON, 'MODE_MANUAL': MANUAL, 'MODE_AUTO': AUTO, 'MODE_MDI': 3,
            'INTERP_IDLE': IDLE, 'INTERP_READING': READING, 'INTERP_PAUSED': PAUSED,
            'INTERP_WAITING': 4, 'AUTO_RUN': AUTO_RUN, 'AUTO_PAUSE': AUTO_PAUSE,
            'AUTO_RESUME': AUTO_RESUME, 'AUTO_STEP': AUTO_STEP, 'NML_ERROR': NML_ERROR,
            'NML_TEXT': NML_TEXT, 'NML_DISPLAY': 3, 'OPERATOR_ERROR': OPERATOR_ERROR,
            'OPERATOR_TEXT': 12, 'OPERATOR_DISPLAY': 13,
        }.items():
            setattr(fake, name, value)

        class Error(Exception):
            """linuxcnc.error."""

        class Ini:
            """linuxcnc.ini: the machine's INI values."""

            def __init__(self, path):
                self.path = path

            def find(self, section, name):
                return machine.ini.get((section, name))

        class Command:
            """linuxcnc.command: the machine's commands."""

            def __getattr__(self, name):
                return getattr(machine, name)

            def wait_complete(self, timeout=None):
                return 0

        class Stat:
            """linuxcnc.stat: the machine's status."""

            def poll(self):
                machine.poll()

            def __getattr__(self, name):
                return getattr(machine, name)

        class ErrorChannel:
            """linuxcnc.error_channel: the machine's errors."""

            def poll(self):
                return machine.errors.pop(0) if machine.errors else None

        fake.error, fake.ini, fake.command = Error, Ini, Command
        fake.stat, fake.error_channel = Stat, ErrorChannel
        return fake


@pytest.fixture
def runner_module(monkeypatch):
    """Return ``(module, make)``: run_program.py, and ``make(**machine)`` wiring a fake to it."""
    monkeypatch.setitem(sys.modules, 'linuxcnc', Machine().module())
    module = load_script('prs3_run_program', 'linuxcnc/run_program.py')
    for name in ('PRS3_PROGRAM', 'PRS3_TIMEOUT_S', 'PRS3_WAIT_READER_S', 'PRS3_SETTLE_S',
                 'PRS3_PAUSE_S', 'INI_FILE_NAME'):
        monkeypatch.delenv(name, raising=False)

    def make(**kwargs):
        machine = Machine(**kwargs)
        monkeypatch.setattr(module, 'linuxcnc', machine.module())
        monkeypatch.setattr(module, 'time', Clock())
        return machine

    return module, make


def run(module, tmp_path, *argv, program='G1 A1\nM2\n'):
    """Write the program and an INI beside it, run ``main``; return its exit code."""
    (tmp_path / 'prog.ngc').write_text(program)
    ini = tmp_path / 'prs3_head.ini'
    ini.write_text('[DISPLAY]\n')
    return module.main(list(argv) or ['-ini', str(ini)])


def said(capsys):
    """Return the runner's stdout lines and its stderr."""
    out = capsys.readouterr()
    return [line for line in out.out.splitlines() if line.startswith('run_program: ')], out.err


def test_a_program_runs_after_estop_reset_machine_on_and_homing_and_exits_0(
    runner_module, tmp_path, capsys, monkeypatch
):
    module, make = runner_module
    machine = make(ini={('DISPLAY', 'OPEN_FILE'): 'prog.ngc'})
    monkeypatch.chdir('/')  # the program is found beside the INI, not in the current directory
    assert run(module, tmp_path) == 0
    lines, err = said(capsys)
    assert err == ''
    assert lines[0] == 'run_program: homed'
    assert lines[1] == f'run_program: running {tmp_path / "prog.ngc"}'
    assert lines[-1].startswith('run_program: done: prog.ngc ran in ')
    assert lines[-1].endswith(
        'at rest at X=1.000000 Y=2.000000 Z=-3.000000 A=4.000000 B=-5.000000'
    )
    assert 'program stops resumed' not in lines[-1]
    states = [s for s in machine.sent if s[0] == 'state']
    assert states == [('state', ESTOP_RESET), ('state', ON)]
    homing = [s for s in machine.sent if s[0] in ('teleop', 'home')]
    assert homing == [('teleop', 0), ('home', -1), ('teleop', 1)]
    assert machine.homed[:5] == [1] * 5 and machine.opened == str(tmp_path / 'prog.ngc')
    assert machine.inpos  # it ended at rest, not when the interpreter went idle


def test_the_run_waits_for_every_joint_homed(runner_module, tmp_path, capsys, monkeypatch):
    module, make = runner_module
    machine = make(joints=5)
    real_home = machine.home

    def lazy_home(joint):  # the last joint homes only on a second request: never here
        real_home(joint)
        machine.homed[4] = 0

    machine.home = lazy_home
    monkeypatch.setenv('PRS3_PROGRAM', 'prog.ngc')
    assert run(module, tmp_path) == 1
    lines, err = said(capsys)
    assert err.strip() == 'run_program: error: homing: not done after 30 s'
    assert ('auto', AUTO_RUN) not in machine.sent


def test_program_stops_are_resumed_counted_and_logged_with_their_line(
    runner_module, tmp_path, capsys, monkeypatch
):
    module, make = runner_module
    machine = make(program=('move', 'stop', 'move', 'stop', 'stop', 'move'))
    monkeypatch.setenv('PRS3_PROGRAM', str(tmp_path / 'prog.ngc'))
    monkeypatch.setenv('PRS3_PAUSE_S', '0.4')
    assert run(module, tmp_path) == 0
    lines, err = said(capsys)
    assert err == ''
    assert [line for line in lines if line.split()[1] in ('paused', 'resumed')] == [
        'run_program: paused at line 3 (a program stop; no operator here)',
        'run_program: resumed after 0.4 s',
        'run_program: paused at line 5 (a program stop; no operator here)',
        'run_program: resumed after 0.4 s',
        'run_program: paused at line 6 (a program stop; no operator here)',
        'run_program: resumed after 0.4 s',
    ]
    assert '(3 program stops resumed)' in lines[-1] and lines[-1].startswith('run_program: done')
    assert machine.sent.count(('auto', AUTO_RESUME)) == 3
    assert machine.step == len(machine.program) and machine.inpos


def test_each_stop_holds_the_pause_before_the_resume(runner_module, tmp_path, monkeypatch):
    module, make = runner_module
    machine = make(program=('move', 'stop', 'move'))
    clock = module.time
    resumed_at = []
    real_auto = machine.auto

    def auto(kind, *line):
        if kind == AUTO_RESUME:
            resumed_at.append(clock.now)
        real_auto(kind, *line)

    machine.auto = auto
    paused_at = []
    real_poll = machine.poll

    def poll():
        real_poll()
        if machine.paused and not paused_at:
            paused_at.append(clock.now)

    machine.poll = poll
    monkeypatch.setenv('PRS3_PROGRAM', 'prog.ngc')
    monkeypatch.setenv('PRS3_PAUSE_S', '2.5')
    assert run(module, tmp_path) == 0
    assert len(resumed_at) == 1 and 2.5 <= resumed_at[0] - paused_at[0] < 2.6


@pytest.mark.parametrize(
    'program, error',
    [
        (('move', 'error'), 'running prog.ngc: LinuxCNC error: A beyond its limit'),
        (('move', 'estop'), 'running prog.ngc: machine left the ON state (estop or off)'),
    ],
)
def test_an_error_or_an_estop_while_running_is_one_line_and_exit_code_1(
    runner_module, tmp_path, capsys, monkeypatch, program, error
):
    module, make = runner_module
    make(program=program)
    monkeypatch.setenv('PRS3_PROGRAM', 'prog.ngc')
    assert run(module, tmp_path) == 1
    lines, err = said(capsys)
    assert err == f'run_program: error: {error}\n'
    assert not any(line.startswith('run_program: done') for line in lines)


def test_an_estop_that_will_not_reset_fails_before_homing(
    runner_module, tmp_path, capsys, monkeypatch
):
    module, make = runner_module
    machine = make()
    machine.state = lambda state: machine.sent.append(('state', state))  # stays in estop
    monkeypatch.setenv('PRS3_PROGRAM', 'prog.ngc')
    assert run(module, tmp_path) == 1
    assert said(capsys)[1] == 'run_program: error: estop reset: not done after 30 s\n'
    assert not any(s[0] == 'home' for s in machine.sent)


def test_a_program_that_does_not_end_in_time_fails(runner_module, tmp_path, capsys, monkeypatch):
    module, make = runner_module
    make(program=('move',) * 100000)
    monkeypatch.setenv('PRS3_PROGRAM', 'prog.ngc')
    monkeypatch.setenv('PRS3_TIMEOUT_S', '2')
    assert run(module, tmp_path) == 1
    assert said(capsys)[1] == 'run_program: error: running prog.ngc: not done after 2 s\n'


def test_the_ini_program_timeout_is_the_default(runner_module, tmp_path, capsys, monkeypatch):
    module, make = runner_module
    make(program=('move',) * 100000, ini={('DISPLAY', 'PROGRAM_TIMEOUT'): '3'})
    monkeypatch.setenv('PRS3_PROGRAM', 'prog.ngc')
    assert run(module, tmp_path) == 1
    assert said(capsys)[1] == 'run_program: error: running prog.ngc: not done after 3 s\n'


def test_no_program_no_ini_and_an_unreadable_program_are_errors(
    runner_module, tmp_path, capsys, monkeypatch
):
    module, make = runner_module
    machine = make()
    assert module.main([]) == 1
    assert said(capsys)[1] == 'run_program: error: no -ini INIFILE argument\n'
    assert run(module, tmp_path) == 1
    assert said(capsys)[1] == (
        'run_program: error: no program: set PRS3_PROGRAM or [DISPLAY]OPEN_FILE\n'
    )
    monkeypatch.setenv('PRS3_PROGRAM', 'missing.ngc')
    assert run(module, tmp_path) == 1
    assert said(capsys)[1] == (
        f'run_program: error: program {tmp_path / "missing.ngc"}: not readable\n'
    )
    assert machine.sent == []  # nothing was commanded
    monkeypatch.setenv('INI_FILE_NAME', str(tmp_path / 'prs3_head.ini'))  # as LinuxCNC sets it
    monkeypatch.setenv('PRS3_PROGRAM', 'prog.ngc')
    assert module.main([]) == 0


def test_the_program_waits_for_a_reader_to_drain_the_fifo(runner_module, tmp_path, monkeypatch):
    module, make = runner_module
    machine = make()
    machine.hal_depth = [4000] * 30 + [99]
    hal = types.ModuleType('hal')

    def get_value(name):
        assert name == 'sampler.0.curr-depth'
        if len(machine.hal_depth) > 1:
            machine.hal_depth.pop(0)
        return machine.hal_depth[0]

    hal.get_value = get_value
    hal.component = lambda name: types.SimpleNamespace(ready=lambda: None)
    monkeypatch.setitem(sys.modules, 'hal', hal)
    monkeypatch.setenv('PRS3_PROGRAM', 'prog.ngc')
    monkeypatch.setenv('PRS3_WAIT_READER_S', '5')
    assert run(module, tmp_path) == 0
    assert machine.depth_at_run == 99  # started once the FIFO was being drained


def test_no_reader_within_the_wait_is_an_error(runner_module, tmp_path, capsys, monkeypatch):
    module, make = runner_module
    machine = make()
    hal = types.ModuleType('hal')
    hal.get_value = lambda name: 4000
    hal.component = lambda name: types.SimpleNamespace(ready=lambda: None)
    monkeypatch.setitem(sys.modules, 'hal', hal)
    monkeypatch.setenv('PRS3_PROGRAM', 'prog.ngc')
    monkeypatch.setenv('PRS3_WAIT_READER_S', '1.5')
    assert run(module, tmp_path) == 1
    assert said(capsys)[1] == (
        'run_program: error: no reader drained the sampler FIFO within 1.5 s '
        '(sampler.0.curr-depth 4000)\n'
    )
    assert ('auto', AUTO_RUN) not in machine.sent
