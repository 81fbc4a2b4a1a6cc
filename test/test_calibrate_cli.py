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
The ``prs3-calibrate`` command's options, reports and written config, as docs/calibration.md says.

The checks use the node's own kinematics (:class:`Mechanism`), not the calibration module's
solver; the defaults are the documented values, written here as numbers.
"""

import json
import math
from pathlib import Path

import numpy as np
from prs3_ros import calibrate as cli
from prs3_ros import calibration as cal
from prs3_ros.config import load_parameters, mechanism_from_params
from prs3_ros.kinematics import Leg, Mechanism, rotation
from prs3_ros.parameters import ConfigError
import pytest
import yaml

REPO = Path(__file__).resolve().parents[1]
CONFIG = str(REPO / 'config' / 'pm1.yaml')
PM1 = mechanism_from_params(load_parameters(CONFIG))
TOOL = (0.02, -0.01, -0.1)  # not the config's machine tool (0, 0, -0.12)


@pytest.fixture(scope='module')
def pose_run(tmp_path_factory):
    """Plan 40 pose measurements and simulate them on an as-built head (with 2 blunders)."""
    d = tmp_path_factory.mktemp('pose')
    poses, samples, truth = d / 'poses.csv', d / 'samples.csv', d / 'truth.yaml'
    assert cli.main(['plan', '--config', CONFIG, '--count', '40', '--candidates', '400',
                     '--out', str(poses)]) == 0  # fmt: skip
    assert cli.main(['simulate', '--config', CONFIG, '--poses', str(poses), '--out', str(samples),
                     '--truth-out', str(truth), '--outliers', '2',
                     '--seed', '5']) == 0  # fmt: skip
    return {'dir': d, 'poses': poses, 'samples': samples, 'truth': truth}


def run_json(capsys, *args):
    capsys.readouterr()
    assert cli.main([*args, '--json']) == 0
    return json.loads(capsys.readouterr().out)


def test_the_written_config_replaces_the_heads_section_only_and_keeps_the_others(tmp_path):
    """A file with a section for another node before the head's: the head's is the one changed."""
    other = {'/**/prs3_mock_cnc': {'ros__parameters': {'rate_hz': 50.0, 'name': 'x'}}}
    source = tmp_path / 'two.yaml'
    source.write_text(yaml.safe_dump(other) + Path(CONFIG).read_text())
    _, truth = cal.perturbed(PM1, np.random.default_rng(2))
    out = tmp_path / 'out.yaml'
    cli.write_config(source, out, truth, 'first line\nsecond line')
    text = out.read_text()
    assert text.startswith('# first line\n# second line\n')
    data = yaml.safe_load(text)
    assert list(data) == ['/**/prs3_mock_cnc', '/**/prs3_kinematics']
    assert data['/**/prs3_mock_cnc'] == other['/**/prs3_mock_cnc']
    head = data['/**/prs3_kinematics']['ros__parameters']['mechanism']
    assert head['preset'] == 'custom'
    got = mechanism_from_params(load_parameters(out))
    for a, b in zip(got.legs, truth.legs):
        for field in ('base', 'rail', 'normal', 'attach'):
            np.testing.assert_allclose(getattr(a, field), getattr(b, field), rtol=0, atol=1e-12)
        assert a.length == pytest.approx(b.length, abs=1e-12)


def test_a_head_the_node_would_refuse_is_an_error_not_a_written_config(tmp_path):
    """Links too short for the home pose: write_config reads its file back as the node would."""
    short = Mechanism(
        legs=tuple(
            Leg(base=g.base, rail=g.rail, normal=g.normal, attach=g.attach, length=0.01)
            for g in PM1.legs
        ),
        stroke=PM1.stroke,
        tilt_max=PM1.tilt_max,
    )
    with pytest.raises(ConfigError):
        cli.write_config(CONFIG, tmp_path / 'bad.yaml', short, 'refused')


def test_the_fit_defaults_are_the_documented_ones_and_the_report_names_its_file(
    pose_run, capsys
):
    out = pose_run['dir'] / 'calibrated.yaml'
    rep = run_json(capsys, 'fit', str(pose_run['samples']), '--config', CONFIG, '--out', str(out))
    assert rep['out'] == str(out)
    # docs/calibration.md: --threshold 3, --max-excluded-fraction 10 %, --loss cauchy,
    # --sigma-position-m 5 um, --sigma-angle-rad 20 urad, --validation-fraction 0.2
    assert rep['blunder_threshold'] == 3.0
    assert rep['max_excluded_fraction'] == 0.1
    assert rep['loss'] == 'cauchy'
    assert rep['noise'] == {'position_m': 5e-6, 'angle_rad': 2e-5}
    assert rep['validation']['samples'] == 8 and rep['train']['samples'] == 32
    # the options given reach the fit
    rep = run_json(capsys, 'fit', str(pose_run['samples']), '--config', CONFIG, '--threshold',
                   '4', '--max-excluded-fraction', '0.3', '--loss', 'huber')  # fmt: skip
    assert (rep['blunder_threshold'], rep['max_excluded_fraction'], rep['loss']) == (
        4.0, 0.3, 'huber'
    )
    assert rep['out'] is None
    # the text report ends with the file written
    assert cli.main(['fit', str(pose_run['samples']), '--config', CONFIG, '--out', str(out)]) == 0
    lines = capsys.readouterr().out.splitlines()
    assert lines[0].startswith('40 samples: 32 fitted, 8 for validation; loss cauchy;')
    assert lines[-1] == f'wrote {out}'


def test_simulate_reports_its_noise_kind_and_blunders_in_millimetres(pose_run, tmp_path, capsys):
    samples = tmp_path / 's.csv'
    args = ['simulate', '--config', CONFIG, '--poses', str(pose_run['poses']), '--out',
            str(samples), '--outliers', '3', '--seed', '8', '--sigma-position-m', '3e-6',
            '--sigma-angle-rad', '1e-5']  # fmt: skip
    rep = run_json(capsys, *args)
    assert rep['kind'] == 'pose' and rep['truth_out'] is None
    assert rep['noise'] == {'position_m': 3e-6, 'angle_rad': 1e-5}
    assert cal.read_samples(samples, PM1).is_pose.all()
    sizes = dict(zip(rep['outlier_lines'], rep['outlier_size_m']))
    assert len(sizes) == 3 and all(0.1e-3 < v < 5e-3 for v in sizes.values())  # about 1 mm
    assert cli.main(args) == 0
    out = capsys.readouterr().out
    for line, size in sizes.items():
        assert f' {line} ({size * 1e3:.2f} mm)' in out
    # more blunders asked than samples: every sample spoiled, once
    rep = run_json(capsys, *args[:-6], '--outliers', '1000')
    assert rep['outlier_lines'] == list(range(2, 42))


def test_simulate_perturbs_up_to_the_documented_half_millimetre_and_0_3_degree():
    args = cli.build_parser().parse_args(
        ['simulate', '--config', CONFIG, '--poses', 'p.csv', '--out', 's.csv']
    )
    assert args.max_error_m == 5e-4 and args.max_error_rad == pytest.approx(math.radians(0.3))


def test_tip_measurements_are_planned_simulated_and_fitted_with_the_tool_offset_given(
    tmp_path, capsys
):
    """--tool-offset, not the config's tool, in plan, simulate and fit."""
    poses, samples, truth_yaml = tmp_path / 'p.csv', tmp_path / 's.csv', tmp_path / 't.yaml'
    tool = [str(v) for v in TOOL]
    assert cli.main(['plan', '--config', CONFIG, '--count', '40', '--candidates', '300',
                     '--kind', 'tip', '--tool-offset', *tool,
                     '--out', str(poses)]) == 0  # fmt: skip
    ref = cal.plan(PM1, 40, kind='tip', tool=TOOL, candidates=300)
    np.testing.assert_allclose(cal.read_plan(poses), ref.d, rtol=0, atol=1e-12)
    rep = run_json(capsys, 'simulate', '--config', CONFIG, '--poses', str(poses), '--out',
                   str(samples), '--truth-out', str(truth_yaml), '--tip', '--tool-offset',
                   *tool, '--seed', '6')  # fmt: skip
    assert rep['kind'] == 'tip'
    got = cal.read_samples(samples, PM1)
    assert not got.is_pose.any()
    # each tip is the as-built head's platform pose (the node's solver) carrying the tool
    truth = mechanism_from_params(load_parameters(truth_yaml))
    for d, tip in zip(got.d, got.tip):
        r = truth.forward_solve(d, None)
        want = np.array([r.x, r.y, r.z]) + np.asarray(rotation(r.psi, r.theta, r.phi)) @ TOOL
        assert np.linalg.norm(tip - want) < 6 * 5e-6
    fit = run_json(capsys, 'fit', str(samples), '--config', CONFIG, '--tool-offset', *tool)
    assert fit['headline']['calibrated']['tip_rms_m'] < 20e-6


