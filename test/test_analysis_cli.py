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
The analysis CLI's options, text output, exit codes and the optimizer's extremes.

References are the test's own: the package's kinematics pose by pose, PM II's closed form
x = -e sin(psi) sin(theta) and PM I's corner twist tan(phi) = sin(a)^2 / (2 cos(a)).
"""

import dataclasses
import json
import math
from pathlib import Path
import re

from analysis_support import keep_saved_figures, reachable
import numpy as np
from prs3_ros import analysis
from prs3_ros.config import load_parameters, mechanism_from_params
from prs3_ros.kinematics import pm1, pm2
import pytest

REPO = Path(__file__).resolve().parents[1]
PM1 = REPO / 'config' / 'pm1.yaml'
KEYS = (('x', 0, 1e3), ('y', 1, 1e3), ('phi', 2, 180.0 / math.pi))


def run(capsys, argv):
    """Run ``prs3-analyze argv``; return the exit code, stdout and stderr."""
    code = analysis.main(argv)
    out = capsys.readouterr()
    return code, out.out, out.err


@pytest.mark.parametrize('kind, size_mm', [('pm1', 250), ('pm2', 100)])
def test_each_exact_maximum_is_the_value_at_its_argmax_inside_the_square(kind, size_mm):
    """Every component's true maximum: attained at its argmax, in the square, above a fine grid."""
    mech = pm1(r=size_mm * 1e-3) if kind == 'pm1' else pm2(e=size_mm * 1e-3)
    for row in analysis.paper_table(kind, size_mm, 5.0)['rows']:
        a = row['range_deg']
        g = np.radians(np.linspace(-a, a, 121))
        fine = mech.parasitic(g[:, None], g[None, :])
        for name, comp, scale in KEYS:
            value = row['exact'][f'{name}_max_mm' if name != 'phi' else 'phi_max_deg']
            psi, theta = row['exact'][f'{name}_argmax_deg']
            assert abs(psi) <= a + 1e-9 and abs(theta) <= a + 1e-9, (row, name)
            at = abs(mech.parasitic_scalar(math.radians(psi), math.radians(theta))[comp]) * scale
            assert at == pytest.approx(value, abs=1e-5), (row, name)
            assert value >= np.abs(fine[comp]).max() * scale - 1e-9, (row, name)


def test_pm2_exact_x_is_the_corner_of_the_closed_form():
    """PM II: |x| = e sin|psi| sin|theta|, largest at the corners (e sin(a)^2)."""
    for row in analysis.paper_table('pm2', 60, 5.0)['rows']:
        a = math.radians(row['range_deg'])
        assert row['exact']['x_max_mm'] == pytest.approx(60 * math.sin(a) ** 2, abs=1e-9)
        psi, theta = row['exact']['x_argmax_deg']
        assert abs(psi) == pytest.approx(row['range_deg'], abs=1e-6)
        assert abs(theta) == pytest.approx(row['range_deg'], abs=1e-6)


def test_the_text_table_prints_the_json_values_under_the_right_names(capsys):
    """Title (table, r or e), each column in its place, and a note only where the grid misses."""
    for kind, size, title in (('pm1', 250, 'PM I (Table 3), r = 250 mm'),
                              ('pm2', 100, 'PM II (Table 5), e = 100 mm')):  # fmt: skip
        code, out, _ = run(capsys, ['table', '--mechanism', kind, '--size-mm', str(size)])
        assert code == 0
        assert out.startswith(title + ', grid step 5 deg\n'), out
        table = analysis.paper_table(kind, size, 5.0)
        lines = [line for line in out.splitlines() if line.startswith('+-')]
        assert len(lines) == len(table['rows'])
        for line, row in zip(lines, table['rows']):
            m = re.match(
                r'^\+-\s*(\d+) deg \|\s+(\S+)\s+(\S+)\s+(\S+) \| x (\S+) at \(.*\), y (\S+), '
                r'phi (\S+)$',
                line,
            )
            assert m, line
            g, e = row['grid'], row['exact']
            want = [row['range_deg'], g['x_max_mm'], g['y_max_mm'], g['phi_max_deg'],
                    e['x_max_mm'], e['y_max_mm'], e['phi_max_deg']]  # fmt: skip
            assert [float(v) for v in m.groups()] == pytest.approx(
                [round(v, 4) for v in want], abs=1e-12
            ), line
        notes = [line for line in out.splitlines() if 'misses the true maximum' in line]
        if kind == 'pm1':
            # x at +-60 deg: the true maximum lies 0.04 mm above the grid's (between points)
            assert any(n.startswith('  +-60 deg: the grid maximum x_max_mm') for n in notes)
        for n in notes:
            grid, true = re.search(r'= (\S+) misses the true maximum (\S+) at', n).groups()
            assert float(true) > float(grid), n
        # a note for every maximum whose printed grid and true values differ, and no other
        missed = {
            (row['range_deg'], key)
            for row in table['rows']
            for key in ('x_max_mm', 'y_max_mm', 'phi_max_deg')
            if f'{row["grid"][key]:.4f}' != f'{row["exact"][key]:.4f}'
        }
        pattern = re.compile(r'  \+-(\d+) deg: the grid maximum (\S+)')
        noted = {(int(a), k) for a, k in (pattern.match(n).groups() for n in notes)}
        assert noted == missed, out


