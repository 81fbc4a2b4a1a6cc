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
``prs3-analyze``: reproduce the paper's parasitic-motion tables and figures, and map the workspace.

Output compared with the paper is in its units, with the unit in the key (``x_max_mm``,
``phi_max_deg``); everything else is SI.
"""

from __future__ import annotations

import argparse
import json
import math
from pathlib import Path
import sys
from typing import Any, Sequence

import numpy as np

from .config import machine_from_params, mechanism_from_params
from .kinematics import Mechanism, pm1, pm2, Status
from .parameters import load_parameters

RANGES_DEG = (60, 45, 30, 15, 10, 5)
_KEYS = (('x_max_mm', 0, 1e3), ('y_max_mm', 1, 1e3), ('phi_max_deg', 2, 180.0 / math.pi))


def fmt(value: float, spec: str = '') -> str:
    """
    Format ``value`` with ``spec`` (as :func:`format`), never as a negative zero.

    A value that rounds to zero at the requested precision (-0.0, -1e-17, -0.0004 with ``.3f``)
    is written as ``0`` is (``0.000``), with the same width and alignment.
    """
    text = format(value, spec)
    if '-' in text:
        try:
            zero = float(text) == 0.0
        except ValueError:  # not a plain number (e.g. a '%' spec): as it is
            zero = False
        if zero:
            return format(0.0, spec)
    return text


def _pair(values: Sequence[float], spec: str, brackets: str) -> str:
    """Return two numbers as ``(a, b)`` (or with other ``brackets``), each through :func:`fmt`."""
    return f'{brackets[0]}{fmt(values[0], spec)}, {fmt(values[1], spec)}{brackets[1]}'


def paper_mechanism(kind: str, size_m: float) -> Mechanism:
    """
    Build PM I with platform circumradius ``r = size_m``, or PM II with ``e = size_m``.

    The other dimensions are those of Table 2/4.

    The paper varies r and e beyond what fits its base (r = 250 mm > R = 125 mm); the parasitic
    motion depends only on the tilt and r or e, so the tables need no reachable link.
    """
    if kind == 'pm1':
        return pm1(r=size_m)
    if kind == 'pm2':
        return pm2(e=size_m)
    raise ValueError(f'mechanism must be pm1 or pm2, got {kind!r}')


def _grid(range_deg: float, step_deg: float) -> np.ndarray:
    count = int(round(2 * range_deg / step_deg))
    if not math.isclose(count * step_deg, 2 * range_deg, rel_tol=0, abs_tol=1e-9):
        raise ValueError(
            f'step {step_deg} deg does not divide the range [-{range_deg}, {range_deg}] deg'
        )
    return np.radians(np.linspace(-range_deg, range_deg, count + 1))


def exact_maximum(
    mech: Mechanism, component: int, range_deg: float, start: Sequence[Sequence[float]]
):
    """
    Find the true maximum of ``|component|`` of the parasitic motion over a square of tilts.

    The square is ``[-range, range]^2`` (radians); bounded L-BFGS-B from each start point. Returns
    ``(value_SI, psi_rad, theta_rad)``.
    """
    from scipy.optimize import minimize

    bound = math.radians(range_deg)

    def negative(q: np.ndarray) -> float:
        return -abs(mech.parasitic(float(q[0]), float(q[1]))[component])

    best = (-math.inf, 0.0, 0.0)
    for q0 in start:
        res = minimize(
            negative,
            np.asarray(q0, float),
            method='L-BFGS-B',
            bounds=[(-bound, bound), (-bound, bound)],
            options={'ftol': 1e-15, 'gtol': 1e-12},
        )
        value = -float(res.fun)
        if value > best[0]:
            best = (value, float(res.x[0]), float(res.x[1]))
    return best


def paper_table(kind: str, size_mm: float, step_deg: float) -> dict[str, Any]:
    """
    Compute Table 3 (PM I) or Table 5 (PM II).

    Grid and true maxima of |x|, |y| (mm) and |phi| (deg) for each tilt range.

    ``size_mm`` is r (PM I) or e (PM II).
    """
    mech = paper_mechanism(kind, size_mm * 1e-3)
    rows = []
    for range_deg in RANGES_DEG:
        g = _grid(range_deg, step_deg)
        surfaces = mech.parasitic(g[:, None], g[None, :])
        grid: dict[str, float] = {}
        exact: dict[str, Any] = {}
        corners = [
            (s * math.radians(range_deg), t * math.radians(range_deg))
            for s in (-1, 1)
            for t in (-1, 1)
        ]
        for key, comp, scale in _KEYS:
            mag = np.abs(surfaces[comp])
            grid[key] = float(mag.max() * scale)
            order = np.argsort(mag, axis=None)[::-1][:4]
            starts = [(g[i // g.size], g[i % g.size]) for i in order] + corners
            value, psi, theta = exact_maximum(mech, comp, range_deg, starts)
            value = max(value, float(mag.max()))
            exact[key] = value * scale
            exact[key.replace('_max_', '_argmax_').rsplit('_', 1)[0] + '_deg'] = [
                round(math.degrees(psi), 6),
                round(math.degrees(theta), 6),
            ]
        rows.append({'range_deg': range_deg, 'grid': grid, 'exact': exact})
    return {'mechanism': kind, 'size_mm': size_mm, 'step_deg': step_deg, 'rows': rows}


def _format_table(table: dict[str, Any]) -> str:
    name = {'pm1': 'PM I (Table 3)', 'pm2': 'PM II (Table 5)'}[table['mechanism']]
    size = 'r' if table['mechanism'] == 'pm1' else 'e'
    lines = [
        f'{name}, {size} = {fmt(table["size_mm"], "g")} mm, '
        f'grid step {fmt(table["step_deg"], "g")} deg',
        f'{"range":>8} | {"x_max_mm":>10} {"y_max_mm":>10} {"phi_max_deg":>11} | exact maxima '
        '(continuous square)',
    ]
    notes = []
    for row in table['rows']:
        g, e = row['grid'], row['exact']
        lines.append(
            f'+-{row["range_deg"]:>3} deg | {fmt(g["x_max_mm"], "10.4f")} '
            f'{fmt(g["y_max_mm"], "10.4f")} {fmt(g["phi_max_deg"], "11.4f")} | '
            f'x {fmt(e["x_max_mm"], ".4f")} at {_pair(e["x_argmax_deg"], "g", "()")}, '
            f'y {fmt(e["y_max_mm"], ".4f")}, phi {fmt(e["phi_max_deg"], ".4f")}'
        )
        for key, _, _ in _KEYS:
            if round(e[key], 4) != round(g[key], 4):
                arg = e[key.replace('_max_', '_argmax_').rsplit('_', 1)[0] + '_deg']
                notes.append(
                    f'  +-{row["range_deg"]} deg: the grid maximum {key} = '
                    f'{fmt(g[key], ".4f")} misses the true maximum {fmt(e[key], ".4f")} at '
                    f'(psi, theta) = {_pair(arg, ".3f", "()")} deg, between grid points'
                )
    if notes:
        lines.append("Where the grid (and so the paper's table) is below the true maximum:")
        lines.extend(notes)
    return '\n'.join(lines)


# ---------------------------------------------------------------------- figures
def _pyplot():
    import matplotlib

    matplotlib.use('Agg')
    import matplotlib.pyplot as plt

    return plt


def _surface_panel(fig, ax, mech, comp, range_deg, title, unit_scale, unit):
    g = np.radians(np.linspace(-range_deg, range_deg, 241))
    values = mech.parasitic(g[:, None], g[None, :])[comp] * unit_scale
    deg = np.degrees(g)
    mesh = ax.pcolormesh(deg, deg, values.T, shading='auto', cmap='viridis')
    ax.contour(deg, deg, values.T, levels=9, colors='white', linewidths=0.5)
    ax.set_xlabel('psi [deg]')
    ax.set_ylabel('theta [deg]')
    ax.set_title(title)
    ax.set_aspect('equal')
    fig.colorbar(mesh, ax=ax, label=unit)


def write_figures(out_dir: str | Path) -> list[Path]:
    """Write PNG figures like the paper's Figures 5-9 and 16-17; returns the paths."""
    plt = _pyplot()
    out = Path(out_dir)
    out.mkdir(parents=True, exist_ok=True)
    paths = []
    specs = [
        ('fig05_pm1_x.png', 'pm1', 0, 'PM I parasitic x', 'x [mm]', 1e3, 'r'),
        ('fig06_pm1_y.png', 'pm1', 1, 'PM I parasitic y', 'y [mm]', 1e3, 'r'),
        ('fig16_pm2_x.png', 'pm2', 0, 'PM II parasitic x', 'x [mm]', 1e3, 'e'),
    ]
    for fname, kind, comp, title, unit, scale, sym in specs:
        fig, axes = plt.subplots(1, 3, figsize=(16, 4.8), constrained_layout=True)
        for ax, size_mm in zip(axes, (250, 175, 100)):
            _surface_panel(
                fig,
                ax,
                paper_mechanism(kind, size_mm * 1e-3),
                comp,
                60,
                f'{title}, {sym} = {size_mm} mm',
                scale,
                unit,
            )
        fig.suptitle(f'{title} over psi, theta in [-60, 60] deg')
        paths.append(out / fname)
        fig.savefig(paths[-1], dpi=110)
        plt.close(fig)
    fig, axes = plt.subplots(1, 3, figsize=(16, 4.8), constrained_layout=True)
    for ax, range_deg in zip(axes, (60, 30, 5)):
        _surface_panel(
            fig,
            ax,
            paper_mechanism('pm1', 0.25),
            2,
            range_deg,
            f'PM I phi, psi and theta in [-{range_deg}, {range_deg}] deg',
            180 / math.pi,
            'phi [deg]',
        )
    fig.suptitle('PM I parasitic rotation phi, r = 250 mm')
    paths.append(out / 'fig07_pm1_phi.png')
    fig.savefig(paths[-1], dpi=110)
    plt.close(fig)
    sizes_mm = np.linspace(35, 350, 64)
    for fname, kind, comp, label, sym in (
        ('fig08_pm1_x_vs_r.png', 'pm1', 0, 'x', 'r'),
        ('fig09_pm1_y_vs_r.png', 'pm1', 1, 'y', 'r'),
        ('fig17_pm2_x_vs_e.png', 'pm2', 0, 'x', 'e'),
    ):
        fig, ax = plt.subplots(figsize=(7.5, 5), constrained_layout=True)
        for range_deg in RANGES_DEG:
            g = np.radians(np.linspace(-range_deg, range_deg, 121))
            # The maxima scale linearly with the size: compute the unit-size maximum once.
            unit = float(
                np.abs(paper_mechanism(kind, 1.0).parasitic(g[:, None], g[None, :])[comp]).max()
            )
            ax.plot(sizes_mm, unit * sizes_mm, label=f'+-{range_deg} deg')
        ax.set_xlabel(f'{sym} [mm]')
        ax.set_ylabel(f'max |{label}| [mm]')
        ax.set_title(
            f'{"PM I" if kind == "pm1" else "PM II"}: maximum parasitic {label} versus {sym}'
        )
        ax.grid(True, alpha=0.3)
        ax.legend(title='psi, theta range')
        paths.append(out / fname)
        fig.savefig(paths[-1], dpi=110)
        plt.close(fig)
    return paths


