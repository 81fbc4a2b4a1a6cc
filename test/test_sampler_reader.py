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
linuxcnc/sampler_reader.py, the 1 ms reader of the sampler FIFO, against a stand-in ``hal``.

It runs on LinuxCNC's system Python; here its ``hal`` module is a fake FIFO, so what it prints is
checked without LinuxCNC: halsampler's line format (as prs3_ros.linuxcnc parses it), the sample
numbers, an ``overrun`` line where samples were lost, every sample of a drain in one write.
The chain with the real FIFO is test_linuxcnc_chain.py's.
"""

import importlib.util
import io
from pathlib import Path
import sys
import types

from prs3_ros.linuxcnc import parse_line, SampleFormat
import pytest

REPO = Path(__file__).resolve().parents[1]
READER = REPO / 'linuxcnc' / 'sampler_reader.py'


class FakeFifo:
    """A sampler FIFO: each poll makes the next batch readable; ``sampleno`` as hal.stream's."""

    def __init__(self, module, batches, numbers, types_='ffffffs', stop_with_last=False):
        self.module = module
        self.stop_with_last = stop_with_last
        self.batches = [list(b) for b in batches]
        self.numbers = iter(numbers)
        self.element_types = types_.encode()
        self.sampleno = 0
        self.ready = []
        self.polls = 0

    def read(self):
        if not self.ready:
            return None
        row = self.ready.pop(0)
        self.sampleno = next(self.numbers)
        return row

    def poll(self):
        """Stand-in for time.sleep: the servo thread writes the next batch meanwhile."""
        self.polls += 1
        if self.batches:
            self.ready.extend(self.batches.pop(0))
            if self.stop_with_last and not self.batches:
                self.module._stop = True  # the signal comes while the last samples are written
        else:
            self.module._stop = True


class CountingOut(io.StringIO):

    def __init__(self):
        super().__init__()
        self.writes = 0
        self.flushes = 0

    def write(self, text):
        self.writes += 1
        return super().write(text)

    def flush(self):
        self.flushes += 1


class HalError(Exception):
    """hal.error: what hal.component raises without a running HAL."""


def run_reader(
    monkeypatch, batches, numbers, types_='ffffffs', stop_with_last=False, argv=(), no_hal=False
):
    """Run the reader's main over a fake FIFO; return (exit code, output, fifo, out)."""
    hal = types.ModuleType('hal')
    hal.sampler_base = 0x48534130
    hal.error = HalError
    made = {}

    class Component:

        def __init__(self, name):
            if no_hal:
                raise HalError('Invalid argument')
            made['name'] = name

        def ready(self):
            made['ready'] = True

        def exit(self):  # noqa: A003 (hal.component's own method name)
            made['exit'] = True

    def stream(comp, key):
        made['key'] = key
        return made['fifo']

    hal.component = Component
    hal.stream = stream
    monkeypatch.setitem(sys.modules, 'hal', hal)
    spec = importlib.util.spec_from_file_location('sampler_reader_under_test', READER)
    module = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(module)
    fifo = FakeFifo(module, batches, numbers, types_, stop_with_last)
    made['fifo'] = fifo
    monkeypatch.setattr(module.time, 'sleep', lambda _s: fifo.poll())
    monkeypatch.setattr(module.signal, 'signal', lambda *_: None)
    out = CountingOut()
    monkeypatch.setattr(module.sys, 'stdout', out)
    code = module.main(['--channel', '2', *argv])
    if no_hal:
        return code, out.getvalue(), fifo, out
    assert made['key'] == hal.sampler_base + 2
    assert made.get('ready') and made.get('exit')
    return code, out.getvalue(), fifo, out


def test_samples_come_out_as_halsampler_prints_them_and_parse(monkeypatch):
    rows = [
        (1.5, -2.25, 100.0, 0.125, -30.0, 0.0, 7),
        (1.5000004, -2.25, 100.0, 0.125, -30.0, 0.0, 7),
    ]
    code, text, _, _ = run_reader(monkeypatch, [[], rows], [5, 6])
    assert code == 0
    lines = text.splitlines(keepends=True)
    # halsampler -t: the sample number minus one, then '%f ' per float, '%ld ' per s32
    assert lines == [
        '4 1.500000 -2.250000 100.000000 0.125000 -30.000000 0.000000 7 \n',
        '5 1.500000 -2.250000 100.000000 0.125000 -30.000000 0.000000 7 \n',
    ]
    fmt = SampleFormat(indexed=True, values=7, overruns_column=6)
    index, values, overruns = parse_line(lines[0], fmt)
    assert index == 4 and values[:5] == (1.5, -2.25, 100.0, 0.125, -30.0) and overruns == 7


def test_a_jump_of_the_sample_number_prints_overrun_first(monkeypatch):
    row = (0.0,) * 6 + (0,)
    code, text, _, _ = run_reader(monkeypatch, [[row, row], [row]], [1, 2, 5])
    assert code == 0
    assert [line.split(' ')[0] for line in text.splitlines()] == ['0', '1', 'overrun', '4']


def test_each_poll_drains_everything_in_one_write(monkeypatch):
    row = (0.0,) * 6 + (0,)
    batches = [[row] * 3, [], [row] * 10, [row]]
    code, text, fifo, out = run_reader(monkeypatch, batches, range(1, 15))
    assert code == 0
    assert len(text.splitlines()) == 14
    assert out.writes == 3 and out.flushes == 3  # the empty poll writes nothing
    assert fifo.polls == len(batches) + 1


@pytest.mark.parametrize(
    'types_, row, expected',
    [('bu', (True, 3), '0 1 3 \n'), ('fb', (-0.5, False), '0 -0.500000 0 \n')],
)
def test_bits_and_integers_print_as_halsampler_prints_them(monkeypatch, types_, row, expected):
    _, text, _, _ = run_reader(monkeypatch, [[row]], [1], types_)
    assert text == expected


def test_the_samples_written_when_the_signal_comes_are_drained_before_the_end(monkeypatch):
    row = (0.0,) * 6 + (0,)
    batches = [[row], [row] * 4]
    code, text, fifo, _ = run_reader(monkeypatch, batches, range(1, 6), stop_with_last=True)
    assert code == 0
    assert len(text.splitlines()) == 5  # the last four came with the stop
    assert fifo.polls == 2


@pytest.mark.parametrize('poll', ['0', '-0.001', 'nan', 'inf'])
def test_a_poll_period_that_is_not_a_positive_time_is_refused(monkeypatch, capsys, poll):
    with pytest.raises(SystemExit) as exit_:
        run_reader(monkeypatch, [[]], [], argv=('--poll-s', poll))
    assert exit_.value.code == 2
    assert '--poll-s must be a positive number of seconds' in capsys.readouterr().err


def test_without_hal_the_reader_says_so_and_exits_1(monkeypatch, capsys):
    code, text, _, _ = run_reader(monkeypatch, [[]], [], no_hal=True)
    assert code == 1 and text == ''
    assert 'sampler_reader: no HAL to attach to: Invalid argument' in capsys.readouterr().err
