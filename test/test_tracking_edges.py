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
A stream's edges joint by joint, in process: steps up and down, and runs into either stroke end.

The streams are made in joint space (a ramp of each joint at its own speed, turned into pose or
tip goals by the forward kinematics, which the controller's inverse turns back to the same joints
to 1e-13 m), so each joint's jump is its own and the place where the stream was going is known
exactly. A step is held to the plan ruckig makes when called directly from the commanded state
the step found, cycle by cycle; the limits to the commanded states' finite differences.
"""

import math

import numpy as np
from prs3_ros.config import build_settings, load_parameters
from prs3_ros.controller import SpindleHeadController
from prs3_ros.datatypes import MotionLimits, SliderState, StreamSettings
from prs3_ros.five_axis import FiveAxisController
from prs3_ros.kinematics import pm1
from prs3_ros.machine import Machine
from prs3_ros.tracking import StreamTracker
import pytest
from references import ruckig_plan
from ros_probe import REPO

HEAD = build_settings(load_parameters(REPO / 'config' / 'pm1.yaml'))
MECH, LIMITS = HEAD.mechanism, HEAD.limits
DT = 0.002  # control period
GOAL_DT = 0.01  # 100 Hz setpoints
THRESHOLD = HEAD.stream.step_threshold_m  # 1 mm
JOINT = MotionLimits(
    (0.2, 0.2, 0.1, 0.1, 0.1), (2.0, 2.0, 1.0, 1.0, 1.0), (40.0, 40.0) + (20.0,) * 3
)
TOOL = MotionLimits(
    (0.1, 0.1, 0.05, 0.5, 0.5), (1.0, 1.0, 0.5, 5.0, 5.0), (20.0,) * 3 + (100.0,) * 2
)


def assert_within_limits(states, limits, bounds):
    q = np.array([s.position for s in states])
    v = np.array([s.velocity for s in states])
    a = np.array([s.acceleration for s in states])
    tol = 1.0 + 1e-9
    assert np.isfinite(q).all() and np.isfinite(v).all() and np.isfinite(a).all()
    assert (np.abs(v) <= np.array(limits.max_velocity) * tol).all()
    assert (np.abs(a) <= np.array(limits.max_acceleration) * tol).all()
    assert (np.abs(np.diff(a, axis=0)) / DT <= np.array(limits.max_jerk) * tol).all()
    assert (np.abs(np.diff(q, axis=0)) / DT <= np.array(limits.max_velocity) * tol).all()
    for i, (lo, hi) in enumerate(bounds):
        assert lo <= q[:, i].min() and q[:, i].max() <= hi, (i, q[:, i].min(), q[:, i].max())


def follow_then_step(ctl, submit, joints_at, count, jump, limits):
    """
    Stream ``count`` setpoints of ``joints_at(t)``, then one displaced by ``jump``; run to rest.

    ``submit(ctl, joints, stamp)`` sends the goal whose joints are ``joints``. Returns the
    commanded state the jump found, the step counts before and after it, the jumped joints and
    every cycle's output from the jump on.
    """
    now = 0.0
    for k in range(count):
        submit(ctl, joints_at(k * GOAL_DT), k * GOAL_DT)
        for _ in range(round(GOAL_DT / DT)):
            ctl.step(now)
            now += DT
    t = count * GOAL_DT
    assert now == pytest.approx(t, abs=1e-12) and ctl.tracker.active
    # where the stream was going: the ramp's own value, which the tracker predicts to 1e-12
    going = joints_at(t)
    assert ctl.tracker.reference.evaluate(t)[0] == pytest.approx(going, abs=1e-12)
    before, steps = ctl.joints.state, ctl.tracker.steps
    jumped = tuple(g + j for g, j in zip(going, jump))
    submit(ctl, jumped, t)
    after = ctl.tracker.steps
    outs = []
    for _ in range(3000):
        outs.append(ctl.step(now))
        now += DT
        if not outs[-1].moving:
            break
    assert not outs[-1].moving
    return before, steps, after, jumped, outs


def check_step(before, steps, after, jumped, outs, ctl, limits, size):
    """Check a step: counted with its size, planned to rest as ruckig plans it, cycle by cycle."""
    assert after == steps + 1 and ctl.tracker.last_step_m == pytest.approx(size, abs=1e-12)
    plan = ruckig_plan(before, jumped, limits)
    for k, out in enumerate(outs, 1):
        if k * DT < plan.duration:
            p, v, a = plan.at_time(k * DT)
        else:
            p, v, a = plan.at_time(plan.duration)[0], [0.0] * len(p), [0.0] * len(p)
        assert out.state.position == pytest.approx(p, abs=1e-12), k
        assert out.state.velocity == pytest.approx(v, abs=1e-11), k
        assert out.state.acceleration == pytest.approx(a, abs=1e-9), k
    assert len(outs) == math.ceil(plan.duration / DT - 1e-9)
    # at rest where ruckig's plan ends: on the jumped setpoint to its precision (a plan from a
    # moving state can end some nanometres off its target: 7.5e-9 m for one joint here)
    assert outs[-1].state.position == pytest.approx(jumped, abs=1e-8)
    assert outs[-1].state.velocity == (0.0,) * len(jumped)


def check_no_step(before, steps, after, jumped, outs, ctl, limits):
    """Not a step: followed as a stream sample, and the stream's end rests on it exactly."""
    assert after == steps and ctl.tracker.steps == steps
    assert ctl.tracker.stream_ends == 1  # it was tracked until the stream ended
    assert outs[0].moving and outs[0].state.position != before.position
    assert outs[-1].state.position == pytest.approx(jumped, abs=1e-12)
    assert outs[-1].state.velocity == (0.0,) * len(jumped)


