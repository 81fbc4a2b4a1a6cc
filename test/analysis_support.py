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

"""What the analysis CLI's tests share: a pose's reachability and the figures a run saved."""

from prs3_ros.kinematics import WorkspaceError


def reachable(mech, psi, theta, z) -> bool:
    """Tell whether the scalar inverse kinematics reaches the pose (no WorkspaceError)."""
    try:
        mech.inverse_tuple(psi, theta, z)
    except WorkspaceError:
        return False
    return True


def keep_saved_figures(monkeypatch) -> list:
    """Return a list that every matplotlib figure saved from now on is appended to."""
    from matplotlib.figure import Figure

    saved = []
    original = Figure.savefig

    def keep(fig, *args, **kwargs):
        saved.append(fig)
        return original(fig, *args, **kwargs)

    monkeypatch.setattr(Figure, 'savefig', keep)
    return saved
