#!/usr/bin/python3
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
Run one G-code program headless: LinuxCNC's DISPLAY for linuxcnc/prs3_head.ini.

LinuxCNC starts it as ``./run_program.py -ini INIFILE``; when it exits, LinuxCNC shuts down and
the ``linuxcnc`` script exits with its exit code. It uses LinuxCNC's ``linuxcnc`` Python module,
so it runs on the system Python (``/usr/bin/python3``), not a venv.

Steps: estop reset, machine on, home all joints, (optionally) wait until a reader drains the
sampler FIFO, auto mode, open the program, run it, wait until the interpreter is idle and the
motion at rest, exit 0. Any failure (estop, homing, an interpreter or motion error, a timeout)
prints one line ``run_program: error: ...`` on stderr and exits 1.

A program stop (M0, an optional stop M1 that LinuxCNC takes, M60) waits for an operator's cycle
start, and there is none here: the runner logs ``run_program: paused at line N`` (the line
LinuxCNC reports executing), resumes the program after ``PRS3_PAUSE_S`` (``run_program:
resumed``) and counts the pauses in its last line.

Environment:
    PRS3_PROGRAM          the .ngc to run (default: [DISPLAY]OPEN_FILE of the INI)
    PRS3_TIMEOUT_S        how long the program may run (default [DISPLAY]PROGRAM_TIMEOUT, 300)
    PRS3_WAIT_READER_S    wait up to this long, after homing, until a reader has drained the
                          sampler FIFO (sampler.0.curr-depth below 100) before the program
                          starts; 0 (default) does not wait
    PRS3_SETTLE_S         rest before the program starts and after it ends (default 0.3 s), so
                          a recording holds the start and end at rest
    PRS3_PAUSE_S          how long a program stop (M0, M1, M60) holds before the runner resumes
                          the program as an operator's cycle start would (default 0.5 s)
"""

import os
import sys
import time

import linuxcnc

POLL_S = 0.01
READER_DEPTH = 100
"""A FIFO shallower than this (samples) is being drained by a reader (it polls every 10 ms)."""
RESUME_TAKEN_S = 0.25
"""A program still paused this long after a resume was sent is at its next stop (s)."""


class RunError(RuntimeError):
    """A step of the run failed; the message says which and why."""


def log(message: str) -> None:
    """Print one progress line on stdout."""
    print(f'run_program: {message}', flush=True)


def ini_value(ini: 'linuxcnc.ini', section: str, name: str, default: str) -> str:
    """Return an INI value, or ``default`` when it is absent."""
    value = ini.find(section, name)
    return default if value is None else value


class Runner:
    """Drive LinuxCNC through the linuxcnc module's command, stat and error channels."""

    def __init__(self, ini_path: str) -> None:
        """Connect to LinuxCNC (task must be up: LinuxCNC starts the DISPLAY after it)."""
        self.ini_path = os.path.abspath(ini_path)
        self.ini = linuxcnc.ini(self.ini_path)
        self.startup_timeout_s = float(ini_value(self.ini, 'DISPLAY', 'STARTUP_TIMEOUT', '30'))
        self.command = linuxcnc.command()
        self.stat = linuxcnc.stat()
        self.errors = linuxcnc.error_channel()
        self.pauses = 0  # program stops resumed
        self.paused_since: float | None = None
        self.resumed_at: float | None = None

    def check_errors(self, step: str) -> None:
        """Raise :class:`RunError` for an error LinuxCNC reported; log its other messages."""
        while True:
            message = self.errors.poll()
            if not message:
                return
            kind, text = message
            if kind in (linuxcnc.NML_ERROR, linuxcnc.OPERATOR_ERROR):
                raise RunError(f'{step}: LinuxCNC error: {text}')
            log(f'{step}: LinuxCNC message: {text}')

    def wait_for(self, step: str, condition, timeout_s: float) -> None:
        """Poll until ``condition(stat)`` holds; :class:`RunError` on a timeout or an error."""
        deadline = time.monotonic() + timeout_s
        while True:
            self.stat.poll()
            self.check_errors(step)
            if condition(self.stat):
                return
            if time.monotonic() > deadline:
                raise RunError(f'{step}: not done after {timeout_s:g} s')
            time.sleep(POLL_S)

    def set_state(self, state: int, name: str) -> None:
        """Request a task state (estop reset, on) and wait until it holds."""
        self.command.state(state)
        self.command.wait_complete(self.startup_timeout_s)
        self.wait_for(name, lambda s: s.task_state == state, self.startup_timeout_s)

    def set_mode(self, mode: int, name: str) -> None:
        """Request a task mode and wait until it holds."""
        self.command.mode(mode)
        self.command.wait_complete(self.startup_timeout_s)
        self.wait_for(name, lambda s: s.task_mode == mode, self.startup_timeout_s)

    def home_all(self) -> None:
        """Home every joint (immediate homing in this machine) and wait until all are homed."""
        self.set_mode(linuxcnc.MODE_MANUAL, 'manual mode')
        self.stat.poll()
        joints = self.stat.joints
        self.command.teleop_enable(0)
        self.command.wait_complete(self.startup_timeout_s)
        self.command.home(-1)
        self.command.wait_complete(self.startup_timeout_s)
        self.wait_for(
            'homing', lambda s: all(s.homed[j] for j in range(joints)), self.startup_timeout_s
        )
        self.command.teleop_enable(1)
        self.command.wait_complete(self.startup_timeout_s)

    def wait_for_reader(self, timeout_s: float) -> None:
        """Wait until the sampler FIFO is being drained (a reader attached), if asked to."""
        if timeout_s <= 0.0:
            return
        import hal  # LinuxCNC's HAL module, beside linuxcnc

        component = hal.component('prs3_run_program')  # HAL reads need a component
        component.ready()
        deadline = time.monotonic() + timeout_s
        while hal.get_value('sampler.0.curr-depth') >= READER_DEPTH:
            if time.monotonic() > deadline:
                raise RunError(
                    f'no reader drained the sampler FIFO within {timeout_s:g} s '
                    f'(sampler.0.curr-depth {hal.get_value("sampler.0.curr-depth")})'
                )
            time.sleep(POLL_S)

    def resume_if_paused(self, s: 'linuxcnc.stat', pause_s: float) -> None:
        """Resume a program stopped by M0, M1 or M60 once it has held ``pause_s``."""
        now = time.monotonic()
        if s.interp_state != linuxcnc.INTERP_PAUSED and not s.paused:
            self.paused_since = None
            return
        if self.resumed_at is not None and now - self.resumed_at < RESUME_TAKEN_S:
            return  # the resume sent, not shown in the status yet: the same stop
        if self.paused_since is None:
            self.paused_since = now
            self.pauses += 1
            log(f'paused at line {s.current_line + 1} (a program stop; no operator here)')
        if now - self.paused_since >= pause_s:
            # no wait_complete(): like AUTO_RUN, the resume completes only with the program
            self.command.auto(linuxcnc.AUTO_RESUME)
            self.paused_since = None
            self.resumed_at = time.monotonic()
            log(f'resumed after {pause_s:g} s')

    def run(
        self,
        program: str,
        *,
        timeout_s: float,
        wait_reader_s: float,
        settle_s: float,
        pause_s: float = 0.5,
    ):
        """Bring the machine up, run ``program`` to its end, return the final position."""
        if not os.access(program, os.R_OK):
            raise RunError(f'program {program}: not readable')
        self.wait_for('task start', lambda s: True, self.startup_timeout_s)
        self.set_state(linuxcnc.STATE_ESTOP_RESET, 'estop reset')
        self.set_state(linuxcnc.STATE_ON, 'machine on')
        self.home_all()
        log('homed')
        self.wait_for_reader(wait_reader_s)
        time.sleep(settle_s)
        self.set_mode(linuxcnc.MODE_AUTO, 'auto mode')
        self.command.program_open(program)
        self.command.wait_complete(self.startup_timeout_s)
        self.check_errors(f'opening {program}')
        log(f'running {program}')
        start = time.monotonic()
        # no wait_complete() here: the AUTO_RUN command completes only when the program has
        self.command.auto(linuxcnc.AUTO_RUN, 0)
        self.wait_for('program start', lambda s: s.interp_state != linuxcnc.INTERP_IDLE, 5.0)
        step = f'running {os.path.basename(program)}'

        def finished(s) -> bool:
            if s.task_state != linuxcnc.STATE_ON:
                raise RunError(f'{step}: machine left the ON state (estop or off)')
            self.resume_if_paused(s, pause_s)
            return s.interp_state == linuxcnc.INTERP_IDLE and s.queue == 0 and s.inpos

        self.wait_for(step, finished, timeout_s)
        elapsed = time.monotonic() - start
        time.sleep(settle_s)
        self.stat.poll()
        self.check_errors(step)
        return elapsed, tuple(self.stat.actual_position[:5])


