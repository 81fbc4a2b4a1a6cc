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

"""ament_python shell: the package, its index, package.xml, config/, launch/, rviz/, linuxcnc/."""

from glob import glob

from setuptools import find_packages, setup

package_name = 'prs3_ros'

setup(
    name=package_name,
    version='0.1.0',
    packages=find_packages(exclude=['test', 'bench']),
    package_data={package_name: ['py.typed']},
    data_files=[
        ('share/ament_index/resource_index/packages', ['resource/' + package_name]),
        ('share/' + package_name, ['package.xml']),
        ('share/' + package_name + '/config', glob('config/*.yaml')),
        ('share/' + package_name + '/launch', glob('launch/*.launch.py')),
        ('share/' + package_name + '/rviz', glob('rviz/*.rviz')),
        (
            'share/' + package_name + '/linuxcnc',
            [
                'linuxcnc/' + name
                for name in (
                    'prs3_head.ini',
                    'prs3_sampler.hal',
                    'prs3_head.tbl',
                    'run_program.py',
                    'eoffset_feeder.py',
                    'sampler_reader.py',
                )
            ],
        ),
        ('share/' + package_name + '/linuxcnc/programs', glob('linuxcnc/programs/*.ngc')),
    ],
    install_requires=['setuptools'],
    zip_safe=True,
    maintainer='prs3_ros developers',
    maintainer_email='dev@prs3-ros.invalid',
    description=(
        '3-PRS spindle head: kinematics, parasitic-motion compensation, ruckig slider trajectories'
    ),
    license='Apache-2.0',
    tests_require=['pytest'],
    entry_points={
        'console_scripts': [
            'prs3-analyze = prs3_ros.analysis:main',
            'prs3-calibrate = prs3_ros.calibrate:main',
            'prs3_node = prs3_ros.entry:prs3_node',
            'prs3_mock_cnc = prs3_ros.entry:prs3_mock_cnc',
            'prs3_echo = prs3_ros.entry:prs3_echo',
            'prs3_mock_drive = prs3_ros.entry:prs3_mock_drive',
            'prs3_lifecycle_node = prs3_ros.entry:prs3_lifecycle_node',
            'prs3_linuxcnc = prs3_ros.entry:prs3_linuxcnc',
        ],
    },
)
