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
How the executables spin (``runtime.spin_until``): in slices, not one callback per call.

On the executor the package uses (rclpy's EventsExecutor), with real timers: the loop ends on
its stop flag set from another thread, on ``until``, and runs many callbacks between two looks
at its flags (``spin_once`` returned to Python after every goal of a stream).
"""

import threading
import time

from prs3_ros.runtime import make_executor, SPIN_SLICE_S, spin_until
import pytest
import rclpy
from rclpy.context import Context
from ros_probe import domain_id


@pytest.fixture
def node_and_executor():
    ctx = Context()
    rclpy.init(context=ctx, domain_id=domain_id(63))
    node = rclpy.create_node('prs3_test_spin', context=ctx)
    executor = make_executor(ctx)
    executor.add_node(node)
    yield node, executor, ctx
    executor.remove_node(node)
    executor.shutdown()
    del executor
    node.destroy_node()
    rclpy.try_shutdown(context=ctx)


def test_many_callbacks_run_between_two_looks_at_the_flags(node_and_executor):
    node, executor, ctx = node_and_executor
    fired = [0]
    polls = [0]
    node.create_timer(0.001, lambda: fired.__setitem__(0, fired[0] + 1))

    def until() -> bool:
        polls[0] += 1
        return fired[0] >= 200

    spin_until(executor, threading.Event(), until, context=ctx)
    assert fired[0] >= 200
    # one callback per call (spin_once's loop) would poll about once per callback; a slice of
    # 50 ms holds some fifty of a 1 kHz timer's (a loaded machine: fewer, never one)
    assert polls[0] * 4 < fired[0], (polls[0], fired[0])


def test_the_stop_flag_set_from_another_thread_ends_the_loop(node_and_executor):
    node, executor, ctx = node_and_executor
    fired = [0]
    node.create_timer(0.001, lambda: fired.__setitem__(0, fired[0] + 1))
    stop = threading.Event()
    done = threading.Event()

    def spin():
        spin_until(executor, stop, context=ctx)
        done.set()

    thread = threading.Thread(target=spin, daemon=True)
    thread.start()
    end = time.monotonic() + 30.0
    while fired[0] < 20:
        assert time.monotonic() < end, 'the timer never ran'
        time.sleep(0.005)
    assert not done.is_set()
    stop.set()
    # within a slice (and whatever a loaded machine adds): a generous bound, no stall
    assert done.wait(30.0), 'the loop did not end on its stop flag'
    count = fired[0]
    time.sleep(3 * SPIN_SLICE_S)
    assert fired[0] == count, 'callbacks ran after the loop ended'


def test_a_shut_down_context_ends_the_loop(node_and_executor):
    node, executor, ctx = node_and_executor
    polls = [0]

    def until() -> bool:
        polls[0] += 1
        if polls[0] == 3:
            rclpy.try_shutdown(context=ctx)
        return polls[0] > 100  # not reached: the context ends it

    spin_until(executor, threading.Event(), until, context=ctx)
    assert polls[0] == 3


def test_a_set_stop_flag_runs_no_callback(node_and_executor):
    node, executor, ctx = node_and_executor
    fired = [0]
    node.create_timer(0.0, lambda: fired.__setitem__(0, fired[0] + 1))
    stop = threading.Event()
    stop.set()
    spin_until(executor, stop, context=ctx)
    assert fired[0] == 0


@pytest.mark.parametrize('by', ['until', 'stop'])
def test_the_loop_ends_while_a_timers_callbacks_overrun_its_period(node_and_executor, by):
    """
    A 1 ms timer whose callback takes 1.5 ms: the end is seen within a slice all the same.

    The EventsExecutor's own timeout is not reached while such a timer is always due (a slice
    lasted a minute, SIGTERM unseen). The callback overruns for its first 3000 calls only, so
    that a loop blind to its end still returns, late: the count of calls tells which it was.
    """
    node, executor, ctx = node_and_executor
    fired = [0]
    stop = threading.Event()

    def overrun():
        fired[0] += 1
        if fired[0] == 5:
            stop.set()
        if fired[0] <= 3000:
            t = time.perf_counter()
            while time.perf_counter() - t < 0.0015:
                pass

    node.create_timer(0.001, overrun)
    if by == 'until':
        spin_until(executor, threading.Event(), lambda: fired[0] >= 5, context=ctx)
    else:
        spin_until(executor, stop, context=ctx)
    # within a slice of the end: some thirty calls of 1.5 ms (a loaded machine: fewer)
    assert 5 <= fired[0] < 1000, fired[0]