# ---------------------------------------------------------------- the head's sliders
HOME = MECH.inverse_tuple(*MECH.home)
SPEEDS = (0.01, -0.02, 0.015)  # m/s, each joint its own


def head_ramp(t):
    return tuple(h + v * t for h, v in zip(HOME, SPEEDS))


def submit_sliders(ctl, sliders, stamp):
    """Send the pose goal whose sliders are ``sliders`` (forward kinematics, checked back)."""
    psi, theta, z = MECH.forward(sliders, tol_m=1e-15)
    assert MECH.inverse_tuple(psi, theta, z) == pytest.approx(sliders, abs=1e-13)
    ctl.submit(psi, theta, z, stamp_s=stamp)


def head_controller():
    ctl = SpindleHeadController(MECH, LIMITS, cycle_time_s=DT, stream=HEAD.stream)
    ctl.start_at(HOME)
    return ctl


@pytest.mark.parametrize('sign', [1.0, -1.0], ids=['up', 'down'])
@pytest.mark.parametrize('joint', [0, 1, 2])
def test_a_jump_of_one_slider_just_beyond_the_threshold_is_a_step(joint, sign):
    ctl = head_controller()
    size = THRESHOLD * (1.0 + 1e-6)
    jump = [0.0] * 3
    jump[joint] = sign * size
    result = follow_then_step(ctl, submit_sliders, head_ramp, 30, jump, LIMITS)
    check_step(*result, ctl, LIMITS, size)
    assert_within_limits([o.state for o in result[-1]], LIMITS, [MECH.stroke] * 3)


@pytest.mark.parametrize('sign', [1.0, -1.0], ids=['up', 'down'])
@pytest.mark.parametrize('joint', [0, 1, 2])
def test_a_jump_of_one_slider_at_the_threshold_is_followed(joint, sign):
    ctl = head_controller()
    jump = [0.0] * 3
    jump[joint] = sign * THRESHOLD * (1.0 - 1e-6)
    result = follow_then_step(ctl, submit_sliders, head_ramp, 30, jump, LIMITS)
    check_no_step(*result, ctl, LIMITS)
    assert_within_limits([o.state for o in result[-1]], LIMITS, [MECH.stroke] * 3)


def test_the_step_threshold_is_the_parameter_not_a_constant():
    from prs3_ros.datatypes import StreamSettings

    wide = StreamSettings(step_threshold_m=5e-3)
    ctl = SpindleHeadController(MECH, LIMITS, cycle_time_s=DT, stream=wide)
    ctl.start_at(HOME)
    result = follow_then_step(ctl, submit_sliders, head_ramp, 30, (0.0, -4e-3, 0.0), LIMITS)
    check_no_step(*result, ctl, LIMITS)
    ctl = SpindleHeadController(MECH, LIMITS, cycle_time_s=DT, stream=wide)
    ctl.start_at(HOME)
    result = follow_then_step(ctl, submit_sliders, head_ramp, 30, (0.0, -5.01e-3, 0.0), LIMITS)
    check_step(*result, ctl, LIMITS, 5.01e-3)


# ---------------------------------------------------------------- the five-axis X and Y
FIVE_HEAD = pm1(tilt_max=(0.5236, 0.5236))
MACHINE = Machine(FIVE_HEAD, tool_offset=(0.0, 0.0, -0.12))
TILT = (0.05, -0.03)
TIP_SPEED = (0.02, -0.03)  # m/s of the tip, so of X and Y


