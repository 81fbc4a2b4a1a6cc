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
Stream tracking against point mode, in process, every figure from this one run.

    bash scripts/bench.sh                                   (every bench)
    python bench/stream.py [--plot docs/stream_tracking.png]

PM I with config/pm1.yaml's limits, control at 500 Hz, the controller driven with the exact cycle
times. Streams (stamped setpoints at 100 and 500 Hz): a 0.15 rad, 2 s tilt circle; a ramp that
stops without decelerating; a step inside a held stream; the circle with 1e-5 rad noise on every
setpoint; the circle with 10 % of the setpoints dropped and +-30 % jitter on the others' times. The
error is the commanded tilt (forward kinematics of the commanded sliders) against the stream's true
tilt at the same instant. Five-axis: an RTCP circle (tip held, tool axis circling) with
config/pm1_xy.yaml, the tip error being the forward kinematics of the commanded joints against the
held tip. Last, the cost of a 1 kHz setpoint stream: ``controller.submit`` per setpoint and the
controller step per cycle, against the scalar inverse kinematics in the same run; LinuxCNC's
programs replayed in full: ``python bench/replay.py``.
"""

from __future__ import annotations

import argparse
import math
from pathlib import Path
import platform
import random
import sys
import time

import numpy as np

REPO = Path(__file__).resolve().parents[1]
sys.path[:0] = [str(REPO)]

from prs3_ros.config import build_settings, load_parameters  # noqa: E402
from prs3_ros.controller import SpindleHeadController  # noqa: E402
from prs3_ros.datatypes import StreamSettings  # noqa: E402
from prs3_ros.five_axis import FiveAxisController  # noqa: E402

DT = 0.002  # control period (500 Hz)
TOOL_MM = 120.0  # tool length the tilt errors are scaled to
A, PERIOD = 0.15, 2.0  # the circle: amplitude (rad) and period (s)

HEAD = build_settings(load_parameters(REPO / 'config' / 'pm1.yaml'))
MECH, LIMITS = HEAD.mechanism, HEAD.limits


def circle(t: float) -> tuple[float, float]:
    w = 2.0 * math.pi / PERIOD
    return A * math.sin(w * t), A * math.cos(w * t)


def ramp(t: float) -> tuple[float, float]:
    return 0.1 * min(t, 1.5), 0.0  # 0.1 rad/s for 1.5 s; the stream stops at 1.5 s


def step(t: float) -> tuple[float, float]:
    return (0.05, 0.0) if t < 1.0 else (0.15, -0.05)


class Stream:
    """What a CNC sends: setpoint times, the true tilt at any time, and what each setpoint says."""

    def __init__(
        self,
        truth,
        rate_hz: float,
        duration_s: float,
        *,
        noise_rad: float = 0.0,
        drop: float = 0.0,
        jitter: float = 0.0,
        seed: int = 1,
    ) -> None:
        rng = random.Random(seed)
        self.truth = truth
        period = 1.0 / rate_hz
        times = []
        t = 0.0
        while t <= duration_s + 1e-12:
            stamp = t + (rng.uniform(-jitter, jitter) * period if t > 0 else 0.0)
            if t == 0.0 or rng.random() >= drop:
                times.append(stamp)
            t += period
        self.goals = []
        for stamp in sorted(times):
            psi, theta = truth(stamp)
            self.goals.append(
                (stamp, psi + rng.gauss(0.0, noise_rad), theta + rng.gauss(0.0, noise_rad))
            )


def run_head(mode: str, stream: Stream, duration_s: float):
    """Drive the head controller through a stream; return per-cycle records."""
    ctl = SpindleHeadController(MECH, LIMITS, cycle_time_s=DT, tracking=mode)
    ctl.start_at(MECH.inverse_tuple(*stream.truth(0.0), MECH.home_z))
    goals = iter(stream.goals)
    pending = next(goals, None)
    rec = {'t': [], 'q': [], 'v': [], 'a': [], 'tilt': [], 'cost': []}
    submit = []
    for k in range(1, int(round(duration_s / DT)) + 1):
        t = k * DT
        while pending is not None and pending[0] <= t:
            t0 = time.perf_counter()
            ctl.submit(pending[1], pending[2], MECH.home_z, stamp_s=pending[0])
            submit.append(time.perf_counter() - t0)
            pending = next(goals, None)
        t0 = time.perf_counter()
        out = ctl.step(now_s=t)
        rec['cost'].append(time.perf_counter() - t0)
        rec['t'].append(t)
        rec['q'].append(out.state.position)
        rec['v'].append(out.state.velocity)
        rec['a'].append(out.state.acceleration)
        rec['tilt'].append((out.psi, out.theta))
    out = {k: np.array(v) for k, v in rec.items()}
    out['submit'] = np.array(submit)
    out['tracker'] = ctl.tracker
    return out


def limit_use(rec, limits) -> dict[str, float]:
    """Return the largest use of each limit, from the commanded states and their differences."""
    v, a, q = rec['v'], rec['a'], rec['q']
    vmax, amax, jmax = (
        np.array(x) for x in (limits.max_velocity, limits.max_acceleration, limits.max_jerk)
    )
    jerk = np.diff(a, axis=0) / DT
    return {
        'v': float(np.max(np.abs(v) / vmax)),
        'a': float(np.max(np.abs(a) / amax)),
        'j': float(np.max(np.abs(jerk) / jmax)),
        'fd_v': float(np.max(np.abs(np.diff(q, axis=0) / DT) / vmax)),
        'fd_a': float(np.max(np.abs(np.diff(v, axis=0) / DT) / amax)),
    }


def tilt_error(rec, truth, since_s: float = 1.0) -> np.ndarray:
    keep = rec['t'] >= since_s
    ref = np.array([truth(t) for t in rec['t'][keep]])
    return np.hypot(*(rec['tilt'][keep] - ref).T)


def lag_s(rec, truth, since_s: float = 1.0) -> float:
    """Return the delay that best explains the commanded tilt (0.1 ms grid up to 100 ms)."""
    keep = rec['t'] >= since_s
    t = rec['t'][keep]
    cmd = rec['tilt'][keep]
    best = (math.inf, 0.0)
    for lag in np.arange(0.0, 0.1, 1e-4):
        ref = np.array([truth(x - lag) for x in t[::10]])
        err = np.sqrt(np.mean(np.sum((cmd[::10] - ref) ** 2, axis=1)))
        best = min(best, (err, lag))
    return best[1]


def jerk_rms(rec, since_s: float = 0.0) -> float:
    """Return the RMS of the commanded jerk (differences of commanded accelerations)."""
    jerk = np.diff(rec['a'], axis=0) / DT
    return float(np.sqrt(np.mean(jerk[rec['t'][1:] >= since_s] ** 2)))


def cost_us(rec) -> tuple[float, float]:
    return float(np.percentile(rec['cost'], 50) * 1e6), float(np.percentile(rec['cost'], 99) * 1e6)


def check_limits(use: dict[str, float]) -> str:
    worst = max(use.values())
    return 'held' if worst <= 1.0 + 1e-9 else f'EXCEEDED ({worst:.6f})'


def tracking_table(rate: float) -> dict:
    print(f'\n== {rate:g} Hz streams, 500 Hz control')
    results = {}
    cases = {
        'circle': (Stream(circle, rate, 6.0), circle, 6.0),
        'noisy': (Stream(circle, rate, 6.0, noise_rad=1e-5), circle, 6.0),
        'dropped': (Stream(circle, rate, 6.0, drop=0.1, jitter=0.3), circle, 6.0),
    }
    for name, (stream, truth, duration) in cases.items():
        for mode in ('point', 'stream'):
            rec = run_head(mode, stream, duration)
            err = tilt_error(rec, truth)
            use = limit_use(rec, LIMITS)
            p50, p99 = cost_us(rec)
            results[(name, mode)] = rec
            tr = rec['tracker']
            print(
                f'  {name:8s} {mode:6s}: max {err.max():.2e} rad ({err.max() * TOOL_MM:.4f} mm),'
                f' rms {np.sqrt(np.mean(err**2)):.2e} rad, lag {lag_s(rec, truth) * 1e3:5.1f} ms,'
                f' jerk rms {jerk_rms(rec):6.2f} (after 1 s {jerk_rms(rec, 1.0):5.2f}) m/s^3,'
                f' limits {check_limits(use)}'
                f' (v {use["v"]:.3f} a {use["a"]:.3f} j {use["j"]:.3f}), step p50 {p50:.0f} us'
                f' p99 {p99:.0f} us'
                + (
                    f', linear/damped/ruckig cycles {tr.linear_cycles}/{tr.damped_cycles}/'
                    f'{tr.ruckig_cycles}, fallbacks {tr.fallbacks}'
                    f' brakes {tr.brakes}'
                    if mode == 'stream'
                    else ''
                )
            )
    return results


def stop_table(rate: float) -> dict:
    """Ramp-then-stop and step: overshoot, settling, rest on the last goal, point vs stream."""
    results = {}
    for name, truth, end, duration in (('ramp-stop', ramp, 1.5, 3.0), ('step', step, 1.0, 3.0)):
        stream = Stream(truth, rate, end if name == 'ramp-stop' else duration)
        last = MECH.inverse_tuple(*stream.goals[-1][1:], MECH.home_z)
        for mode in ('point', 'stream'):
            rec = run_head(mode, stream, duration)
            results[(name, mode)] = rec
            q = rec['q']
            after = rec['t'] >= end
            final = np.array(last)
            direction = np.sign(final - q[np.argmax(after) - 1])
            over = (
                np.max((q[after] - final) * direction)
                if name == 'ramp-stop'
                else np.max(
                    np.abs(rec['tilt'][after] - np.array(stream.goals[-1][1:])), initial=0.0
                )
            )
            off = np.max(np.abs(q - final), axis=1)
            settled = np.nonzero(off > 1e-6)[0]
            settle = rec['t'][settled[-1] + 1] - end if settled.size else 0.0
            use = limit_use(rec, LIMITS)
            print(
                f'  {name:9s} {mode:6s}: overshoot {max(over, 0.0) * 1e3:7.4f} '
                f'{"mm (slider)" if name == "ramp-stop" else "mrad (tilt)"}, settled to 1 um '
                f'{settle * 1e3:6.1f} ms after the stream stops/steps, rest on the last goal to '
                f'{np.max(np.abs(q[-1] - final)):.1e} m, jerk rms {jerk_rms(rec):7.3f}, limits '
                f'{check_limits(use)}'
            )
        if name == 'step':
            diff = np.max(
                np.abs(results[('step', 'point')]['q'] - results[('step', 'stream')]['q'])
            )
            print(f'  step: stream vs point commands differ by at most {diff:.1e} m')
    return results


def rtcp(rate: float) -> None:
    """Five-axis: tip held while the tool axis circles; tip error from the commanded joints."""
    s = build_settings(load_parameters(REPO / 'config' / 'pm1_xy.yaml'))
    machine = s.machine
    tip = machine.tip_of(0.0, 0.0, 0.0, 0.0, machine.head.home_z, 0.0, 0.0, 0.0)
    stream = Stream(lambda t: tuple(0.5 * v for v in circle(t)), rate, 6.0)
    for mode in ('point', 'stream'):
        for interpolation in ('joint', 'tool'):
            ctl = FiveAxisController(
                machine,
                *s.five_axis_limits,
                cycle_time_s=DT,
                interpolation=interpolation,
                tracking=mode,
            )
            ctl.start_at(machine.inverse(tip, *stream.truth(0.0)))
            goals = iter(stream.goals)
            pending = next(goals, None)
            errs, tilt_errs, cost, vel, acc = [], [], [], [], []
            for k in range(1, int(round(6.0 / DT)) + 1):
                t = k * DT
                while pending is not None and pending[0] <= t:
                    ctl.submit(tip, pending[1], pending[2], stamp_s=pending[0])
                    pending = next(goals, None)
                t0 = time.perf_counter()
                out = ctl.step(now_s=t)
                cost.append(time.perf_counter() - t0)
                vel.append(out.state.velocity)
                acc.append(out.state.acceleration)
                if t >= 1.0:
                    back = machine.forward(out.state.position)  # independent of out.tip
                    errs.append(math.dist(back.tip, tip))
                    tilt_errs.append(math.dist((back.psi, back.theta), stream.truth(t)))
            use = limit_use(
                {'v': np.array(vel), 'a': np.array(acc), 'q': np.zeros((len(vel), 5))},
                s.five_axis_limits[0],
            )
            use.pop('fd_v')
            print(
                f'  RTCP {rate:g} Hz {mode:6s} ({interpolation:5s}): tip error max '
                f'{max(errs) * 1e3:.4f} mm, tool-axis error max {max(tilt_errs):.2e} rad, '
                f'limits {check_limits(use)}, step p50 {np.percentile(cost, 50) * 1e6:.0f} us'
            )


def setpoint_cost() -> None:
    """
    Print the per-setpoint and per-cycle cost of a 1 kHz stream (LinuxCNC's rate), 500 Hz control.

    ``controller.submit`` of each setpoint (checks, inverse kinematics, the stream fit) and the
    controller step, against the bare scalar inverse kinematics in the same run (this machine's
    speed); the stream is the circle, then LinuxCNC's recorded lines program (bench/replay.py).
    """
    print('\n== per-setpoint cost: 1 kHz setpoint streams, 500 Hz control')
    ik = []
    for _ in range(5000):
        t0 = time.perf_counter()
        MECH.inverse_tuple(0.1, -0.05, MECH.home_z)
        ik.append(time.perf_counter() - t0)
    ik_p50 = float(np.percentile(ik, 50) * 1e6)
    print(f'  baseline: scalar inverse kinematics p50 {ik_p50:.1f} us')
    for mode in ('stream', 'point'):
        rec = run_head(mode, Stream(circle, 1000.0, 4.0), 4.0)
        sub = rec['submit'] * 1e6
        p50, p99 = cost_us(rec)
        print(
            f'  circle {mode:6s}: submit p50 {np.percentile(sub, 50):6.1f} us p99 '
            f'{np.percentile(sub, 99):6.1f} us ({np.percentile(sub, 50) / ik_p50:4.1f}x the '
            f'inverse), step p50 {p50:5.1f} us p99 {p99:5.1f} us'
        )
    sys.path.insert(0, str(REPO / 'bench'))
    import replay

    r = replay.replay('lines', timing=True)
    sub, st = r.submit_s * 1e6, r.step_s * 1e6
    print(
        f'  LinuxCNC lines stream: submit p50 {np.percentile(sub, 50):6.1f} us p99 '
        f'{np.percentile(sub, 99):6.1f} us ({np.percentile(sub, 50) / ik_p50:4.1f}x), step p50 '
        f'{np.percentile(st, 50):5.1f} us p99 {np.percentile(st, 99):5.1f} us'
    )


def plot(path: Path, by_rate: dict) -> None:
    import matplotlib

    matplotlib.use('Agg')
    import matplotlib.pyplot as plt

    fig, axes = plt.subplots(1, 3, figsize=(15, 4.2))
    ax = axes[0]
    for (rate, mode), color in (
        ((100.0, 'point'), 'tab:red'),
        ((100.0, 'stream'), 'tab:blue'),
        ((500.0, 'stream'), 'tab:green'),
    ):
        rec = by_rate[rate][('circle', mode)]
        err = tilt_error(rec, circle, 0.0)
        ax.semilogy(
            rec['t'],
            np.maximum(err, 1e-9) * TOOL_MM,
            color=color,
            label=f'{mode}, {rate:g} Hz stream',
        )
    ax.set(
        title='0.15 rad tilt circle: error at a 120 mm tool',
        xlabel='t [s]',
        ylabel='tip error from tilt [mm]',
        ylim=(1e-5, 10),
    )
    ax.legend()
    ax = axes[1]
    for mode, color in (('point', 'tab:red'), ('stream', 'tab:blue')):
        rec = by_rate[100.0][('ramp-stop', mode)]
        ax.plot(rec['t'], rec['tilt'][:, 0], color=color, label=mode)
    ax.plot(
        np.linspace(0, 3, 300),
        [ramp(t)[0] if t <= 1.5 else math.nan for t in np.linspace(0, 3, 300)],
        'k--',
        label='setpoints (the stream stops at 1.5 s)',
    )
    ax.axvline(1.5, color='grey', lw=0.8)
    ax.axvline(
        1.5 + StreamSettings().timeout_s,
        color='grey',
        lw=0.8,
        ls=':',
        label='stream.timeout_s later',
    )
    ax.set(
        title='ramp that stops without decelerating (100 Hz)',
        xlabel='t [s]',
        ylabel='psi [rad]',
        xlim=(1.2, 2.0),
        ylim=(0.11, 0.17),
    )
    ax.legend()
    ax = axes[2]
    for mode, style in (('point', '-'), ('stream', '--')):
        rec = by_rate[100.0][('step', mode)]
        ax.plot(rec['t'], rec['tilt'][:, 0], style, label=f'{mode}: psi')
    ax.set(
        title='step inside a held stream (100 Hz): identical',
        xlabel='t [s]',
        ylabel='psi [rad]',
        xlim=(0.9, 1.6),
    )
    ax.legend()
    fig.tight_layout()
    path.parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(path, dpi=110)
    print(f'\nplot: {path}')


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[1])
    parser.add_argument('--plot', type=Path, default=None, help='write the figure here (PNG)')
    args = parser.parse_args()
    print(
        f'machine: {platform.machine()}, {platform.python_implementation()} '
        f'{platform.python_version()}; PM I, limits v {LIMITS.max_velocity[0]} m/s, '
        f'a {LIMITS.max_acceleration[0]} m/s^2, j {LIMITS.max_jerk[0]} m/s^3'
    )
    by_rate = {}
    for rate in (100.0, 500.0):
        by_rate[rate] = tracking_table(rate)
        by_rate[rate].update(stop_table(rate))
    print('\n== five-axis RTCP circle (tip held, tool axis on a 0.075 rad circle)')
    for rate in (100.0, 500.0):
        rtcp(rate)
    setpoint_cost()
    if args.plot is not None:
        plot(args.plot, by_rate)
    return 0


if __name__ == '__main__':
    sys.exit(main())
