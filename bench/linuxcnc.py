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
The live LinuxCNC chain over DDS: LinuxCNC's programs followed by the node, every figure by stamps.

    .venv/bin/python bench/linuxcnc.py [--plot docs/linuxcnc.png] [--quick]
    .venv/bin/python bench/linuxcnc.py --programs my.ngc [--config config/pm1_xy.yaml] --quick

For each program (cone, lines: ``axes: head``, config/pm1.yaml; rtcp, chamfer: ``axes: head_xy``,
config/pm1_xy.yaml), ``tracking: stream`` and ``tracking: point``, at 500 Hz and 1 kHz control,
and stream with ``stream.delay_s`` (``--delay-s``, 20 ms: judged against the setpoint that much
earlier, the delay being intended) at 500 Hz:
node, mock drive and bridge as processes (``prs3_linuxcnc --program``, which runs LinuxCNC's sim
machine), this process listening. Figures:

* tilt error, max and rms (rad), between the node's ``platform_pose`` (head) or ``tcp_pose``
  (head_xy) and LinuxCNC's own setpoint interpolated at the pose's stamp (the bridge's record:
  every anchored sample), and in head_xy the tip error (mm);
* the sliders' velocity, acceleration and jerk against their limits, every cycle, from the
  commanded positions and velocities over their stamps (max ratio; <= 1 is within);
* samples, lost samples, samples not published (late), the goals' latency;
* the stream's end: the last command's distance from the inverse of the last setpoint, and
  whether it is at rest;
* gaps over 3 ms between the ``platform_pose`` stamps the bridge received (the node's late
  cycles, or messages the bridge lost: reliable depth 10), CPU of the node and the bridge
  (s of CPU per s of run), start-up times;
* the machine's stalls (a watcher process, at SCHED_FIFO 90 with ``--realtime``: a throttled VM
  stalls every process at once for 100 ms). The tilt error is given three ways: over all poses;
  without the 0.3 s after each machine stall; and steady: without the 0.3 s after a stall, a hole
  in the published goals (late samples not published) or a gap over 20 ms in the node's poses (a
  cycle that ran late), with the share of poses that leaves: what the chain does where the
  machine kept up, as a real-time machine would.