def five_controller(interpolation='joint'):
    ctl = FiveAxisController(
        MACHINE, JOINT, TOOL, cycle_time_s=DT, interpolation=interpolation, stream=HEAD.stream
    )
    start = MACHINE.inverse(tip_ramp(0.0), *TILT)
    ctl.start_at(start)
    return ctl


def tip_ramp(t):
    tip0 = MACHINE.tip_of(0.0, 0.0, TILT[0], TILT[1], FIVE_HEAD.home_z, 0.0, 0.0, 0.0)
    return (tip0[0] + TIP_SPEED[0] * t, tip0[1] + TIP_SPEED[1] * t, tip0[2])


def five_ramp(t):
    return tuple(MACHINE.inverse(tip_ramp(t), *TILT))


def submit_joints(ctl, joints, stamp):
    """Send the tip goal whose joints are ``joints`` (X, Y and the sliders)."""
    tip = MACHINE.forward(joints).tip
    assert MACHINE.inverse(tip, *TILT) == pytest.approx(joints, abs=1e-12)
    ctl.submit(tip, *TILT, stamp_s=stamp)


@pytest.mark.parametrize('sign', [1.0, -1.0], ids=['up', 'down'])
@pytest.mark.parametrize('axis', [0, 1], ids=['X', 'Y'])
def test_a_jump_of_x_or_y_just_beyond_the_threshold_is_a_step(axis, sign):
    ctl = five_controller()
    # the ramp moves X and Y only: the sliders hold still
    assert five_ramp(0.3)[2:] == pytest.approx(five_ramp(0.0)[2:], abs=1e-12)
    size = THRESHOLD * (1.0 + 1e-6)
    jump = [0.0] * 5
    jump[axis] = sign * size
    result = follow_then_step(ctl, submit_joints, five_ramp, 30, jump, JOINT)
    check_step(*result, ctl, JOINT, size)
    assert_within_limits([o.state for o in result[-1]], JOINT, MACHINE.bounds)


@pytest.mark.parametrize('sign', [1.0, -1.0], ids=['up', 'down'])
@pytest.mark.parametrize('axis', [0, 1], ids=['X', 'Y'])
def test_a_jump_of_x_or_y_at_the_threshold_is_followed(axis, sign):
    ctl = five_controller()
    jump = [0.0] * 5
    jump[axis] = sign * THRESHOLD * (1.0 - 1e-6)
    result = follow_then_step(ctl, submit_joints, five_ramp, 30, jump, JOINT)
    check_no_step(*result, ctl, JOINT)


def test_a_five_axis_step_in_tool_interpolation_is_a_joint_plan_too():
    """From a moving tracked state only the joints know where the head is."""
    ctl = five_controller('tool')
    size = THRESHOLD * (1.0 + 1e-6)
    result = follow_then_step(ctl, submit_joints, five_ramp, 30, (0.0, -size, 0, 0, 0), JOINT)
    check_step(*result, ctl, JOINT, size)


# ---------------------------------------------------------------- into either end of the stroke
@pytest.mark.parametrize('end', ['lower', 'upper'])
@pytest.mark.parametrize('joint', [0, 1, 2])
def test_a_stream_into_the_stroke_brakes_once_stays_inside_and_rests_on_its_goal(joint, end):
    """One slider at 80 mm/s to 0.1 mm inside an end of the stroke, where its stream stops."""
    lo, hi = MECH.stroke
    stop = hi - 1e-4 if end == 'upper' else lo + 1e-4
    sign = 1.0 if end == 'upper' else -1.0
    others = 0.175 if end == 'upper' else 0.125

    def sliders_at(t):
        d = [others] * 3
        d[joint] = stop - sign * max(0.0, 0.04 - 0.08 * t)  # 40 mm in 0.5 s, then held
        return tuple(d)

    ctl = SpindleHeadController(MECH, LIMITS, cycle_time_s=DT, stream=HEAD.stream)
    ctl.start_at(sliders_at(0.0))
    now, states = 0.0, []
    for k in range(100):  # 1 s of setpoints
        submit_sliders(ctl, sliders_at(k * GOAL_DT), k * GOAL_DT)
        for _ in range(round(GOAL_DT / DT)):
            states.append(ctl.step(now).state)
            now += DT
    for _ in range(3000):
        out = ctl.step(now)
        states.append(out.state)
        now += DT
        if not out.moving:
            break
    assert not out.moving
    q = np.array([s.position for s in states])
    assert lo <= q[:, joint].min() and q[:, joint].max() <= hi
    status = ctl.stream_status()
    assert (status['stream_brakes'], status['stream_brakes_stroke']) == (1, 1), status
    assert status['stream_brakes_limits'] == 0
    cause, why = ctl.tracker.last_brake
    assert cause == 'stroke' and why.startswith(f'leg {joint + 1} would stop at '), why
    assert why.endswith(f', outside [{lo:.6g}, {hi:.6g}]'), why
    # where the fastest stop from the refused candidate would have gone: beyond that end
    stopped_at = float(why.split(' would stop at ')[1].split(',')[0])
    assert stopped_at > hi if end == 'upper' else stopped_at < lo
    assert out.state.position == pytest.approx(sliders_at(1.0), abs=1e-12)
    assert out.state.velocity == (0.0, 0.0, 0.0)
    assert_within_limits(states, LIMITS, [MECH.stroke] * 3)