# ---------------------------------------------------------------------- workspace
def _tilt_grid(limit_rad: float, step_deg: float) -> np.ndarray:
    """
    Return 0, every ``step_deg`` either side of it, and the limit itself (radians).

    Zero is the middle point and the limits are the ends, so the edge poses are tested, not
    rounded away, whatever the limit (a grid spread evenly from limit to limit had an even
    count for some limits: no zero tilt, and the square's search ran off its end).
    """
    step = math.radians(step_deg)
    inner = np.arange(1, int(limit_rad / step) + 2) * step
    inner = inner[inner < limit_rad - 1e-12]
    side = np.append(inner, limit_rad)
    return np.concatenate([-side[::-1], [0.0], side])


def workspace_report(mech: Mechanism, z: float, step_deg: float = 0.5) -> dict[str, Any]:
    """Reachable tilt region at height ``z`` (metres) on a (psi, theta) grid with ``step_deg``."""
    g_psi = _tilt_grid(mech.tilt_max[0], step_deg)
    g_theta = _tilt_grid(mech.tilt_max[1], step_deg)
    batch = mech.inverse_batch(g_psi[:, None], g_theta[None, :], z)
    ok = batch.status == Status.OK
    deg_psi, deg_theta = np.degrees(g_psi), np.degrees(g_theta)
    cp, ct = g_psi.size // 2, g_theta.size // 2  # zero tilt
    square = 0.0
    for k in range(0, min(cp, ct) + 1):
        lo_p, hi_p, lo_t, hi_t = cp - k, cp + k + 1, ct - k, ct + k + 1
        if ok[lo_p:hi_p, lo_t:hi_t].all():
            square = float(min(deg_psi[cp + k], deg_theta[ct + k]))
        else:
            break

    def axis_extent(line: np.ndarray, deg: np.ndarray) -> list[float]:
        centre = line.size // 2
        if not line[centre]:
            return [0.0, 0.0]
        lo = hi = centre
        while lo > 0 and line[lo - 1]:
            lo -= 1
        while hi < line.size - 1 and line[hi + 1]:
            hi += 1
        return [round(float(deg[lo]), 9), round(float(deg[hi]), 9)]

    counts = {s.name.lower(): int(np.count_nonzero(batch.status == s)) for s in Status}
    return {
        'mechanism': mech.name,
        'z_m': z,
        'step_deg': step_deg,
        'reachable_fraction': float(ok.mean()),
        'square_tilt_deg': round(square, 9),
        'psi_extent_deg_at_theta0': axis_extent(ok[:, ct], deg_psi),
        'theta_extent_deg_at_psi0': axis_extent(ok[cp, :], deg_theta),
        'status_counts': counts,
        '_psi_deg': deg_psi,
        '_theta_deg': deg_theta,
        '_status': batch.status,
    }


