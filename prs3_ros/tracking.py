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
  jerk past the newest setpoint. The stream is piecewise: a CNC that limits acceleration, not
  jerk (LinuxCNC 2.9), steps its acceleration within one servo period at every segment's start
  and end, and a window fitted across such a *kink* lagged it by the window's length (a start
  from rest took 20 ms to show a tenth of its acceleration, a stop read as noise grew the window
  to 0.1 s and the head ran on at 10 mm/s). A setpoint the fit did not expect by more than the
  setpoint noise and the jerk limit explain is a kink: the fit starts afresh from the path and
  velocity at the setpoint before it, so the new acceleration is known from the next setpoint on.
  LinuxCNC's planner spreads some steps over three servo periods (100, 91, 51, 8, 0 deg/s^2): a
  piece begun on that ramp misses each next setpoint by less than a kink, though every time on
  the same side, so on a young piece a second such suspect in a row is a kink too.
  Three equal setpoints are a stop: a stationary piece starts at the first. The fit is kept as
  running sums (each setpoint costs the same whatever the window holds).
* :class:`StreamTracker` commands, every cycle, the reference plus a correction of the error
  (commanded minus reference), in the reference's moving frame. Small errors, the ones setpoint
  noise and each new fit make, get a linear law: critically damped feedback at ``bandwidth_hz``
  on top of the reference's jerk (lower where the fit's noise would make jerk, but not for an
  error on a young piece that its standard errors do not explain). A time-optimal law (what a
  ruckig plan to zero error is) would answer them with bang-bang jerk, and sampled once a cycle
  it turns setpoint noise into chatter.
  Errors up to what the damped law closes in ``DAMPED_RANGE_S`` at its velocity (0.5 mm at PM
  I's 0.1 m/s; an acceleration step, what a fit's kink leaves) get a damped law: saturated
  proportional loops from the error's position to its velocity, to its acceleration, to its
  jerk (:meth:`StreamTracker._damped`). It meets a step at the jerk limit as the time-optimal
  plan does, then brings the error back without that plan's overshoot of the stream's
  acceleration: on short moves (three steps as far apart as a catch-up takes) the plan met each
  step with the last one's catch-up and swung further each time. Larger errors (a stream joined
  from afar, a late cycle caught up) get the first cycle of a ruckig plan of the error to zero,
  with the velocity and acceleration limits shifted by the reference's own and the jerk limit
  less the reference's jerk, so the commanded joints stay within every limit. At an
  acceleration step ``da`` the plan lags the stream by ``2 da^3 / (3 j^2)`` at most, which no
  jerk-limited follower that learns of the step when it comes avoids (its acceleration rises no
  faster than ``j t``: the velocity has caught up at ``t = 2 da / j``, when the lag peaks); the
  damped law lags a step of 0.2-1 m/s^2 (j 20 m/s^3) as much, a smaller one more (1.2 times that
  bound at 0.1 m/s^2, 1.9 at 0.05, 4 at 0.03: 0.4 and 0.2 micrometres). Where that plan fails, a
  reference that leaves a joint (nearly) no acceleration to catch up with (accelerating at its
  limit or beyond) has its motion
  matched instead, its velocity reached as fast as the limits allow, the lag caught up once it
  eases. A candidate still beyond a limit (possible only where the reference itself is not
  feasible) falls back to a plan in the joints' own frame, and one from which the head could not
  stop inside its bounds is replaced by the fastest stop.
* ``stream.delay_s`` (``d``) makes the reference the stream averaged over ``2 h`` around ``now -
  d``, ``h = min(d - L, d / 2)`` (``L`` how late the setpoints arrive, its upper envelope learnt at
  each cycle; a wider window only adds path error): every setpoint of that window is known, so an
  acceleration step becomes a ramp that starts ``h`` before it, which the head follows without the
  lag (with ``h >= da / (2 j)``) and off the path by ``da h^2 / 6`` at most. Each cycle's end of
  the reference is its start integrated at constant jerk, so every command is a jerk-limited motion
  from the one before. The head then runs ``d`` behind the stream: harmless where every joint is
  the node's (five-axis), not where a CNC drives other axes alongside.
* What is not a stream sample is left to the caller's rest-to-rest plan, so it behaves exactly as
  ``point``: a stream's first setpoint, a stationary stream (one that never moved since it began),
  and a *step* (a setpoint further than ``step_threshold_m`` from where the stream was going). A
  stream that stops while it is followed (a CNC's exact stop or dwell: it goes on streaming the
  setpoint) is followed to rest, put there exactly, and left at rest until it moves again, when
  it is followed again from there: neither re-planned nor a new stream. A stream without
  setpoints is extrapolated for ``timeout_s`` (a hole in the stream shorter than that is
  bridged); then the caller brings the head to rest exactly on the last setpoint, and a setpoint
  after that starts a new stream. Without look-ahead a stream that stops without decelerating
  overshoots: by its speed times ``timeout_s``, plus the stopping distance.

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
#: On a young piece an error beyond this many of the fit's standard errors is no noise
SIGNAL_SIGMAS = 4.0
#: Setpoint noise may move the commanded jerk by at most this fraction of the jerk limit (one
#: standard error's worth): it caps the loop's bandwidth and the jerk estimate's gain.
NOISE_JERK_FRACTION = 0.03
#: The noise cap never takes the loop's bandwidth below this (Hz; below ``bandwidth_hz`` where
#: that is lower): a slower loop no longer pulls the command back onto the stream. On the mock's
#: random walk (4 mrad a goal) the cap had reached 0.2 Hz and the head drifted 46 mm off the
#: stream, to the stroke; at 1 Hz it stays within 12 mm of it, in every limit.
MIN_LOOP_BANDWIDTH_HZ = 1.0
#: With a delay ``d`` the stream is averaged over ``2 h`` around ``now - d``, ``h = d - L`` (at
#: least this fraction of ``d``, at most the next), ``L`` the upper envelope of how old the
#: newest setpoint is at a cycle: so the window ends where the setpoints are known. halsampler
#: delivers LinuxCNC's samples in 10 ms bursts: with ``h = d`` the window's newest 11 ms were
#: extrapolated, and each burst moved the reference (chamfer tip 0.13 mm at d = 10 ms).
MIN_SMOOTHING_FRACTION = 0.25
#: and at most this fraction of ``d``: a wider window only takes the command further off the path
#: (``da h^2 / 6``): on LinuxCNC's exact-time recordings ``h = d`` at d = 20 ms put the rtcp tip
#: 0.0134 mm off, ``h = d / 2`` 0.0034 mm. A delay of twice the half-width the acceleration steps
#: need (about 10 ms), plus the setpoints' latency, is the rule the README gives.
MAX_SMOOTHING_FRACTION = 0.5
#: The envelope ``L`` falls by this much per second of control where the setpoints come sooner.
LATENCY_DECAY = 0.05
#: With a delay, the averaged stream's jerk is followed up to this fraction of the jerk limit
#: (the rest of the limit corrects the error that a steeper stream leaves).
FEASIBLE_JERK_FRACTION = 0.8
#: The damped law (:meth:`StreamTracker._damped`) between the linear law and the plan of the
#: error to zero: a cascade of saturated proportional loops, the error's velocity commanded from
#: its position, its acceleration from that velocity, its jerk from that acceleration. The inner
#: gain (1/s), at most :data:`DAMPED_GAIN_CYCLE` over the control period, and the ratios of each
#: outer gain to the one inside it: poles at -70 and -165 +- 40j at 400/s.
DAMPED_GAIN = 400.0
DAMPED_GAIN_CYCLE = 0.8
DAMPED_VELOCITY_RATIO = 0.325
DAMPED_POSITION_RATIO = 0.3
#: The error's velocity and acceleration the damped law commands at most, as fractions of the
#: joint's limits. On LinuxCNC's short moves under G61 (``steps.ngc``: three acceleration steps
#: 14-140 ms apart, about a catch-up's time) the time-optimal plan met each step with its own
#: catch-up's acceleration and swung further at each (a slider 675 um off a stream moving 100 um,
#: 6.1e-3 rad at 500 Hz); the saturated loops bring what a step leaves back without that swing
#: (2.2e-3 rad), and a step alone they lag as the plan did, within 3 % from 0.2 to 1 m/s^2 (at
#: 0.1 m/s^2 2.4 times ``a^3 / (3 j^2)`` against 2.1). Measured beside: an acceleration cap of
#: 0.15 lagged a lone 0.5 m/s^2 step 3.4 times; 0.5, or a velocity cap of 0.05, left steps.ngc
#: 2.7e-3 rad.
DAMPED_VELOCITY_FRACTION = 0.02
DAMPED_ACCEL_FRACTION = 0.3
#: Errors beyond what the damped law closes in this long at its velocity are the plan's (a stream
#: joined from afar, a late cycle caught up): time-optimal there, as the law would take long.
DAMPED_RANGE_S = 0.25
#: Where the plan of the error to zero fails, a reference that leaves a joint less than this
#: fraction of its acceleration limit has its motion matched (:meth:`StreamTracker._match`)
#: instead of a plan to its state of the cycle.
CATCH_UP_ROOM = 0.05
#: Relative rounding :func:`viable` allows on the limits: a plan that meets the velocity limit
#: exactly (acceleration zero as the velocity reaches it) is viable; 1e-17 over it was not, and
#: the head braked at the limit for nothing.
VIABLE_ROUNDING = 1e-12
#: A command this close to a stationary stream (m, m/s, m/s^2) has settled there: it is put
#: exactly on it, at rest (the step in acceleration is a jerk of SETTLE_ACCEL / period at most).
SETTLE_POSITION = 1e-12
SETTLE_VELOCITY = 1e-9
SETTLE_ACCEL = 1e-6
#: A setpoint this many standard deviations of the setpoint noise from the reference's prediction
#: (and further than ``kink_jerk`` could take it over the gap) is a kink.
KINK_SIGMAS = 8.0
#: A setpoint this many standard deviations off (and beyond the kink jerk's reach) is suspect:
#: where the next is a kink, the kink began at the first of the suspects in a row before it (as
#: many as KINK_BACKTRACK), and the new piece is fitted freely from there. A step in the
#: acceleration a at a sample deviates by a gap^2 / 2, then 4, 9 times that: under setpoint
#: noise (or a fit's model error) it becomes a kink a setpoint or two late.
KINK_SUSPECT_SIGMAS = 3.0
KINK_BACKTRACK = 3
#: A piece of fewer setpoints is young: two suspects in a row are a kink, and an error beyond
#: its fit's noise gets the full loop bandwidth
YOUNG_PIECE = 16
#: The tracker's kink jerk: this fraction of each joint's jerk limit; and the largest
#: acceleration a kink is continued to: this many times the acceleration limit.
KINK_JERK_FRACTION = 1.0
KINK_ACCEL_FACTOR = 2.0
#: The setpoint noise is learnt as a moving average (this gain) of the innovations' size, each
#: clipped at NOISE_CLIP times the average: the few large innovations of a transition raise it
#: by a fifth each at most, so they do not mask the next one as noise, while a stream made of
#: them (noise after all) raises it until they are not kinks any more.
NOISE_GAIN = 0.05
NOISE_CLIP = 2.0
#: That clipped mean of |innovation| is this many standard deviations of Gaussian noise.
NOISE_MEAN_ABS = 0.74
#: Gain of the moving average of the fit's residuals that is the setpoint noise estimate.
RESIDUAL_GAIN = 0.2
#: The mean of |x| for Gaussian x, in standard deviations (sqrt(2 / pi)): the residuals' mean size
#: over it is their standard deviation.
GAUSS_MEAN_ABS = math.sqrt(2.0 / math.pi)
#: The variance of the prediction of a fit restarted at a kink, in setpoint variances.
KINK_LEVERAGE = 16.0
#: Most past pieces of a stream kept (for evaluations in the past: ``stream.delay_s``), and
#: how much longer than twice the delay they are kept (s).
HISTORY_PIECES = 32
HISTORY_MARGIN_S = 0.05
#: This many equal setpoints in a row are a stop: a stationary piece of the stream starts there.
STILL_SAMPLES = 3
#: Kinks are looked for once the noise has been learnt from this many setpoints of a stream.
KINK_MIN_SAMPLES = 8