def test_a_state_no_command_can_keep_in_limits_brakes_and_says_which_joint_and_limit():
    """
    Engaged at its velocity limit and still accelerating outward, leg 1 must overshoot it.

    Nothing the tracker can command keeps that leg's velocity limit (not its laws, not the plan
    in the joints' own frame): it brakes, counted as a limits brake, and says which leg and
    what it would have reached; the other legs, well inside their limits, are not named.
    """
    lim = MotionLimits((0.1,) * 3, (1.0,) * 3, (20.0,) * 3)
    tracker = StreamTracker(
        lim, [(0.0, 1.0)] * 3, cycle_time_s=0.002, names=('leg 1', 'leg 2', 'leg 3')
    )
    for k in range(20):  # a stream at 50 mm/s
        t = 0.005 * k
        assert tracker.offer(t, (0.5 + 0.05 * t,) * 3) is (k > 0)
    start = 0.5 + 0.05 * 0.095
    tracker.engage(SliderState((start,) * 3, (0.1, 0.05, 0.05), (1.0, 0.0, 0.0)), 0.095)
    out = tracker.step(0.097)
    assert tracker.brakes == 1
    assert tracker.brake_causes == {'limits': 1, 'stroke': 0}
    cause, why = tracker.last_brake
    assert cause == 'limits'
    assert why.startswith('leg 1 cannot follow the stream within its limits (velocity 0.10'), why
    assert 'of 0.1, acceleration' in why and 'leg 2' not in why and 'leg 3' not in why
    assert tracker.braking
    # the brake is ruckig's fastest stop: it takes the acceleration down at the jerk limit
    assert out.acceleration[0] == pytest.approx(1.0 - 20.0 * 0.002)


def test_the_arrival_latency_is_learnt_from_arrivals_and_afresh_for_each_stream():
    """
    A hole in the stream is no latency, and a new stream does not inherit the last one's.

    The latency decides how much of ``stream.delay_s`` the averaging may use: learnt from how
    long past the newest setpoint a hole lasted, it kept the window at its narrowest for
    seconds after every hole and every stream's end.
    """
    lim = MotionLimits((0.2,) * 3, (2.0,) * 3, (50.0,) * 3)
    tracker = StreamTracker(
        lim,
        [(0.0, 1.0)] * 3,
        cycle_time_s=0.002,
        settings=StreamSettings(delay_s=0.02),
        names=('leg 1', 'leg 2', 'leg 3'),
    )
    state = SliderState((0.5,) * 3, (0.0,) * 3, (0.0,) * 3)
    t, now = 0.0, 0.0

    def run(until, hole=()):
        nonlocal t, now, state
        while now < until:
            now = round(now + 0.002, 9)
            if not (hole and hole[0] <= now < hole[1]):
                t = round(now - 0.0015, 9)  # a setpoint a cycle, arriving 1.5 ms late
                if tracker.offer(t, (0.5 + 0.01 * math.sin(t),) * 3) and not tracker.active:
                    tracker.engage(state, now)
            if tracker.active:
                out = tracker.step(now)
                if out is not None:
                    state = out
        return tracker.latency_s

    assert 0.0014 <= run(0.5) <= 0.0016 and tracker.active  # tracked, setpoints 1.5 ms late
    assert run(1.0, hole=(0.6, 0.68)) <= 0.0021  # bridged: 80 ms without a setpoint
    assert tracker.active and tracker.stream_ends == 0
    tracker.latency_s = 0.09  # as a stream that ended by timeout left it
    tracker.engage(state, now)
    assert tracker.latency_s == 0.0