def test_the_workspace_options_reach_the_report(capsys, tmp_path):
    """--z-m, --step-deg, --range-deg (both tilts) and --png, against the scalar inverse."""
    mech = mechanism_from_params(load_parameters(PM1))
    z = mech.home_z + 0.02
    png = tmp_path / 'ws.png'
    argv = ['workspace', '--config', str(PM1), '--z-m', str(z), '--step-deg', '2',
            '--range-deg', '40', '--png', str(png), '--json']  # fmt: skip
    code, out, _ = run(capsys, argv)
    assert code == 0
    report = json.loads(out)
    assert report['z_m'] == z and report['step_deg'] == 2.0
    assert report['png'] == str(png) and png.stat().st_size > 1000
    deg = np.arange(-40, 41, 2)  # 2 divides 40: the grid is every 2 deg of +-40
    rad = np.radians(deg)
    # the stroke and link alone: tilt limits of +-40 deg on both axes
    wide = dataclasses.replace(mech, tilt_max=(math.radians(40), math.radians(40)))
    ok = np.array([[reachable(wide, p, t, z) for t in rad] for p in rad])
    assert 0.0 < ok.mean() < 1.0
    assert report['reachable_fraction'] == pytest.approx(ok.mean(), abs=1e-12)
    assert sum(report['status_counts'].values()) == deg.size**2
    c = deg.size // 2

    def extent(line):
        lo = hi = c
        while lo > 0 and line[lo - 1]:
            lo -= 1
        while hi < line.size - 1 and line[hi + 1]:
            hi += 1
        return [float(deg[lo]), float(deg[hi])]

    assert report['psi_extent_deg_at_theta0'] == pytest.approx(extent(ok[:, c]))
    assert report['theta_extent_deg_at_psi0'] == pytest.approx(extent(ok[c, :]))


def test_the_workspace_text_is_the_json_report(capsys, tmp_path):
    """The printed fraction (in %), square and extents are the JSON report's."""
    mech = mechanism_from_params(load_parameters(PM1))
    z = mech.home_z + 0.02
    base = ['workspace', '--config', str(PM1), '--z-m', str(z), '--step-deg', '1',
            '--png', str(tmp_path / 'ws.png')]  # fmt: skip
    code, out, _ = run(capsys, base + ['--json'])
    assert code == 0
    report = json.loads(out)
    assert report['psi_extent_deg_at_theta0'] != report['theta_extent_deg_at_psi0']
    code, text, _ = run(capsys, base)
    assert code == 0
    pct = float(re.search(r'reachable: (\S+) % of the tilt-limit square', text).group(1))
    assert pct == pytest.approx(round(report['reachable_fraction'] * 100, 1), abs=1e-9)
    square = float(re.search(r'largest square of tilts reachable: \+-(\S+) deg', text).group(1))
    assert square == pytest.approx(report['square_tilt_deg'], abs=1e-6)
    for label, key in (('psi extent at theta = 0', 'psi_extent_deg_at_theta0'),
                       ('theta extent at psi = 0', 'theta_extent_deg_at_psi0')):  # fmt: skip
        lo, hi = re.search(label + r': \[(\S+), (\S+)\] deg', text).groups()
        assert [float(lo), float(hi)] == pytest.approx(report[key], abs=1e-6), label
    assert text.rstrip().endswith(f'map: {tmp_path / "ws.png"}')


@pytest.mark.parametrize(
    'argv, message',
    [
        (['table', '--mechanism', 'pm1', '--size-mm', '0'], '--size-mm'),
        (['table', '--mechanism', 'pm2', '--size-mm', '-5'], '--size-mm'),
        (['table', '--mechanism', 'pm1', '--size-mm', '250', '--step-deg', '0'], '--step-deg'),
        (['workspace', '--config', str(PM1), '--range-deg', '0'], '--range-deg'),
        (['workspace', '--config', str(PM1), '--range-deg', '90'], '--range-deg'),
        (['workspace', '--config', str(REPO / 'no_such.yaml')], 'no_such.yaml'),
    ],
)
def test_bad_input_is_exit_code_2_with_a_message(capsys, argv, message):
    code, out, err = run(capsys, argv)
    assert code == 2 and out == ''
    assert err.startswith('prs3-analyze: error: ') and message in err, err


