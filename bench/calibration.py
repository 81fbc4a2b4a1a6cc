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
Kinematic calibration on synthetic as-built heads: accuracy ratios and fit time, in one run.

    python bench/calibration.py [--seeds 3]

Per head (PM I, PM II from config/, and an asymmetric custom head) and seed: every geometric
parameter perturbed uniformly up to 0.5 mm and 0.3 degree (rail origins also along their rails),
measured at 60 planned poses with 5 um / 20 urad noise (or tip-only, 5 um, tool 120 mm below the
platform). Errors are the max over 500 random held-out poses inside the measured range (90 % of
the tilt range) and 200 beyond it (90-100 %), of the forward kinematics (Mechanism.forward_solve)
of the calibrated and of the nominal head against the as-built one at the same slider readings.
Time: the fit, and as a ratio to one sweep of Mechanism.forward_solve over the 60 samples.

Blunders (PM I, pose): the same set-up with a 1 mm blunder placed in one fit sample and one
validation sample (the default split, validation fraction 0.2): the lines each split flags, the
validation error without and with its blunder, and the calibrated head against the as-built one
for the Cauchy fit and for plain least squares.
"""

from __future__ import annotations

import argparse
import math
from pathlib import Path
import platform
import sys
import time

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))
sys.path.insert(0, str(Path(__file__).resolve().parents[1] / 'test'))

from prs3_ros import calibration as cal  # noqa: E402
from prs3_ros.config import load_parameters, mechanism_from_params  # noqa: E402
from test_calibration import custom_head  # noqa: E402

REPO = Path(__file__).resolve().parents[1]
TOOL = (0.0, 0.0, -0.12)


def run(name, nominal, kind, seed):
    rng = np.random.default_rng(seed)
    _, truth = cal.perturbed(nominal, rng)
    tool = TOOL if kind == 'tip' else None
    t0 = time.perf_counter()
    plan = cal.plan(nominal, 60, kind=kind, tool=tool, seed=seed)
    t_plan = time.perf_counter() - t0
    samples = cal.measure(truth, plan.d, rng, tool=tool)
    t0 = time.perf_counter()
    result = cal.fit(nominal, samples, tool=tool)
    t_fit = time.perf_counter() - t0
    t0 = time.perf_counter()
    cal.seed_poses(nominal, plan.d)
    t_sweep = time.perf_counter() - t0
    out = {'head': name, 'kind': kind, 'seed': seed, 'plan_s': t_plan, 'fit_s': t_fit,
           'fit_sweeps': t_fit / t_sweep, 'k': result.identifiable}  # fmt: skip
    for label, span, count in (('in', (0.0, 0.9), 500), ('beyond', (0.9, 1.0), 200)):
        poses = cal.workspace(nominal, count, rng, tilt_fraction=span)
        d = np.array([nominal.inverse(*p) for p in poses])
        before = cal.prediction_errors(nominal, truth, d, tool=tool, guesses=poses)
        after = cal.prediction_errors(result.mechanism, truth, d, tool=tool, guesses=poses)
        if kind == 'tip':
            before, after = (before, math.nan), (after, math.nan)
        out[label] = (before, after)
    return out


def run_blunders(nominal, seed):
    rng = np.random.default_rng(seed)
    _, truth = cal.perturbed(nominal, rng)
    plan = cal.plan(nominal, 60, seed=seed)
    samples = cal.measure(truth, plan.d, rng)
    train_i, val_i = cal.split(len(samples), 0.2, seed=0)
    placed = [int(train_i[seed % len(train_i)]), int(val_i[seed % len(val_i)])]
    for k in placed:
        direction = rng.normal(size=3)
        samples.position[k] += 1e-3 * direction / np.linalg.norm(direction)
    poses = cal.workspace(nominal, 500, rng, tilt_fraction=(0.0, 0.9))
    d = np.array([nominal.inverse(*p) for p in poses])
    out = {'placed': [int(samples.lines[k]) for k in placed]}
    for loss in ('cauchy', 'linear'):
        result = cal.fit(nominal, samples, loss=loss, validation_fraction=0.2, seed=0)
        out[loss] = cal.prediction_errors(result.mechanism, truth, d, guesses=poses)[0]
        if loss == 'cauchy':
            out['fit'] = result
    return out


def main() -> int:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[1])
    p.add_argument('--seeds', type=int, default=3)
    args = p.parse_args()
    heads = [
        ('PM I', mechanism_from_params(load_parameters(REPO / 'config' / 'pm1.yaml'))),
        ('PM II', mechanism_from_params(load_parameters(REPO / 'config' / 'pm2.yaml'))),
        ('custom', custom_head()),
    ]
    print(f'# calibration bench, {platform.processor() or platform.machine()}, '
          f'Python {platform.python_version()}, numpy {np.__version__}')  # fmt: skip
    print(
        '| head | measured | seed | identifiable | in range: calibrated um / urad '
        '| nominal um / urad | ratio pos / ang | beyond: calibrated um / urad | plan s | fit s '
        '| fit / FK sweep |'
    )
    print('|---|---|---|---|---|---|---|---|---|---|---|')
    for name, mech in heads:
        for kind in ('pose', 'tip'):
            for seed in range(1, args.seeds + 1):
                r = run(name, mech, kind, seed)
                (nb, na), (_, ba) = r['in'], r['beyond']
                ratio_a = nb[1] / na[1] if kind == 'pose' else math.nan
                print(
                    f'| {name} | {kind} | {seed} | {r["k"]} |'
                    f' {na[0] * 1e6:.2f} / {na[1] * 1e6:.1f} |'
                    f' {nb[0] * 1e6:.0f} / {nb[1] * 1e6:.0f} |'
                    f' {nb[0] / na[0]:.0f} / {ratio_a:.0f} |'
                    f' {ba[0] * 1e6:.2f} / {ba[1] * 1e6:.1f} |'
                    f' {r["plan_s"]:.1f} | {r["fit_s"]:.2f} |'
                    f' {r["fit_sweeps"]:.0f} |'
                )
    print()
    print(
        '| PM I, 1 mm blunders | placed on lines (fit, validation) | flagged: fit / validation '
        '| validation without blunders, RMS / max um | with them | calibrated vs as-built max um '
        '| plain least squares |'
    )
    print('|---|---|---|---|---|---|---|')
    for seed in range(1, args.seeds + 1):
        r = run_blunders(heads[0][1], seed)
        head = r['fit'].headline()
        clean, raw = head['calibrated'], head['calibrated_all']
        print(
            f'| seed {seed} | {r["placed"][0]}, {r["placed"][1]} |'
            f' {r["fit"].outliers} / {r["fit"].validation_outliers} |'
            f' {clean["position_rms_m"] * 1e6:.2f} / {clean["position_max_m"] * 1e6:.2f}'
            f' ({head["samples"]} of {head["samples"] + head["excluded"]}) |'
            f' {raw["position_rms_m"] * 1e6:.1f} / {raw["position_max_m"] * 1e6:.1f} |'
            f' {r["cauchy"] * 1e6:.2f} | {r["linear"] * 1e6:.1f} |'
        )
    return 0


if __name__ == '__main__':
    sys.exit(main())