def write_workspace_png(report: dict[str, Any], path: str | Path) -> Path:
    plt = _pyplot()
    from matplotlib.colors import ListedColormap

    fig, ax = plt.subplots(figsize=(7, 6), constrained_layout=True)
    colours = ['#2e8b57', '#000000', '#bbbbbb', '#d62728', '#ff7f0e', '#9467bd']
    mesh = ax.pcolormesh(
        report['_psi_deg'],
        report['_theta_deg'],
        report['_status'].T,
        cmap=ListedColormap(colours),
        vmin=-0.5,
        vmax=len(colours) - 0.5,
        shading='auto',
    )
    bar = fig.colorbar(mesh, ax=ax, ticks=range(len(colours)))
    bar.ax.set_yticklabels([s.name.lower() for s in Status])
    sq = report['square_tilt_deg']
    ax.plot(
        [-sq, sq, sq, -sq, -sq],
        [-sq, -sq, sq, sq, -sq],
        'w--',
        lw=1.2,
        label=f'square +-{fmt(sq, "g")} deg',
    )
    ax.legend(loc='upper right')
    ax.set_xlabel('psi [deg]')
    ax.set_ylabel('theta [deg]')
    ax.set_title(
        f'{report["mechanism"]} workspace at z = {fmt(report["z_m"] * 1e3, ".2f")} mm '
        f'({fmt(report["reachable_fraction"] * 100, ".1f")} % reachable)'
    )
    ax.set_aspect('equal')
    fig.savefig(path, dpi=110)
    plt.close(fig)
    return Path(path)


