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

"""The source the ROS linters check: named explicitly, so no venv or build output is read."""

from pathlib import Path

REPO = Path(__file__).resolve().parents[1]
#: Folders that hold no source of ours: venvs, build and test output, mutation trees.
SKIPPED = {'build', 'install', 'log', 'figures', 'mutants', 'mutation-report', 'node_modules'}


def python_files() -> list[Path]:
    """Return every Python file of the repository, sorted (none in hidden or output folders)."""
    return sorted(
        path
        for path in REPO.rglob('*.py')
        if not any(
            part.startswith('.') or part in SKIPPED or part.endswith('.egg-info')
            for part in path.relative_to(REPO).parts[:-1]
        )
    )
