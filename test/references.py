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
Independent references for the tests: nothing here calls the module under test.

Rotations from scipy, distances and derivatives computed from the numbers the code commands.
"""

import numpy as np
from ruckig import InputParameter, Result, Ruckig, Trajectory
from scipy.spatial.transform import Rotation


#: The refusal (``limit``) the node gives each kind of goal the mock CNC breaks on purpose: a NaN
#: or an infinity is not finite, a zero quaternion no rotation, the wrong frame the frame, a tilt
#: beyond the limits the tilt, a height out of reach a slider beyond its stroke.
MALFORMED_REFUSALS = {
    'nan': 'non_finite',
    'inf': 'non_finite',
    'zero_quaternion': 'quaternion',
    'wrong_frame': 'frame',
    'tilt': 'tilt',
    'unreachable_z': 'stroke',
}


def platform_rotation(psi, theta, phi):
    """Return ``T = Ry(theta) Rx(psi) Rz(phi)``: scipy's intrinsic Y-X-Z Euler angles."""
    return Rotation.from_euler('YXZ', [theta, psi, phi]).as_matrix()


def segment_distance(p, a, b) -> float:
    """Return the distance of point ``p`` from the segment ``a``-``b``."""
    p, a, b = (np.asarray(v, float) for v in (p, a, b))
    ab = b - a
    t = np.clip(np.dot(p - a, ab) / np.dot(ab, ab), 0.0, 1.0)
    return float(np.linalg.norm(p - (a + t * ab)))


def central_velocity(positions, dt):
    """Return velocities of the inner samples by central differences of positions (N-2, n)."""
    q = np.asarray(positions, float)
    return (q[2:] - q[:-2]) / (2.0 * dt)


def cycle_jerk(accelerations, dt):
    """Return the mean jerk over each cycle, from the commanded accelerations (N-1, n)."""
    return np.diff(np.asarray(accelerations, float), axis=0) / dt


def ruckig_plan(state, target, limits) -> Trajectory:
    """Return the rest-to-rest plan ruckig itself makes from a state, called directly."""
    n = len(target)
    otg, inp, traj = Ruckig(n), InputParameter(n), Trajectory(n)
    inp.current_position = list(state.position)
    inp.current_velocity = list(state.velocity)
    inp.current_acceleration = list(state.acceleration)
    inp.target_position = list(target)
    inp.target_velocity = [0.0] * n
    inp.target_acceleration = [0.0] * n
    inp.max_velocity = list(limits.max_velocity)
    inp.max_acceleration = list(limits.max_acceleration)
    inp.max_jerk = list(limits.max_jerk)
    assert otg.calculate(inp, traj) == Result.Working
    return traj