def test_an_unwritable_output_is_exit_code_2(capsys, tmp_path):
    """An OSError (the PNG's folder missing) is a one-line error, not a traceback."""
    png = tmp_path / 'missing' / 'ws.png'
    argv = ['workspace', '--config', str(PM1), '--step-deg', '5', '--png', str(png)]
    code, _, err = run(capsys, argv)
    assert code == 2 and err.startswith('prs3-analyze: error: ')


def test_tcp_json_is_the_table_and_the_default_is_pm1_xy(capsys):
    """--json prints the rows; with no --config, the rows of config/pm1_xy.yaml, as --help says."""
    code, out, _ = run(capsys, ['tcp', '--json'])
    assert code == 0
    default = json.loads(out)
    code, out, _ = run(capsys, ['tcp', '--json', '--config', str(REPO / 'config' / 'pm1_xy.yaml')])
    assert code == 0
    assert json.loads(out) == pytest.approx(default)
    # a 120 mm tool tilted 5 deg about x: the lever is 2 * 120 sin(2.5 deg) mm
    assert default[0]['psi_deg'] == 5.0 and default[0]['theta_deg'] == 0.0
    assert default[0]['lever_mm'] == pytest.approx(240 * math.sin(math.radians(2.5)), abs=1e-6)


def test_head_draws_the_configured_mechanism(tmp_path, monkeypatch, capsys):
    """--config pm2.yaml: the panels are titled with PM II's name and its parasitic offset."""
    saved = keep_saved_figures(monkeypatch)
    png = tmp_path / 'head.png'
    argv = ['head', '--config', str(REPO / 'config' / 'pm2.yaml'), '--pose', '20', '20',
            '--png', str(png)]  # fmt: skip
    code, out, _ = run(capsys, argv)
    assert code == 0 and out.strip() == str(png)
    (title,) = [ax.get_title() for ax in saved[0].axes]
    assert title.startswith('pm2: psi 20, theta 20 deg')
    # PM II's x = -e sin(psi) sin(theta), e = 60 mm; no y, no phi
    x = -60.0 * math.sin(math.radians(20)) ** 2
    assert f'x {x:.2f} mm, y 0.00 mm, phi 0.000 deg' in title, title


def test_plot_writes_the_figures_into_out_dir_with_the_papers_values(tmp_path, monkeypatch,
                                                                     capsys):
    """Each figure in --out-dir; its panels' surfaces peak where the closed forms say."""
    from matplotlib.collections import QuadMesh
    from matplotlib.figure import Figure

    saved = {}
    original = Figure.savefig

    def keep(fig, path, *args, **kwargs):
        saved[Path(path).name] = fig
        return original(fig, path, *args, **kwargs)

    monkeypatch.setattr(Figure, 'savefig', keep)
    out_dir = tmp_path / 'figs'
    code, out, _ = run(capsys, ['plot', '--out-dir', str(out_dir)])
    assert code == 0
    printed = [Path(p) for p in out.split()]
    assert len(printed) == 7 and all(p.parent == out_dir and p.is_file() for p in printed)

    def peaks(name):
        panels = [ax for ax in saved[name].axes if ax.get_title()]  # not the colour bars
        meshes = [c for ax in panels for c in ax.collections if isinstance(c, QuadMesh)]
        return [float(np.abs(m.get_array()).max()) for m in meshes]

    # PM II: |x| = e sin(60 deg)^2 at the corners, for e = 250, 175, 100 mm
    np.testing.assert_allclose(
        peaks('fig16_pm2_x.png'), [e * 0.75 for e in (250, 175, 100)], rtol=1e-9
    )
    # PM I phi (r = 250 mm) at the corners of +-60, +-30, +-5 deg, in degrees
    corner = [
        math.degrees(math.atan(math.sin(a) ** 2 / (2 * math.cos(a))))
        for a in np.radians([60, 30, 5])
    ]
    np.testing.assert_allclose(peaks('fig07_pm1_phi.png'), corner, rtol=1e-9)
    # PM I y (r = 250, 175, 100): the paper's 62.5 mm at +-60 deg, scaled with r
    np.testing.assert_allclose(
        peaks('fig06_pm1_y.png'), [62.5 * r / 250 for r in (250, 175, 100)], rtol=1e-6
    )
