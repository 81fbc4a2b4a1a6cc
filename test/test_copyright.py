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
Copyright and license headers.

ament_copyright runs where it is installed (a ROS install; no registry here serves it). The same
rule is also checked directly, so the test means something everywhere: each Python file opens with
a copyright line and the Apache-2.0 header that package.xml and LICENSE declare.
"""

import re

from lint_paths import python_files, REPO
import pytest

APACHE_HEADER = (
    'Licensed under the Apache License, Version 2.0 (the "License");',
    'you may not use this file except in compliance with the License.',
    'You may obtain a copy of the License at',
    'http://www.apache.org/licenses/LICENSE-2.0',
    'Unless required by applicable law or agreed to in writing, software',
    'distributed under the License is distributed on an "AS IS" BASIS,',
    'WITHOUT WARRANTIES OR CONDITIONS OF ANY KIND, either express or implied.',
    'See the License for the specific language governing permissions and',
    'limitations under the License.',
)


def header_problem(text: str) -> str | None:
    """
    Return what is wrong with a file's leading comment block, or None when it is right.

    A first ``#!`` line (a script LinuxCNC or the shell runs directly) comes before the block.
    """
    lines = []
    rows = text.splitlines()
    if rows and rows[0].startswith('#!'):
        rows = rows[1:]
    for line in rows:
        if not line.startswith('#'):
            break
        lines.append(line.lstrip('#').strip())
    if not lines or not re.fullmatch(r'Copyright \d{4}(-\d{4})? \S.*', lines[0]):
        return 'no copyright line first'
    body = [line for line in lines[1:] if line]
    if tuple(body[0:len(APACHE_HEADER)]) != APACHE_HEADER:
        return 'no Apache-2.0 license header after the copyright line'
    return None


def test_every_python_file_has_the_copyright_and_license_header():
    problems = [f'{p.relative_to(REPO)}: {header_problem(p.read_text())}' for p in python_files()]
    problems = [p for p in problems if not p.endswith(': None')]
    assert not problems, '\n'.join(problems)


def test_the_header_check_refuses_what_is_wrong():
    good = '# Copyright 2026 prs3_ros developers\n#\n' + ''.join(
        f'# {line}\n' for line in APACHE_HEADER
    )
    assert header_problem(good + '"""Doc."""\n') is None
    assert header_problem('"""Doc."""\n') == 'no copyright line first'
    assert header_problem(good.replace('Version 2.0', 'Version 3.0')) is not None
    assert header_problem(good.replace('Copyright 2026', 'Copyright')) is not None


def test_license_file_and_package_xml_agree():
    assert 'Version 2.0, January 2004' in (REPO / 'LICENSE').read_text()
    assert '<license>Apache-2.0</license>' in (REPO / 'package.xml').read_text()


@pytest.mark.copyright
@pytest.mark.linter
def test_ament_copyright():
    main = pytest.importorskip('ament_copyright.main').main
    assert main(argv=[str(p) for p in python_files()]) == 0, 'Found errors'