class StreamReference:
    """
    Per-joint piecewise-quadratic fit of the recent stamped setpoints, and a smoothed jerk.

    Each :meth:`add` first compares the setpoint with where the reference said it would be (the
    *innovation*). A deviation beyond both :data:`KINK_SIGMAS` standard deviations of the setpoint
    noise (learnt from the innovations) and what the jerk limit ``kink_jerk`` could do over the
    gap (``kink_jerk gap^3 / 6``) is a *kink*: the stream's acceleration changed faster than a
    jerk-limited head could follow, as a CNC that limits acceleration, not jerk, does at every
    segment's start and end. The fit then restarts at the setpoint before it, with the position
    and velocity the old fit had there and the acceleration the new setpoint says (the stream's
    path is continuous there, its acceleration is not); from the third setpoint on the new piece
    it is a free fit again. On a piece of fewer than :data:`YOUNG_PIECE` setpoints two
    *suspects* in a row (deviations beyond :data:`KINK_SUSPECT_SIGMAS`) are a kink as well: a
    young fit's prediction is too uncertain for one deviation to tell, and a piece begun on a
    step spread over a few setpoints keeps deviating (its fitted acceleration decayed from
    setpoint to setpoint: 0.05, 0.03, 0.02 m/s^2 of a 0.1 step). Without kinks (``kink_jerk``
    infinite, the default) every setpoint of the last ``fit_window_s`` is fitted.

    The fit is a least-squares quadratic (a 3x3 normal-equation solve shared by all joints) of
    the setpoints of the current piece stamped within ``fit_window_s`` of the newest one (at least
    the newest three), less the cubic term of the current jerk estimate; the estimate follows the
    change of the fitted acceleration from fit to fit (smoothed at ``bandwidth_hz``). The normal
    equations are kept as running sums over the window (a setpoint added, the oldest dropped),
    relative to an origin re-set to the newest setpoint whenever the oldest fitted one is
    younger, so each setpoint costs the same whatever the window holds. A stationary stretch
    (every fitted setpoint alike) has exactly zero velocity, acceleration and jerk.
    :meth:`evaluate` is a cubic evaluation at any time.

    :param dofs: number of joints.
    :param window_s: the fit window (s).
    :param bandwidth_hz: smoothing of the jerk estimate (0: no jerk estimate).
    :param max_window_s: the window grows up to this where setpoints are noisy.
    :param capacity: most setpoints kept.
    """

    def __init__(
        self,
        dofs: int,
        *,
        window_s: float,
        bandwidth_hz: float = 0.0,
        max_window_s: float | None = None,
        capacity: int = 128,
    ) -> None:
        self.dofs = dofs
        self.window_s = window_s
        self.max_window_s = max_window_s
        self.capacity = max(4, int(capacity))
        self.fit_window_now = window_s  # the window in use: longer where setpoints are noisy
        #: the acceleration standard error the window is lengthened to reach [m/s^2]
        self.acceleration_target: list[float] = [math.inf] * dofs
        #: per joint: the jerk whose one-gap effect a setpoint must exceed to be a kink (inf: no
        #: kinks; the tracker sets the jerk limit)
        self.kink_jerk: list[float] = [math.inf] * dofs
        #: per joint: the largest acceleration a kink may step to and still be continued from
        #: the path and velocity before it (the tracker sets twice the acceleration limit)
        self.kink_accel: list[float] = [math.inf] * dofs
        self._bandwidth_hz = float(bandwidth_hz)
        self._times: deque[float] = deque()
        self._values: deque[tuple[float, ...]] = deque()
        self._sigma = [0.0] * dofs  # setpoint noise (standard deviation) per joint
        self._noise = [0.0] * dofs  # per joint: the clipped mean innovation (NOISE_MEAN_ABS)
        self.jerk_noise_limit: list[float] = [math.inf] * dofs  # jerk noise allowed [m/s^3]
        self.newest_t = -math.inf
        self.newest: tuple[float, ...] | None = None
        self.kinks = 0  # kinks found since the reference was made
        self._learnt = 0  # innovations the noise estimate has learnt from
        self._suspect = False  # the newest setpoint deviated, if less than a kink does
        #: how long past pieces are kept, for evaluations in the past (s)
        self.history_s = 0.0
        #: the pieces before the current one, oldest first: (start, coefficients, jerk, time
        #: the coefficients are about); each is valid until the next one's start
        self._history: deque[tuple[float, list, list, float]] = deque()
        #: the standard errors of the fitted position, velocity, acceleration per unit noise
        #: (kept over a reset, as the noise is, until the next free fit or continued kink)
        self._se_factors = (0.0, 0.0, 0.0)
        self._clear()

    def _clear(self) -> None:
        """Hold no setpoint (the fit's state; what the noise estimate learnt stays)."""
        self._times.clear()
        self._values.clear()
        self._history.clear()
        #: per joint (c0, c1, c2) of c0 + c1 tau + c2 tau^2 / 2 + jerk tau^3 / 6, tau = t - newest
        self._coef: list[tuple[float, float, float]] = []
        self._raw: list[tuple[float, float, float]] = []  # the quadratic fit, uncorrected
        self.jerk: list[float] = [0.0] * self.dofs  # per joint: the jerk estimate [m/s^3]
        self._fit_n = 0  # the fit holds the newest _fit_n setpoints
        self._piece_n = 0  # setpoints since the current piece began (its first one included)
        self._still = 0  # setpoints equal to the newest, it included
        self._suspects = 0  # setpoints in a row that deviated, up to the newest
        self._kind = 'none'  # the fit: 'point', 'line', 'kink' (continued), 'few', 'free'
        self._stationary = True  # the fit says: no velocity, no acceleration
        self._inv = None  # the inverse normal matrix of the last 'free' or 'few' fit
        self._origin_t = 0.0
        self._origin_q = (0.0,) * self.dofs
        self._s = [0.0] * 6  # sum of u^k, u = t - origin_t, k = 0..5
        self._r = [0.0] * (3 * self.dofs)  # per joint: sum of d u^k (k = 0..2), d = q - origin_q

    @property
    def bandwidth_hz(self) -> float:
        """Return the jerk estimate's smoothing (Hz; 0: no jerk estimate)."""
        return self._bandwidth_hz

    @bandwidth_hz.setter
    def bandwidth_hz(self, value: float) -> None:
        """Smooth the jerk estimate at ``value`` from the next setpoint on; 0 drops it at once."""
        self._bandwidth_hz = float(value)
        if self._bandwidth_hz <= 0.0:
            self.jerk = [0.0] * self.dofs

    def reset(self, t: float, q: Sequence[float]) -> None:
        """Start over with one setpoint (what the noise estimate learnt stays)."""
        self._clear()
        self.fit_window_now = self.window_s
        q = tuple(map(float, q))
        self._origin_t, self._origin_q = float(t), q  # the sums are about it
        self.add(t, q)

    def __len__(self) -> int:
        return len(self._times)

    @property
    def period_s(self) -> float | None:
        """Return the median spacing of the setpoints kept (None with fewer than two)."""
        times = self._times
        if len(times) < 2:
            return None
        return statistics.median(b - a for a, b in zip(times, list(times)[1:]))

    @property
    def young(self) -> bool:
        """Tell whether the current piece holds fewer than :data:`YOUNG_PIECE` setpoints."""
        return self._piece_n < YOUNG_PIECE

    @property
    def stationary(self) -> bool:
        """Tell whether the fitted setpoints are all one value (no velocity, no acceleration)."""
        return self._stationary

    # ------------------------------------------------------------------ running sums
    def _sums_add(self, t: float, q: Sequence[float], sign: float) -> None:
        u = t - self._origin_t
        u2 = u * u
        s = self._s
        s[0] += sign
        s[1] += sign * u
        s[2] += sign * u2
        s[3] += sign * u2 * u
        s[4] += sign * u2 * u2
        s[5] += sign * u2 * u2 * u
        r = self._r
        for i, (v, o) in enumerate(zip(q, self._origin_q)):
            d = sign * (v - o)
            k = 3 * i
            r[k] += d
            r[k + 1] += d * u
            r[k + 2] += d * u2

    def _rebuild(self) -> None:
        """Re-set the origin to the newest setpoint and sum the fitted setpoints afresh."""
        times, values = self._times, self._values
        origin_t = self._origin_t = times[-1]
        origin_q = self._origin_q = values[-1]
        s0 = s1 = s2 = s3 = s4 = s5 = 0.0
        r = [0.0] * (3 * self.dofs)
        n = len(times)
        for k in range(n - self._fit_n, n):
            u = times[k] - origin_t
            u2 = u * u
            s0 += 1.0
            s1 += u
            s2 += u2
            s3 += u2 * u
            s4 += u2 * u2
            s5 += u2 * u2 * u
            j = 0
            for v, o in zip(values[k], origin_q):
                d = v - o
                r[j] += d
                r[j + 1] += d * u
                r[j + 2] += d * u2
                j += 3
        self._s = [s0, s1, s2, s3, s4, s5]
        self._r = r

    def _set_fit(self, count: int) -> None:
        """Make the fit hold the newest ``count`` setpoints (adding and dropping from the sums)."""
        times, values = self._times, self._values
        n = len(times)
        while self._fit_n > count:
            k = n - self._fit_n
            self._sums_add(times[k], values[k], -1.0)
            self._fit_n -= 1
        while self._fit_n < count:
            self._fit_n += 1
            k = n - self._fit_n
            self._sums_add(times[k], values[k], 1.0)

    # ------------------------------------------------------------------ a setpoint
    def predict(self, t: float) -> list[float]:
        """Return the current piece's positions at time ``t`` (the prediction of a setpoint)."""
        tau = t - self.newest_t
        return [
            c0 + tau * (c1 + tau * (0.5 * c2 + tau * j / 6.0))
            for (c0, c1, c2), j in zip(self._coef, self.jerk)
        ]

    def add(self, t: float, q: Sequence[float], predicted: Sequence[float] | None = None) -> None:
        """
        Add a setpoint stamped ``t`` (it must be later than the newest) and refit.

        ``predicted``: :meth:`predict` at ``t``, where the caller has it already.
        """
        if type(q) is not tuple:
            q = tuple(map(float, q))
        t = float(t)
        gap = t - self.newest_t
        kind = self._kind
        kink = False
        self._suspect = False
        if (kind == 'free' or kind == 'kink') and gap > 0.0:
            kink = self._innovation(t, q, gap, predicted)
            if not kink and self._suspect and self._suspects and self.young:
                kink = True
        if not kink:  # how many setpoints in a row have deviated, up to this one
            self._suspects = self._suspects + 1 if self._suspect else 0
        if kind == 'free' and not kink and q != self.newest and self._slide(t, q, gap):
            return
        previous = self._raw if kind == 'free' else None
        before = self._coef
        times, values = self._times, self._values
        piece_before = self._piece_n
        if len(times) >= self.capacity:  # the oldest goes; out of the fit first
            if self._fit_n >= len(times):
                self._set_fit(len(times) - 1)
            times.popleft()
            values.popleft()
        times.append(t)
        values.append(q)
        self._still = self._still + 1 if q == self.newest else 1
        self.newest_t, self.newest = t, q
        # the new setpoint into the sums (inline: the per-setpoint path)
        u = t - self._origin_t
        u2 = u * u
        s = self._s
        s[0] += 1.0
        s[1] += u
        s[2] += u2
        s[3] += u2 * u
        s[4] += u2 * u2
        s[5] += u2 * u2 * u
        r = self._r
        k = 0
        for v, o in zip(q, self._origin_q):
            d = v - o
            r[k] += d
            r[k + 1] += d * u
            r[k + 2] += d * u2
            k += 3
        self._fit_n += 1
        jerk_before = self.jerk
        self._piece_n += 1
        new_piece = True
        if kink:
            # setpoints before the kink's that already deviated: it began there
            back = min(self._suspects, KINK_BACKTRACK, max(0, self._piece_n - 3))
            self._suspects = 0
            self.kinks += 1
            self.jerk = [0.0] * self.dofs
            # the new piece starts at the setpoint before the first that deviated
            self._piece_n = 2 + back
            if back:
                kink = False  # three setpoints or more on the new piece: a free fit of them
        elif self._still == STILL_SAMPLES and self._piece_n > STILL_SAMPLES:
            self.kinks += 1  # a stop: a stationary piece starts at the first of them
            self._piece_n = STILL_SAMPLES
        else:
            new_piece = False
        if new_piece and self.history_s > 0.0:
            # the piece that ends: from its first setpoint (before this one came)
            start = times[-min(piece_before, len(times) - 1) - 1] if piece_before else t - gap
            history = self._history
            history.append((start, before, jerk_before, t - gap))
            while history and (
                len(history) > HISTORY_PIECES
                or (len(history) > 1 and history[1][0] < t - self.history_s)
            ):
                history.popleft()
        if kink and kind == 'free' and self._continuable(q, gap, before):
            self._continue(q, gap, before)
            return
        beta = self._fit(t, q, kink)
        jerk = self.jerk
        if (
            previous is not None
            and self._kind == 'free'
            and self._piece_n > self._fit_n  # the window is full: no kink inside
            and self._bandwidth_hz > 0.0
        ):
            # The raw fit's acceleration is biased by a constant for a constant jerk, so its
            # change measures the jerk without feeding the correction back into the estimate.
            # Noise in that change (sqrt(2) standard errors over the gap) limits the gain, so
            # the estimate's own noise stays below jerk_noise_limit.
            alpha = min(1.0, 2.0 * math.pi * self._bandwidth_hz * gap)
            noise_k = math.sqrt(2.0) * self._se_factors[2] / gap
            updated = []
            for j, c, p, sg, limit in zip(
                jerk, self._raw, previous, self._sigma, self.jerk_noise_limit
            ):
                noise = noise_k * sg
                gain = alpha if noise <= limit else min(alpha, 2.0 * (limit / noise) ** 2)
                updated.append(j + gain * ((c[2] - p[2]) / gap - j))
            self.jerk = jerk = updated
        if beta is None:
            self._coef = self._raw
        else:
            # a quadratic fitted to a stream with jerk reports the acceleration near the
            # window's middle, not at its end; taking the jerk's own projection out puts it at
            # the end
            b0, b1, b2 = beta
            self._coef = [
                (c0 - j * b0, c1 - j * b1, c2 - j * b2) for (c0, c1, c2), j in zip(self._raw, jerk)
            ]
        if self._fit_n > 3 and self._kind == 'free':  # ('few' fits hold three at most)
            self._learn_residuals(q, self._coef, self._se_factors[0] ** 2)

    def _slide(self, t: float, q: tuple[float, ...], gap: float) -> bool:
        """
        Take a moving setpoint into a free fit whose window slides; False where it does not.

        The per-setpoint path, in one pass: the window gains the new setpoint and drops its
        oldest where that left it (one at most; anything else is left to the general path,
        which gives the same fit), without re-centring the sums. Returns False, having changed
        nothing, where the general path is needed.
        """
        times, values = self._times, self._values
        n = len(times)
        count = self._fit_n  # before the new setpoint
        if count < 3 or count > self._piece_n or count >= n:
            return False
        oldest = t - self.fit_window_now
        k_old = n - count  # the oldest fitted setpoint
        origin_t = self._origin_t
        drop = count >= 3 and times[k_old] < oldest
        if drop:
            if count > 3 and times[k_old + 1] < oldest:
                return False  # more than one to drop
            if origin_t < times[k_old + 1]:
                return False  # the origin leaves the window: re-centre
        else:
            if k_old > 0 and count < self._piece_n and times[k_old - 1] >= oldest:
                return False  # the window grew into the piece's older setpoints
            if origin_t < times[k_old]:
                return False
        if n >= self.capacity:  # the oldest kept goes (it is not in the fit: count < n)
            times.popleft()
            values.popleft()
            k_old -= 1
        times.append(t)
        values.append(q)
        self._still = 1
        self.newest_t, self.newest = t, q
        self._piece_n += 1
        s0, s1, s2, s3, s4, s5 = self._s
        u = t - origin_t
        u2 = u * u
        s0 += 1.0
        s1 += u
        s2 += u2
        s3 += u2 * u
        s4 += u2 * u2
        s5 += u2 * u2 * u
        if drop:
            old_q = values[k_old]
            w = times[k_old] - origin_t
            w2 = w * w
            s0 -= 1.0
            s1 -= w
            s2 -= w2
            s3 -= w2 * w
            s4 -= w2 * w2
            s5 -= w2 * w2 * w
        else:
            count += 1
        self._fit_n = count
        self._s = [s0, s1, s2, s3, s4, s5]
        self._inv = i00, i01, i02, i11, i12, i22 = _normal_inverse(s0, s1, s2, s3, s4)
        sh = u  # the fit's origin to the newest setpoint
        hsh = 0.5 * sh
        v00 = i00 + sh * (2.0 * i01 + sh * (i11 + i02 + sh * (i12 + 0.25 * sh * i22)))
        v11 = i11 + sh * (2.0 * i12 + sh * i22)
        f2 = math.sqrt(i22) if i22 > 0.0 else 0.0
        self._se_factors = (
            math.sqrt(v00) if v00 > 0.0 else 0.0,
            math.sqrt(v11) if v11 > 0.0 else 0.0,
            f2,
        )
        # the fit of g = tau^3 / 6 (tau = u - sh): the jerk's bias on the coefficients
        m = sh * sh
        g0 = (s3 - 3.0 * sh * s2 + 3.0 * m * s1 - m * sh * s0) / 6.0
        g1 = (s4 - 3.0 * sh * s3 + 3.0 * m * s2 - m * sh * s1) / 6.0
        g2 = (s5 - 3.0 * sh * s4 + 3.0 * m * s3 - m * sh * s2) / 12.0
        ga = i00 * g0 + i01 * g1 + i02 * g2
        gb = i01 * g0 + i11 * g1 + i12 * g2
        b2 = i02 * g0 + i12 * g1 + i22 * g2
        b0, b1 = ga + sh * (gb + hsh * b2), gb + sh * b2
        learn_jerk = self._bandwidth_hz > 0.0 and self._piece_n > count
        if learn_jerk:
            alpha = min(1.0, 2.0 * math.pi * self._bandwidth_hz * gap)
            noise_k = math.sqrt(2.0) * f2 / gap
        r = self._r
        raw, coef, jerk = [], [], []
        if not drop:
            old_q, w, w2 = q, 0.0, 0.0  # nothing leaves: a zero weight
        learn_jerk = learn_jerk and gap > 0.0
        worst = 0.0  # the largest ratio of an acceleration standard error to its target
        k = 0
        for v, old, o, p, j, sg, limit, target in zip(
            q,
            old_q,
            self._origin_q,
            self._raw,
            self.jerk,
            self._sigma,
            self.jerk_noise_limit,
            self.acceleration_target,
        ):
            d = v - o
            e = old - o if drop else 0.0
            r0 = r[k] + d - e
            r1 = r[k + 1] + d * u - e * w
            r2 = r[k + 2] + d * u2 - e * w2
            r[k] = r0
            r[k + 1] = r1
            r[k + 2] = r2
            k += 3
            r2 *= 0.5
            a = i00 * r0 + i01 * r1 + i02 * r2
            b = i01 * r0 + i11 * r1 + i12 * r2
            c = i02 * r0 + i12 * r1 + i22 * r2
            c0 = o + a + sh * (b + hsh * c)
            c1 = b + sh * c
            raw.append((c0, c1, c))
            ratio = sg * f2 / target
            if ratio > worst:
                worst = ratio
            if learn_jerk:
                # The raw fit's acceleration is biased by a constant for a constant jerk, so
                # its change measures the jerk without feeding the correction back into the
                # estimate. Noise in that change (sqrt(2) standard errors over the gap) limits
                # the gain, so the estimate's own noise stays below jerk_noise_limit.
                noise = noise_k * sg
                gain = alpha if noise <= limit else min(alpha, 2.0 * (limit / noise) ** 2)
                j += gain * ((c - p[2]) / gap - j)
            jerk.append(j)
            # a quadratic fitted to a stream with jerk reports the acceleration near the
            # window's middle, not at its end; taking the jerk's own projection out puts it at
            # the end
            coef.append((c0 - j * b0, c1 - j * b1, c - j * b2))
        self._raw, self._coef, self.jerk = raw, coef, jerk
        self._stationary = False
        if count > 3:
            self._learn_residuals(q, coef, v00)
            if self.max_window_s:
                self._adapt_window(worst)
        return True

    def _learn_residuals(self, q: tuple[float, ...], coef, v00: float) -> None:
        """
        Learn the setpoint noise from the newest setpoint's residual of the fit (with the jerk).

        A least-squares residual at a point of leverage ``h`` has the variance ``(1 - h)``
        setpoint variances (``h``: ``v00``, the fitted position's variance there); a moving
        average of the residuals' size so scaled, over :data:`GAUSS_MEAN_ABS`, is the noise (a
        standard deviation) the standard errors, the loop's bandwidth and the jerk estimate's
        gain answer to. (The innovations, which also carry how far the fit's model misses a
        smooth stream ahead of it, set the kink threshold instead.)
        """
        free = 1.0 - v00
        if free <= 1e-9:
            return
        k = 1.0 / (math.sqrt(free) * GAUSS_MEAN_ABS)
        self._sigma = [
            (1.0 - RESIDUAL_GAIN) * s + RESIDUAL_GAIN * abs(v - c[0]) * k
            for s, v, c in zip(self._sigma, q, coef)
        ]

    def _innovation(self, t: float, q: tuple[float, ...], gap: float, predicted) -> bool:
        """Learn the noise from the setpoint's deviation from the prediction; True for a kink."""
        inv = self._inv
        if inv is not None:  # the prediction's variance, in setpoint variances (its leverage)
            u = t - self._origin_t
            x2 = 0.5 * u * u
            h = (
                inv[0]
                + u * (u * inv[3] + 2.0 * (inv[1] + x2 * inv[4]))
                + x2 * (x2 * inv[5] + 2.0 * inv[2])
            )
            h1 = 1.0 + (h if h > 0.0 else 0.0)
        else:
            h1 = 1.0 + KINK_LEVERAGE
        root = math.sqrt(h1)
        if predicted is None:
            predicted = self.predict(t)
        # until the noise is known, every innovation teaches it (a running mean at first)
        self._learnt += 1
        learning = self._learnt <= KINK_MIN_SAMPLES
        g3 = gap * gap * gap / 6.0
        kink = suspect = False
        noise = self._noise
        limit = KINK_SIGMAS * root / NOISE_MEAN_ABS
        doubt = KINK_SUSPECT_SIGMAS * root / NOISE_MEAN_ABS
        for i, (v, p, kj) in enumerate(zip(q, predicted, self.kink_jerk)):
            r = v - p
            if r < 0.0:
                r = -r
            x = r / root  # in setpoint standard deviations
            m = noise[i]
            if learning:
                m += (x - m) / self._learnt
            else:
                floor = kj * g3
                if r > floor and r > doubt * m:
                    suspect = True
                    if r > limit * m:
                        kink = True
                clip = NOISE_CLIP * m
                if clip < floor / root:
                    clip = floor / root
                m += NOISE_GAIN * ((x if x < clip else clip) - m)
            noise[i] = m
        self._suspect = suspect
        return kink

    def _continuable(self, q: tuple[float, ...], gap: float, before) -> bool:
        """
        Tell whether a kink is an acceleration step (the path and its velocity continuous).

        Not where the acceleration that would reach the setpoint is beyond ``kink_accel``: a
        stream that stops dead (its velocity steps) then gets a free fit of its newest three
        setpoints, whose velocity falls at once, instead of a continued velocity that a two
        setpoint piece reverses.
        """
        g2 = 0.5 * gap * gap
        for (c0, c1, _), v, a_max in zip(before, q, self.kink_accel):
            if abs(v - c0 - c1 * gap) > a_max * g2:
                return False
        return True

    def _continue(self, q: tuple[float, ...], gap: float, before) -> None:
        """
        Start a piece at a kink: the old fit's position and velocity at the setpoint before.

        The acceleration is the one that reaches the new setpoint. Only from a free fit:
        chained, the continued velocity's error would flip sign from setpoint to setpoint for
        ever (``v' = 2 dq / gap - v``); a kink right after one is fitted freely (the newest
        three).
        """
        self._fit_n = 2
        self._kind = 'kink'
        raw = []
        for (c0, c1, _), v in zip(before, q):
            a = 2.0 * (v - c0 - c1 * gap) / (gap * gap)
            raw.append((v, c1 + a * gap, a))
        self._raw = self._coef = raw
        self._stationary = all(c1 == 0.0 and c2 == 0.0 for _, c1, c2 in raw)
        self._inv = None
        self._se_factors = (1.0, 2.0 / gap, 2.0 / (gap * gap))
        self._rebuild()

    def _fit(self, t: float, q: tuple[float, ...], kink: bool):
        """
        Fit the piece's setpoints in the window; return the jerk's bias on the coefficients.

        None where there is none (not a free quadratic fit).
        """
        times = self._times
        n_all = len(times)
        count = self._fit_n
        limit = 3 if kink else self._piece_n
        if limit > n_all:
            limit = n_all
        if count > limit:
            self._set_fit(limit)
            count = limit
        else:
            oldest = t - self.fit_window_now
            if count > 3 and times[n_all - count] < oldest:  # the window slides
                s, r = self._s, self._r
                origin_t, origin_q = self._origin_t, self._origin_q
                values = self._values
                while count > 3 and times[n_all - count] < oldest:
                    k = n_all - count
                    u = times[k] - origin_t
                    u2 = u * u
                    s[0] -= 1.0
                    s[1] -= u
                    s[2] -= u2
                    s[3] -= u2 * u
                    s[4] -= u2 * u2
                    s[5] -= u2 * u2 * u
                    j = 0
                    for v, o in zip(values[k], origin_q):
                        d = v - o
                        r[j] -= d
                        r[j + 1] -= d * u
                        r[j + 2] -= d * u2
                        j += 3
                    count -= 1
                self._fit_n = count
            elif count < limit and times[n_all - count - 1] >= oldest:  # the window grew
                while count < limit and times[n_all - count - 1] >= oldest:
                    count += 1
                self._set_fit(count)
        if count == 1:
            self._kind = 'point'
            self._raw = [(v, 0.0, 0.0) for v in q]
            self._inv = None
            self._stationary = True
            return None
        if self._still >= count:  # all alike: exactly at rest
            self._raw = [(v, 0.0, 0.0) for v in q]
            self.jerk = [0.0] * self.dofs
            self._kind = 'free' if count >= 3 and self._piece_n >= 3 else 'few'
            self._inv = None
            self._stationary = True
            return None
        self._stationary = False
        if count == 2:  # a line through both
            t0, q0 = times[-2], self._values[-2]
            tau = t0 - t
            self._raw = [(v, (v0 - v) / tau, 0.0) for v, v0 in zip(q, q0)]
            self._kind = 'line'
            self._inv = None
            return None
        if self._origin_t < times[n_all - count]:  # the origin left the window: re-centre
            self._rebuild()
        s0, s1, s2, s3, s4, s5 = self._s
        self._inv = i00, i01, i02, i11, i12, i22 = _normal_inverse(s0, s1, s2, s3, s4)
        sh = t - self._origin_t  # the fit's origin to the newest setpoint
        hsh = 0.5 * sh
        raw = []
        r = self._r
        k = 0
        for o in self._origin_q:
            r0, r1, r2 = r[k], r[k + 1], 0.5 * r[k + 2]
            k += 3
            a = i00 * r0 + i01 * r1 + i02 * r2
            b = i01 * r0 + i11 * r1 + i12 * r2
            c = i02 * r0 + i12 * r1 + i22 * r2
            raw.append((o + a + sh * (b + hsh * c), b + sh * c, c))
        self._raw = raw
        self._kind = 'free' if self._piece_n >= count else 'few'
        # standard errors of the coefficients at the newest setpoint (T inv T^T's diagonal),
        # per unit setpoint noise
        v00 = i00 + sh * (2.0 * i01 + sh * (i11 + i02 + sh * (i12 + 0.25 * sh * i22)))
        v11 = i11 + sh * (2.0 * i12 + sh * i22)
        self._se_factors = (
            math.sqrt(v00) if v00 > 0.0 else 0.0,
            math.sqrt(v11) if v11 > 0.0 else 0.0,
            math.sqrt(i22) if i22 > 0.0 else 0.0,
        )
        if self._kind != 'free':
            return None
        if count > 3 and self.max_window_s:
            self._adapt_window()
        if self._bandwidth_hz <= 0.0:  # no jerk estimate, so no bias to take out
            return None
        # the same fit of g = tau^3 / 6 (tau = u - sh): the jerk's bias on the coefficients
        m = sh * sh
        g0 = (s3 - 3.0 * sh * s2 + 3.0 * m * s1 - m * sh * s0) / 6.0
        g1 = (s4 - 3.0 * sh * s3 + 3.0 * m * s2 - m * sh * s1) / 6.0
        g2 = (s5 - 3.0 * sh * s4 + 3.0 * m * s3 - m * sh * s2) / 12.0
        a = i00 * g0 + i01 * g1 + i02 * g2
        b = i01 * g0 + i11 * g1 + i12 * g2
        c = i02 * g0 + i12 * g1 + i22 * g2
        return (a + sh * (b + hsh * c), b + sh * c, c)

    @property
    def standard_errors(self) -> list[tuple[float, float, float]]:
        """Return per joint the standard errors of the fitted position, velocity, acceleration."""
        f0, f1, f2 = self._se_factors
        return [(s * f0, s * f1, s * f2) for s in self._sigma]

    def _adapt_window(self, ratio: float | None = None) -> None:
        """
        Lengthen the window where noise makes the fitted acceleration imprecise.

        The acceleration's standard error falls about as ``W^-2.5``: the next fits use the window
        that brings the worst joint to its target, between ``window_s`` and ``max_window_s``.
        ``ratio``: the worst joint's standard error over its target, where known.
        """
        if ratio is None:
            f2 = self._se_factors[2]
            ratio = max(
                s * f2 / target for s, target in zip(self._sigma, self.acceleration_target)
            )
        window = self.window_s
        if ratio <= 1.0 and self.fit_window_now == window:
            return  # precise enough at the shortest window: it stays
        wanted = self.fit_window_now * ratio**0.4 if ratio > 0.0 else window
        now = 0.5 * (self.fit_window_now + wanted)
        self.fit_window_now = min(self.max_window_s, now if now > window else window)

    def evaluate(self, t: float) -> tuple[list[float], list[float], list[float]]:
        """Return position, velocity and acceleration of the current piece at time ``t``."""
        tau = t - self.newest_t
        pos, vel, acc = [], [], []
        for (c0, c1, c2), j in zip(self._coef, self.jerk):
            pos.append(c0 + tau * (c1 + tau * (0.5 * c2 + tau * j / 6.0)))
            vel.append(c1 + tau * (c2 + 0.5 * tau * j))
            acc.append(c2 + tau * j)
        return pos, vel, acc

    @property
    def piece_start(self) -> float:
        """Return the time the current piece starts (the stream's oldest setpoint kept)."""
        times = self._times
        if not times:
            return math.inf
        n = min(self._piece_n, len(times))
        return times[-n] if n > 0 else times[-1]

    def _pieces(self, a: float, b: float):
        """
        Yield ``(lo, hi, coefficients, jerk, t_ref)`` of the pieces overlapping ``[a, b]``.

        Each piece holds from its start to the next one's; the oldest kept one also before it,
        the current one also past the newest setpoint. For ``a < b`` at least one overlaps.
        """
        pieces = list(self._history) + [(self.piece_start, self._coef, self.jerk, self.newest_t)]
        last = len(pieces) - 1
        for k, (start, coef, jerk, t_ref) in enumerate(pieces):
            lo = a if k == 0 else max(a, start)
            hi = b if k == last else min(b, pieces[k + 1][0])
            if hi > lo:
                yield lo, hi, coef, jerk, t_ref

    def evaluate_smoothed(self, t: float, half_width_s: float):
        """
        Return the reference averaged over ``[t - h, t + h]``: position, velocity, acceleration.

        Per joint (lists); the velocity and acceleration are the averages of the reference's own.

        The piecewise reference (every piece where it was valid, the current one extrapolated
        past the newest setpoint) averaged over a window of ``2 h``: its acceleration changes
        no faster than its steps divided by ``2 h``, so an acceleration step becomes a ramp
        centred on it, which a jerk-limited follower can match when the ramp is slow enough.
        A delay of ``h`` makes every part of the window known (interpolation); on a constant
        acceleration ``a`` the average is ``a h^2 / 6`` off the path.
        """
        h = half_width_s
        a, b = t - h, t + h
        dofs = self.dofs
        area = [0.0] * dofs
        first = last = None
        for lo, hi, coef, jerk, t_ref in self._pieces(a, b):
            if first is None:
                first = (lo, coef, jerk, t_ref)
            last = (hi, coef, jerk, t_ref)
            u0, u1 = lo - t_ref, hi - t_ref
            for i, ((c0, c1, c2), j) in enumerate(zip(coef, jerk)):
                area[i] += _antiderivative(c0, c1, c2, j, u1) - _antiderivative(c0, c1, c2, j, u0)
        ends = []
        for when, coef, jerk, t_ref in (first, last):
            u = when - t_ref
            ends.append(
                [
                    (
                        c0 + u * (c1 + u * (0.5 * c2 + u * j / 6.0)),
                        c1 + u * (c2 + 0.5 * u * j),
                    )
                    for (c0, c1, c2), j in zip(coef, jerk)
                ]
            )
        k = 0.5 / h
        pos = [x * k for x in area]
        vel = [(e[0] - s[0]) * k for s, e in zip(*ends)]
        acc = [(e[1] - s[1]) * k for s, e in zip(*ends)]
        return pos, vel, acc


