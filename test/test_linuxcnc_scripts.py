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
The small scripts beside LinuxCNC, without LinuxCNC: eoffset_feeder.py, record.py, analyze.py.

eoffset_feeder.py runs against a stand-in ``hal`` that records its pins, signals and settings;
record.py against a stand-in ``halsampler`` (a script printing lines); analyze.py on a small
recording made up here, whose figures are known.
"""

import io
import os
from pathlib import Path
import subprocess
import sys
import types

import pytest
from scripts_under_test import load_script

REPO = Path(__file__).resolve().parents[1]


# ------------------------------------------------------------------------- eoffset_feeder.py
class FakeHal:
    """A stand-in ``hal`` module: pins written, signals made, connections and set_p recorded."""

    HAL_S32, HAL_BIT, HAL_FLOAT, HAL_OUT, HAL_IN = 's32', 'bit', 'float', 'out', 'in'

    def __init__(self):
        """Nothing made yet."""
        self.pins = {}
        self.writes = []
        self.signals = {}
        self.connections = []
        self.params = {}
        hal = self

        class Component:
            """A HAL component: its pins."""

            def __init__(self, name):
                self.name = name

            def newpin(self, name, kind, direction):
                assert direction == hal.HAL_OUT
                hal.pins[name] = kind

            def ready(self):
                pass

            def __setitem__(self, name, value):
                assert name in hal.pins, name
                hal.writes.append((name, value))

        self.component = Component

    def new_sig(self, name, kind):
        """Make a signal."""
        self.signals[name] = kind

    def connect(self, pin, signal):
        """Connect a pin to a signal."""
        assert signal in self.signals, signal
        self.connections.append((pin, signal))

    def set_p(self, name, value):
        """Set a parameter (as text, as halcmd setp)."""
        self.params[name] = value

    def module(self):
        """Return this as a module."""
        module = types.ModuleType('hal')
        for name in dir(self):
            if not name.startswith('__'):
                setattr(module, name, getattr(self, name))
        return module


def feed(monkeypatch, text, *argv):
    """Run eoffset_feeder.py's main on ``text`` as stdin; return the fake hal."""
    hal = FakeHal()
    monkeypatch.setitem(sys.modules, 'hal', hal.module())
    feeder = load_script('prs3_eoffset_feeder', 'linuxcnc/eoffset_feeder.py')
    monkeypatch.setattr(feeder, 'hal', hal.module())
    monkeypatch.setattr(sys, 'stdin', io.StringIO(text))
    assert feeder.main(list(argv)) == 0
    return hal


def test_the_feeder_wires_x_and_y_counts_and_enable_to_both_axes(monkeypatch, capsys):
    hal = feed(monkeypatch, '')
    wired = {}
    for pin, signal in hal.connections:
        wired.setdefault(signal, []).append(pin)
    assert wired == {
        'prs3:eoffset-x': ['prs3_eoffset.x-counts', 'axis.x.eoffset-counts'],
        'prs3:eoffset-y': ['prs3_eoffset.y-counts', 'axis.y.eoffset-counts'],
        'prs3:eoffset-enable': [
            'prs3_eoffset.enable',
            'axis.x.eoffset-enable',
            'axis.y.eoffset-enable',
        ],
    }
    assert hal.signals == {'prs3:eoffset-x': 's32', 'prs3:eoffset-y': 's32',
                           'prs3:eoffset-enable': 'bit'}
    # a count is 0.1 um by default: 1e-4 mm, LinuxCNC's unit
    assert {k: float(v) for k, v in hal.params.items()} == pytest.approx(
        {'axis.x.eoffset-scale': 1e-4, 'axis.y.eoffset-scale': 1e-4}, rel=1e-12
    )
    assert hal.writes[0] == ('enable', True)
    out = capsys.readouterr().out
    assert 'eoffset_feeder: ready, one count = 1e-07 m' in out
    assert 'eoffset_feeder: 0 offsets applied, 0 bad lines' in out


def test_each_line_sets_the_counts_in_metres_and_the_end_returns_them_to_zero(
    monkeypatch, capsys
):
    hal = feed(monkeypatch, '1.5e-5 -2e-6\nnonsense\n0.001 0\n1 2 3\n')
    counts = [w for w in hal.writes if w[0] != 'enable']
    assert counts == [
        ('x-counts', 150),
        ('y-counts', -20),
        ('x-counts', 10000),
        ('y-counts', 0),
        ('x-counts', 0),
        ('y-counts', 0),
    ]
    assert 'eoffset_feeder: 2 offsets applied, 2 bad lines' in capsys.readouterr().out


