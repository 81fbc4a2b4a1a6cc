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
The launch files' arguments and what they pass to each node, without starting anything.

Each launch file of this tree (launch/, not the installed copy) builds its description, its
OpaqueFunction runs in a launch context holding the arguments, and the nodes it returns are
read: executable, namespace, parameters, arguments, remappings, the exit handlers. The launches
running for real are test_launch_*.py's and test_cli.py's.
"""

from pathlib import Path

from launch_support import LAUNCH_MISSING
import pytest
from scripts_under_test import load_script

REPO = Path(__file__).resolve().parents[1]
PROGRAM = REPO / 'test' / 'data' / 'linuxcnc' / 'chain_head.ngc'

pytestmark = pytest.mark.skipif(LAUNCH_MISSING is not None, reason=str(LAUNCH_MISSING))


def launch_file(name):
    """Import launch/NAME from this tree."""
    return load_script(name.replace('.', '_'), f'launch/{name}')


def expand(context, value):
    """Return a launch value (text, substitutions, nested) as plain Python."""
    from launch.utilities import perform_substitutions

    if isinstance(value, (str, int, float, bool)) or value is None:
        return value
    if isinstance(value, dict):  # parameters: their values as YAML (launch_ros dumps them)
        import yaml

        values = {expand(context, k): expand(context, v) for k, v in value.items()}
        return {k: yaml.safe_load(v) if isinstance(v, str) else v for k, v in values.items()}
    if hasattr(value, 'param_file'):
        return expand(context, value.param_file)
    if all(hasattr(v, 'perform') for v in value):
        return perform_substitutions(context, list(value))
    return [expand(context, v) for v in value]


def run_setup(name, **arguments):
    """Return ``(defaults, nodes, handlers)`` of launch/NAME with these arguments."""
    from launch import LaunchContext
    from launch.actions import DeclareLaunchArgument, OpaqueFunction, RegisterEventHandler
    from launch_ros.actions import Node

    description = launch_file(name).generate_launch_description()
    context = LaunchContext()
    defaults = {}
    for entity in description.entities:
        if isinstance(entity, DeclareLaunchArgument):
            defaults[entity.name] = expand(context, entity.default_value)
    context.launch_configurations.update(defaults)
    context.launch_configurations.update(arguments)
    setups = [e for e in description.entities if isinstance(e, OpaqueFunction)]
    assert len(setups) == 1
    actions = setups[0].execute(context)
    nodes, handlers = {}, {}
    for action in actions:
        if isinstance(action, Node):
            nodes[action.node_executable] = {
                'namespace': expand(context, action._Node__node_namespace),
                'name': expand(context, action._Node__node_name),
                'parameters': expand(context, action._Node__parameters or []),
                'arguments': expand(context, action._Node__arguments or []),
                'remappings': [
                    tuple(expand(context, part) for part in rule)
                    for rule in action._Node__remappings or []
                ],
            }
        elif isinstance(action, RegisterEventHandler):
            handler = action._RegisterEventHandler__event_handler
            target = handler._OnActionEventBase__action_matcher
            handlers[target.node_executable] = handler._OnActionEventBase__on_event.__name__
    return defaults, nodes, handlers


def installed(*parts):
    """Return a path in the installed share directory."""
    from launch_support import share

    return share(*parts)


# ------------------------------------------------------------------ spindle_head.launch.py
def test_spindle_head_defaults_start_the_node_alone_on_pm1():
    defaults, nodes, handlers = run_setup('spindle_head.launch.py')
    assert defaults == {
        'config': installed('config', 'pm1.yaml'),
        'namespace': '',
        'frame_prefix': '',
        'mock': 'false',
        'mock_drive': 'false',
        'mock_pattern': 'circle',
        'mock_rate_hz': '200.0',
        'mock_malformed_every': '0',
        'managed': 'false',
        'rviz': 'false',
    }
    assert list(nodes) == ['prs3_node']
    assert nodes['prs3_node']['name'] == 'prs3_kinematics'
    assert nodes['prs3_node']['parameters'] == [installed('config', 'pm1.yaml')]
    assert handlers == {'prs3_node': '_failed'}


def test_spindle_head_mock_passes_the_config_pattern_rate_and_prefixed_frames(tmp_path):
    config = REPO / 'config' / 'pm1.yaml'
    _, nodes, handlers = run_setup(
        'spindle_head.launch.py', config=str(config), namespace='head1', frame_prefix='head1/',
        mock='true', mock_pattern='step', mock_rate_hz='50', mock_malformed_every='7',
    )
    assert set(nodes) == {'prs3_node', 'prs3_mock_drive', 'prs3_mock_cnc'}
    assert {n['namespace'] for n in nodes.values()} == {'head1'}
    from prs3_ros.parameters import DEFAULTS, load_parameters

    params = load_parameters(str(config), namespace='/head1')
    frames = {
        name: 'head1/' + str(params.get(name, DEFAULTS[name]))
        for name in ('base_frame', 'machine_frame')
    }
    assert frames['base_frame'] != frames['machine_frame']
    assert nodes['prs3_node']['parameters'] == [str(config), frames]
    assert nodes['prs3_mock_drive']['arguments'] == ['--config', str(config)]
    assert nodes['prs3_mock_cnc']['arguments'] == [
        '--config', str(config), '--pattern', 'step', '--rate-hz', '50',
        '--malformed-every', '7', '--frame', frames['base_frame'],
        '--machine-frame', frames['machine_frame'], '--wait-for-subscriber',
    ]
    assert handlers == dict.fromkeys(nodes, '_failed')


def test_spindle_head_mock_drive_alone_managed_and_rviz():
    _, nodes, handlers = run_setup(
        'spindle_head.launch.py', mock_drive='true', managed='true', rviz='true', namespace='h2'
    )
    assert set(nodes) == {'prs3_lifecycle_node', 'prs3_mock_drive', 'rviz2'}
    assert nodes['prs3_lifecycle_node']['name'] == 'prs3_kinematics'
    assert nodes['rviz2']['arguments'] == ['-d', installed('rviz', 'prs3.rviz')]
    assert nodes['rviz2']['remappings'] == [('/markers', 'markers')]
    assert nodes['rviz2']['namespace'] == 'h2'
    assert 'rviz2' not in handlers  # closing RViz is no failure


def test_spindle_head_refuses_a_bad_flag_and_a_bad_config(tmp_path):
    module = launch_file('spindle_head.launch.py')
    with pytest.raises(Exception, match='mock:=yes: expected true or false'):
        run_setup('spindle_head.launch.py', mock='yes')
    with pytest.raises(Exception, match='refused, nothing started'):
        run_setup('spindle_head.launch.py', config=str(tmp_path / 'missing.yaml'))
    assert module.LaunchRefused


# ---------------------------------------------------------------------- linuxcnc.launch.py
def test_linuxcnc_defaults_run_the_program_from_joint_states():
    defaults, nodes, handlers = run_setup('linuxcnc.launch.py', program=str(PROGRAM))
    assert defaults == {
        'program': '',
        'config': installed('config', 'pm1.yaml'),
        'namespace': '',
        'tracking': '',
        'control_rate_hz': '',
        'stream_delay_s': '',
        'compensate': 'false',
        'record': '',
    }
    config = installed('config', 'pm1.yaml')
    assert set(nodes) == {'prs3_node', 'prs3_mock_drive', 'prs3_linuxcnc'}
    assert nodes['prs3_node']['parameters'] == [config, {'start_from': 'joint_states'}]
    assert nodes['prs3_mock_drive']['arguments'] == ['--config', config]
    from prs3_ros.parameters import load_parameters

    delay = float(load_parameters(config).get('stream.delay_s', 0.0))
    assert nodes['prs3_linuxcnc']['arguments'] == [
        '--config', config, '--program', str(PROGRAM), '--delay-s', str(delay),
    ]
    assert handlers == {
        'prs3_node': '_failed', 'prs3_mock_drive': '_failed', 'prs3_linuxcnc': '_bridge_ended',
    }


def test_linuxcnc_overrides_reach_the_node_and_the_bridge(tmp_path):
    _, nodes, _ = run_setup(
        'linuxcnc.launch.py', program=str(PROGRAM), namespace='cnc', tracking='stream',
        control_rate_hz='500', stream_delay_s='0.02', compensate='true',
        record=str(tmp_path / 'run.npz'),
    )
    assert {n['namespace'] for n in nodes.values()} == {'cnc'}
    assert nodes['prs3_node']['parameters'][1] == {
        'start_from': 'joint_states', 'tracking': 'stream', 'control_rate_hz': 500.0,
        'stream.delay_s': 0.02,
    }
    assert nodes['prs3_linuxcnc']['arguments'][4:] == [
        '--compensate', '--delay-s', '0.02', '--record', str(tmp_path / 'run.npz'),
    ]


def test_linuxcnc_point_tracking_judges_without_a_delay():
    _, nodes, _ = run_setup(
        'linuxcnc.launch.py', program=str(PROGRAM), tracking='point', stream_delay_s='0.02'
    )
    assert nodes['prs3_linuxcnc']['arguments'][-2:] == ['--delay-s', '0.0']


@pytest.mark.parametrize(
    'arguments, refusal',
    [
        ({'program': ' '}, 'program:=PATH.ngc is required'),
        ({'program': 'missing.ngc'}, 'not a readable file, nothing started'),
        ({'tracking': 'fast'}, 'tracking:=fast: expected stream or point'),
        ({'stream_delay_s': '0.6'}, 'expected 0 to 0.5 s'),
        ({'stream_delay_s': '-0.01'}, 'expected 0 to 0.5 s'),
        ({'stream_delay_s': 'nan'}, 'expected 0 to 0.5 s'),
        ({'control_rate_hz': 'fast'}, 'not a number'),
        ({'compensate': 'yes'}, 'compensate:=yes: expected true or false'),
        (
            {'compensate': 'true', 'config': str(REPO / 'config' / 'pm1_xy.yaml')},
            'compensate:=true is for axes: head',
        ),
    ],
)
def test_linuxcnc_refuses_bad_arguments_before_anything_starts(arguments, refusal):
    arguments = {'program': str(PROGRAM), **arguments}
    with pytest.raises(Exception, match=refusal):
        run_setup('linuxcnc.launch.py', **arguments)


def test_linuxcnc_bridge_exit_codes_end_the_launch(tmp_path):
    import types

    module = launch_file('linuxcnc.launch.py')
    bridge = types.SimpleNamespace(name='prs3_linuxcnc-3')
    for code, why in ((1, 'LinuxCNC or the chain failed'), (2, 'a configuration or argument'),
                      (3, 'the node refused some of its goals'), (-9, 'killed or crashed')):
        event = types.SimpleNamespace(returncode=code, action=bridge)
        with pytest.raises(module.LaunchRefused, match=why):
            module._bridge_ended(event, None)
    from launch.actions import EmitEvent

    done = module._bridge_ended(types.SimpleNamespace(returncode=0, action=bridge), None)
    assert any(isinstance(action, EmitEvent) for action in done)
    assert module._failed(types.SimpleNamespace(returncode=0, action=bridge), None) is None
    with pytest.raises(module.LaunchRefused, match='code 2 \\(a configuration it refuses'):
        module._failed(types.SimpleNamespace(returncode=2, action=bridge), None)
