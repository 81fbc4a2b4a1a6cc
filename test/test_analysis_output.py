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
What the analysis and calibration commands show a reader: numbers, help texts, the head figure.

Each check reads the real output (printed text, argparse's help, the drawn matplotlib figure).
"""

import itertools
from pathlib import Path
import re

from analysis_support import keep_saved_figures
from prs3_ros import analysis, calibrate
from prs3_ros.config import load_parameters, machine_from_params
import pytest

REPO = Path(__file__).resolve().parents[1]


NEGATIVE_ZEROS = [
    (-0.0, '.3f', '0.000'),
    (-1e-17, '.3f', '0.000'),
    (-0.0004, '.3f', '0.000'),
    (-0.0004, '8.3f', '   0.000'),
    (-0.0004, '<8.3f', '0.000   '),
    (-0.001, '.2f', '0.00'),
    (-0.0, 'g', '0'),
    (-0.0, '6g', '     0'),
    (-0.0, '.1e', '0.0e+00'),
    (-0.0, '+.2f', '+0.00'),
]
UNCHANGED = [
    (-0.0006, '.3f', '-0.001'),
    (-1e-17, '.1e', '-1.0e-17'),
    (-2.41, '.2f', '-2.41'),
    (0.152, '8.3f', '   0.152'),
    (0.0, '.3f', '0.000'),
    (-0.25, '.0%', '-25%'),
]


@pytest.mark.parametrize('value, spec, text', NEGATIVE_ZEROS)
def test_fmt_writes_a_negative_zero_as_zero(value, spec, text):
    assert '-' in format(value, spec)  # what plain formatting prints
    assert analysis.fmt(value, spec) == text


@pytest.mark.parametrize('value, spec, text', UNCHANGED)
def test_fmt_leaves_every_other_number_as_format_does(value, spec, text):
    assert analysis.fmt(value, spec) == format(value, spec) == text


def test_the_tcp_table_prints_no_negative_zero(capsys):
    config = REPO / 'config' / 'pm1_xy.yaml'
    assert analysis.main(['tcp', '--config', str(config)]) == 0
    out = capsys.readouterr().out
    assert '-0.000' not in out and not re.search(r'-0\.0+\b', out)
    rows = analysis.tcp_error_table(machine_from_params(load_parameters(config)))
    # the (5, 0) tilt has a parasitic x of (about) zero; its cell reads 0.000 and every cell is
    # the table's value, rounded
    lines = [line for line in out.splitlines() if re.match(r'^\s+-?\d+\s+-?\d+ \|', line)]
    assert len(lines) == len(rows)
    for line, row in zip(lines, rows):
        cells = line.replace('|', ' ').split()
        assert [float(c) for c in cells[:2]] == [row['psi_deg'], row['theta_deg']]
        for cell, key in zip(
            cells[2:7],
            ('parasitic_x_mm', 'parasitic_y_mm', 'lever_mm', 'error_uncompensated_mm',
             'error_lever_only_mm'),
        ):  # fmt: skip
            assert float(cell) == pytest.approx(round(row[key], 3), abs=1e-12), (line, key)
    first = lines[0].replace('|', ' ').split()
    assert abs(rows[0]['parasitic_x_mm']) < 5e-4 and first[2] == '0.000'


def help_text(main, argv, capsys) -> str:
    with pytest.raises(SystemExit) as done:
        main(argv)
    assert done.value.code == 0
    return capsys.readouterr().out


@pytest.mark.parametrize('command', [[], ['fit'], ['plan'], ['simulate'], ['compare']])
def test_the_calibrate_help_is_plain_text(capsys, command):
    text = help_text(calibrate.main, [*command, '--help'], capsys)
    assert text.startswith('usage: prs3-calibrate')
    for markup in (':func:', ':mod:', ':class:', ':data:', '``'):
        assert markup not in text, markup
    if not command:
        assert 'prs3-calibrate fit samples.csv --config config/pm1.yaml' in text


@pytest.mark.parametrize(
    'command', [[], ['table'], ['plot'], ['workspace'], ['head'], ['tcp']]
)  # fmt: skip
def test_the_analyze_help_is_plain_text(capsys, command):
    text = help_text(analysis.main, [*command, '--help'], capsys)
    assert text.startswith('usage: prs3-analyze')
    for markup in (':func:', ':mod:', ':class:', '``'):
        assert markup not in text, markup


def test_plot_out_dir_has_a_help_and_says_its_default(capsys):
    text = help_text(analysis.main, ['plot', '--help'], capsys)
    option = text.split('options:', 1)[1].split('--out-dir OUT_DIR', 1)[1]
    assert 'folder for the PNG files' in option
    assert '(default: figures)' in ' '.join(option.split())
    assert analysis.build_parser().parse_args(['plot']).out_dir == 'figures'


@pytest.fixture
def drawn_head(tmp_path, monkeypatch):
    """Draw the README's head figure and keep the matplotlib figure it saved."""
    saved = keep_saved_figures(monkeypatch)
    png = tmp_path / 'head.png'
    argv = ['head', '--config', str(REPO / 'config' / 'pm1.yaml'), '--png', str(png)]
    assert analysis.main(argv) == 0
    assert png.stat().st_size > 10_000 and len(saved) == 1
    return saved[0]


def test_the_head_figure_has_one_legend_naming_every_part(drawn_head):
    fig = drawn_head
    assert len(fig.legends) == 1
    names = [t.get_text() for t in fig.legends[0].get_texts()]
    for part in ('rails', 'sliders', 'links', 'spherical joints', 'platform', 'tool',
                 'parasitic offset (x10)'):  # fmt: skip
        assert part in names, names
    assert len(names) == len(set(names))  # once, not once per panel


def test_the_head_figure_titles_have_no_negative_zero(drawn_head):
    titles = [ax.get_title() for ax in drawn_head.axes]
    assert len(titles) == len(analysis.HEAD_POSES_DEG)
    assert not any(re.search(r'-0\.0+\b', t) for t in titles), titles
    assert 'x 0.00 mm, y 0.00 mm, phi 0.000 deg' in titles[0]  # the home pose


def gap_px(a, b) -> float:
    """Return the distance between two boxes (0 when they touch or overlap), pixels."""
    dx = max(b.x0 - a.x1, a.x0 - b.x1, 0.0)
    dy = max(b.y0 - a.y1, a.y0 - b.y1, 0.0)
    return (dx * dx + dy * dy) ** 0.5


def test_the_head_figure_labels_are_inside_and_ticks_do_not_overlap(drawn_head):
    from matplotlib.backends.backend_agg import FigureCanvasAgg

    fig = drawn_head
    canvas = FigureCanvasAgg(fig)  # pyplot let go of it once saved: draw it again as saved
    canvas.draw()
    renderer = canvas.get_renderer()
    width, height = fig.bbox.width, fig.bbox.height
    for ax in fig.axes:
        for axis in (ax.xaxis, ax.yaxis, ax.zaxis):
            name = axis.label.get_text()
            box = axis.label.get_window_extent(renderer)
            assert 0 <= box.x0 and box.x1 <= width and 0 <= box.y0 and box.y1 <= height, (
                name,
                box,
            )
            # the tick labels as drawn (mplot3d places only those inside the view)
            lo, hi = sorted(axis.get_view_interval())
            ticks = [
                tick.label1.get_window_extent(renderer)
                for tick in axis.majorTicks
                if lo <= tick.get_loc() <= hi and tick.label1.get_text()
            ]
            assert len(ticks) >= 2, name
            for a, b in itertools.combinations(ticks, 2):
                assert gap_px(a, b) >= 4.0, (name, a, b)