def test_the_count_and_the_unit_set_the_scale(monkeypatch):
    hal = feed(monkeypatch, '1e-5 1e-5\n', '--count-m', '1e-6', '--linear-unit-m', '0.0254')
    assert float(hal.params['axis.x.eoffset-scale']) == pytest.approx(1e-6 / 0.0254)
    assert float(hal.params['axis.y.eoffset-scale']) == pytest.approx(1e-6 / 0.0254)
    assert ('x-counts', 10) in hal.writes and ('y-counts', 10) in hal.writes


# --------------------------------------------------------------------------------- record.py
FAKE_HALSAMPLER = """\
import os, sys
sys.stdout.write(' '.join(sys.argv[1:]) + '\\n')
sys.stdout.flush()
sys.stdout.write('1 0.5 0\\n2 0.6 0\\n3 0.7')
sys.stdout.flush()
sys.exit(int(os.environ.get('FAKE_RC', '0')))
"""


def record(tmp_path, rc=0):
    """Run record.py with the fake halsampler on channel 2; return the run and the outputs."""
    fake = tmp_path / 'halsampler'
    fake.write_text(f'#!{sys.executable}\n{FAKE_HALSAMPLER}')
    fake.chmod(0o755)
    out, arrivals = tmp_path / 'out.txt', tmp_path / 'arrivals.txt'
    run = subprocess.run(
        [sys.executable, str(REPO / 'linuxcnc' / 'record.py'), str(out),
         '--arrivals', str(arrivals), '--channel', '2', '--halsampler', str(fake)],
        capture_output=True, text=True, timeout=60, env={**os.environ, 'FAKE_RC': str(rc)},
    )
    return run, out, arrivals


def test_record_writes_the_lines_as_printed_and_each_with_its_arrival(tmp_path):
    run, out, arrivals = record(tmp_path)
    assert run.returncode == 0, run.stderr
    assert out.read_text() == '-t -c 2\n1 0.5 0\n2 0.6 0\n3 0.7'
    rows = [row.split('\t') for row in arrivals.read_text().splitlines()]
    assert [line for _, line in rows] == ['-t -c 2', '1 0.5 0', '2 0.6 0', '3 0.7']
    stamps = [float(stamp) for stamp, _ in rows]
    assert stamps == sorted(stamps) and all(s > 0 for s in stamps)
    assert run.stdout.startswith('record: 3 lines in ')
    assert run.stdout.rstrip().endswith('halsampler exit code 0')


def test_record_fails_when_halsampler_does(tmp_path):
    run, _, _ = record(tmp_path, rc=3)
    assert run.returncode == 1 and 'halsampler exit code 3' in run.stdout


# -------------------------------------------------------------------------------- analyze.py
def recording(tmp_path, gz=False):
    """
    Write a recording: a 400-line backlog in one read, then one line a read every 1 ms.

    X moves at 2 mm/s (2 um a sample) from sample 1000 to 1500, with one sample (1800) lost;
    B ends at -3 deg.
    """
    rows, x = [], 0.0
    for i in range(3000):
        if i == 1800:
            continue
        if 1000 < i <= 1500:
            x += 0.002
        b = -3.0 if i >= 2500 else 0.0
        t = 50.0 if i < 400 else 50.0 + (i - 399) * 1e-3
        rows.append(f'{t:.6f}\t{i} {x:.6f} 0.000000 0.000000 0.000000 {b:.6f} 0 ')
    text = '\n'.join(rows) + '\n'
    if gz:
        import gzip

        path = tmp_path / 'made.txt.gz'
        with gzip.open(path, 'wt') as f:
            f.write(text)
        return path
    path = tmp_path / 'made.txt'
    path.write_text(text)
    return path


@pytest.mark.parametrize('gz', [False, True])
def test_analyze_prints_the_figures_of_a_recording(tmp_path, capsys, gz):
    analyze = load_script('prs3_linuxcnc_analyze', 'linuxcnc/analyze.py')
    assert analyze.main([str(recording(tmp_path, gz))]) == 0
    lines = capsys.readouterr().out.splitlines()
    assert lines[0].endswith(': 2999 samples, index 0..2999')
    assert lines[1] == '  index gaps: 1, overrun column at the end: 0'
    assert lines[2].startswith('  backlog burst: ')
    motion = next(line for line in lines if line.startswith('  motion from'))
    # v 2 mm/s in X; B's step of 3 deg in one 1 ms sample: 3000 deg/s, then 3e6 deg/s^2
    assert 'max |v| X Y Z A B [2.0, 0.0, 0.0, 0.0, 3000.0]' in motion
    assert 'max |a| [2000.0, 0.0, 0.0, 0.0, 3000000.0] (mm, deg, s)' in motion
    assert '  final X Y Z A B: [1.0, 0.0, 0.0, 0.0, -3.0]' in lines
    assert 'lost 1 + 0' in lines[-1]