def _normal_inverse(s0: float, s1: float, s2: float, s3: float, s4: float) -> tuple:
    """
    Return the inverse of the normal equations of ``d = a + b u + c u^2 / 2`` (six values).

    ``s0 .. s4``: the sums of ``u^0 .. u^4`` over the fitted setpoints; the matrix is symmetric,
    so ``(i00, i01, i02, i11, i12, i22)``. ZeroDivisionError for degenerate setpoint times.
    """
    n02, n12, n22 = 0.5 * s2, 0.5 * s3, 0.25 * s4
    ca, cb, cc = s2 * n22 - n12 * n12, n02 * n12 - s1 * n22, s1 * n12 - n02 * s2
    det = s0 * ca + s1 * cb + n02 * cc
    if det == 0.0:
        raise ZeroDivisionError('degenerate setpoint times')
    f = 1.0 / det
    return (
        ca * f,
        cb * f,
        cc * f,
        (s0 * n22 - n02 * n02) * f,
        (s1 * n02 - s0 * n12) * f,
        (s0 * s2 - s1 * s1) * f,
    )


def _antiderivative(c0: float, c1: float, c2: float, j: float, u: float) -> float:
    """Return the integral from 0 to ``u`` of ``c0 + c1 u + c2 u^2 / 2 + j u^3 / 6``."""
    return u * (c0 + u * (0.5 * c1 + u * (c2 / 6.0 + u * j / 24.0)))


