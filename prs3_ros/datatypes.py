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
The value types every layer shares: motion limits, stream settings, a joint state.

Plain frozen dataclasses in SI units (metres, radians, seconds), validated where they are made.
This module imports nothing of the package (as moveit_servo's ``datatypes.hpp``), so anything may
import it: the trajectories and the stream tracker use them, the configuration builds them.
"""

from __future__ import annotations

from dataclasses import dataclass
import math

__all__ = ['MotionLimits', 'SliderState', 'StreamSettings']


@dataclass(frozen=True)
class MotionLimits:
    """Per-joint kinematic limits for trajectory generation (SI units), one value per joint."""

    max_velocity: tuple[float, ...]
    max_acceleration: tuple[float, ...]
    max_jerk: tuple[float, ...]

    def __post_init__(self) -> None:
        count = len(tuple(self.max_velocity))
        for name in ('max_velocity', 'max_acceleration', 'max_jerk'):
            values = tuple(float(v) for v in getattr(self, name))
            if (
                len(values) != count
                or count == 0
                or not all(math.isfinite(v) and v > 0.0 for v in values)
            ):
                raise ValueError(
                    f'{name} must be {count or "some"} positive finite numbers, got {values!r}'
                )
            object.__setattr__(self, name, values)

    @property
    def dofs(self) -> int:
        """Return the number of joints."""
        return len(self.max_velocity)

    def scaled(self, k: float) -> 'MotionLimits':
        """
        Return the limits of the same motion slowed in time by ``1/k``.

        Velocity scales with k, acceleration with k^2, jerk with k^3.
        """
        return MotionLimits(
            tuple(v * k for v in self.max_velocity),
            tuple(a * k * k for a in self.max_acceleration),
            tuple(j * k**3 for j in self.max_jerk),
        )

    def __add__(self, other: 'MotionLimits') -> 'MotionLimits':
        """Concatenate the joints of two limit sets (e.g. X/Y axes and sliders)."""
        return MotionLimits(
            self.max_velocity + other.max_velocity,
            self.max_acceleration + other.max_acceleration,
            self.max_jerk + other.max_jerk,
        )


#: The shortest non-zero ``stream.delay_s`` [s]: a tenth of a servo period at 1 kHz, and far above
#: the float resolution of stamps in seconds since 1970 (2.4e-7 s).
MIN_STREAM_DELAY_S = 1e-4


@dataclass(frozen=True)
class StreamSettings:
    """
    How a stream is followed (seconds, metres, hertz).

    :param fit_window_s: setpoints stamped this long before the newest one enter the fit (at least
        the last three are always used).
    :param max_fit_window_s: where the setpoints are noisy the window grows, up to this, until
        the fitted acceleration is precise enough for the full bandwidth.
    :param delay_s: the reference is evaluated this long in the past (0: no delay; a delay of a
        period or two interpolates instead of extrapolating, at the cost of that much lag). Else
        at least :data:`MIN_STREAM_DELAY_S`: the stream is averaged over a window of the delay's
        order, and one narrower than the stamps' float resolution has no width.
    :param timeout_s: a stream without a setpoint for this long has ended (as MoveIt Servo's
        incoming command timeout): until then it is extrapolated, so a shorter hole (a late CNC
        cycle, a DDS hiccup) is bridged on the stream's own path; a setpoint after it starts a
        new stream. Longer than the stream's period; the cost is the overshoot of a stream that
        stops without decelerating (speed times this, plus the stop).
    :param step_threshold_m: a setpoint further than this from the stream's prediction, in any
        joint, is a step: planned rest-to-rest, and a new stream starts at it.
    :param bandwidth_hz: bandwidth of the small-error correction and of the jerk estimate: higher
        follows each fit more tightly, lower rejects setpoint noise better (0: always ruckig,
        neither the linear nor the damped law).
    """

    fit_window_s: float = 0.03
    max_fit_window_s: float = 0.1
    delay_s: float = 0.0
    timeout_s: float = 0.1
    step_threshold_m: float = 1e-3
    bandwidth_hz: float = 30.0
    jerk_bandwidth_hz: float = 2.0

    def __post_init__(self) -> None:
        for name in (
            'fit_window_s',
            'max_fit_window_s',
            'timeout_s',
            'step_threshold_m',
        ):
            value = getattr(self, name)
            if not (math.isfinite(value) and value > 0.0):
                raise ValueError(f'{name} must be positive, got {value!r}')
        for name in ('delay_s', 'bandwidth_hz', 'jerk_bandwidth_hz'):
            value = getattr(self, name)
            if not (math.isfinite(value) and value >= 0.0):
                raise ValueError(f'{name} must be >= 0, got {value!r}')
        if 0.0 < self.delay_s < MIN_STREAM_DELAY_S:
            raise ValueError(
                f'delay_s must be 0 or at least {MIN_STREAM_DELAY_S:g} s, got {self.delay_s!r}'
            )
        if self.max_fit_window_s < self.fit_window_s:
            raise ValueError(
                f'max_fit_window_s ({self.max_fit_window_s}) must be >= fit_window_s '
                f'({self.fit_window_s})'
            )


@dataclass(frozen=True)
class SliderState:
    """Commanded joint state: positions (m), velocities (m/s), accelerations (m/s^2), per joint."""

    position: tuple[float, ...]
    velocity: tuple[float, ...]
    acceleration: tuple[float, ...]