# ---------------------------------------------------------------------- the head, drawn
#: Poses ``(psi_deg, theta_deg)`` of ``prs3-analyze head`` by default.
HEAD_POSES_DEG = ((0.0, 0.0), (20.0, 0.0), (0.0, -20.0), (15.0, 15.0))


def write_head_png(mech: Mechanism, poses_deg, path: str | Path, tool=(0.0, 0.0, -0.12)) -> Path:
    """
    Draw the head in each pose (3-D, one panel each) from the marker geometry; return the path.

    Each pose is solved as the node does it (inverse, then forward kinematics of those sliders),
    and drawn with :func:`prs3_ros.markers.head_geometry`, as the RViz markers are. One legend
    names the parts for every panel.
    """
    from matplotlib.ticker import MultipleLocator

    from .markers import head_geometry

    mm = 1e3
    drawn = []
    for psi_deg, theta_deg in poses_deg:  # solve every pose before drawing any
        psi, theta, z = math.radians(psi_deg), math.radians(theta_deg), mech.home_z
        d = mech.inverse(psi, theta, z)
        res = mech.forward_solve(d, (psi, theta, z))
        pose = (res.psi, res.theta, res.z, res.x, res.y, res.phi)
        drawn.append((psi_deg, theta_deg, res, head_geometry(mech, d, pose, tool)))
    plt = _pyplot()
    count = len(drawn)
    fig = plt.figure(figsize=(4.4 * count, 5.6))
    for k, (psi_deg, theta_deg, res, g) in enumerate(drawn):
        ax = fig.add_subplot(1, count, k + 1, projection='3d')
        for j, seg in enumerate(g.rails):
            ax.plot(*(seg.T * mm), color='0.6', lw=2, label='rails' if j == 0 else None)
        for j, seg in enumerate(g.links):
            ax.plot(*(seg.T * mm), color='tab:orange', lw=2.5, label='links' if j == 0 else None)
        ax.scatter(*(g.sliders.T * mm), color='tab:blue', s=40, marker='s', label='sliders')
        ax.scatter(*(g.joints.T * mm), color='tab:red', s=30, label='spherical joints')
        tri = np.vstack([g.joints, g.joints[:1]]) * mm
        ax.plot(*tri.T, color='tab:green', lw=2, label='platform')
        ax.plot_trisurf(*(g.joints.T * mm), color='tab:green', alpha=0.35)
        base = np.vstack([g.rail_origins, g.rail_origins[:1]]) * mm
        ax.plot(*base.T, color='0.4', lw=1.5, label='base (rail origins)')
        ax.plot(*(np.vstack([g.centre, g.tool_tip]).T * mm), color='k', lw=3, label='tool')
        arrow = g.offset[0] + 10.0 * (g.offset[1] - g.offset[0])
        ax.plot(
            *(np.vstack([g.offset[0], arrow]).T * mm),
            color='m',
            lw=2,
            label='parasitic offset (x10)',
        )
        ax.set_title(
            f'{mech.name}: psi {fmt(psi_deg, "g")}, theta {fmt(theta_deg, "g")} deg\n'
            f'x {fmt(res.x * mm, ".2f")} mm, y {fmt(res.y * mm, ".2f")} mm, '
            f'phi {fmt(math.degrees(res.phi), ".3f")} deg',
            fontsize=9,
        )
        for axis in (ax.xaxis, ax.yaxis, ax.zaxis):
            axis.set_major_locator(MultipleLocator(100.0))
        ax.set_xlabel('x [mm]', labelpad=8)
        ax.set_ylabel('y [mm]', labelpad=8)
        ax.set_zlabel('z [mm]', labelpad=12)
        ax.tick_params(axis='z', pad=6)
        # true proportions (the box follows the parts' extent), zoomed out so that the tick
        # labels and the z label stay inside the panel
        points = (
            np.vstack([g.rails.reshape(-1, 3), g.rail_origins, g.joints, g.tool_tip, arrow]) * mm
        )
        lo, hi = points.min(axis=0) - 15.0, points.max(axis=0) + 15.0
        ax.set_xlim(lo[0], hi[0])
        ax.set_ylim(lo[1], hi[1])
        ax.set_zlim(lo[2], hi[2])
        ax.set_box_aspect(tuple(hi - lo), zoom=0.85)
        ax.view_init(elev=18, azim=-60)
        if k == 0:
            handles, labels = ax.get_legend_handles_labels()
    # one row of eight under three panels or more, two rows of four under fewer
    columns = len(labels) if count >= 3 else (len(labels) + 1) // 2
    rows = -(-len(labels) // columns)
    fig.legend(handles, labels, loc='lower center', ncol=columns, frameon=False, fontsize=9)
    fig.subplots_adjust(left=0.0, right=1.0, bottom=0.06 + 0.04 * rows, top=0.9, wspace=0.0)
    fig.savefig(path, dpi=100)
    plt.close(fig)
    return Path(path)


# ---------------------------------------------------------------------- five-axis tip error
TCP_TILTS_DEG = ((5.0, 0.0), (0.0, 10.0), (10.0, 10.0), (15.0, -10.0), (20.0, 20.0), (-20.0, 15.0))


def tcp_error_table(machine, tilts_deg=TCP_TILTS_DEG) -> list[dict[str, float]]:
    """
    Tabulate the tool-tip error (mm) at a programmed tip for a few tilts.

    The tip is under the head, 10 mm above its home height, so that the head can drop as the tilt
    lifts the tool. Three errors: without any compensation (parasitic x, y plus the tool lever),
    compensating only the tool lever (what a TCP that ignores parasitic motion gets: the parasitic
    x, y), and with this package's compensation.
    """
    head = machine.head
    tip = machine.tip_of(0.0, 0.0, 0.0, 0.0, head.home_z + 0.01, 0.0, 0.0, 0.0)
    rows = []
    for psi_deg, theta_deg in tilts_deg:
        psi, theta = math.radians(psi_deg), math.radians(theta_deg)
        X, Y, z, x, y, phi = machine.head_pose_for_tip(tip, psi, theta)
        lever = np.subtract(
            machine.tip_of(0.0, 0.0, psi, theta, z, 0.0, 0.0, phi),
            machine.tip_of(0.0, 0.0, 0.0, 0.0, z, 0.0, 0.0, 0.0),
        )

        def miss(joints) -> float:
            got = machine.forward(joints).tip
            return float(np.linalg.norm(np.subtract(got, tip))) * 1e3

        naive = machine.uncompensated(tip, psi, theta)
        lever_only = (X + x, Y + y) + tuple(machine.head.inverse_tuple(psi, theta, z))
        rows.append(
            {
                'psi_deg': psi_deg,
                'theta_deg': theta_deg,
                'parasitic_x_mm': x * 1e3,
                'parasitic_y_mm': y * 1e3,
                'lever_mm': float(np.linalg.norm(lever)) * 1e3,
                'error_uncompensated_mm': miss(naive),
                'error_lever_only_mm': miss(lever_only),
                'error_compensated_mm': miss(machine.inverse(tip, psi, theta)),
            }
        )
    return rows


def format_tcp_table(machine, rows: Sequence[dict[str, float]]) -> str:
    """Return the text table of :func:`tcp_error_table` rows (mm; no negative zeros)."""
    t = machine.tool_offset
    lines = [
        f'{machine.head.name}, tool tip at '
        f'({fmt(t[0] * 1e3, "g")}, {fmt(t[1] * 1e3, "g")}, {fmt(t[2] * 1e3, "g")}) mm '
        'in the platform frame; tip errors in mm',
        f'{"psi":>6} {"theta":>6} | {"par. x":>8} {"par. y":>8} {"lever":>8} | '
        f'{"no comp.":>9} {"lever only":>10} {"prs3_ros":>9}',
    ]
    for r in rows:
        lines.append(
            f'{fmt(r["psi_deg"], "6g")} {fmt(r["theta_deg"], "6g")} | '
            f'{fmt(r["parasitic_x_mm"], "8.3f")} {fmt(r["parasitic_y_mm"], "8.3f")} '
            f'{fmt(r["lever_mm"], "8.3f")} | {fmt(r["error_uncompensated_mm"], "9.3f")} '
            f'{fmt(r["error_lever_only_mm"], "10.3f")} {fmt(r["error_compensated_mm"], "9.1e")}'
        )
    return '\n'.join(lines)


# ---------------------------------------------------------------------- CLI
#: What ``prs3-analyze --help`` says before the commands (plain text: argparse prints it as is).
DESCRIPTION = (
    "Reproduce the paper's parasitic-motion tables and figures, map the workspace, draw the "
    'head and tabulate the five-axis tip error. Output compared with the paper is in its units, '
    'with the unit in the key (x_max_mm, phi_max_deg); everything else is SI.'
)


def build_parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(prog='prs3-analyze', description=DESCRIPTION)
    sub = parser.add_subparsers(dest='command', required=True)
    t = sub.add_parser('table', help='reproduce Table 3 (pm1) or Table 5 (pm2)')
    t.add_argument('--mechanism', choices=('pm1', 'pm2'), required=True)
    t.add_argument('--size-mm', type=float, required=True, help='r for PM I, e for PM II [mm]')
    t.add_argument(
        '--step-deg', type=float, default=5.0, help="grid step [deg] (the paper's is 5)"
    )
    t.add_argument('--json', action='store_true', help='print JSON instead of text')
    p = sub.add_parser('plot', help="write PNG figures like the paper's Figures 5-9, 16-17")
    p.add_argument(
        '--out-dir',
        default='figures',
        help='folder for the PNG files, made if missing (default: %(default)s)',
    )
    w = sub.add_parser('workspace', help='reachable tilt region of a configured mechanism')
    w.add_argument('--config', required=True, help='parameter YAML, e.g. config/pm1.yaml')
    w.add_argument('--z-m', type=float, default=None, help='platform height [m] (default: home)')
    w.add_argument(
        '--step-deg', type=float, default=0.5, help='tilt grid step [deg] (default: %(default)s)'
    )
    w.add_argument(
        '--range-deg',
        type=float,
        default=None,
        help='scan +-RANGE in both tilts instead of the configured tilt limits (shows what the '
        'stroke and link length alone allow)',
    )
    w.add_argument('--png', default=None, help='output PNG (default: workspace_<mechanism>.png)')
    w.add_argument('--json', action='store_true')
    h = sub.add_parser('head', help='draw the head in a few poses (the RViz markers geometry)')
    h.add_argument('--config', default=None, help='parameter YAML (default: PM I defaults)')
    h.add_argument(
        '--pose',
        nargs=2,
        type=float,
        action='append',
        metavar=('PSI_DEG', 'THETA_DEG'),
        help='a pose to draw (repeat; default: four poses)',
    )
    h.add_argument('--png', default='head_poses.png', help='output PNG (default: %(default)s)')
    c = sub.add_parser('tcp', help='tool-tip error with and without five-axis compensation')
    c.add_argument(
        '--config', default=None, help='parameter YAML (default: config/pm1_xy.yaml values)'
    )
    c.add_argument('--json', action='store_true')
    return parser


def main(argv: Sequence[str] | None = None) -> int:
    args = build_parser().parse_args(argv)
    try:
        if args.command == 'table':
            if not (args.size_mm > 0 and args.step_deg > 0):
                raise ValueError('--size-mm and --step-deg must be positive')
            table = paper_table(args.mechanism, args.size_mm, args.step_deg)
            print(json.dumps(table, indent=2) if args.json else _format_table(table))
        elif args.command == 'plot':
            for path in write_figures(args.out_dir):
                print(path)
        elif args.command == 'head':
            from .config import build_settings

            params = load_parameters(args.config) if args.config else {}
            settings = build_settings(params)
            poses = [tuple(p) for p in args.pose] if args.pose else HEAD_POSES_DEG
            print(write_head_png(settings.mechanism, poses, args.png, settings.tool_offset))
        elif args.command == 'tcp':
            machine = machine_from_params(
                load_parameters(args.config) if args.config else {'machine.tool_length_m': 0.12}
            )
            rows = tcp_error_table(machine)
            if args.json:
                print(json.dumps(rows, indent=2))
            else:
                print(format_tcp_table(machine, rows))
        else:
            mech = mechanism_from_params(load_parameters(args.config))
            if args.range_deg is not None:
                import dataclasses

                if not 0 < args.range_deg < 90:
                    raise ValueError('--range-deg must lie in (0, 90)')
                limit = math.radians(args.range_deg)
                mech = dataclasses.replace(mech, tilt_max=(limit, limit))
            z = mech.home_z if args.z_m is None else args.z_m
            report = workspace_report(mech, z, args.step_deg)
            png = write_workspace_png(report, args.png or f'workspace_{mech.name}.png')
            public = {k: v for k, v in report.items() if not k.startswith('_')}
            public['png'] = str(png)
            if args.json:
                print(json.dumps(public, indent=2))
            else:
                print(
                    f'{mech.name} at z = {fmt(z, ".6f")} m (home {fmt(mech.home_z, ".6f")} m), '
                    f'step {fmt(args.step_deg, "g")} deg'
                )
                print(
                    f'  reachable: {fmt(public["reachable_fraction"] * 100, ".1f")} % '
                    'of the tilt-limit square'
                )
                print(
                    '  largest square of tilts reachable: '
                    f'+-{fmt(public["square_tilt_deg"], "g")} deg'
                )
                psi_extent = _pair(public['psi_extent_deg_at_theta0'], 'g', '[]')
                theta_extent = _pair(public['theta_extent_deg_at_psi0'], 'g', '[]')
                print(f'  psi extent at theta = 0: {psi_extent} deg')
                print(f'  theta extent at psi = 0: {theta_extent} deg')
                print(f'  status counts: {public["status_counts"]}')
                print(f'  map: {png}')
    except (ValueError, OSError) as exc:
        print(f'prs3-analyze: error: {exc}', file=sys.stderr)
        return 2
    return 0


if __name__ == '__main__':
    sys.exit(main())