def test_compare_over_the_whole_tilt_range_has_nothing_beyond_and_says_micrometres(
    pose_run, capsys
):
    args = ['compare', CONFIG, str(pose_run['truth']), '--count', '20']
    assert list(run_json(capsys, *args)) == ['in range', 'beyond']
    rep = run_json(capsys, *args, '--tilt-fraction', '1.0')
    assert list(rep) == ['in range']
    assert cli.main([*args, '--tilt-fraction', '1.0']) == 0
    v = rep['in range']
    assert capsys.readouterr().out.splitlines() == [
        f'in range  (20 random poses): position max {v["position_max_m"] * 1e6:.2f} um, '
        f'angle max {v["angle_max_rad"] * 1e6:.2f} urad'
    ]
    assert v['position_max_m'] > 50e-6  # the nominal head against an as-built one: not zero


def test_a_bad_input_is_exit_code_2_and_one_line_on_stderr(tmp_path, capsys):
    path = tmp_path / 'bad.csv'
    path.write_text('d1,d2,d3,x\n0.15,0.15,0.15,0.0\n')
    capsys.readouterr()
    assert cli.main(['fit', str(path), '--config', CONFIG]) == 2  # the documented code
    out, err = capsys.readouterr()
    assert out == ''
    assert len(err.splitlines()) == 1 and err.startswith('prs3-calibrate: error: ')