def main(argv: list[str]) -> int:
    """Run the program LinuxCNC was started for; exit code 0 when it has run."""
    ini_path = argv[argv.index('-ini') + 1] if '-ini' in argv else os.environ.get('INI_FILE_NAME')
    if not ini_path:
        print('run_program: error: no -ini INIFILE argument', file=sys.stderr)
        return 1
    try:
        runner = Runner(ini_path)
        program = os.environ.get('PRS3_PROGRAM') or ini_value(
            runner.ini, 'DISPLAY', 'OPEN_FILE', ''
        )
        if not program:
            raise RunError('no program: set PRS3_PROGRAM or [DISPLAY]OPEN_FILE')
        program = os.path.abspath(os.path.join(os.path.dirname(runner.ini_path), program))
        default_timeout = ini_value(runner.ini, 'DISPLAY', 'PROGRAM_TIMEOUT', '300')
        elapsed, position = runner.run(
            program,
            timeout_s=float(os.environ.get('PRS3_TIMEOUT_S', default_timeout)),
            wait_reader_s=float(os.environ.get('PRS3_WAIT_READER_S', '0')),
            settle_s=float(os.environ.get('PRS3_SETTLE_S', '0.3')),
            pause_s=float(os.environ.get('PRS3_PAUSE_S', '0.5')),
        )
    except (RunError, linuxcnc.error, RuntimeError, ValueError) as exc:
        print(f'run_program: error: {exc}', file=sys.stderr, flush=True)
        return 1
    axes = ' '.join(f'{name}={value:.6f}' for name, value in zip('XYZAB', position))
    pauses = f' ({runner.pauses} program stops resumed)' if runner.pauses else ''
    log(f'done: {os.path.basename(program)} ran in {elapsed:.3f} s{pauses}, at rest at {axes}')
    return 0


if __name__ == '__main__':
    sys.exit(main(sys.argv[1:]))
