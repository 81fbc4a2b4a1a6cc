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
How the executables start and stop: the entry points, the command line, the signals, ``run``.

Whatever installs signal handlers (and the shutdown watchdog, which ends its process) runs in a
process of its own.
"""

import subprocess
import sys
import types

from prs3_ros import entry, runtime
from prs3_ros.parameters import ConfigError
import pytest
from ros_probe import domain_id, REPO, ros_env

ENTRY_MODULES = {
    'prs3_node': 'node',
    'prs3_mock_cnc': 'mock_cnc',
    'prs3_mock_drive': 'mock_drive',
    'prs3_echo': 'echo',
    'prs3_lifecycle_node': 'lifecycle_node',
    'prs3_linuxcnc': 'linuxcnc_bridge',
}


@pytest.mark.parametrize('name', sorted(ENTRY_MODULES))
def test_each_entry_point_catches_the_signals_then_runs_its_own_executable(name, monkeypatch):
    calls = []
    monkeypatch.setattr(entry, 'catch_signals', lambda: calls.append('signals'))
    for exe, module in ENTRY_MODULES.items():
        fake = types.ModuleType(f'prs3_ros.{module}')
        fake.main = lambda exe=exe: calls.append(exe) or exe
        monkeypatch.setitem(sys.modules, f'prs3_ros.{module}', fake)
    assert getattr(entry, name)() == name
    assert calls == ['signals', name]
    # and setup.py installs the executable of that name on this entry point
    assert f"'{name} = prs3_ros.entry:{name}'" in (REPO / 'setup.py').read_text()


def test_the_ros_arguments_are_the_command_line_from_ros_args_on():
    argv = ['--every', '3', '--ros-args', '-p', 'a:=1', '--params-file', 'x.yaml']
    assert runtime.split_ros_args(argv) == (
        ['--every', '3'],
        ['--ros-args', '-p', 'a:=1', '--params-file', 'x.yaml'],
    )
    assert runtime.split_ros_args(['--every', '3']) == (['--every', '3'], [])


def test_every_params_file_is_checked_and_a_missing_path_is_a_config_error(tmp_path):
    good = tmp_path / 'good.yaml'
    good.write_text('/**:\n  ros__parameters:\n    control_rate_hz: 100.0\n')
    runtime.check_params_files(['--ros-args', '--params-file', str(good)])
    with pytest.raises(ConfigError, match='--params-file needs a path'):
        runtime.check_params_files(['--ros-args', '--params-file', str(good), '--params-file'])
    missing = str(tmp_path / 'missing.yaml')
    with pytest.raises(ConfigError, match='missing.yaml'):
        runtime.check_params_files(
            ['--ros-args', '--params-file', str(good), '--params-file', missing]
        )


RUN_SCRIPT = """
import gc, os, signal, sys
sys.path.insert(0, {repo!r})
import rclpy
from rclpy.node import Node
from prs3_ros import runtime

class Counter(Node):
    def __init__(self):
        super().__init__('prs3_run_probe')
        self.count = 0
        self.frozen = None
        self.create_timer(0.005, self.tick)

    def tick(self):
        self.count += 1
        if self.count == {signal_at}:
            os.kill(os.getpid(), signal.SIGTERM)
        if self.count == 400:  # the bound of a run that misses its end
            os.kill(os.getpid(), signal.SIGTERM)

    def done(self):
        self.frozen = gc.get_freeze_count()  # not in tick: it walks every frozen object
        return self.count >= {until_at}

nodes = []

def make():
    nodes.append(Counter())
    return nodes[0]

def on_stop(node):
    print('on_stop', node.count, rclpy.ok(), flush=True)

code = runtime.run('probe', ['--ros-args'], make, until=lambda n: n.done(), on_stop=on_stop)
print('ended', code, nodes[0].count, nodes[0].frozen > 0, rclpy.ok(), flush=True)
"""


def run_probe(signal_at, until_at, offset):
    code = RUN_SCRIPT.format(repo=str(REPO), signal_at=signal_at, until_at=until_at)
    out = subprocess.run(
        [sys.executable, '-c', code],
        env=ros_env(domain_id(offset)),
        capture_output=True,
        text=True,
        timeout=60,
    )
    assert out.returncode == 0, out.stderr
    return out.stdout.split('\n')


def test_run_ends_on_until_of_its_node_without_on_stop_and_shuts_rclpy_down():
    lines = run_probe(signal_at=-1, until_at=5, offset=95)
    words = lines[0].split()
    assert words[0] == 'ended' and words[1] == '0'
    assert 5 <= int(words[2]) < 400  # until(node) ended it, not the bound's signal
    assert words[3:] == ['True', 'False']  # gc frozen while spinning; rclpy down after


def test_run_ends_on_sigterm_with_on_stop_while_rclpy_is_up():
    lines = run_probe(signal_at=5, until_at=10**9, offset=96)
    on_stop, ended = lines[0].split(), lines[1].split()
    assert on_stop[0] == 'on_stop' and on_stop[2] == 'True'
    assert ended[:2] == ['ended', '0'] and int(ended[2]) < 400 and ended[3:] == ['True', 'False']


SIGNAL_SCRIPT = """
import os, signal, sys
sys.path.insert(0, {repo!r})
from prs3_ros.signals import catch_signals
stop = catch_signals()
assert catch_signals() is stop
print(stop.is_set(), end=' ')
os.kill(os.getpid(), signal.{sig})
print(stop.wait(10), flush=True)
"""


@pytest.mark.parametrize('sig', ['SIGINT', 'SIGTERM'])
def test_a_signal_sets_the_stop_flag_and_raises_nothing(sig):
    out = subprocess.run(
        [sys.executable, '-c', SIGNAL_SCRIPT.format(repo=str(REPO), sig=sig)],
        capture_output=True,
        text=True,
        timeout=60,
    )
    assert out.returncode == 0, out.stderr
    assert out.stdout.split() == ['False', 'True']
    assert out.stderr == ''