# ---------------------------------------------------------------------- scripts/linuxcnc.sh
FAKE_PYTHON = """\
#!/bin/bash
# stands in for the venv's python: logs how it was started, then plays its part
echo "$*" >> "$FAKE_LOG"
case "$*" in
  *linuxcnc_bridge*) [ "$FAKE_BRIDGE_RC" = hold ] && exec sleep 120
    echo "prs3_linuxcnc: prog.ngc: the summary"; exit "$FAKE_BRIDGE_RC" ;;
  *prs3_ros.node*) [ "$FAKE_NODE_RC" = hold ] && exec sleep 120
    echo "node: refused"; exit "$FAKE_NODE_RC" ;;
  *) exec sleep 120 ;;
esac
"""


def linuxcnc_sh(tmp_path, *argv, bridge='0', node='hold'):
    """Run scripts/linuxcnc.sh with a stand-in venv; return the run and the processes' argv."""
    venv = tmp_path / 'venv'
    (venv / 'bin').mkdir(parents=True)
    python = venv / 'bin' / 'python'
    python.write_text(FAKE_PYTHON)
    python.chmod(0o755)
    stamp = (REPO / 'requirements.txt').read_bytes() + (REPO / 'setup.py').read_bytes()
    (venv / '.prs3-requirements').write_bytes(stamp)  # env.sh installs nothing
    log = tmp_path / 'started.txt'
    log.write_text('')
    run = subprocess.run(
        ['bash', str(REPO / 'scripts' / 'linuxcnc.sh'), *argv],
        capture_output=True, text=True, timeout=120, cwd=tmp_path,
        env={**os.environ, 'PRS3_VENV': str(venv), 'FAKE_LOG': str(log),
             'FAKE_BRIDGE_RC': bridge, 'FAKE_NODE_RC': node},
    )
    return run, sorted(log.read_text().splitlines())


def test_linuxcnc_sh_starts_the_three_processes_and_exits_with_the_bridge(tmp_path):
    (tmp_path / 'prog.ngc').write_text('M2\n')
    (tmp_path / 'my.yaml').write_text('')
    run, started = linuxcnc_sh(tmp_path, 'prog.ngc', 'my.yaml', '--', '--compensate')
    assert run.returncode == 0, run.stderr
    assert run.stdout.splitlines()[-1] == 'prs3_linuxcnc: prog.ngc: the summary'
    program, config = tmp_path / 'prog.ngc', tmp_path / 'my.yaml'
    assert started == [
        f'-m prs3_ros.linuxcnc_bridge --config {config} --program {program} --compensate',
        f'-m prs3_ros.mock_drive --config {config}',
        f'-m prs3_ros.node --ros-args --params-file {config} -p start_from:=joint_states',
    ]
    run, started = linuxcnc_sh(tmp_path / 'b', str(program), '--', '--record', 'r.npz',
                               bridge='3')
    assert run.returncode == 3 and 'the bridge failed (exit code 3)' in run.stderr
    assert started[0].endswith(f'--config {REPO}/config/pm1.yaml --program {program} '
                               '--record r.npz')


def test_linuxcnc_sh_ends_with_an_error_when_the_node_stops_first(tmp_path):
    (tmp_path / 'prog.ngc').write_text('M2\n')
    run, _ = linuxcnc_sh(tmp_path, 'prog.ngc', bridge='hold', node='2')
    assert run.returncode == 1
    assert 'prs3 linuxcnc: node stopped (exit code 2) before the program ended' in run.stderr
    assert 'node: refused' in run.stderr


def test_linuxcnc_sh_refuses_no_program_and_an_unreadable_one(tmp_path):
    run, started = linuxcnc_sh(tmp_path)
    assert run.returncode == 2 and run.stderr.startswith('usage: ') and started == []
    for program in ('missing.ngc', '.'):
        run, started = linuxcnc_sh(tmp_path / program.strip('.') / 'x', program)
        assert run.returncode == 2 and 'not a readable file' in run.stderr and started == []