def test_the_text_report_has_the_json_reports_figures_in_micrometres(pose_run, capsys):
    args = ['fit', str(pose_run['samples']), '--config', CONFIG]
    rep = run_json(capsys, *args)
    assert cli.main(args) == 0
    lines = capsys.readouterr().out.splitlines()
    scale = rep['residual_scale']
    assert lines[1].startswith(
        f'blunders (RMS residual beyond 3 residual scales = {3 * scale:.2f} x the stated noise)'
    )
    for p in rep['parameters']:
        assert f'  {p["name"]:18}{p["estimate"] * 1e6:+10.2f} +- {p["std"] * 1e6:7.2f}' in lines
    for held in rep['held_at_nominal']:
        assert any(f'held at nominal (std {held["std_m"] * 1e6:.0f} um)' in v for v in lines)
    assert rep['held_at_nominal']  # PM I: each link length against its slider zero offset
    assert rep['train']['excluded'] + rep['validation']['excluded'] == 2  # the 2 blunders
    for split, name in (('train', 'fit'), ('validation', 'validation')):
        block = rep[split]
        rows = [v for v in lines if v.startswith(f'  {name}, no blunders ')]
        assert len(rows) == (2 if block['excluded'] else 0), (split, block['excluded'])
        if block['excluded']:
            got = block['calibrated_inliers']['position_rms_m'] * 1e6
            assert f'{got:9.2f} /' in rows[0]