def viable(v: float, a: float, v_max: float, a_max: float, j_max: float) -> bool:
    """
    Tell whether a joint at velocity ``v`` and acceleration ``a`` can stay within its limits.

    Within them now, and the velocity it reaches while the jerk limit brings the acceleration to
    zero, ``v + a |a| / (2 j_max)``, within the velocity limit too. A state inside every limit
    but not viable must overshoot; ruckig then brakes through the limit ("as fast as possible").
    To rounding (:data:`VIABLE_ROUNDING`, relative): ruckig's plans that reach a limit exactly
    land a few units of the last place either side of it.
    """
    v_max *= 1.0 + VIABLE_ROUNDING
    return (
        abs(a) <= a_max * (1.0 + VIABLE_ROUNDING)
        and abs(v) <= v_max
        and abs(v + a * abs(a) / (2.0 * j_max)) <= v_max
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
        self.reference.history_s = 2.0 * self.settings.delay_s + HISTORY_MARGIN_S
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
        self._follow = InputParameter(self.dofs)  # a reference's motion matched
        self._follow.control_interface = ControlInterface.Velocity
        self._follow.target_acceleration = [0.0] * self.dofs  # the matched velocity, held
        self.cycle_time_s = float(cycle_time_s)
        self._brake = SliderTrajectory(
            limits, bounds, cycle_time_s=cycle_time_s, start=[0.5 * (lo + hi) for lo, hi in bounds]
        )
        self.set_limits(limits, bounds)
        self.active = False
        self.braking = False
        self._t_prev: float | None = None
        #: upper envelope of the newest setpoint's age at a cycle (s): see MIN_SMOOTHING_FRACTION
        self.latency_s = 0.0
        self._latency_seen_t: float | None = None
        self._full_bandwidths = [2.0 * math.pi * self.settings.bandwidth_hz] * self.dofs
        self._bandwidths = self._full_bandwidths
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
        self.settles = 0  # streams followed to rest where they stopped
        self.fallbacks = 0
        self.matched = 0  # cycles that matched a reference with no room to catch up
        self.linear_cycles = 0
        self.damped_cycles = 0
        self.ruckig_cycles = 0
        self.last_step_m = 0.0

    def set_limits(self, limits: MotionLimits, bounds) -> None:
        """Use new limits and bounds from the next step on."""
        self.limits = limits
        self.reference.jerk_noise_limit = [NOISE_JERK_FRACTION * j for j in limits.max_jerk]
        self.reference.kink_jerk = [KINK_JERK_FRACTION * j for j in limits.max_jerk]
        self._least_noise_jerk = NOISE_JERK_FRACTION * min(limits.max_jerk)
        self.reference.kink_accel = [KINK_ACCEL_FACTOR * a for a in limits.max_acceleration]
        # the window grows until one standard error of acceleration costs the full-bandwidth loop
        # (3 w se) no more than its share of the jerk limit
        w = 2.0 * math.pi * max(self.settings.bandwidth_hz, 1e-9)
        self.reference.acceleration_target = [
            NOISE_JERK_FRACTION * j / (3.0 * w) for j in limits.max_jerk
        ]
        self.bounds = [tuple(b) for b in bounds]
        for inp in (self._stop, self._follow):
            inp.max_velocity = list(limits.max_velocity)
            inp.max_acceleration = list(limits.max_acceleration)
            inp.max_jerk = list(limits.max_jerk)
        self._brake.set_limits(limits, self.bounds)

    def set_cycle_time(self, cycle_time_s: float) -> None:
        """Use a new control period from the next step on."""
        self.cycle_time_s = float(cycle_time_s)
        self._brake.set_cycle_time(cycle_time_s)

    def set_settings(self, settings: StreamSettings) -> None:
        """Use new stream settings (the fit window applies from the next setpoint on)."""
        self.settings = settings
        self._full_bandwidths = [2.0 * math.pi * settings.bandwidth_hz] * self.dofs
        self.reference.window_s = settings.fit_window_s
        self.reference.max_window_s = settings.max_fit_window_s
        self.reference.bandwidth_hz = settings.jerk_bandwidth_hz
        self.reference.history_s = 2.0 * settings.delay_s + HISTORY_MARGIN_S
        self.set_limits(self.limits, self.bounds)

    # ------------------------------------------------------------------ setpoints
    def offer(self, t: float, q: Sequence[float]) -> bool:
        """
        Take a setpoint stamped ``t``; return True when it is a stream sample to track.

        False means: plan it rest-to-rest as ``point`` would (a stream's first setpoint, a
        stationary stream, a step); the reference then starts over at it, or holds it. A
        stream that stops while it is tracked stays tracked (True) until :meth:`step` has put
        the head at rest on it (:attr:`settles` counts those); then its setpoints are a
        stationary stream's, until it moves again.
        """
        ref = self.reference
        q = tuple(map(float, q))
        if ref.newest is None or t - ref.newest_t > self.settings.timeout_s or t <= ref.newest_t:
            ref.reset(t, q)
            self.active = False
            return False
        predicted = ref.predict(t)
        # With one setpoint there is no velocity to predict with: the second one defines it, and
        # only a jump further than the joints could travel in the gap is a step.
        threshold = self.settings.step_threshold_m
        if len(ref) > 1:
            step = False
            for a, b in zip(q, predicted):
                if a - b > threshold or b - a > threshold:
                    step = True
        else:
            slack = 2.0 * (t - ref.newest_t)
            step = any(
                abs(a - b) - slack * v_max > threshold
                for a, b, v_max in zip(q, predicted, self.limits.max_velocity)
            )
        if step:
            slack = 0.0 if len(ref) > 1 else 2.0 * (t - ref.newest_t)
            self.steps += 1
            self.last_step_m = max(
                abs(a - b) - slack * v_max
                for a, b, v_max in zip(q, predicted, self.limits.max_velocity)
            )
            ref.reset(t, q)
            self.active = False
            return False
        ref.add(t, q, predicted)
        self._bandwidths = self._loop_bandwidths()
        # a stationary stream is planned to rest as point would; a stream that stops while it
        # is followed is followed on to rest (step() settles it there)
        return self.active or not ref.stationary

    def _loop_bandwidths(self) -> list[float]:
        """
        Return per joint the loop's angular bandwidth: ``bandwidth_hz``, or less where noise.

        The largest ``w`` (bisection, on ``w^3 s0 + 3 w^2 s1 + 3 w s2``, the jerk the linear law
        answers one standard error of the fit with) that keeps that jerk within
        :data:`NOISE_JERK_FRACTION` of the limit, but not below :data:`MIN_LOOP_BANDWIDTH_HZ`.
        """
        w_max = 2.0 * math.pi * self.settings.bandwidth_hz
        f0, f1, f2 = self.reference._se_factors
        # the jerk per unit setpoint noise at w_max, the same for every joint
        unit = w_max * (w_max * (w_max * f0 + 3.0 * f1) + 3.0 * f2)
        if max(self.reference._sigma) * unit <= self._least_noise_jerk:
            return self._full_bandwidths  # no joint's noise limits it (the usual case)
        out = []
        for sigma, j_max in zip(self.reference._sigma, self.limits.max_jerk):
            target = NOISE_JERK_FRACTION * j_max
            if sigma * unit <= target:
                out.append(w_max)
                continue
            s0, s1, s2 = sigma * f0, sigma * f1, sigma * f2
            lo, hi = 0.0, w_max
            for _ in range(30):
                mid = 0.5 * (lo + hi)
                if mid * (mid * (mid * s0 + 3.0 * s1) + 3.0 * s2) <= target:
                    lo = mid
                else:
                    hi = mid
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
        self.latency_s = 0.0  # learnt afresh for each stream
        self._latency_seen_t = None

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
        # how late setpoints arrive: the newest one's age at the first cycle after it came (a
        # hole in the stream is no latency: it only lets the envelope fall)
        newest_t = self.reference.newest_t
        age = now - newest_t if newest_t != self._latency_seen_t else 0.0
        self._latency_seen_t = newest_t
        self.latency_s = max(age, self.latency_s - LATENCY_DECAY * elapsed, 0.0)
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
        if cause is None and not self.stoppable(candidate):
            cause = 'stroke'
        if cause is not None:
            self.brakes += 1
            self.brake_causes[cause] += 1
            self.last_brake = (cause, self._why)
            self._brake.reset(s.position, s.velocity, s.acceleration)
            self._brake.hold()
            candidate = self._brake.step(elapsed)
            self.braking = self._brake.moving
        elif self._stationary_at(now - self.settings.delay_s) and self._settled(candidate):
            # at rest on a stationary stream: exactly there, and nothing more to follow until
            # it moves again (offer() then engages afresh from here)
            candidate = SliderState(self.reference.newest, (0.0,) * self.dofs, (0.0,) * self.dofs)
            self.active = False
            self.settles += 1
        self.state = candidate
        return candidate

    def _settled(self, s: SliderState) -> bool:
        """Tell whether ``s`` is at rest on the (stationary) reference, to rounding."""
        target = self.reference.newest
        return all(
            abs(p - r) <= SETTLE_POSITION and abs(v) <= SETTLE_VELOCITY and abs(a) <= SETTLE_ACCEL
            for p, r, v, a in zip(s.position, target, s.velocity, s.acceleration)
        )

    def _track(self, t0: float, s: SliderState, dt: float) -> SliderState | None:
        """
        One cycle from ``s`` at ``t0`` to ``t0 + dt``: the linear law, the damped one, else ruckig.

        With ``stream.delay_s`` the reference is the stream averaged over twice the delay,
        centred on ``t0``: every setpoint in that window is known, so an acceleration step
        becomes a ramp that starts before it (see :meth:`StreamReference.evaluate_smoothed`).
        """
        ref = self.reference
        delay = self.settings.delay_s
        if delay > 0.0:
            half = max(
                MIN_SMOOTHING_FRACTION * delay,
                min(MAX_SMOOTHING_FRACTION * delay, delay - self.latency_s),
            )
            r0, rv0, ra0 = ref.evaluate_smoothed(t0, half)
            r1, rv1, ra1 = ref.evaluate_smoothed(t0 + dt, half)
            # its jerk over the cycle (the change of its acceleration); where that is more than
            # the joint can do (a step faster than twice the delay ramps it), the part it can
            # follow, and the rest is an error for the laws below to correct. The cycle's end
            # is that constant jerk integrated from its start, always: the averaged stream's own
            # end (a ramp with a corner inside the cycle) has a velocity no constant jerk from
            # the start reaches, and the command made of it was a triple no jerk-limited motion
            # joins (its velocities differenced 1.02-1.13 times the jerk limit over DDS, its
            # accelerations within it); what the integration leaves is an error, corrected.
            jerk = [(b - a) / dt for a, b in zip(ra0, ra1)]
            for i, j_max in enumerate(self.limits.max_jerk):
                cap = FEASIBLE_JERK_FRACTION * j_max
                j = jerk[i]
                if abs(j) > cap:
                    j = jerk[i] = math.copysign(cap, j)
                r1[i] = r0[i] + dt * (rv0[i] + dt * (0.5 * ra0[i] + dt * j / 6.0))
                rv1[i] = rv0[i] + dt * (ra0[i] + 0.5 * dt * j)
                ra1[i] = ra0[i] + dt * j
        else:
            r0, rv0, ra0 = ref.evaluate(t0)
            r1, rv1, ra1 = ref.evaluate(t0 + dt)
            jerk = ref.jerk
        n = self.dofs
        e = [s.position[i] - r0[i] for i in range(n)]
        ev = [s.velocity[i] - rv0[i] for i in range(n)]
        ea = [s.acceleration[i] - ra0[i] for i in range(n)]
        # towards a stationary stream the plan to zero error (to rest on it, time-optimal)
        # arrives exactly; the linear law would only converge
        still = self._stationary_at(t0)
        if not still:
            out = self._linear(e, ev, ea, r1, rv1, ra1, dt, jerk)
            if out is not None:
                self.linear_cycles += 1
                return out
            out = self._damped(e, ev, ea, r1, rv1, ra1, dt, jerk)
            if out is not None:
                self.damped_cycles += 1
                return out
        self.ruckig_cycles += 1
        return self._ruckig(s, e, ev, ea, (r0, rv0, ra0), (r1, rv1, ra1), dt, jerk)

    def _stationary_at(self, t0: float) -> bool:
        """Tell whether the reference is stationary at ``t0`` (the delay's window included)."""
        ref = self.reference
        return ref.stationary and t0 - self.settings.delay_s >= ref.piece_start

    def _linear(self, e, ev, ea, r1, rv1, ra1, dt, jerk_ref) -> SliderState | None:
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
        bandwidths = self._bandwidths
        if bandwidths is not self._full_bandwidths and self.reference.young:
            bandwidths = self._signal_bandwidths(e, ev, ea, bandwidths)
        jerks = []
        for i, j_ref in enumerate(jerk_ref):
            w = bandwidths[i]
            j = -(w * w * w * e[i] + 3.0 * w * w * ev[i] + 3.0 * w * ea[i])
            j_max = lim.max_jerk[i]
            if abs(j) > LINEAR_JERK_FRACTION * j_max or abs(j + j_ref) > j_max:
                return None
            jerks.append(j)
        return self._corrected(e, ev, ea, r1, rv1, ra1, dt, jerk_ref, jerks)

    def _signal_bandwidths(self, e, ev, ea, bandwidths) -> list[float]:
        """
        Return the loop's bandwidths with the full one for each joint whose error is no noise.

        Only on a young piece (:attr:`StreamReference.young`). The bandwidth falls where the
        fit is imprecise, so that its noise does not become jerk, and a young piece's fit of a
        few setpoints is: there an error beyond :data:`SIGNAL_SIGMAS` of the fit's standard
        errors (position, velocity or acceleration) is the stream's, not noise (an acceleration
        step spread over a few servo periods, which the fit took as a kink and then a second
        one): answered at the reduced bandwidth, it grew for as long as the bandwidth stayed low
        (1 kHz, 0.12 m/s^2: 7.7e-5 rad, four times the time-optimal follower's lag). On a noisy
        stream's long pieces the reduced bandwidth stays (there the error is the fit's noise
        low-passed, and the full bandwidth there made 24-43 % more jerk on a noisy circle).
        """
        out = list(bandwidths)
        full = self._full_bandwidths
        for i, ((sp, sv, sa), w) in enumerate(zip(self.reference.standard_errors, bandwidths)):
            if w < full[i] and (
                abs(ea[i]) > SIGNAL_SIGMAS * sa
                or abs(ev[i]) > SIGNAL_SIGMAS * sv
                or abs(e[i]) > SIGNAL_SIGMAS * sp
            ):
                out[i] = full[i]
        return out

    def _damped(self, e, ev, ea, r1, rv1, ra1, dt, jerk_ref) -> SliderState | None:
        """
        Return the damped law's command, or None where it does not apply.

        Three saturated proportional loops on the error: its velocity is to be ``-k_p e``, at
        most :data:`DAMPED_VELOCITY_FRACTION` of the velocity limit; its acceleration ``k_v``
        times that velocity's error, at most :data:`DAMPED_ACCEL_FRACTION` of the acceleration
        limit; its jerk ``k_a`` times that acceleration's error, within what the reference's jerk
        leaves of the jerk limit. Linear near zero (a stable third-order loop), it answers an
        acceleration step at the jerk limit as the time-optimal plan does, but brings the error
        back without that plan's overshoot of the stream's acceleration, which the next step of
        a short move met (see :data:`DAMPED_ACCEL_FRACTION`). None for an error beyond
        :data:`DAMPED_RANGE_S` at the law's velocity (or not a number), or a command beyond a
        limit; None too without a bandwidth (``bandwidth_hz`` 0: every large error is the plan's).
        """
        if self.settings.bandwidth_hz <= 0.0:
            return None
        lim = self.limits
        k_a = min(DAMPED_GAIN, DAMPED_GAIN_CYCLE / dt)
        k_v = DAMPED_VELOCITY_RATIO * k_a
        k_p = DAMPED_POSITION_RATIO * k_v
        jerks = []
        for i, j_ref in enumerate(jerk_ref):
            v_cap = DAMPED_VELOCITY_FRACTION * lim.max_velocity[i]
            room = lim.max_jerk[i] - abs(j_ref)
            if not abs(e[i]) <= DAMPED_RANGE_S * v_cap or room <= 0.0:  # a NaN error too
                return None
            a_cap = DAMPED_ACCEL_FRACTION * lim.max_acceleration[i]
            v_target = max(-v_cap, min(v_cap, -k_p * e[i]))
            a_target = max(-a_cap, min(a_cap, k_v * (v_target - ev[i])))
            jerks.append(max(-room, min(room, k_a * (a_target - ea[i]))))
        return self._corrected(e, ev, ea, r1, rv1, ra1, dt, jerk_ref, jerks)

    def _corrected(self, e, ev, ea, r1, rv1, ra1, dt, jerk_ref, jerks) -> SliderState | None:
        """
        Return the reference at the cycle's end plus the error moved by ``jerks`` for the cycle.

        The error is integrated at its constant jerk, the reference keeps its own; None where the
        command would exceed a limit (at the cycle's end, or its velocity's peak inside it).
        """
        lim = self.limits
        pos, vel, acc = [], [], []
        for i, (j, j_ref) in enumerate(zip(jerks, jerk_ref)):
            e1 = e[i] + dt * (ev[i] + dt * (0.5 * ea[i] + dt * j / 6.0))
            ev1 = ev[i] + dt * (ea[i] + 0.5 * dt * j)
            v, a = rv1[i] + ev1, ra1[i] + ea[i] + dt * j
            if not viable(v, a, lim.max_velocity[i], lim.max_acceleration[i], lim.max_jerk[i]):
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

    def _ruckig(self, s, e, ev, ea, at0, at1, dt, jerk_ref) -> SliderState | None:
        """
        Return the first cycle of a ruckig plan of the error to zero, in the moving frame.

        The limits are shifted by the reference's velocity and acceleration over the whole cycle
        and the jerk limit reduced by the reference's jerk, so the command keeps every limit.
        """
        lim = self.limits
        (_, rv0, ra0), (r1, rv1, ra1) = at0, at1
        eps = 1e-9
        vhi, vlo, ahi, alo, jerk = [], [], [], [], []
        for i, j_ref in enumerate(jerk_ref):
            if abs(j_ref) >= lim.max_jerk[i]:  # no frame moving like that keeps the jerk limit
                return self._fallback(s, e, (r1, rv1, ra1), dt)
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
            return self._fallback(s, e, (r1, rv1, ra1), dt)
        pos, vel, acc = [], [], []
        for i in range(self.dofs):
            v, a = rv1[i] + pv[i], ra1[i] + pa[i]
            if not viable(v, a, lim.max_velocity[i], lim.max_acceleration[i], lim.max_jerk[i]):
                return self._fallback(s, e, (r1, rv1, ra1), dt)
            pos.append(r1[i] + pe[i])
            vel.append(v)
            acc.append(a)
        return SliderState(tuple(pos), tuple(vel), tuple(acc))

    def _match(self, s: SliderState, e, rv1, dt: float) -> SliderState | None:
        """
        Match the reference's motion as fast as the limits allow, taking its error back.

        Where the reference uses (nearly) a joint's whole acceleration, no command within the
        limits catches up an error: a plan of the error to zero in the moving frame has (nearly)
        no room and can fail, and one in the joints' own frame to the reference's state of this
        cycle (a target it will have left) backs away from a target only just ahead to reach it
        at speed (a stream accelerating at the limit from rest was followed backwards at 25
        mm/s). Matching the velocity keeps the error from growing, and the error term takes it
        back as fast as the acceleration left allows; the plan of the error to zero takes over
        once the reference leaves room again.
        """
        self.matched += 1
        lim = self.limits
        inp = self._follow
        inp.current_position = list(s.position)
        inp.current_velocity = list(s.velocity)
        inp.current_acceleration = list(s.acceleration)
        # the reference's velocity, plus the error taken back over the time a catch-up at the
        # whole acceleration takes (``2 a_max / j``), held there (acceleration 0): a plan to
        # the reference's velocity and acceleration together would first back away to arrive
        # at both, and a target ahead of its velocity (where it will be) turns the noise of a
        # fitted acceleration into velocity (the mock's random walk drifted 20 mm off)
        target = []
        for v_max, w, j, a_max, err in zip(
            lim.max_velocity, rv1, lim.max_jerk, lim.max_acceleration, e
        ):
            w -= err * j / (2.0 * a_max)
            target.append(max(-v_max, min(v_max, w)))  # ruckig takes a target within the limit
        inp.target_velocity = target
        try:
            pos, vel, acc = calculate(self._otg, inp, self.dofs).at_time(dt)
        except PlanError as exc:
            self._why = f'no plan matching the stream: {exc}'
            return None
        return SliderState(tuple(pos), tuple(vel), tuple(acc))

    def _fallback(self, s: SliderState, e, at1, dt: float) -> SliderState | None:
        """
        Plan in the joints' own frame towards the reference, which ruckig keeps in limits.

        Where the reference accelerates at (nearly) a joint's whole limit, its motion is matched
        instead (:meth:`_match`).
        """
        self.fallbacks += 1
        lim = self.limits
        r1, rv1, ra1 = at1
        for a, a_max in zip(ra1, lim.max_acceleration):
            if abs(a) > (1.0 - CATCH_UP_ROOM) * a_max:
                return self._match(s, e, rv1, dt)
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

    def stoppable(self, s: SliderState) -> bool:
        """Tell whether the fastest stop from ``s`` stays inside the bounds (why not: ``_why``)."""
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
