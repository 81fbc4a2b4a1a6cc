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

"""Real-time scheduling and the timing ring buffer: what is obtained, what is refused, and why."""

import os
from pathlib import Path
import shutil
import subprocess
import sys

import numpy as np
from prs3_ros.realtime import make_realtime
from prs3_ros.timing import RingStats
import pytest

REPO = Path(__file__).resolve().parents[1]
PROBE = (
    'import os, sys; sys.path.insert(0, {repo!r}); from prs3_ros.realtime import make_realtime; '
    'r = make_realtime({prio}); '
    'print(r.scheduled, r.memory_locked, os.sched_getscheduler(0) == os.SCHED_FIFO, '
    'os.sched_getparam(0).sched_priority, "|", r.summary)'
)


def run_probe(prio, prefix=()):
    code = PROBE.format(repo=str(REPO), prio=prio)
    out = subprocess.run(
        [*prefix, sys.executable, '-c', code], capture_output=True, text=True, timeout=60
    )
    assert out.returncode == 0, out.stderr
    flags, summary = out.stdout.split('|')
    return flags.split(), summary.strip()


def test_zero_asks_nothing_and_bad_priorities_are_refused():
    r = make_realtime(0)
    assert not r.scheduled and not r.memory_locked and r.summary.startswith('off')
    for bad in (-1, 100):
        with pytest.raises(ValueError):
            make_realtime(bad)


@pytest.mark.skipif(os.geteuid() != 0, reason='SCHED_FIFO is granted here only to root')
def test_root_gets_fifo_and_locked_memory_in_its_own_process():
    flags, summary = run_probe(80)
    assert flags == ['True', 'True', 'True', '80'], (flags, summary)
    assert summary == 'SCHED_FIFO 80, memory locked'


@pytest.mark.skipif(
    os.geteuid() != 0 or shutil.which('setpriv') is None,
    reason='needs root to become an unprivileged user (setpriv)',
)
def test_an_unprivileged_user_is_refused_cleanly_and_keeps_normal_scheduling():
    prefix = ['setpriv', '--reuid=65534', '--regid=65534', '--clear-groups', '--inh-caps=-all']
    flags, summary = run_probe(80, prefix)
    assert flags == ['False', 'False', 'False', '0'], (flags, summary)
    assert 'refused' in summary and 'SCHED_FIFO 80' in summary and 'mlockall' in summary


def test_a_refusal_is_reported_not_raised(monkeypatch):
    def refuse(*args):
        raise PermissionError(1, 'Operation not permitted')

    monkeypatch.setattr(os, 'sched_setscheduler', refuse)
    r = make_realtime(50, lock_memory=False)
    assert not r.scheduled and not r.memory_locked
    assert r.problems and 'needs root or an rtprio limit' in r.problems[0]


def test_ring_stats_percentiles_match_numpy_and_forget_the_oldest():
    rng = np.random.default_rng(3)
    stats = RingStats(500)
    assert stats.summary() == {}
    samples = rng.exponential(size=1234)
    for x in samples:
        stats.add(float(x))
    kept = samples[-500:]
    assert len(stats) == 500 and np.array_equal(stats.values(), kept)
    s = stats.summary()
    ordered = np.sort(kept)
    assert s['p50'] == ordered[(500 - 1) // 2] and s['p99'] == ordered[(99 * 499) // 100]
    assert s['max'] == kept.max()
    assert stats.count_above(ordered[-10]) == 9
    stats.clear()
    assert len(stats) == 0 and stats.summary() == {}
