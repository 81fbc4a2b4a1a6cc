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
The package's layers, read from its own source: no import cycle, no ROS below the bindings.

Every import counts, at module level or inside a function (a lazily imported name is how a cycle
hides), under ``TYPE_CHECKING`` too. The ROS-free modules may import only each other; the leaves
import nothing of the package. A new module must be placed in one of the lists below.
"""

import ast
import os
from pathlib import Path
import subprocess
import sys

import pytest

PACKAGE = Path(__file__).resolve().parents[1] / 'prs3_ros'
#: Modules that import nothing of the package.
LEAVES = {
    'kinematics',
    'datatypes',
    'parameters',
    'signals',
    'timing',
    'realtime',
    'status',
    'clock_sync',
    'inbox',
    'throttle',
}
#: Modules usable without ROS (numpy, ruckig, the standard library).
ROS_FREE = LEAVES | {
    'stamps',
    'trajectory',
    'tracking',
    'machine',
    'config',
    'controller',
    'five_axis',
    'calibration',
    'markers',
    'linuxcnc',
    'analysis',
}
#: The bindings and tools: they may import ROS.
ROS_SIDE = {
    'conversions',
    'node',
    'lifecycle_node',
    'runtime',
    'entry',
    'mock_cnc',
    'mock_drive',
    'echo',
    'calibrate',
    'linuxcnc_bridge',
}
ROS_PACKAGES = {'rclpy', 'builtin_interfaces', 'rcl_interfaces', 'launch', 'launch_ros'}


def modules() -> dict[str, Path]:
    return {p.stem: p for p in sorted(PACKAGE.glob('*.py')) if p.stem != '__init__'}


def imports(path: Path) -> tuple[set[str], set[str]]:
    """Return ``(modules of the package, other top-level packages)`` that ``path`` imports."""
    ours, others = set(), set()
    for node in ast.walk(ast.parse(path.read_text())):
        if isinstance(node, ast.ImportFrom):
            if node.level == 1:  # from .x import y, or from . import x
                if node.module:
                    ours.add(node.module.split('.')[0])
                else:
                    ours.update(alias.name for alias in node.names)
            elif node.module and node.module.startswith('prs3_ros.'):
                ours.add(node.module.split('.')[1])
            elif node.module:
                others.add(node.module.split('.')[0])
        elif isinstance(node, ast.Import):
            for alias in node.names:
                if alias.name.startswith('prs3_ros.'):
                    ours.add(alias.name.split('.')[1])
                else:
                    others.add(alias.name.split('.')[0])
    return ours, others


def is_ros(package: str) -> bool:
    return package in ROS_PACKAGES or package.endswith(('_msgs', '_srvs', '_interfaces'))


def test_every_module_has_a_place_in_the_layers():
    placed = ROS_FREE | ROS_SIDE
    assert set(modules()) <= placed, sorted(set(modules()) - placed)


def test_the_package_has_no_import_cycle():
    graph = {name: imports(path)[0] for name, path in modules().items()}
    for name, targets in graph.items():
        assert targets <= set(graph), (name, targets - set(graph))
    state: dict[str, int] = {}  # 1 on the current path, 2 done
    path: list[str] = []

    def visit(name: str) -> None:
        state[name] = 1
        path.append(name)
        for target in sorted(graph[name]):
            if state.get(target) == 1:
                start = path.index(target)
                cycle = path[start:] + [target]
                raise AssertionError('import cycle: ' + ' -> '.join(cycle))
            if target not in state:
                visit(target)
        path.pop()
        state[name] = 2

    for name in sorted(graph):
        if name not in state:
            visit(name)


@pytest.mark.parametrize('name', sorted(LEAVES))
def test_a_leaf_imports_nothing_of_the_package(name):
    path = modules().get(name)
    if path is None:
        pytest.skip(f'{name} is not in the package')
    assert imports(path)[0] == set()


@pytest.mark.parametrize('name', sorted(ROS_FREE))
def test_a_ros_free_module_imports_no_ros_and_only_ros_free_modules(name):
    path = modules().get(name)
    if path is None:
        pytest.skip(f'{name} is not in the package')
    ours, others = imports(path)
    assert ours <= ROS_FREE, (name, ours - ROS_FREE)
    assert not [p for p in others if is_ros(p)], (name, sorted(p for p in others if is_ros(p)))


def test_the_ros_free_modules_load_without_rclpy():
    """The same, as Python sees it: importing them all in a fresh interpreter loads no ROS."""
    names = sorted(n for n in ROS_FREE if n in modules())
    code = (
        'import sys\n'
        + ''.join(f'import prs3_ros.{n}\n' for n in names)
        + 'bad = sorted(m for m in sys.modules if m.split(".")[0] in '
        + repr(sorted(ROS_PACKAGES))
        + ' or m.split(".")[0].endswith(("_msgs", "_srvs", "_interfaces")))\n'
        + 'print(",".join(bad))\n'
    )
    env = dict(
        os.environ, PYTHONPATH=str(PACKAGE.parent) + os.pathsep + os.environ.get('PYTHONPATH', '')
    )
    out = subprocess.run(
        [sys.executable, '-c', code], capture_output=True, text=True, env=env, check=True
    )
    assert out.stdout.strip() == '', out.stdout
