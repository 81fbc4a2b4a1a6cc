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

"""The repository's scripts (``bench/replay.py``, ``linuxcnc/limits.py``) imported as modules."""

import importlib.util
from pathlib import Path
import sys

REPO = Path(__file__).resolve().parents[1]


def load_script(name: str, relative: str):
    """
    Import the script ``relative`` (from the repository root) as the module ``name``, once.

    A second call for the same file returns the module the first made, so test files that
    stub its functions share one module; the module goes into ``sys.modules`` before it runs,
    where its dataclasses look their module up.
    """
    path = (REPO / relative).resolve()
    loaded = sys.modules.get(name)
    if loaded is not None and Path(getattr(loaded, '__file__', '')).resolve() == path:
        return loaded
    spec = importlib.util.spec_from_file_location(name, path)
    module = importlib.util.module_from_spec(spec)
    sys.modules[name] = module
    spec.loader.exec_module(module)
    return module
