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

"""Shared test helpers: the paper's tables and a few mechanisms."""

import json
import math
import os
from pathlib import Path

from hypothesis import settings
import numpy as np
from prs3_ros.kinematics import Leg, Mechanism
import pytest

# CI runs the property tests on a fixed sequence of examples (HYPOTHESIS_PROFILE=ci, set by
# .ci/run), so a landing does not depend on what a random seed happens to try; local runs explore.
settings.register_profile('ci', derandomize=True, print_blob=True)
settings.load_profile(os.environ.get('HYPOTHESIS_PROFILE', 'default'))

HERE = Path(__file__).resolve().parent
SHARED_TABLES = HERE.parents[1] / 'shared' / 'reference' / 'paper_tables.json'
VENDORED_TABLES = HERE / 'data' / 'paper_tables.json'


@pytest.fixture(scope='session')
def paper_tables():
    """Return the paper's Tables 3 and 5 (shared/ when it is beside the repo, else our copy)."""
    path = SHARED_TABLES if SHARED_TABLES.exists() else VENDORED_TABLES
    return json.loads(path.read_text())


def skewed_mechanism() -> Mechanism:
    """Build a general 3-PRS: tilted rails, off-axis leg planes, attach points off the plane."""
    legs = []
    for k, deg in enumerate((200.0, 335.0, 95.0)):
        a = math.radians(deg)
        radial = np.array([math.cos(a), math.sin(a), 0.0])
        tangent = np.array([-math.sin(a), math.cos(a), 0.0])
        rail = np.array([0.0, 0.0, 1.0]) - 0.15 * radial  # leaning inwards
        rail /= np.linalg.norm(rail)
        # normal: perpendicular to the rail, rotated a little out of the radial plane
        normal = tangent + 0.1 * np.cross(rail, tangent)
        normal -= rail * (normal @ rail)
        normal /= np.linalg.norm(normal)
        base = 0.13 * radial + 0.01 * tangent + np.array([0.0, 0.0, 0.002 * k])
        attach = 0.075 * np.array([math.cos(a + 0.05), math.sin(a + 0.05), 0.0]) + [0, 0, -0.005]
        legs.append(
            Leg(base=base, rail=rail, normal=normal, attach=attach, length=0.21 + 0.005 * k)
        )
    return Mechanism(legs=tuple(legs), stroke=(0.08, 0.25), tilt_max=(0.6, 0.6))


@pytest.fixture
def context():
    """Return a private rclpy Context of the test's own (in-process nodes), shut down after."""
    import rclpy
    from rclpy.context import Context
    from ros_probe import domain_id

    ctx = Context()
    rclpy.init(context=ctx, domain_id=domain_id(61))
    yield ctx
    rclpy.try_shutdown(context=ctx)


def solves_on_a_tilt_circle(monkeypatch, ctl, submit, cycles=1500, dt=0.001):
    """
    Follow a 200 Hz stream of a 0.1 rad tilt circle; count the forward solves and iterations.

    ``submit(ctl, psi, theta, t)`` gives one stamped setpoint. Returns the number of
    ``Mechanism.forward_solve`` calls and each cycle's ``fk_iterations``.
    """
    from prs3_ros.kinematics import Mechanism

    calls = []
    real = Mechanism.forward_solve

    def counting(self, d, guess=None, **kw):
        calls.append(guess)
        return real(self, d, guess, **kw)

    monkeypatch.setattr(Mechanism, 'forward_solve', counting)
    iterations = []
    for k in range(cycles):
        t = k * dt
        if k % 5 == 0:
            w = 2 * math.pi * t
            submit(ctl, 0.1 * math.sin(w), 0.1 * math.cos(w) - 0.1, t)
        iterations.append(ctl.step(t).fk_iterations)
    return len(calls), iterations


def settle(ctl, cycles=5000):
    """Step a controller until it is at rest; return that cycle's output."""
    for _ in range(cycles):
        out = ctl.step()
        if not out.moving:
            return out
    raise AssertionError('the head did not come to rest')
