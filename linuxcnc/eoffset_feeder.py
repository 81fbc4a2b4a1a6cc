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
Feed X/Y external offsets into a running LinuxCNC from lines on stdin (a HAL userspace component).

Each stdin line is ``<x_m> <y_m>``: the offset (metres) LinuxCNC should add to its X and Y
commands from now on (to cancel the head's parasitic motion: minus the node's
``parasitic_offset``). The component ``prs3_eoffset`` wires itself to ``axis.x.eoffset-counts``,
``axis.y.eoffset-counts`` and both ``eoffset-enable`` pins, sets ``axis.L.eoffset-scale`` so a
count is ``--count-m`` metres, and sets the counts as each line arrives; the servo thread takes
them at its next period and moves the offset within ``[AXIS_L]OFFSET_AV_RATIO`` of the axis
limits. At the end of stdin the offsets return to zero. The machine must be on and homed, and
the axes need a nonzero ``OFFSET_AV_RATIO`` (linuxcnc/prs3_head.ini has 0.5).

Runs on the system Python (LinuxCNC's ``hal`` module), as the user LinuxCNC runs as.
"""

import argparse
import sys

import hal

MM_M = 1e-3


def main(argv: list[str] | None = None) -> int:
    """Wire the component, then apply every offset line until stdin ends."""
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[1])
    parser.add_argument('--count-m', type=float, default=1e-7, help='one count, m (0.1 um)')
    parser.add_argument('--linear-unit-m', type=float, default=MM_M, help='LinuxCNC unit, m')
    args = parser.parse_args(argv)

    comp = hal.component('prs3_eoffset')
    comp.newpin('x-counts', hal.HAL_S32, hal.HAL_OUT)
    comp.newpin('y-counts', hal.HAL_S32, hal.HAL_OUT)
    comp.newpin('enable', hal.HAL_BIT, hal.HAL_OUT)
    comp.ready()
    for pin, signal, kind, readers in (
        ('x-counts', 'prs3:eoffset-x', hal.HAL_S32, ['axis.x.eoffset-counts']),
        ('y-counts', 'prs3:eoffset-y', hal.HAL_S32, ['axis.y.eoffset-counts']),
        (
            'enable',
            'prs3:eoffset-enable',
            hal.HAL_BIT,
            ['axis.x.eoffset-enable', 'axis.y.eoffset-enable'],
        ),
    ):
        hal.new_sig(signal, kind)
        hal.connect(f'prs3_eoffset.{pin}', signal)
        for reader in readers:
            hal.connect(reader, signal)
    scale = args.count_m / args.linear_unit_m
    hal.set_p('axis.x.eoffset-scale', repr(scale))
    hal.set_p('axis.y.eoffset-scale', repr(scale))
    comp['enable'] = True
    print(f'eoffset_feeder: ready, one count = {args.count_m:g} m', flush=True)
    lines = bad = 0
    try:
        for line in sys.stdin:
            try:
                x_m, y_m = (float(v) for v in line.split())
            except ValueError:
                bad += 1
                continue
            comp['x-counts'] = int(round(x_m / args.count_m))
            comp['y-counts'] = int(round(y_m / args.count_m))
            lines += 1
        comp['x-counts'] = 0
        comp['y-counts'] = 0
    except KeyboardInterrupt:  # LinuxCNC's shutdown unloads the component with a signal
        pass
    print(f'eoffset_feeder: {lines} offsets applied, {bad} bad lines', flush=True)
    return 0


if __name__ == '__main__':
    sys.exit(main())
