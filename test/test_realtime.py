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


@pytest.mark.skipif(os.geteuid() != 0, reason='SCHED_FIFO is granted here only to root')
def test_the_priority_range_ends_are_granted_and_restore_normal_undoes_it():
    assert run_probe(99)[0] == ['True', 'True', 'True', '99']
    assert run_probe(1)[0] == ['True', 'True', 'True', '1']
    code = (
        f'import os, sys; sys.path.insert(0, {str(REPO)!r}); '
        'from prs3_ros.realtime import make_realtime, restore_normal; '
        'make_realtime(50, lock_memory=False); restore_normal(); '
        'print(os.sched_getscheduler(0) == os.SCHED_OTHER, os.sched_getparam(0).sched_priority)'
    )
    out = subprocess.run([sys.executable, '-c', code], capture_output=True, text=True, timeout=60)
    assert out.stdout.split() == ['True', '0'], out.stderr


def locked_kib():
    status = Path('/proc/self/status').read_text()
    return int(next(v for v in status.splitlines() if v.startswith('VmLck:')).split()[1])


@pytest.mark.skipif(os.geteuid() != 0, reason='mlockall is granted here only to root')
def test_memory_allocated_after_the_lock_is_locked_too():
    """MCL_FUTURE: what the control loop allocates later cannot page out either."""
    code = (
        f'import sys; sys.path.insert(0, {str(REPO)!r}); '
        f'sys.path.insert(0, {str(REPO / "test")!r})'
        '; from prs3_ros.realtime import make_realtime; from test_realtime import locked_kib; '
        'r = make_realtime(10); before = locked_kib(); block = bytearray(64 << 20); '
        'print(r.memory_locked, locked_kib() - before)'
    )
    out = subprocess.run([sys.executable, '-c', code], capture_output=True, text=True, timeout=60)
    locked, grown = out.stdout.split()
    assert locked == 'True' and int(grown) >= 64 << 10, out.stderr


def test_the_summary_says_what_was_obtained_and_what_was_refused():
    from prs3_ros.realtime import RealtimeReport

    assert RealtimeReport(80, False, False, ('a', 'b')).summary == (
        'normal scheduling (refused: a; b)'
    )
    assert RealtimeReport(80, False, True, ('a',)).summary == 'memory locked (refused: a)'
    assert RealtimeReport(80, True, False, ('b',)).summary == 'SCHED_FIFO 80 (refused: b)'


def test_no_c_library_is_a_refusal_to_lock_reported(monkeypatch):
    import ctypes.util

    monkeypatch.setattr(os, 'sched_setscheduler', lambda *a: None)  # this process stays normal
    monkeypatch.setattr(os, 'sched_getscheduler', lambda pid: os.SCHED_FIFO)
    monkeypatch.setattr(ctypes.util, 'find_library', lambda name: None)
    r = make_realtime(50)
    assert r.scheduled and not r.memory_locked
    assert r.problems == ('mlockall: no C library found',)


def test_a_refused_memory_lock_is_reported(monkeypatch):
    import prs3_ros.realtime as rt

    monkeypatch.setattr(os, 'sched_setscheduler', lambda *a: None)  # this process stays normal
    monkeypatch.setattr(os, 'sched_getscheduler', lambda pid: os.SCHED_FIFO)
    monkeypatch.setattr(rt, '_mlockall', lambda: 'mlockall: refused here')
    r = make_realtime(50)
    assert not r.memory_locked and r.problems == ('mlockall: refused here',)
    assert r.summary == 'SCHED_FIFO 50 (refused: mlockall: refused here)'
