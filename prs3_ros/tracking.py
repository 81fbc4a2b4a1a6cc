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
Following a stream of time-stamped joint setpoints without lag (ruckig and numbers, no ROS).

A CNC streams setpoints every interpolation period. Planning each to rest (``tracking: point``)
chases the stream by the jerk-limited stopping time; here the stream is a *reference* and the
commanded joints follow it.

* :class:`StreamReference` fits, per joint, a least-squares quadratic to the setpoints stamped
  within ``fit_window_s`` of the newest one, when a setpoint arrives, and estimates the stream's
  jerk from how the fitted acceleration moves from fit to fit (smoothed at ``bandwidth_hz``). Any
  cycle evaluates position, velocity and acceleration at its own time, extrapolating with that
  jerk past the newest setpoint.
* :class:`StreamTracker` commands, every cycle, the reference plus a correction of the error
  (commanded minus reference), in the reference's moving frame. Small errors, the ones setpoint
  noise and each new fit make, get a linear law: critically damped feedback at ``bandwidth_hz``
  on top of the reference's jerk. A time-optimal law (what a ruckig plan to zero error is) would
  answer them with bang-bang jerk, and sampled once a cycle it turns setpoint noise into chatter.
  Large errors (a stream joined from rest, a late cycle caught up) get the first cycle of a ruckig
  plan of the error to zero, with the velocity and acceleration limits shifted by the reference's
  own and the jerk limit less the reference's jerk, so the commanded joints stay within every
  limit. A candidate still beyond a limit (possible only where the reference itself is not
  feasible) falls back to a plan in the joints' own frame, and one from which the head could not
  stop inside its bounds is replaced by the fastest stop.
* What is not a stream sample is left to the caller's rest-to-rest plan, so it behaves exactly as
  ``point``: a stream's first setpoint, a stationary stream, and a *step* (a setpoint further than
  ``step_threshold_m`` from where the stream was going). A stream that stops is extrapolated for
  ``timeout_s`` (a hole in the stream shorter than that is bridged); then the caller brings the
  head to rest exactly on the last setpoint, and a setpoint after that starts a new stream.
  Without look-ahead a stream that stops without decelerating overshoots: by its speed times
  ``timeout_s``, plus the stopping distance.