Then the way back: cone and lines with ``--compensate`` (the node's parasitic offset into
LinuxCNC's X/Y external offsets, without and with a prediction ``--lead-s``): the tip of a
120 mm tool (LinuxCNC's X/Y setpoints plus the node's head pose against the programmed tip),
against the same programs without compensation (the parasitic offset left in) and in head_xy,
where the node drives X/Y itself. ``--plot FILE.png`` draws the tilt error against time per
program (stream and point, 500 Hz).
"""

from __future__ import annotations

import argparse
import json
import math
import os
from pathlib import Path
import platform
import shutil
import signal
import sys
import tempfile
import time

REPO = Path(__file__).resolve().parents[1]
sys.path[:0] = [str(REPO), str(REPO / 'test')]  # the package and the tests' DDS helpers

import numpy as np  # noqa: E402
from prs3_ros.config import (  # noqa: E402
    five_axis_limits_from_params,
    load_parameters,
    machine_from_params,
    mechanism_from_params,
    motion_limits_from_params,
)
from prs3_ros.linuxcnc_bridge import linuxcnc_missing, tracking_errors  # noqa: E402
from ros_probe import domain_id, Probe, StallWatch, start, stop  # noqa: E402

HEAD = REPO / 'config' / 'pm1.yaml'
HEAD_XY = REPO / 'config' / 'pm1_xy.yaml'
PROGRAMS = REPO / 'linuxcnc' / 'programs'
RUNS = (
    ('cone', HEAD),
    ('lines', HEAD),
    ('steps', HEAD),
    ('rtcp', HEAD_XY),
    ('chamfer', HEAD_XY),
    ('helix', HEAD_XY),
    ('indexing', HEAD),
    ('corners', HEAD_XY),
    ('pocket', HEAD_XY),
)
TOOL_M = 0.12


class BenchProbe(Probe):
    """Listens to the joint commands only (the node's poses come from the bridge's record)."""

    def __init__(self, domain: int) -> None:
        super().__init__(domain, poses=False)
        self.first_joint_at: float | None = None

    def _on_joints(self, msg) -> None:
        super()._on_joints(msg)
        if self.first_joint_at is None:
            self.first_joint_at = time.monotonic()


def cpu_seconds(pid: int) -> float:
    """Return the CPU time (user + system, all threads) a process has used so far."""
    try:
        fields = Path(f'/proc/{pid}/stat').read_text().rsplit(')', 1)[1].split()
    except OSError:
        return math.nan
    return (int(fields[11]) + int(fields[12])) / os.sysconf('SC_CLK_TCK')


def derivative_ratios(joints, limits, *, n_joints: int) -> dict:
    """Return max |v|, |a|, |j| over the limits, each joint, from commands over their stamps."""
    t = np.array([j[0] for j in joints], dtype=np.int64)
    vel = np.array([j[2] for j in joints])
    keep = np.concatenate([[True], np.diff(t) > 0])
    t, vel = t[keep], vel[keep]
    dt = np.diff(t) * 1e-9
    acc = np.diff(vel, axis=0) / dt[:, None]
    # jerk only across consecutive cycles (a lost message would spread a step over two)
    period = np.median(dt)
    pair = (dt[1:] < 1.5 * period) & (dt[:-1] < 1.5 * period)
    jerk = np.diff(acc, axis=0)[pair] / (0.5 * (dt[1:] + dt[:-1]))[pair, None]
    v = np.max(np.abs(vel) / np.array(limits.max_velocity), axis=0)
    a = np.max(np.abs(acc) / np.array(limits.max_acceleration), axis=0)
    j = np.max(np.abs(jerk) / np.array(limits.max_jerk), axis=0)
    return {'v': float(v.max()), 'a': float(a.max()), 'j': float(j.max()), 'joints': n_joints}


def error_trace(samples: dict, poses: dict, stalls: list) -> tuple:
    """
    Return ``(t, tilt error, stall windows)`` for the plot, in s from the program's first motion.

    The tilt error of every pose against the setpoint at its stamp; the stalls as ``(start,
    end)`` on the same time axis.
    """
    s_ns = np.asarray(samples['stamp_ns'], dtype=np.int64)
    p_ns = np.asarray(poses['stamp_ns'], dtype=np.int64)
    moving = np.nonzero(
        (
            np.abs(samples['psi'] - samples['psi'][0])
            + np.abs(samples['theta'] - samples['theta'][0])
        )
        > 1e-9
    )[0]
    t0 = s_ns[moving[0]] if len(moving) else s_ns[0]
    keep = (p_ns >= s_ns[0]) & (p_ns <= s_ns[-1])
    ts = (s_ns - t0) * 1e-9
    tp = (p_ns[keep] - t0) * 1e-9
    ax, ay, az = (np.asarray(poses[k])[keep] for k in ('ax', 'ay', 'az'))
    psi = np.arctan2(-ay, np.hypot(ax, az))
    theta = np.arctan2(ax, az)
    err = np.hypot(
        psi - np.interp(tp, ts, samples['psi']), theta - np.interp(tp, ts, samples['theta'])
    )
    return tp, err, [((a - t0) * 1e-9, (b - t0) * 1e-9) for a, b in stalls]


def program_path(name: str) -> Path:
    """Return the program of a run: one of linuxcnc/programs by name, or any file."""
    return PROGRAMS / f'{name}.ngc' if name in dict(RUNS) else Path(name).resolve()


def run_once(
    name: str,
    config: Path,
    *,
    tracking: str,
    rate_hz: float,
    offset: int,
    bridge_args: tuple = (),
    label: str = '',
    realtime: bool = False,
    delay_s: float = 0.0,
    node_params: tuple = (),
) -> dict:
    """Run one program through the chain; return its figures."""
    params = load_parameters(config)
    rt_node = ['-p', 'realtime_priority:=80'] if realtime else []
    # the bridge (the stream's source, 10 % of a core) above the node: a node that falls
    # behind must not starve what feeds it
    rt_bridge = ['--realtime-priority', '85'] if realtime else []
    head_xy = params.get('axes') == 'head_xy'
    domain = domain_id(offset)
    tmp = Path(tempfile.mkdtemp(prefix='prs3_bench_linuxcnc.'))
    program = program_path(name)
    record = tmp / 'record.npz'
    started = time.monotonic()
    node = start(
        'prs3_ros.node',
        [
            '--ros-args',
            '--params-file',
            str(config),
            '-p',
            f'tracking:={tracking}',
            '-p',
            f'control_rate_hz:={rate_hz}',
            '-p',
            f'stream.delay_s:={delay_s}',
            *rt_node,
            *(arg for p in node_params for arg in ('-p', p)),
        ],
        domain,
        tmp / 'node.log',
    )
    drive = start('prs3_ros.mock_drive', ['--config', str(config)], domain, tmp / 'drive.log')
    probe = BenchProbe(domain)
    signal.signal(signal.SIGINT, signal.default_int_handler)  # rclpy's would swallow Ctrl-C
    watch = StallWatch(prefix=('chrt', '-f', '90') if realtime else ())
    bridge = None
    try:
        bridge = start(
            'prs3_ros.linuxcnc_bridge',
            ['--config', str(config), '--program', str(program), '--record', str(record)]
            + rt_bridge
            + list(bridge_args),
            domain,
            tmp / 'bridge.log',
        )
        cpu0 = {'node': cpu_seconds(node.pid), 'bridge': cpu_seconds(bridge.pid)}
        t_cpu0 = t_cpu1 = time.monotonic()
        cpu1 = dict(cpu0)
        while bridge.poll() is None:  # CPU up to the bridge's end (the node keeps going)
            cpu1 = {'node': cpu_seconds(node.pid), 'bridge': cpu_seconds(bridge.pid)}
            t_cpu1 = time.monotonic()
            time.sleep(0.2)
        code = bridge.wait()
        log = (tmp / 'bridge.log').read_text()
        if code != 0:
            raise RuntimeError(f'{name}: the bridge exited with {code}:\n{log[-2000:]}')
        data = np.load(record)
        summary = json.loads(str(data['summary']))
        samples = {k[7:]: data[k] for k in data.files if k.startswith('sample_')}
        poses = {k[5:]: data[k] for k in data.files if k.startswith('pose_')}
        # with stream.delay_s the node follows the stream that much later, on purpose: judged
        # against the setpoint of its stamp minus the delay
        samples['stamp_ns'] = samples['stamp_ns'] + round(delay_s * 1e9)
        last = int(samples['stamp_ns'][-1])
        probe.wait_for(
            lambda: probe.joints and probe.joints[-1][0] > last + 1_000_000_000,
            30.0,
            'commands a second past the last sample',
        )
        with probe.lock:
            joints = list(probe.joints)
            first_pose_at = probe.first_joint_at
    finally:
        stalls = watch.close()
        probe.close()
        if bridge is not None:
            stop(bridge)
        stop(node)
        stop(drive)
        if not os.environ.get('PRS3_KEEP_BENCH'):
            shutil.rmtree(tmp, ignore_errors=True)
    tool = float(params.get('machine.tool_length_m', TOOL_M))
    errors = tracking_errors(samples, poses, head_xy=head_xy, tool_length_m=tool)
    # the machine's stalls (the watcher saw them: a throttled VM stalls every process at once,
    # real-time ones too) and the 0.3 s after each, apart; 'steady' also leaves out the 0.3 s
    # after a hole in the published goals (late samples) or a gap over 20 ms in the node's
    # poses (a late cycle): what the chain does where the machine kept up
    first, last_ns = int(samples['stamp_ns'][0]), int(samples['stamp_ns'][-1])
    stalls = [(a, b) for a, b in stalls if b >= first and a <= last_ns]
    p_ns = np.asarray(poses['stamp_ns'], dtype=np.int64)

    def without(windows):
        out = np.zeros(len(p_ns), dtype=bool)
        for a, b in windows:
            out |= (p_ns >= a - 5_000_000) & (p_ns <= b + 300_000_000)
        kept = {k: np.asarray(v)[~out] for k, v in poses.items()}
        return tracking_errors(samples, kept, head_xy=head_xy, tool_length_m=tool)

    sent = np.asarray(samples['stamp_ns'])[np.asarray(samples['published']) == 1]
    holes = [(a, b) for a, b in zip(sent[:-1], sent[1:]) if b - a > 3_000_000]
    ordered = np.sort(p_ns[(p_ns >= first) & (p_ns <= last_ns)])
    late = [(a, b) for a, b in zip(ordered[:-1], ordered[1:]) if b - a > 20_000_000]
    clean = without(stalls)
    steady = without(stalls + holes + late)
    mech = mechanism_from_params(params)
    if head_xy:
        machine = machine_from_params(params, mech)
        limits, _ = five_axis_limits_from_params(params)
        end = machine.inverse(
            (samples['tip_x'][-1], samples['tip_y'][-1], samples['tip_z'][-1]),
            samples['psi'][-1],
            samples['theta'][-1],
        )
        n = 5
    else:
        limits = motion_limits_from_params(params)
        end = mech.inverse(samples['psi'][-1], samples['theta'][-1], samples['z'][-1])
        n = 3
    ratios = derivative_ratios(joints, limits, n_joints=n)
    final = joints[-1]
    rest_at = None  # the first command from which the head stays at rest on the end
    for k in range(len(joints) - 1, -1, -1):
        stamp, pos, vel = joints[k]
        if max(map(abs, vel)) > 0.0 or max(abs(a - b) for a, b in zip(pos, end)) > 1e-9:
            break
        rest_at = stamp
    stamps = poses['stamp_ns']
    inside = (stamps >= samples['stamp_ns'][0]) & (stamps <= last)
    gaps = np.diff(stamps[inside]) * 1e-9
    latency = samples['latency_s']
    trace = error_trace(samples, poses, stalls)
    wall = t_cpu1 - t_cpu0 if t_cpu1 > t_cpu0 else math.nan
    return {
        'program': program.stem,
        'label': label or tracking,
        'delay_s': delay_s,
        'axes': 'head_xy' if head_xy else 'head',
        'tracking': tracking,
        'rate_hz': rate_hz,
        'summary': summary,
        'errors': errors,
        'clean': clean,
        'steady': steady,
        'stalls': len(stalls),
        'realtime': realtime,
        'ratios': ratios,
        'end_error_m': float(max(abs(a - b) for a, b in zip(final[1], end))),
        'end_at_rest': max(map(abs, final[2])) == 0.0,
        'rest_after_s': None if rest_at is None else (rest_at - last) * 1e-9,
        'pose_gaps_over_3ms': int((gaps > 3e-3).sum()),
        'pose_gap_max_ms': float(gaps.max() * 1e3) if len(gaps) else math.nan,
        'latency_ms': [float(v) for v in np.percentile(latency, [50, 99, 100]) * 1e3],
        'cpu': {k: (cpu1[k] - cpu0[k]) / wall for k in cpu0},
        'node_first_command_s': None if first_pose_at is None else first_pose_at - started,
        'plot': trace,
        'load': os.getloadavg()[0],
    }


def fmt_row(r: dict) -> str:
    e, c, s, q = r['errors'], r['clean'], r['summary'], r['ratios']
    end = f'{r["end_error_m"]:.1e} m' + (' at rest' if r['end_at_rest'] else ' MOVING')
    st = r['steady']
    share = st.get('poses_compared', 0) / max(1, e.get('poses_compared', 0))
    tilt = (
        f'{e.get("tilt_max_rad", math.nan):.1e} / {e.get("tilt_rms_rad", math.nan):.1e} | '
        f'{c.get("tilt_max_rad", math.nan):.1e} / {c.get("tilt_rms_rad", math.nan):.1e} | '
        f'{st.get("tilt_max_rad", math.nan):.1e} / {st.get("tilt_rms_rad", math.nan):.1e} '
        f'({share:.0%})'
    )
    if r['axes'] == 'head_xy' or r['label'].startswith('comp'):
        tip = (
            f'{e["tip_max_m"] * 1e3:.4f} / {e["tip_rms_m"] * 1e3:.4f} | '
            f'{st.get("tip_max_m", math.nan) * 1e3:.4f} / '
            f'{st.get("tip_rms_m", math.nan) * 1e3:.4f}'
        )
    else:
        tip = '— | —'
    return (
        f'| {r["program"]} | {r["label"]} | {r["rate_hz"]:g} | {tilt} | {tip} | '
        f'{q["v"]:.2f} / {q["a"]:.2f} / '
        f'{q["j"]:.2f} | {s["samples"]} / {s["lost"]} / {s["late_dropped"]} | {end} | '
        f'{r["pose_gaps_over_3ms"]} ({r["pose_gap_max_ms"]:.0f} ms) | '
        f'{r["cpu"]["node"]:.2f} / {r["cpu"]["bridge"]:.2f} | {r["stalls"]} | {r["load"]:.1f} |'
    )


HEADER = (
    '| program | tracking | Hz | tilt error max / rms, rad: all | without machine stalls | '
    'steady (share of poses) | tip max / rms, mm: all | steady | v / a / j of limit | '
    'samples / lost / late | stream end | pose gaps > 3 ms (max) | CPU node / bridge | '
    'machine stalls | load |\n'
    '|---|---|---|---|---|---|---|---|---|---|---|---|---|---|---|'
)


def report(results: list[dict], comp: list[dict]) -> None:
    """Print the tables the README takes (from a run, or from its ``--json``)."""
    print()
    print(HEADER)
    for r in results:
        print(fmt_row(r))
    if comp:
        print()
        print(
            '| program | X/Y | tip error max / rms, mm, 120 mm tool: all | steady | '
            'parasitic x, y left max / rms, mm: all | steady | machine stalls |'
        )
        print('|---|---|---|---|---|---|---|')
        for r in comp:
            e, st = r['errors'], r['steady']

            def left(d):
                if 'xy_residual_max_m' not in d:
                    return '— (the node drives X/Y)'
                return f'{d["xy_residual_max_m"] * 1e3:.4f} / {d["xy_residual_rms_m"] * 1e3:.4f}'

            print(
                f'| {r["program"]} | {r["label"]} | {e["tip_max_m"] * 1e3:.4f} / '
                f'{e["tip_rms_m"] * 1e3:.4f} | {st.get("tip_max_m", math.nan) * 1e3:.4f} / '
                f'{st.get("tip_rms_m", math.nan) * 1e3:.4f} | {left(e)} | {left(st)} | '
                f'{r["stalls"]} |'
            )
    starts = [r['summary'] for r in results + comp]
    print()
    print(
        '# start-up: node to its first command {:.1f}-{:.1f} s; LinuxCNC to its sampler '
        '{:.2f}-{:.2f} s, to the program start {:.2f}-{:.2f} s; reader thread {:.0f}-{:.0f} us '
        'CPU per sample; latency p50 {:.1f} ms, p99 up to {:.1f} ms, max {:.1f} ms; load up to '
        '{:.1f}'.format(
            min(r['node_first_command_s'] or math.nan for r in results + comp),
            max(r['node_first_command_s'] or math.nan for r in results + comp),
            min(s.get('sampler_up_s', math.nan) for s in starts),
            max(s.get('sampler_up_s', math.nan) for s in starts),
            min(s.get('program_start_s', math.nan) for s in starts),
            max(s.get('program_start_s', math.nan) for s in starts),
            min(s['reader_cpu_us_per_sample'] for s in starts),
            max(s['reader_cpu_us_per_sample'] for s in starts),
            float(np.median([r['latency_ms'][0] for r in results + comp])),
            max(r['latency_ms'][1] for r in results + comp),
            max(r['latency_ms'][2] for r in results + comp),
            max(r['load'] for r in results + comp),
        )
    )


def plot(results: list[dict], path: str) -> None:
    import matplotlib

    matplotlib.use('Agg')
    import matplotlib.pyplot as plt

    names = list(dict.fromkeys(r['program'] for r in results))
    fig, axes = plt.subplots(len(names), 1, figsize=(9, 2.6 * len(names)), squeeze=False)
    for ax, name in zip(axes[:, 0], names):
        shaded = False
        for r in results:
            if (
                r['program'] != name
                or r['rate_hz'] != 500.0
                or r['label'] not in ('stream', 'point')
            ):
                continue
            t, err, stalls = r['plot']
            line = ax.semilogy(t, np.maximum(err, 1e-9), lw=0.7, label=f'{r["label"]}, 500 Hz')
            for a, b in stalls:
                ax.axvspan(
                    a,
                    b + 0.3,
                    color=line[0].get_color(),
                    alpha=0.12,
                    lw=0,
                    label=None if shaded else 'machine stall + 0.3 s',
                )
                shaded = True
        axes_of = next(r['axes'] for r in results if r['program'] == name)
        ax.set_title(f'{name}.ngc ({axes_of})')
        ax.set_ylabel('tilt error [rad]')
        ax.set_ylim(1e-7, 1.0)
        ax.grid(True, which='both', alpha=0.3)
        ax.legend(loc='upper right', fontsize=8)
    axes[-1, 0].set_xlabel("time from the program's first motion [s] (LinuxCNC's sample clock)")
    fig.tight_layout()
    fig.savefig(path, dpi=120)
    print(f'plot: {path}')


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[1])
    parser.add_argument('--plot', default=None, help='draw the tilt error per program here')
    parser.add_argument('--quick', action='store_true', help='stream and point at 500 Hz only')
    parser.add_argument(
        '--programs',
        nargs='+',
        default=[n for n, _ in RUNS],
        help='programs of linuxcnc/programs by name, or any .ngc file',
    )
    parser.add_argument(
        '--config',
        type=Path,
        default=HEAD,
        help='the parameter file for programs given as files (default config/pm1.yaml)',
    )
    parser.add_argument(
        '--lead-s', type=float, default=0.006, help="the bridge's --lead-s for the way back"
    )
    parser.add_argument('--no-compensate', action='store_true', help='skip the way back')
    parser.add_argument(
        '--delay-s',
        type=float,
        default=0.02,
        help='also run stream tracking with this stream.delay_s at 500 Hz (0: not)',
    )
    parser.add_argument(
        '--reader',
        choices=('auto', 'hal', 'halsampler'),
        default='auto',
        help="the bridge's --reader of the sampler FIFO (auto: the 1 ms reader where it runs)",
    )
    parser.add_argument(
        '--compare-readers',
        action='store_true',
        help='also run stream tracking at 500 Hz with halsampler (10 ms bursts) for comparison',
    )
    parser.add_argument('--way-back-only', action='store_true', help='only the way back')
    parser.add_argument(
        '--node-param',
        action='append',
        default=[],
        metavar='NAME:=VALUE',
        help='another parameter for every node run (e.g. stream.timeout_s:=0.3)',
    )
    parser.add_argument('--json', default=None, help='write every figure here')
    parser.add_argument(
        '--report', default=None, metavar='JSON', help="print the tables of a run's --json"
    )
    parser.add_argument(
        '--realtime',
        action='store_true',
        help='node at SCHED_FIFO 80, bridge and halsampler at 85 (as a real machine would run)',
    )
    args = parser.parse_args()
    if args.report:
        runs = json.loads(Path(args.report).read_text())
        back = [r for r in runs if r.get('way_back')]
        report([r for r in runs if not r.get('way_back')], back)
        return 0
    missing = linuxcnc_missing()
    if missing is not None:
        print(f'bench/linuxcnc.py: skipped: {missing}')
        return 0
    load0 = os.getloadavg()
    print(
        f'# LinuxCNC chain over DDS: {platform.node()}, {os.cpu_count()} cores, '
        f'load {load0[0]:.1f} at start, kernel {platform.release()}, '
        f'{"real-time priorities" if args.realtime else "normal scheduling"}'
        + (f', node parameters {" ".join(args.node_param)}' if args.node_param else '')
    )
    rates = (500.0,) if args.quick else (500.0, 1000.0)
    results = []
    offset = 40
    configs = dict(RUNS)
    for name in args.programs:
        if name not in configs:
            if not Path(name).is_file():
                parser.error(f'{name}: neither a program of {PROGRAMS} nor a file')
            configs[name] = args.config.resolve()
    for name in [] if args.way_back_only else args.programs:
        for rate in rates:
            variants = [('stream', 0.0, 'stream', ()), ('point', 0.0, 'point', ())]
            if args.delay_s > 0.0 and rate == 500.0:
                variants.append(('stream', args.delay_s, f'stream, delay {args.delay_s:g} s', ()))
            if args.compare_readers and rate == 500.0:
                variants.append(('stream', 0.0, 'stream, halsampler', ('--reader', 'halsampler')))
            for tracking, delay, label, extra in variants:
                offset += 1
                r = run_once(
                    name,
                    configs[name],
                    tracking=tracking,
                    rate_hz=rate,
                    offset=offset,
                    realtime=args.realtime,
                    delay_s=delay,
                    label=label,
                    node_params=tuple(args.node_param),
                    bridge_args=extra or ('--reader', args.reader),
                )
                results.append(r)
                print(fmt_row(r), flush=True)
    comp = []
    if not args.no_compensate:
        for name in ('cone', 'lines'):
            if name not in args.programs:
                continue
            for label, cfg, extra in (
                ('uncompensated', HEAD, ()),
                ('compensate', HEAD, ('--compensate',)),
                (
                    f'compensate, lead {args.lead_s * 1e3:g} ms',
                    HEAD,
                    ('--compensate', '--lead-s', str(args.lead_s)),
                ),
                ('head_xy', HEAD_XY, ()),
            ):
                offset += 1
                r = run_once(
                    name,
                    cfg,
                    tracking='stream',
                    rate_hz=500.0,
                    offset=offset,
                    bridge_args=extra + ('--reader', args.reader),
                    label=label,
                    realtime=args.realtime,
                    node_params=tuple(args.node_param),
                )
                r['way_back'] = True
                comp.append(r)
                print(
                    f'# way back {name}: {label}: tip error max '
                    f'{r["errors"]["tip_max_m"] * 1e3:.4f} mm rms '
                    f'{r["errors"]["tip_rms_m"] * 1e3:.4f} mm, parasitic x, y left max '
                    f'{r["errors"].get("xy_residual_max_m", math.nan) * 1e3:.4f} mm, tilt max '
                    f'{r["errors"]["tilt_max_rad"]:.1e} rad, offsets fed '
                    f'{r["summary"].get("offsets_fed", 0)}',
                    flush=True,
                )
    report(results, comp)
    if args.plot:
        plot(results, args.plot)
    if args.json:
        out = [{k: v for k, v in r.items() if k != 'plot'} for r in results + comp]
        Path(args.json).write_text(json.dumps(out, indent=1))
    return 0


if __name__ == '__main__':
    sys.exit(main())
