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

"""ROS's flake8 configuration (ament_flake8) over the package, tests, launch files, benches."""

from lint_paths import python_files
import pytest


@pytest.mark.flake8
@pytest.mark.linter
def test_flake8():
    main_with_errors = pytest.importorskip('ament_flake8.main').main_with_errors
    pytest.importorskip('flake8_quotes')  # ament_flake8's plugins come with rosdep, not pip
    pytest.importorskip('flake8_import_order')
    rc, errors = main_with_errors(argv=[str(p) for p in python_files()])
    assert rc == 0, f'{len(errors)} code style errors / warnings:\n' + '\n'.join(errors)
