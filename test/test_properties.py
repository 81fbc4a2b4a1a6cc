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
Property-based tests (Hypothesis) over the ROS-free layers.

* Random mechanisms inside the parameters' documented bounds, and random poses: the inverse and
  forward kinematics round-trip to 1e-9, or a typed error says why not.
* Random sequences of goals, measured states, parameter changes, holds and cycles through both
  controllers: no command is ever non-finite, outside its joint bounds or beyond a velocity or
  acceleration limit, and nothing is raised but the documented refusals.
"""

import math
import random

from hypothesis import event, example, given, HealthCheck, settings
from hypothesis import strategies as st
from prs3_ros.config import build_settings, ConfigError
from prs3_ros.controller import GoalRejected, MeasurementRejected, SpindleHeadController
from prs3_ros.five_axis import FiveAxisController
from prs3_ros.kinematics import ConvergenceError, WorkspaceError
from test_config import FOLDING_PM2

SETTINGS = settings(deadline=None, suppress_health_check=[HealthCheck.too_slow])
SEQUENCES = settings(SETTINGS, max_examples=200)
finite = st.floats(allow_nan=False, allow_infinity=False)
anything = st.one_of(finite, st.sampled_from([math.nan, math.inf, -math.inf, 1e308, -1e308]))


@st.composite
def mechanisms(draw):
    """Parameters of a PM I, PM II or perturbed custom head inside the documented bounds."""
    preset = draw(st.sampled_from(['pm1', 'pm2', 'custom']))
    L = draw(st.floats(0.12, 0.4))
    params = {
        'mechanism.preset': preset,
        'mechanism.leg_length_m': L,
        'limits.tilt_max_rad': [draw(st.floats(0.1, 0.8))] * 2,
        'limits.stroke_m': [0.0, draw(st.floats(0.2, 0.6))],
    }
    if preset == 'pm1':
        R = draw(st.floats(0.05, 0.3))
        params.update({'mechanism.pm1.R_m': R, 'mechanism.pm1.r_m': draw(st.floats(0.02, R))})
    elif preset == 'pm2':
        a = draw(st.floats(0.05, 0.3))
        params.update(
            {
                'mechanism.pm2.a_m': a,
                'mechanism.pm2.b_m': draw(st.floats(0.05, 0.3)),
                'mechanism.pm2.c_m': draw(st.floats(0.02, a)),
                'mechanism.pm2.e_m': draw(st.floats(0.02, 0.2)),
            }
        )
    else:  # PM I with every rail leaning and every leg plane turned a little
        base, rail, normal, attach = [], [], [], []
        for k, deg in enumerate((210.0, 330.0, 90.0)):
            a = math.radians(deg + draw(st.floats(-5.0, 5.0)))
            c, s = math.cos(a), math.sin(a)
            lean = draw(st.floats(-0.1, 0.1))
            u = (lean * c, lean * s, 1.0)
            n_u = math.sqrt(sum(v * v for v in u))
            u = tuple(v / n_u for v in u)
            n = (-s, c, 0.0)  # perpendicular to u (u has no tangential part)
            base += [0.125 * c, 0.125 * s, 0.0]
            rail += list(u)
            normal += list(n)
            attach += [0.08 * c, 0.08 * s, draw(st.floats(-0.01, 0.01))]
        params.update(
            {
                'mechanism.custom.base_m': base,
                'mechanism.custom.rail': rail,
                'mechanism.custom.normal': normal,
                'mechanism.custom.attach_m': attach,
                'mechanism.custom.length_m': [L] * 3,
            }
        )
    return params


@SETTINGS
@given(mechanisms(), st.floats(-1.0, 1.0), st.floats(-1.0, 1.0), st.floats(-0.05, 0.05))
@example(
    params=FOLDING_PM2,
    a=-1.0,
    b=0.0,
    dz=0.0,
).via('a fold inside the tilt range: the forward kinematics found the mirror pose')
def test_random_mechanisms_round_trip_or_say_why(params, a, b, dz):
    try:
        mech = build_settings(params).mechanism
    except ConfigError:
        event('geometry refused')
        return  # a geometry inside the bounds that cannot take its home pose: refused, typed
    psi, theta, z = a * mech.tilt_max[0], b * mech.tilt_max[1], mech.home_z + dz
    try:
        d = mech.inverse(psi, theta, z)
    except WorkspaceError as exc:
        assert exc.limit in ('tilt', 'reach', 'stroke', 'cone')
        event(f'pose refused: {exc.limit}')
        return
    try:
        res = mech.forward_solve(d, (0.95 * psi, 0.95 * theta, z + 0.001))
    except ConvergenceError as exc:
        assert exc.reason in ('max_iterations', 'diverged', 'singular')
        event(f'forward failed: {exc.reason}')
        return
    event(f'round trip {params["mechanism.preset"]}')
    assert abs(res.psi - psi) < 1e-9 and abs(res.theta - theta) < 1e-9 and abs(res.z - z) < 1e-9
    x, y, phi = mech.parasitic(psi, theta, z)
    assert abs(res.x - x) < 1e-9 and abs(res.y - y) < 1e-9 and abs(res.phi - phi) < 1e-9


# ---------------------------------------------------------------------- controller sequences
action = st.one_of(
    st.tuples(st.just('goal'), st.floats(-0.7, 0.7), st.floats(-0.7, 0.7), st.floats(-0.05, 0.05)),
    st.tuples(st.just('goal'), st.floats(-0.7, 0.7), st.floats(-0.7, 0.7), st.floats(-0.05, 0.05)),
    st.tuples(st.just('bad_goal'), anything, anything, anything),
    st.tuples(st.just('measure'), st.lists(anything, min_size=0, max_size=6)),
    st.tuples(st.just('measure_near'), st.floats(-0.02, 0.02)),
    st.tuples(
        st.just('params'),
        st.sampled_from(
            [
                {'limits.max_velocity_m_s': [0.02] * 3},
                {'limits.max_velocity_m_s': [1e-7] * 3},
                {'limits.stroke_m': [0.16, 0.19]},
                {'limits.stroke_m': [0.1, 0.2]},
                {'limits.max_acceleration_m_s2': [0.3] * 3},
                {'mechanism.pm1.r_m': 1e308},
                {'limits.max_jerk_m_s3': [1e-15] * 3},
                {'limits.tilt_max_rad': [0.2, 0.2]},
            ]
        ),
    ),
    st.tuples(st.just('hold')),
    st.tuples(st.just('resume')),
    st.tuples(st.just('home')),
    st.tuples(st.just('halt')),
)
#: An action and the number of control cycles that follow it.
op = st.tuples(action, st.integers(0, 150))
DT = 0.002


def check_cycle(ctl, out, previous_velocity):
    limits = ctl.joint_limits if isinstance(ctl, FiveAxisController) else ctl.limits
    values = out.state.position + out.state.velocity + (out.psi, out.theta, out.z)
    assert all(math.isfinite(v) for v in values), out
    for value, (lo, hi) in zip(out.state.position, ctl.joints.bounds):
        assert lo - 1e-12 <= value <= hi + 1e-12, (value, lo, hi)
    for i, v in enumerate(out.state.velocity):
        assert abs(v) <= limits.max_velocity[i] * (1 + 1e-9) + 1e-12, (i, v)
        if previous_velocity is not None:
            a = (v - previous_velocity[i]) / DT
            assert abs(a) <= limits.max_acceleration[i] * 1.001 + 1e-6, (i, a)


def run_sequence(ctl, ops, submit_goal, apply_params):
    previous = None
    moved = False
    for o, count in ops:
        kind = o[0]
        try:
            if kind == 'goal':
                submit_goal(ctl, o[1], o[2], o[3])
            elif kind == 'bad_goal':
                submit_goal(ctl, o[1], o[2], o[3], raw=True)
            elif kind == 'measure':
                ctl.start_at(o[1])
                previous = None  # a (re)start at a measurement, by definition at rest
            elif kind == 'measure_near':
                ctl.start_at([v + o[1] for v in ctl.joints.state.position])
                previous = None
            elif kind == 'params':
                apply_params(ctl, o[1])
            elif kind == 'hold':
                ctl.hold('test')
            elif kind == 'resume':
                ctl.resume()
            elif kind == 'home':
                ctl.home()
            elif kind == 'halt':
                ctl.halt()
                previous = None  # a halt is a new start: the drive saw no deceleration
        except (GoalRejected, MeasurementRejected, ConfigError):
            pass
        for _ in range(count):
            out = ctl.step()
            check_cycle(ctl, out, previous)
            previous = out.state.velocity
            moved = moved or out.moving
    event('moved' if moved else 'never moved')


def head_goal(ctl, a, b, dz, raw=False):
    mech = ctl.mechanism
    if raw:
        ctl.submit(a, b, dz)
    else:
        ctl.submit(a * mech.tilt_max[0], b * mech.tilt_max[1], mech.home_z + dz)


def head_params(ctl, change):
    s = build_settings(change)
    if ctl.configuration_problem(s.mechanism, s.limits) is None:
        ctl.configure(s.mechanism, s.limits)


@SEQUENCES
@given(st.lists(op, min_size=1, max_size=25))
def test_random_operations_never_command_anything_unsafe_head(ops):
    s = build_settings({'limits.tilt_max_rad': [0.5, 0.5]})
    ctl = SpindleHeadController(s.mechanism, s.limits, cycle_time_s=DT)
    run_sequence(ctl, ops, head_goal, head_params)


FIVE = build_settings(
    {
        'axes': 'head_xy',
        'limits.tilt_max_rad': [0.5, 0.5],
        'joint_names': ['x', 'y', 's1', 's2', 's3'],
    }
)


def five_goal(ctl, a, b, dz, raw=False):
    if raw:
        ctl.submit((a, b, dz), a, b)
    else:
        tip = ctl.machine.tip_of(0.0, 0.0, 0.0, 0.0, ctl.mechanism.home_z + dz, 0.0, 0.0, 0.0)
        ctl.submit((tip[0] + 0.05 * a, tip[1] + 0.05 * b, tip[2]), 0.6 * a * 0.5, 0.6 * b * 0.5)


def five_params(ctl, change):
    s = build_settings({**change, 'axes': 'head_xy', 'joint_names': ['x', 'y', 's1', 's2', 's3']})
    if ctl.configuration_problem(s.machine, *s.five_axis_limits, ctl.interpolation) is None:
        ctl.configure(s.machine, *s.five_axis_limits, ctl.interpolation)


@SEQUENCES
@given(st.lists(op, min_size=1, max_size=20), st.sampled_from(['joint', 'tool']))
@example(
    ops=[
        (('params', {'limits.max_acceleration_m_s2': [0.3, 0.3, 0.3]}), 0),
        (('resume',), 0),
        (('goal', 0.0, 0.5, 0.0), 77),
        (('goal', 0.6875, 0.5, 0.0), 33),
    ],
    interpolation='tool',
).via('found in CI: a tool plan from a moving state, slider 3 at 100.2 % of its acceleration')
def test_random_operations_never_command_anything_unsafe_five_axis(ops, interpolation):
    ctl = FiveAxisController(
        FIVE.machine, *FIVE.five_axis_limits, cycle_time_s=DT, interpolation=interpolation
    )
    run_sequence(ctl, ops, five_goal, five_params)


# ---------------------------------------------------------------------- stamped streams
@st.composite
def streams(draw):
    """Draw a stamped goal stream: a random walk of random speed and rate, jumps and holes."""
    rate = draw(st.sampled_from([50.0, 100.0, 200.0, 500.0, 1000.0]))
    count = draw(st.integers(20, 300))
    step = draw(st.floats(1e-5, 0.02))  # rad per goal: slow to far beyond the joints' limits
    jitter = draw(st.floats(0.0, 0.4))
    seed = draw(st.integers(0, 2**16))
    return rate, count, step, jitter, seed


def stream_goals(rate, count, step, jitter, seed, tilt_max):
    rng = random.Random(seed)
    psi = theta = 0.0
    t = 0.0
    for k in range(count):
        if rng.random() < 0.02:
            t += rng.uniform(0.0, 0.2)  # a hole, or the end of one stream and a new one
        if rng.random() < 0.01:
            psi, theta = rng.uniform(-1, 1) * tilt_max, rng.uniform(-1, 1) * tilt_max  # a jump
        psi = max(-tilt_max, min(tilt_max, psi + rng.uniform(-step, step)))
        theta = max(-tilt_max, min(tilt_max, theta + rng.uniform(-step, step)))
        yield t + rng.uniform(-jitter, jitter) / rate, psi, theta
        t += 1.0 / rate


def run_stream(ctl, goals, submit, extra_cycles=400):
    previous = previous_a = None
    pending = next(goals, None)
    k = 0
    while pending is not None or extra_cycles > 0:
        k += 1
        t = k * DT
        while pending is not None and pending[0] <= t:
            try:
                submit(ctl, pending)
            except (GoalRejected, MeasurementRejected):
                pass
            pending = next(goals, None)
        if pending is None:
            extra_cycles -= 1
        out = ctl.step(now_s=t)
        check_cycle(ctl, out, previous)
        if previous is not None:  # and the jerk, which streams exercise
            limits = ctl.joint_limits if isinstance(ctl, FiveAxisController) else ctl.limits
            for i, (a, a0) in enumerate(zip(out.state.acceleration, previous_a)):
                assert abs(a - a0) / DT <= limits.max_jerk[i] * (1 + 1e-9), (i, a, a0)
        previous, previous_a = out.state.velocity, out.state.acceleration
    event(f'stream brakes {ctl.tracker.brakes > 0}, fallbacks {ctl.tracker.fallbacks > 0}')


STREAMS = settings(SETTINGS, max_examples=120)


@STREAMS
@given(streams())
@example((50.0, 25, 0.001, 0.001, 93))  # found: a braking state over the limit counted viable
def test_random_stamped_streams_never_command_anything_unsafe_head(stream):
    s = build_settings({'limits.tilt_max_rad': [0.5, 0.5]})
    ctl = SpindleHeadController(s.mechanism, s.limits, cycle_time_s=DT)
    z = s.mechanism.home_z
    goals = stream_goals(*stream, 0.45)
    run_stream(ctl, goals, lambda c, g: c.submit(g[1], g[2], z, stamp_s=g[0]))


@STREAMS
@given(streams(), st.sampled_from(['joint', 'tool']))
def test_random_stamped_streams_never_command_anything_unsafe_five_axis(stream, interpolation):
    ctl = FiveAxisController(
        FIVE.machine, *FIVE.five_axis_limits, cycle_time_s=DT, interpolation=interpolation
    )
    tip = ctl.machine.tip_of(0.0, 0.0, 0.0, 0.0, ctl.mechanism.home_z, 0.0, 0.0, 0.0)
    goals = stream_goals(*stream, 0.3)
    run_stream(ctl, goals, lambda c, g: c.submit(tip, g[1], g[2], stamp_s=g[0]))