Times are seconds on one clock (the node's: ROS time, sim time where used); positions in the
joints' units (metres).
"""

from __future__ import annotations

from collections import deque
import math
import statistics
from typing import Sequence

from ruckig import ControlInterface, InputParameter, Ruckig, Synchronization

from .datatypes import MotionLimits, SliderState, StreamSettings
from .trajectory import calculate, PlanError, position_extrema, SliderTrajectory

__all__ = ['StreamReference', 'StreamTracker', 'viable']

#: A cycle later than this many periods advances the stream by this many only (a pause).
MAX_LATE_PERIODS = 25.0
#: The linear law takes errors whose correction needs at most this fraction of the jerk limit.
LINEAR_JERK_FRACTION = 0.5
#: Setpoint noise may move the commanded jerk by at most this fraction of the jerk limit (one
#: standard error's worth): it caps the loop's bandwidth and the jerk estimate's gain.
NOISE_JERK_FRACTION = 0.03
#: The noise cap never takes the loop's bandwidth below this (Hz; below ``bandwidth_hz`` where
#: that is lower): a slower loop no longer pulls the command back onto the stream. On the mock's
#: random walk (4 mrad a goal) the cap had reached 0.2 Hz and the head drifted 46 mm off the
#: stream, to the stroke; at 1 Hz it stays within 12 mm of it, in every limit.
MIN_LOOP_BANDWIDTH_HZ = 1.0


class StreamReference:
    """
    Per-joint quadratic fit of the recent stamped setpoints, with a smoothed jerk estimate.

    :meth:`add` refits (a 3x3 normal-equation solve shared by all joints) a quadratic to the
    setpoints less the cubic term of the current jerk estimate, then updates the estimate from the
    change of the fitted acceleration; :meth:`evaluate` is a cubic evaluation. Fitted on
    differences from the newest setpoint, so a stationary stream has exactly zero velocity,
    acceleration and jerk.

    :param dofs: number of joints.
    :param window_s: the fit window (s).
    :param bandwidth_hz: smoothing of the jerk estimate (0: no jerk estimate).
    :param capacity: most setpoints kept.
    """

    def __init__(
        self,
        dofs: int,
        *,
        window_s: float,
        bandwidth_hz: float = 0.0,
        max_window_s: float | None = None,
        capacity: int = 64,
    ) -> None:
        self.dofs = dofs
        self.window_s = window_s
        self.max_window_s = max_window_s
        self.fit_window_now = window_s  # the window in use: longer where setpoints are noisy
        #: the acceleration standard error the window is lengthened to reach [m/s^2]
        self.acceleration_target: list[float] = [math.inf] * dofs
        self.bandwidth_hz = bandwidth_hz
        self._samples: deque[tuple[float, tuple[float, ...]]] = deque(maxlen=capacity)
        # per joint (c0, c1, c2) of c0 + c1 tau + c2 tau^2 / 2 + jerk tau^3 / 6, tau = t - newest_t
        self._coef: list[tuple[float, float, float]] = []
        self._raw: list[tuple[float, float, float]] = []  # the quadratic fit, uncorrected
        self._quadratic = False  # whether _raw is a quadratic (three setpoints or more)
        self._sigma = [0.0] * dofs  # setpoint noise per joint, from the fit's residuals
        #: per joint: standard errors of the fitted position, velocity and acceleration
        self.standard_errors: list[tuple[float, float, float]] = [(0.0, 0.0, 0.0)] * dofs
        #: per joint: the largest jerk estimate gain setpoint noise allows (1 = none limits it)
        self.jerk_gain_cap: list[float] = [1.0] * dofs
        self.jerk_noise_limit: list[float] = [math.inf] * dofs  # jerk noise allowed [m/s^3]
        self.jerk: list[float] = [0.0] * dofs
        self.newest_t = -math.inf
        self.newest: tuple[float, ...] | None = None
        self.period_s: float | None = None  # median spacing of the recent setpoints

    def reset(self, t: float, q: Sequence[float]) -> None:
        """Start over with one setpoint."""
        self._samples.clear()
        self.fit_window_now = self.window_s
        self.jerk = [0.0] * self.dofs
        self._coef = []
        self._raw = []
        self.add(t, q)

    def add(self, t: float, q: Sequence[float]) -> None:
        """Add a setpoint stamped ``t`` (it must be later than the newest) and refit."""
        q = tuple(float(v) for v in q)
        previous_t, previous = self.newest_t, self._raw if self._quadratic else None
        self._samples.append((float(t), q))
        self.newest_t, self.newest = float(t), q
        beta = self._fit()
        gap = self.newest_t - previous_t
        if previous and self._quadratic and self.bandwidth_hz > 0.0 and gap > 0.0:
            # The raw fit's acceleration is biased by a constant for a constant jerk, so its
            # change measures the jerk without feeding the correction back into the estimate.
            # Noise in that change (sqrt(2) standard errors over the gap) limits the gain, so
            # the estimate's own noise stays below jerk_noise_limit.
            alpha = min(1.0, 2.0 * math.pi * self.bandwidth_hz * gap)
            jerk = []
            for j, c, p, se, limit in zip(
                self.jerk, self._raw, previous, self.standard_errors, self.jerk_noise_limit
            ):
                noise = math.sqrt(2.0) * se[2] / gap
                a = alpha if noise <= limit else min(alpha, 2.0 * (limit / noise) ** 2)
                jerk.append(j + a * ((c[2] - p[2]) / gap - j))
            self.jerk = jerk
        # a quadratic fitted to a stream with jerk reports the acceleration near the window's
        # middle, not at its end; taking the jerk's own projection out puts it at the end
        self._coef = [
            (c0 - j * beta[0], c1 - j * beta[1], c2 - j * beta[2])
            for (c0, c1, c2), j in zip(self._raw, self.jerk)
        ]

    def __len__(self) -> int:
        return len(self._samples)

    @property
    def stationary(self) -> bool:
        """Tell whether the fitted setpoints are all one value (no velocity, no acceleration)."""
        return all(c1 == 0.0 and c2 == 0.0 for _, c1, c2 in self._raw)

    def _fit(self) -> tuple[float, float, float]:
        """Fit the raw quadratics; return the fit's coefficients for ``tau^3 / 6`` (the bias)."""
        t_new, q_new = self._samples[-1]
        times = [t for t, _ in self._samples]
        self.period_s = (
            statistics.median(b - a for a, b in zip(times, times[1:])) if len(times) > 1 else None
        )
        used = [(t - t_new, q) for t, q in self._samples if t >= t_new - self.fit_window_now]
        if len(used) < 3:
            used = [(t - t_new, q) for t, q in list(self._samples)[-3:]]
        n = len(used)
        self._quadratic = n >= 3  # a line or a point says nothing of the jerk
        if n == 1:
            self._raw = [(v, 0.0, 0.0) for v in q_new]
            return (0.0, 0.0, 0.0)
        # differences from the newest setpoint: exactly zero for a stationary stream
        deltas = [(tau, [a - b for a, b in zip(q, q_new)]) for tau, q in used]
        if n == 2:  # a line through both
            tau, d = deltas[0]
            self._raw = [(v, di / tau, 0.0) for v, di in zip(q_new, d)]  # both negative
            return (0.0, tau * tau / 6.0, 0.0)  # the line through tau^3/6 at tau and 0
        # least squares for d(tau) = a + b tau + c tau^2 / 2 (normal equations, 3x3)
        s = [0.0] * 5
        for tau, _ in deltas:
            p = 1.0
            for k in range(5):
                s[k] += p
                p *= tau
        inv = _inverse3(
            (
                (s[0], s[1], 0.5 * s[2]),
                (s[1], s[2], 0.5 * s[3]),
                (0.5 * s[2], 0.5 * s[3], 0.25 * s[4]),
            )
        )

        def solve(r0, r1, r2):
            return tuple(row[0] * r0 + row[1] * r1 + row[2] * r2 for row in inv)

        raw = []
        for j, v in enumerate(q_new):
            r0 = r1 = r2 = 0.0
            for tau, d in deltas:
                r0 += d[j]
                r1 += d[j] * tau
                r2 += 0.5 * d[j] * tau * tau
            a, b, c = solve(r0, r1, r2)
            raw.append((v + a, b, c))
        self._raw = raw
        g0 = g1 = g2 = 0.0  # the same fit of g(tau) = tau^3 / 6
        for tau, _ in deltas:
            g = tau * tau * tau / 6.0
            g0 += g
            g1 += g * tau
            g2 += 0.5 * g * tau * tau
        beta = solve(g0, g1, g2)
        if n > 3:  # the residuals of the jerk-corrected curve say how noisy the setpoints are
            for j, ((c0, c1, c2), jerk) in enumerate(zip(raw, self.jerk)):
                a, b, c = c0 - q_new[j] - jerk * beta[0], c1 - jerk * beta[1], c2 - jerk * beta[2]
                ss = sum(
                    (d[j] - a - tau * (b + tau * (0.5 * c + tau * jerk / 6.0))) ** 2
                    for tau, d in deltas
                )
                self._sigma[j] = 0.8 * self._sigma[j] + 0.2 * math.sqrt(ss / (n - 3))
            self.standard_errors = [
                (sg * math.sqrt(inv[0][0]), sg * math.sqrt(inv[1][1]), sg * math.sqrt(inv[2][2]))
                for sg in self._sigma
            ]
            self._adapt_window()
        return beta

    def _adapt_window(self) -> None:
        """
        Lengthen the window where noise makes the fitted acceleration imprecise.

        The acceleration's standard error falls about as ``W^-2.5``: the next fits use the window
        that brings the worst joint to its target, between ``window_s`` and ``max_window_s``.
        """
        limit = self.max_window_s or self.window_s
        ratio = max(
            se[2] / target for se, target in zip(self.standard_errors, self.acceleration_target)
        )
        wanted = self.fit_window_now * ratio**0.4 if ratio > 0.0 else self.window_s
        self.fit_window_now = min(limit, max(self.window_s, 0.5 * (self.fit_window_now + wanted)))

    def evaluate(self, t: float) -> tuple[list[float], list[float], list[float]]:
        """Return position, velocity and acceleration of the reference at time ``t``."""
        tau = t - self.newest_t
        pos, vel, acc = [], [], []
        for (c0, c1, c2), j in zip(self._coef, self.jerk):
            pos.append(c0 + tau * (c1 + tau * (0.5 * c2 + tau * j / 6.0)))
            vel.append(c1 + tau * (c2 + 0.5 * tau * j))
            acc.append(c2 + tau * j)
        return pos, vel, acc


def viable(v: float, a: float, v_max: float, a_max: float, j_max: float) -> bool:
    """
    Tell whether a joint at velocity ``v`` and acceleration ``a`` can stay within its limits.

    Within them now, and the velocity it reaches while the jerk limit brings the acceleration to
    zero, ``v + a |a| / (2 j_max)``, within the velocity limit too. A state inside every limit
    but not viable must overshoot; ruckig then brakes through the limit ("as fast as possible").
    """
    return abs(a) <= a_max and abs(v) <= v_max and abs(v + a * abs(a) / (2.0 * j_max)) <= v_max


def _inverse3(m):
    (a, b, c), (d, e, f), (g, h, i) = m
    co = (e * i - f * h, -(d * i - f * g), d * h - e * g)
    det = a * co[0] + b * co[1] + c * co[2]
    if det == 0.0:
        raise ZeroDivisionError('degenerate setpoint times')
    k = 1.0 / det
    return (
        (co[0] * k, -(b * i - c * h) * k, (b * f - c * e) * k),
        (co[1] * k, (a * i - c * g) * k, -(a * f - c * d) * k),
        (co[2] * k, -(a * h - b * g) * k, (a * e - b * d) * k),
    )


class StreamTracker:
    """
    Follows a :class:`StreamReference` within the joint limits and bounds.

    :param limits: per-joint velocity, acceleration and jerk limits.
    :param bounds: per-joint ``(min, max)`` the head must always be able to stop inside.
    :param cycle_time_s: the control period: the commanded motion advances by it each step.
    :param settings: the stream parameters.
    :param names: the joints' names, for what :attr:`last_brake` says.
    """

    def __init__(
        self,
        limits: MotionLimits,
        bounds,
        *,
        cycle_time_s: float,
        settings: StreamSettings | None = None,
        names: Sequence[str] | None = None,
    ) -> None:
        self.dofs = limits.dofs
        self.names = (
            tuple(names)
            if names is not None
            else tuple(f'joint {i + 1}' for i in range(self.dofs))
        )
        self.settings = settings or StreamSettings()
        self.reference = StreamReference(
            self.dofs,
            window_s=self.settings.fit_window_s,
            bandwidth_hz=self.settings.jerk_bandwidth_hz,
            max_window_s=self.settings.max_fit_window_s,
        )
        self._otg = Ruckig(dofs=self.dofs)
        self._inp = InputParameter(self.dofs)
        self._inp.synchronization = Synchronization.No  # each joint's error on its own
        self._inp.target_position = [0.0] * self.dofs  # the error goes to zero
        self._inp.target_velocity = [0.0] * self.dofs
        self._inp.target_acceleration = [0.0] * self.dofs
        self._stop = InputParameter(self.dofs)
        self._stop.control_interface = ControlInterface.Velocity
        self._stop.target_velocity = [0.0] * self.dofs
        self._stop.target_acceleration = [0.0] * self.dofs
        self.cycle_time_s = float(cycle_time_s)
        self._brake = SliderTrajectory(
            limits, bounds, cycle_time_s=cycle_time_s, start=[0.5 * (lo + hi) for lo, hi in bounds]
        )
        self.set_limits(limits, bounds)
        self.active = False
        self.braking = False
        self._t_prev: float | None = None
        self._bandwidths = [2.0 * math.pi * self.settings.bandwidth_hz] * self.dofs
        self.state: SliderState | None = None
        self.steps = 0
        self.brakes = 0
        #: brakes by cause: ``'limits'`` (no command within the velocity, acceleration and jerk
        #: limits follows the reference) and ``'stroke'`` (the head could not stop inside a bound)
        self.brake_causes = {'limits': 0, 'stroke': 0}
        #: ``(cause, what failed)`` of the latest brake, None before one
        self.last_brake: tuple[str, str] | None = None
        self._why = ''  # what made the latest candidate fail
        self.stream_ends = 0
        self.fallbacks = 0
        self.linear_cycles = 0
        self.ruckig_cycles = 0
        self.last_step_m = 0.0

    def set_limits(self, limits: MotionLimits, bounds) -> None:
        """Use new limits and bounds from the next step on."""
        self.limits = limits
        self.reference.jerk_noise_limit = [NOISE_JERK_FRACTION * j for j in limits.max_jerk]
        # the window grows until one standard error of acceleration costs the full-bandwidth loop
        # (3 w se) no more than its share of the jerk limit
        w = 2.0 * math.pi * max(self.settings.bandwidth_hz, 1e-9)
        self.reference.acceleration_target = [
            NOISE_JERK_FRACTION * j / (3.0 * w) for j in limits.max_jerk
        ]
        self.bounds = [tuple(b) for b in bounds]
        self._stop.max_velocity = list(limits.max_velocity)
        self._stop.max_acceleration = list(limits.max_acceleration)
        self._stop.max_jerk = list(limits.max_jerk)
        self._brake.set_limits(limits, self.bounds)

    def set_cycle_time(self, cycle_time_s: float) -> None:
        """Use a new control period from the next step on."""
        self.cycle_time_s = float(cycle_time_s)
        self._brake.set_cycle_time(cycle_time_s)

    def set_settings(self, settings: StreamSettings) -> None:
        """Use new stream settings (the fit window applies from the next setpoint on)."""
        self.settings = settings
        self.reference.window_s = settings.fit_window_s
        self.reference.max_window_s = settings.max_fit_window_s
        self.reference.bandwidth_hz = settings.jerk_bandwidth_hz
        self.set_limits(self.limits, self.bounds)

    # ------------------------------------------------------------------ setpoints
    def offer(self, t: float, q: Sequence[float]) -> bool:
        """
        Take a setpoint stamped ``t``; return True when it is a stream sample to track.

        False means: plan it rest-to-rest as ``point`` would (a stream's first setpoint, a
        stationary stream, a step); the reference then starts over at it, or holds it.
        """
        ref = self.reference
        q = tuple(float(v) for v in q)
        if ref.newest is None or t - ref.newest_t > self.settings.timeout_s or t <= ref.newest_t:
            ref.reset(t, q)
            self.active = False
            return False
        predicted, _, _ = ref.evaluate(t)
        # With one setpoint there is no velocity to predict with: the second one defines it, and
        # only a jump further than the joints could travel in the gap is a step.
        slack = 0.0 if len(ref) > 1 else 2.0 * (t - ref.newest_t)
        deviation = 0.0
        for a, b, v_max in zip(q, predicted, self.limits.max_velocity):
            deviation = max(deviation, abs(a - b) - slack * v_max)
        if deviation > self.settings.step_threshold_m:
            self.steps += 1
            self.last_step_m = deviation
            ref.reset(t, q)
            self.active = False
            return False
        ref.add(t, q)
        self._bandwidths = self._loop_bandwidths()
        if ref.stationary:
            self.active = False
            return False
        return True

    def _loop_bandwidths(self) -> list[float]:
        """
        Return per joint the loop's angular bandwidth: ``bandwidth_hz``, or less where noise.

        The largest ``w`` (bisection, on ``w^3 s0 + 3 w^2 s1 + 3 w s2``, the jerk the linear law
        answers one standard error of the fit with) that keeps that jerk within
        :data:`NOISE_JERK_FRACTION` of the limit, but not below :data:`MIN_LOOP_BANDWIDTH_HZ`.
        """
        w_max = 2.0 * math.pi * self.settings.bandwidth_hz
        out = []
        for (s0, s1, s2), j_max in zip(self.reference.standard_errors, self.limits.max_jerk):
            target = NOISE_JERK_FRACTION * j_max

            def jerk(w):
                return w * w * w * s0 + 3.0 * w * w * s1 + 3.0 * w * s2

            if jerk(w_max) <= target:
                out.append(w_max)
                continue
            lo, hi = 0.0, w_max
            for _ in range(30):
                mid = 0.5 * (lo + hi)
                lo, hi = (mid, hi) if jerk(mid) <= target else (lo, mid)
            out.append(max(lo, min(w_max, 2.0 * math.pi * MIN_LOOP_BANDWIDTH_HZ)))
        return out

    def engage(self, state: SliderState, t: float | None = None) -> None:
        """
        Start tracking from the commanded state of the previous cycle, at time ``t``.

        The first step advances from ``t`` (one period when ``t`` is None), so a cycle that comes
        early or late after the engagement moves the joints by its own time, not a period's.
        """
        self.state = state
        self.active = True
        self.braking = False
        self._t_prev = t

    # ------------------------------------------------------------------ the cycle
    def step(self, now: float) -> SliderState | None:
        """
        Return the command for time ``now``; None when the stream has ended.

        The commanded motion advances from the previous command over the time since its cycle
        (one control period when cycles are on time, at most :data:`MAX_LATE_PERIODS`), so a late
        cycle commands what belongs to its own time. A candidate from which the head could not
        stop inside the bounds is replaced by the fastest stop from the previous command (which
        could), followed to rest.
        """
        if now - self.reference.newest_t > self.settings.timeout_s:
            self.active = False
            self.braking = False
            self.stream_ends += 1
            return None
        s = self.state
        period = self.cycle_time_s
        elapsed = period
        if self._t_prev is not None:
            elapsed = min(MAX_LATE_PERIODS * period, now - self._t_prev)
            if elapsed <= 1e-9:  # two cycles at one instant: the same command again
                return s
        self._t_prev = now
        if self.braking:
            s = self._brake.step(elapsed)
            self.braking = self._brake.moving
            self.state = s
            return s
        # a late cycle is run as the cycles it stands for: the loop is only stable for steps of
        # about a period, and each sub-step keeps every limit on its own
        count = max(1, math.ceil(elapsed / period - 1e-9))
        dt = elapsed / count
        candidate = s
        for k in range(count, 0, -1):
            candidate = self._track(now - k * dt - self.settings.delay_s, candidate, dt)
            if candidate is None:
                break
        cause = 'limits' if candidate is None else None
        if cause is None and not self._stoppable(candidate):
            cause = 'stroke'
        if cause is not None:
            self.brakes += 1
            self.brake_causes[cause] += 1
            self.last_brake = (cause, self._why)
            self._brake.reset(s.position, s.velocity, s.acceleration)
            self._brake.hold()
            candidate = self._brake.step(elapsed)
            self.braking = self._brake.moving
        self.state = candidate
        return candidate

    def _track(self, t0: float, s: SliderState, dt: float) -> SliderState | None:
        """One cycle from ``s`` at ``t0`` to ``t0 + dt``: the linear law, else ruckig."""
        ref = self.reference
        r0, rv0, ra0 = ref.evaluate(t0)
        r1, rv1, ra1 = ref.evaluate(t0 + dt)
        n = self.dofs
        e = [s.position[i] - r0[i] for i in range(n)]
        ev = [s.velocity[i] - rv0[i] for i in range(n)]
        ea = [s.acceleration[i] - ra0[i] for i in range(n)]
        out = self._linear(e, ev, ea, r1, rv1, ra1, dt)
        if out is not None:
            self.linear_cycles += 1
            return out
        self.ruckig_cycles += 1
        return self._ruckig(s, e, ev, ea, (r0, rv0, ra0), (r1, rv1, ra1), dt)

    def _linear(self, e, ev, ea, r1, rv1, ra1, dt) -> SliderState | None:
        """
        Return the small-signal law's command, or None where it does not apply.

        The error gets the jerk ``-(w^3 e + 3 w^2 e' + 3 w e'')`` (three poles at ``-w``) for the
        cycle, the reference its own. None when that correction needs more than
        :data:`LINEAR_JERK_FRACTION` of the jerk limit, or the command would exceed a limit.
        """
        w_max = 2.0 * math.pi * self.settings.bandwidth_hz
        if w_max <= 0.0:
            return None
        lim = self.limits
        pos, vel, acc = [], [], []
        for i, j_ref in enumerate(self.reference.jerk):
            w = self._bandwidths[i]
            j = -(w * w * w * e[i] + 3.0 * w * w * ev[i] + 3.0 * w * ea[i])
            j_max = lim.max_jerk[i]
            if abs(j) > LINEAR_JERK_FRACTION * j_max or abs(j + j_ref) > j_max:
                return None
            # the error, integrated over the cycle at constant jerk
            e1 = e[i] + dt * (ev[i] + dt * (0.5 * ea[i] + dt * j / 6.0))
            ev1 = ev[i] + dt * (ea[i] + 0.5 * dt * j)
            v, a = rv1[i] + ev1, ra1[i] + ea[i] + dt * j
            if not viable(v, a, lim.max_velocity[i], lim.max_acceleration[i], j_max):
                return None
            # the velocity is a parabola in the cycle: its peak, where the acceleration crosses 0
            a0, jc = a - dt * (j + j_ref), j + j_ref
            if jc != 0.0 and 0.0 < -a0 / jc < dt:
                v0 = v - dt * (a0 + 0.5 * dt * jc)
                if abs(v0 - 0.5 * a0 * a0 / jc) > lim.max_velocity[i]:
                    return None
            pos.append(r1[i] + e1)
            vel.append(v)
            acc.append(a)
        return SliderState(tuple(pos), tuple(vel), tuple(acc))

    def _ruckig(self, s, e, ev, ea, at0, at1, dt) -> SliderState | None:
        """
        Return the first cycle of a ruckig plan of the error to zero, in the moving frame.

        The limits are shifted by the reference's velocity and acceleration over the whole cycle
        and the jerk limit reduced by the reference's jerk, so the command keeps every limit.
        """
        lim = self.limits
        (_, rv0, ra0), (r1, rv1, ra1) = at0, at1
        eps = 1e-9
        vhi, vlo, ahi, alo, jerk = [], [], [], [], []
        for i, j_ref in enumerate(self.reference.jerk):
            v_max, a_max = lim.max_velocity[i], lim.max_acceleration[i]
            vhi.append(max(v_max - max(rv0[i], rv1[i]), eps))
            vlo.append(min(-v_max - min(rv0[i], rv1[i]), -eps))
            ahi.append(max(a_max - max(ra0[i], ra1[i]), eps))
            alo.append(min(-a_max - min(ra0[i], ra1[i]), -eps))
            jerk.append(max(lim.max_jerk[i] - abs(j_ref), eps))
        inp = self._inp
        inp.current_position, inp.current_velocity, inp.current_acceleration = e, ev, ea
        inp.max_velocity, inp.min_velocity = vhi, vlo
        inp.max_acceleration, inp.min_acceleration = ahi, alo
        inp.max_jerk = jerk
        try:
            pe, pv, pa = calculate(self._otg, inp, self.dofs).at_time(dt)
        except PlanError:
            return self._fallback(s, r1, rv1, dt)
        pos, vel, acc = [], [], []
        for i in range(self.dofs):
            v, a = rv1[i] + pv[i], ra1[i] + pa[i]
            if not viable(v, a, lim.max_velocity[i], lim.max_acceleration[i], lim.max_jerk[i]):
                return self._fallback(s, r1, rv1, dt)
            pos.append(r1[i] + pe[i])
            vel.append(v)
            acc.append(a)
        return SliderState(tuple(pos), tuple(vel), tuple(acc))

    def _fallback(self, s: SliderState, r1, rv1, dt: float) -> SliderState | None:
        """Plan in the joints' own frame towards the reference, which ruckig keeps in limits."""
        self.fallbacks += 1
        lim = self.limits
        inp = InputParameter(self.dofs)
        inp.current_position = list(s.position)
        inp.current_velocity = list(s.velocity)
        inp.current_acceleration = list(s.acceleration)
        inp.target_position = list(r1)
        inp.target_velocity = [
            max(-0.99 * v, min(0.99 * v, w)) for v, w in zip(lim.max_velocity, rv1)
        ]
        inp.max_velocity = list(lim.max_velocity)
        inp.max_acceleration = list(lim.max_acceleration)
        inp.max_jerk = list(lim.max_jerk)
        try:
            pos, vel, acc = calculate(self._otg, inp, self.dofs).at_time(dt)
        except PlanError as exc:
            self._why = f'no plan towards the stream: {exc}'
            return None
        for name, v, a, v_max, a_max, j_max in zip(
            self.names, vel, acc, lim.max_velocity, lim.max_acceleration, lim.max_jerk
        ):
            if not viable(v, a, v_max, a_max, j_max):  # ruckig keeps a viable state viable
                self._why = (
                    f'{name} cannot follow the stream within its limits (velocity {v:.4g} of '
                    f'{v_max:.4g}, acceleration {a:.4g} of {a_max:.4g})'
                )
                return None
        return SliderState(tuple(pos), tuple(vel), tuple(acc))

    def _stoppable(self, s: SliderState) -> bool:
        """Tell whether the fastest stop from ``s`` stays inside the bounds."""
        lim = self.limits
        near = False
        for i, (lo, hi) in enumerate(self.bounds):
            v, a, j = abs(s.velocity[i]), s.acceleration[i], lim.max_jerk[i]
            amax = lim.max_acceleration[i]
            peak = v + a * a / (2.0 * j)  # a bound on the stop's distance, cheap
            reach = peak * (abs(a) / j + peak / amax + amax / j)
            if not lo <= s.position[i] <= hi:
                self._why = f'{self.names[i]} at {s.position[i]:.6g} outside [{lo:.6g}, {hi:.6g}]'
                return False
            if s.position[i] - reach < lo or s.position[i] + reach > hi:
                near = True
        if not near:
            return True
        stop = self._stop
        stop.current_position = list(s.position)
        stop.current_velocity = list(s.velocity)
        stop.current_acceleration = list(s.acceleration)
        try:
            plan = calculate(self._otg, stop, self.dofs)
        except PlanError as exc:
            self._why = f'no stop could be planned: {exc}'
            return False
        for name, ext, (lo, hi) in zip(
            self.names, position_extrema(plan, velocity_interface=True), self.bounds
        ):
            if not (lo <= ext.lowest and ext.highest <= hi):
                self._why = (
                    f'{name} would stop at {ext.lowest if ext.lowest < lo else ext.highest:.6g}, '
                    f'outside [{lo:.6g}, {hi:.6g}]'
                )
                return False
        return True
