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
The ``prs3-calibrate`` command: identify the as-built head from measurements.

The method is :mod:`prs3_ros.calibration`'s; this module reads and writes the files and formats
the reports. ``prs3-calibrate --help`` shows :data:`DESCRIPTION`, plain text.
"""

from __future__ import annotations

import argparse
import json
import math
from pathlib import Path
import sys
from typing import Any, Mapping, Sequence

import numpy as np

from . import calibration as cal
from .config import build_settings, mechanism_from_params
from .parameters import ConfigError, flatten, load_parameters, NODE_NAME, read_parameter_file

EXIT_BAD_INPUT = 2

#: What ``prs3-calibrate --help`` says before the commands (plain text: argparse prints it as is).
DESCRIPTION = """\
Identify the as-built head from measurements and write a config the node loads unchanged.

  prs3-calibrate plan --config config/pm1.yaml --count 60 --out poses.csv
  prs3-calibrate simulate --config config/pm1.yaml --poses poses.csv --out samples.csv \\
      --truth-out as_built.yaml                  # a synthetic as-built head, to try it
  prs3-calibrate fit samples.csv --config config/pm1.yaml --out calibrated.yaml
  prs3-calibrate compare calibrated.yaml as_built.yaml   # two heads' poses, 500 random poses

The fit screens both the fit and the validation samples for blunders and reports them by line;
its headline is the validation error without them. Exit code 0, or 2 with a one-line reason for
a bad file or option.
"""


def _unflatten(flat: Mapping[str, Any]) -> dict:
    out: dict = {}
    for key, value in flat.items():
        node = out
        *parents, leaf = key.split('.')
        for p in parents:
            node = node.setdefault(p, {})
        node[leaf] = value
    return out


def custom_parameters(mechanism) -> dict[str, list[float]]:
    """Return the ``mechanism.custom.*`` parameters (and ``preset: custom``) of a mechanism."""
    legs = mechanism.legs
    return {
        'mechanism.preset': 'custom',
        'mechanism.custom.base_m': [float(v) for leg in legs for v in leg.base],
        'mechanism.custom.rail': [float(v) for leg in legs for v in leg.rail],
        'mechanism.custom.normal': [float(v) for leg in legs for v in leg.normal],
        'mechanism.custom.attach_m': [float(v) for leg in legs for v in leg.attach],
        'mechanism.custom.length_m': [float(leg.length) for leg in legs],
    }


def write_config(source: str | Path, out: str | Path, mechanism, header: str) -> None:
    """
    Write ``source`` with its mechanism replaced by ``mechanism`` (``preset: custom``).

    Every other parameter of the file is kept; the node's section keeps its key (so a
    ``/**/prs3_kinematics:`` file stays valid in any namespace). The result is read back through
    the node's own loader, so a head the node would refuse is an error here.
    """
    import yaml

    data = dict(read_parameter_file(source))
    keys = [k for k in data if isinstance(k, str) and k.rstrip('/').endswith(NODE_NAME)]
    key = keys[0] if keys else next(iter(data))
    section = dict(data[key])
    params = flatten(section.get('ros__parameters', {}))
    params.update(custom_parameters(mechanism))
    section['ros__parameters'] = _unflatten(params)
    data[key] = section
    text = ''.join(f'# {line}\n' for line in header.splitlines())
    text += yaml.safe_dump(data, sort_keys=False, default_flow_style=None, width=99)
    Path(out).write_text(text)
    mechanism_from_params(load_parameters(out))  # the node must load it as it is


def _mechanism(config: str | None):
    params = load_parameters(config) if config else {}
    settings = build_settings(params)
    return settings


def _tool(args, settings) -> tuple[float, float, float]:
    return tuple(args.tool_offset) if args.tool_offset else settings.tool_offset


def _um(v: float) -> str:
    return f'{v * 1e6:9.2f}'


_QUANTITIES = (('position', 'm', 'um'), ('angle', 'rad', 'urad'), ('tip', 'm', 'um'))


def _figures(block: Mapping[str, Any]) -> str:
    """Return 'position 8.21 / 12.42 um, angle ...' (RMS / max) of an error block."""
    return ', '.join(
        f'{what} {block[f"{what}_rms_{unit}"] * 1e6:.2f} / '
        f'{block[f"{what}_max_{unit}"] * 1e6:.2f} {shown}'
        for what, unit, shown in _QUANTITIES
        if f'{what}_rms_{unit}' in block
    )


def _lines(lines: Sequence[int]) -> str:
    return ('line ' if len(lines) == 1 else 'lines ') + ', '.join(str(v) for v in lines)


def format_headline(result: cal.Fit) -> list[str]:
    """
    Return the lines to judge a fit by: the blunders of both splits, the headline, warnings.

    The headline is the validation error without the validation blunders, the number excluded
    beside it and the figure with them after it (the fit split's, said so, without validation).
    """
    head = result.headline()
    train, val = result.train, result.validation
    limit = result.threshold * result.residual_scale
    rule = (
        f'blunders (RMS residual beyond {result.threshold:g} residual scales = '
        f'{limit:.2f} x the stated noise)'
    )
    parts = [
        f'fit {train["excluded"]} of {train["samples"]}'
        + (f' ({_lines(train["excluded_lines"])})' if train['excluded'] else '')
    ]
    if val:
        parts.append(
            f'validation {val["excluded"]} of {val["samples"]}'
            + (f' ({_lines(val["excluded_lines"])})' if val['excluded'] else '')
        )
    out = [f'{rule}: ' + ', '.join(parts)]
    name = head['split'] if head['split'] == 'validation' else 'fit (no validation split)'
    total = head['samples'] + head['excluded']
    if head['excluded'] == 0:
        counted = f'{total} samples, none excluded'
    else:
        noun = 'blunder' if head['excluded'] == 1 else 'blunders'
        counted = (
            f'{head["samples"]} of {total} samples, {head["excluded"]} {noun} excluded: '
            f'{_lines(head["excluded_lines"])}'
        )
    if head['calibrated'] is None:
        out.append(f'{name} ({counted}): no sample left to judge the fit by')
    else:
        out.append(f'{name} error ({counted}): {_figures(head["calibrated"])} (RMS / max)')
    if head['excluded']:
        with_them = 'it' if head['excluded'] == 1 else 'them'
        out.append(f'  with {with_them}: {_figures(head["calibrated_all"])}')
    out.extend(f'WARN: {w}' for w in result.warnings)
    return out


def format_fit(result: cal.Fit, samples: int) -> str:
    rep = result.report()
    lines = []
    n_val = len(result.validation_lines)
    lines.append(
        f'{samples} samples: {samples - n_val} fitted, {n_val} for validation; loss '
        f'{result.loss}; {result.iterations} iterations, {result.seconds:.2f} s'
    )
    lines.extend(format_headline(result))
    lines.append(f'{"errors (um, urad)":36}{"nominal RMS / max":>20}{"calibrated RMS / max":>24}')
    parts = [('fit', rep['train']), ('validation', rep['validation'])]
    for name, block in parts:
        if not block:
            continue
        rows = [('', 'all')]
        if block['excluded'] and block['calibrated_inliers'] is not None:
            rows.append(('_inliers', 'no blunders'))
        for suffix, which in rows:
            label = f'{name}, {which}' if len(rows) > 1 else name
            a, b = block['nominal' + suffix], block['calibrated' + suffix]
            for what, unit, _ in _QUANTITIES:
                if f'{what}_rms_{unit}' not in a:
                    continue
                lines.append(
                    f'  {label:24} {what:9}'
                    f'{_um(a[f"{what}_rms_{unit}"])} /{_um(a[f"{what}_max_{unit}"])}    '
                    f'{_um(b[f"{what}_rms_{unit}"])} /{_um(b[f"{what}_max_{unit}"])}'
                )
    lines.append(
        f'identifiable combinations: {result.identifiable} of {cal.N_PARAMS} '
        f'(angles scaled by {result.model.length_scale * 1e3:.1f} mm/rad)'
    )
    for held in result.held:
        combo = ' '.join(f'{v:+.2f} {k}' for k, v in held['combination'].items())
        lines.append(f'  held at nominal (std {held["std_m"] * 1e6:.0f} um): {combo}')
    lines.append('parameters (change from nominal +- std; um or urad):')
    for k, name in enumerate(cal.PARAM_NAMES):
        lines.append(f'  {name:18}{result.params[k] * 1e6:+10.2f} +- {result.std[k] * 1e6:7.2f}')
    return '\n'.join(lines)


def cmd_fit(args) -> int:
    settings = _mechanism(args.config)
    mech = settings.mechanism
    samples = cal.read_samples(args.samples, mech)
    tool = _tool(args, settings) if (~samples.is_pose).any() else None
    result = cal.fit(
        mech,
        samples,
        tool=tool,
        noise=cal.Noise(args.sigma_position_m, args.sigma_angle_rad),
        loss=args.loss,
        threshold=args.threshold,
        max_std_m=args.max_std_m,
        validation_fraction=args.validation_fraction,
        seed=args.seed,
        max_excluded_fraction=args.max_excluded_fraction,
    )
    if args.out:
        write_config(
            args.config,
            args.out,
            result.mechanism,
            f'calibrated by prs3-calibrate fit from {args.samples} ({len(samples)} samples)\n'
            f'on {args.config}: mechanism.preset is custom, every other parameter kept',
        )
    if args.json:
        rep = result.report()
        rep['out'] = args.out
        print(json.dumps(rep, indent=2))
    else:
        print(format_fit(result, len(samples)))
        if args.out:
            print(f'wrote {args.out}')
    return 0


def cmd_plan(args) -> int:
    settings = _mechanism(args.config)
    tool = _tool(args, settings) if args.kind == 'tip' else None
    result = cal.plan(
        settings.mechanism,
        args.count,
        kind=args.kind,
        tool=tool,
        noise=cal.Noise(args.sigma_position_m, args.sigma_angle_rad),
        candidates=args.candidates,
        tilt_fraction=args.tilt_fraction,
        max_std_m=args.max_std_m,
        seed=args.seed,
    )
    cal.write_plan(args.out, result)
    if args.json:
        print(json.dumps(result.report(), indent=2))
    else:
        print(f'{args.count} {args.kind} measurement poses, {result.seconds:.1f} s:')
        print(f'  {"":32}{"planned":>12}{"random":>12}')
        for key, value in result.planned.items():
            print(f'  {key:32}{value:12.4g}{result.random[key]:12.4g}')
        print(f'wrote {args.out}')
    return 0


def cmd_simulate(args) -> int:
    settings = _mechanism(args.config)
    mech = settings.mechanism
    rng = np.random.default_rng(args.seed)
    _, truth = cal.perturbed(mech, rng, max_m=args.max_error_m, max_rad=args.max_error_rad)
    d = cal.read_plan(args.poses)
    noise = cal.Noise(args.sigma_position_m, args.sigma_angle_rad)
    tool = _tool(args, settings) if args.tip else None
    samples = cal.measure(truth, d, rng, noise=noise, tool=tool)
    spoiled = {}
    for k in rng.choice(len(d), min(args.outliers, len(d)), replace=False):
        blunder = 1e-3 * rng.normal(size=3)
        (samples.position if samples.is_pose[k] else samples.tip)[k] += blunder
        # the line write_samples gives sample k (the header is line 1)
        spoiled[int(samples.lines[k])] = float(np.linalg.norm(blunder))
    cal.write_samples(args.out, samples)
    if args.truth_out:
        write_config(
            args.config,
            args.truth_out,
            truth,
            f'synthetic as-built head of {args.config}\n'
            f'(prs3-calibrate simulate, seed {args.seed})',
        )
    lines = sorted(spoiled)
    if args.json:
        report = {
            'out': args.out,
            'truth_out': args.truth_out,
            'samples': len(d),
            'kind': 'tip' if args.tip else 'pose',
            'seed': args.seed,
            'noise': {'position_m': noise.position_m, 'angle_rad': noise.angle_rad},
            'outlier_lines': lines,
            'outlier_size_m': [spoiled[v] for v in lines],
        }
        print(json.dumps(report, indent=2))
        return 0
    print(f'wrote {args.out}: {len(d)} samples of a synthetic as-built head')
    if lines:
        sizes = ', '.join(f'{v} ({spoiled[v] * 1e3:.2f} mm)' for v in lines)
        print(f'  blunders added on {len(lines)} line(s): {sizes}')
    if args.truth_out:
        print(f'wrote {args.truth_out}')
    return 0


def cmd_compare(args) -> int:
    a, b = (mechanism_from_params(load_parameters(p)) for p in (args.a, args.b))
    rng = np.random.default_rng(args.seed)
    out: dict[str, Any] = {}
    spans = (('in range', (0.0, args.tilt_fraction)), ('beyond', (args.tilt_fraction, 1.0)))
    for label, span in spans:
        if span[0] >= span[1]:
            continue
        poses = cal.workspace(a, args.count, rng, tilt_fraction=span)
        d = np.array([a.inverse(*p) for p in poses])
        pos, ang = cal.prediction_errors(a, b, d, guesses=poses)
        out[label] = {'position_max_m': pos, 'angle_max_rad': ang, 'poses': args.count}
    if args.json:
        print(json.dumps(out, indent=2))
    else:
        for label, v in out.items():
            print(
                f'{label:9} ({v["poses"]} random poses): position max '
                f'{v["position_max_m"] * 1e6:.2f} um, '
                f'angle max {v["angle_max_rad"] * 1e6:.2f} urad'
            )
    return 0


def build_parser() -> argparse.ArgumentParser:
    p = argparse.ArgumentParser(
        prog='prs3-calibrate',
        description=DESCRIPTION,
        formatter_class=argparse.RawDescriptionHelpFormatter,
    )
    sub = p.add_subparsers(dest='command', required=True)

    def common(s, *, config_required=True):
        s.add_argument('--config', required=config_required, help='the head: parameter YAML')
        s.add_argument('--sigma-position-m', type=float, default=5e-6, help='position noise')
        s.add_argument('--sigma-angle-rad', type=float, default=2e-5, help='angle noise')
        s.add_argument(
            '--tool-offset',
            type=float,
            nargs=3,
            metavar=('X', 'Y', 'Z'),
            help='tool tip in the platform frame [m] (default: the config machine.* tool)',
        )
        s.add_argument('--seed', type=int, default=0)
        s.add_argument('--json', action='store_true', help='the report as JSON')

    f = sub.add_parser('fit', help='identify the head from SAMPLES.csv, write a config')
    f.add_argument('samples', help='CSV: d1,d2,d3 and x,y,z,qx,qy,qz,qw and/or tip_x,tip_y,tip_z')
    common(f)
    f.add_argument('--out', help='calibrated parameter YAML to write')
    f.add_argument('--loss', choices=cal.LOSSES, default='cauchy', help='robust loss')
    f.add_argument(
        '--threshold',
        type=float,
        default=3.0,
        help='robust loss threshold, and the blunder criterion of both splits [residual scales]',
    )
    f.add_argument(
        '--max-std-m',
        type=float,
        default=1e-4,
        help='hold a combination at nominal when its std exceeds this (angles scaled) [m]',
    )
    f.add_argument(
        '--validation-fraction', type=float, default=0.2, help='samples left out of the fit'
    )
    f.add_argument(
        '--max-excluded-fraction',
        type=float,
        default=0.1,
        help='warn when more than this share of the fit or the validation samples are blunders',
    )
    f.set_defaults(run=cmd_fit)

    pl = sub.add_parser('plan', help='measurement poses that condition the identification')
    common(pl)
    pl.add_argument('--count', type=int, required=True)
    pl.add_argument('--out', required=True, help='CSV: psi,theta,z,d1,d2,d3')
    pl.add_argument('--kind', choices=('pose', 'tip'), default='pose', help='what is measured')
    pl.add_argument('--candidates', type=int, default=2000)
    pl.add_argument('--tilt-fraction', type=float, default=0.9, help='share of the tilt range')
    pl.add_argument('--max-std-m', type=float, default=1e-4)
    pl.set_defaults(run=cmd_plan)

    s = sub.add_parser('simulate', help='samples of a synthetic as-built head at planned poses')
    common(s)
    s.add_argument('--poses', required=True, help='CSV with d1,d2,d3 (a plan)')
    s.add_argument('--out', required=True, help='sample CSV to write')
    s.add_argument('--truth-out', help='write the as-built head as a parameter YAML')
    s.add_argument('--tip', action='store_true', help='measure the tool tip, not the pose')
    s.add_argument('--max-error-m', type=float, default=5e-4)
    s.add_argument('--max-error-rad', type=float, default=math.radians(0.3))
    s.add_argument('--outliers', type=int, default=0, help='samples given a ~1 mm blunder')
    s.set_defaults(run=cmd_simulate)

    c = sub.add_parser('compare', help="two heads' forward kinematics on random poses")
    c.add_argument('a', help='parameter YAML (e.g. calibrated)')
    c.add_argument('b', help='parameter YAML (e.g. the as-built truth)')
    c.add_argument('--count', type=int, default=500)
    c.add_argument('--tilt-fraction', type=float, default=0.9)
    c.add_argument('--seed', type=int, default=1)
    c.add_argument('--json', action='store_true')
    c.set_defaults(run=cmd_compare)
    return p


def main(argv: Sequence[str] | None = None) -> int:
    args = build_parser().parse_args(argv)
    try:
        return args.run(args)
    except (cal.CalibrationError, ConfigError) as exc:
        print(f'prs3-calibrate: error: {exc}', file=sys.stderr)
        return EXIT_BAD_INPUT


if __name__ == '__main__':
    sys.exit(main())
