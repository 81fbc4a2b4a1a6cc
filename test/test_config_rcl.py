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
A parameter file read by :func:`~prs3_ros.parameters.load_parameters` and by rclpy itself.

The sections a node gets, and which of them wins, are rcl's: the same file is given to an rclpy
node in each namespace, and what that node was given is what the package's reader returns. The
table of keys and what they select is ``test_config_rules.py``'s (apart, so the mutation run of
``parameters`` needs no DDS participant in its forked workers).
"""

from prs3_ros.parameters import load_parameters
import pytest
from test_config_rules import keyed_file, KEYS, SELECTED


@pytest.mark.parametrize('namespace', sorted(SELECTED))
def test_the_selection_and_its_order_are_rclpys_own(tmp_path, namespace):
    """The same file given to rclpy: the parameters a node there gets are what we read."""
    import rclpy
    from rclpy.context import Context
    from ros_probe import domain_id

    keys = list(KEYS)
    keys.insert(3, keys.pop(0))  # '/**' after two more specific keys: the later one wins
    path = keyed_file(tmp_path, keys)
    args = ['--ros-args', '--params-file', str(path)]
    if namespace:
        args += ['-r', f'__ns:={namespace}']
    context = Context()
    rclpy.init(context=context, args=args, domain_id=domain_id(51))
    try:
        node = rclpy.create_node(
            'prs3_kinematics',
            context=context,
            automatically_declare_parameters_from_overrides=True,
        )
        own = {
            name: p.value
            for name, p in node.get_parameters_by_prefix('').items()
            if name not in ('use_sim_time', 'start_type_description_service')
        }
        node.destroy_node()
    finally:
        rclpy.try_shutdown(context=context)
    assert load_parameters(path, namespace=namespace) == own
    assert own['last'] == max(i for i, key in enumerate(keys) if key in SELECTED[namespace])
