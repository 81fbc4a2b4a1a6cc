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
The floor of rclpy for bench/node.py: a node that does nothing but what every control loop must.

Each cycle it reads the clock once and publishes the three messages prs3_node publishes every
cycle (``joint_commands`` JointState, ``parasitic_offset`` and ``platform_pose`` PoseStamped),
reused and filled in place; it subscribes ``pose_goal`` (and drops the goals) and publishes a
10 Hz DiagnosticArray with its own per-cycle compute time in prs3_node's keys. No kinematics, no
planning. ``--loop`` picks how cycles are run, to evaluate the executors:

* ``events-timer`` (prs3_node's): a ROS timer on rclpy's EventsExecutor.
* ``deadline``: the EventsExecutor spun with timeouts up to monotonic deadlines, the cycle called
  at each deadline from that loop.
* ``timer``: a ROS timer on the SingleThreadedExecutor (rclpy.spin's executor).
* ``callback-groups``: the timer and the subscription in callback groups of their own on a
  two-thread ``MultiThreadedExecutor``: a goal no longer waits for a cycle, nor a cycle for a
  goal, but for the GIL.
* ``thread``: a control thread with its own wait (``time.sleep`` to each monotonic deadline) runs
  the cycles; the EventsExecutor in the main thread takes the goals. ``--switch-interval``
  sets ``sys.setswitchinterval`` (the longest a thread holds the GIL while another waits for
  it; CPython's default 5 ms is five 1 kHz periods) for both thread designs.

    python bench/floor_node.py --rate-hz 1000 [--loop events-timer] [--realtime 80]
"""

from __future__ import annotations

import argparse
import array
import gc
import math
from pathlib import Path
import sys
import threading
import time

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

from builtin_interfaces.msg import Time as TimeMsg  # noqa: E402
from diagnostic_msgs.msg import DiagnosticArray, DiagnosticStatus, KeyValue  # noqa: E402
from geometry_msgs.msg import PoseStamped  # noqa: E402
from prs3_ros.realtime import make_realtime  # noqa: E402
from prs3_ros.runtime import make_executor, spin_until  # noqa: E402
from prs3_ros.signals import catch_signals  # noqa: E402
from prs3_ros.timing import RingStats  # noqa: E402
import rclpy  # noqa: E402
from rclpy.callback_groups import MutuallyExclusiveCallbackGroup  # noqa: E402
from rclpy.executors import MultiThreadedExecutor, SingleThreadedExecutor  # noqa: E402
from rclpy.node import Node  # noqa: E402
from rclpy.qos import QoSProfile, ReliabilityPolicy  # noqa: E402
from rclpy.signals import SignalHandlerOptions  # noqa: E402
from sensor_msgs.msg import JointState  # noqa: E402


class FloorNode(Node):
    """Three reused messages per cycle, one clock read, a 10 Hz DiagnosticArray."""

    def __init__(self, rate_hz: float, *, groups: bool = False) -> None:
        super().__init__('prs3_floor')
        # with groups, the goals and the cycle (the timer) can run in two threads at once
        self.goal_group = MutuallyExclusiveCallbackGroup() if groups else None
        self.cycle_group = MutuallyExclusiveCallbackGroup() if groups else None
        qos = QoSProfile(depth=10, reliability=ReliabilityPolicy.RELIABLE)
        self.pub_joints = self.create_publisher(JointState, 'joint_commands', qos)
        self.pub_offset = self.create_publisher(PoseStamped, 'parasitic_offset', qos)
        self.pub_pose = self.create_publisher(PoseStamped, 'platform_pose', qos)
        self.pub_diag = self.create_publisher(DiagnosticArray, '/diagnostics', qos)
        self.create_subscription(
            PoseStamped, 'pose_goal', lambda msg: None, 100, callback_group=self.goal_group
        )
        self.period_ns = round(1e9 / rate_hz)
        self.stamp = TimeMsg()
        self.joints = JointState()
        self.joints.header.stamp = self.stamp
        self.joints.name = ['slider_1', 'slider_2', 'slider_3']
        self.joints.position = array.array('d', [0.0] * 3)
        self.joints.velocity = array.array('d', [0.0] * 3)
        self.offset, self.pose = PoseStamped(), PoseStamped()
        self.offset.header.stamp = self.pose.header.stamp = self.stamp
        self.compute = RingStats(2000)
        self.last_start = None
        self.missed = 0
        self.cycles = 0
        self.diag_due = 0
        self.status = DiagnosticStatus(name='prs3_floor: control loop', hardware_id='prs3_floor')
        self.diag = DiagnosticArray(status=[self.status])

    def cycle(self) -> None:
        """Publish the three messages, then /diagnostics when due."""
        started = time.perf_counter()
        if self.last_start is not None and (started - self.last_start) * 1e9 > 1.5 * (
            self.period_ns
        ):
            self.missed += 1
        self.last_start = started
        now_ns = self.get_clock().now().nanoseconds
        self.stamp.sec, self.stamp.nanosec = divmod(now_ns, 1_000_000_000)
        x = math.sin(now_ns * 1e-9)  # something that changes
        position, velocity = self.joints.position, self.joints.velocity
        for i in range(3):
            position[i] = x
            velocity[i] = x
        self.pub_joints.publish(self.joints)
        p = self.offset.pose
        p.position.x, p.position.y = x, x
        p.orientation.z, p.orientation.w = math.sin(0.5 * x), math.cos(0.5 * x)
        self.pub_offset.publish(self.offset)
        p = self.pose.pose
        p.position.x, p.position.y, p.position.z = x, x, x
        p.orientation.x, p.orientation.y = math.sin(0.5 * x), math.cos(0.5 * x)
        self.pub_pose.publish(self.pose)
        self.cycles += 1
        self.compute.add(time.perf_counter() - started)
        if now_ns >= self.diag_due:
            self.diag_due = now_ns + 100_000_000
            values = {
                f'compute_{k}_us': f'{v * 1e6:.1f}' for k, v in self.compute.summary().items()
            }
            values.update({'missed_cycles': str(self.missed), 'cycles': str(self.cycles)})
            self.status.values = [KeyValue(key=k, value=v) for k, v in values.items()]
            self.diag.header.stamp = self.stamp
            self.pub_diag.publish(self.diag)


#: The ways ``--loop`` runs the cycles (see the module docstring).
LOOPS = ('events-timer', 'deadline', 'timer', 'callback-groups', 'thread')


def run_at_deadlines(node: FloorNode, keep_going, wait) -> None:
    """Run the cycles at monotonic deadlines, ``wait(s)`` before each, while ``keep_going()``."""
    deadline = time.monotonic_ns() + node.period_ns
    while keep_going():
        left = deadline - time.monotonic_ns()
        if left > 0:
            wait(left * 1e-9)
            continue
        node.cycle()
        deadline += node.period_ns
        behind = time.monotonic_ns() - deadline
        if behind > node.period_ns:  # skip what was missed, keep the phase
            deadline += (behind // node.period_ns) * node.period_ns


def control_thread(node: FloorNode, stop, priority: int) -> None:
    """Run the cycles at monotonic deadlines, sleeping in between, until ``stop`` is set."""
    report = make_realtime(priority)
    if report.problems:
        node.get_logger().warning(report.summary)
    run_at_deadlines(node, lambda: not stop.is_set(), time.sleep)


def main() -> int:
    """Run the floor node until SIGINT/SIGTERM."""
    p = argparse.ArgumentParser(description=__doc__.split('\n\n')[0])
    p.add_argument('--rate-hz', type=float, default=1000.0)
    p.add_argument('--loop', choices=LOOPS, default='events-timer')
    p.add_argument('--realtime', type=int, default=0, help='SCHED_FIFO priority (0: off)')
    p.add_argument(
        '--switch-interval', type=float, default=0.0, help='sys.setswitchinterval (s; 0: keep)'
    )
    args = p.parse_args()
    stop = catch_signals()
    rclpy.init(signal_handler_options=SignalHandlerOptions.NO)
    node = FloorNode(args.rate_hz, groups=args.loop == 'callback-groups')
    gc.collect()
    gc.freeze()  # as prs3_ros.runtime does for the node
    if args.switch_interval > 0.0:
        sys.setswitchinterval(args.switch_interval)
    if args.loop != 'thread':  # there the control thread takes the priority
        report = make_realtime(args.realtime)
        if report.problems:
            node.get_logger().warning(report.summary)
    if args.loop == 'timer':
        executor = SingleThreadedExecutor()
    elif args.loop == 'callback-groups':
        executor = MultiThreadedExecutor(num_threads=2)
    else:
        executor = make_executor(node.context)
    executor.add_node(node)
    if args.loop == 'thread':
        control = threading.Thread(target=control_thread, args=(node, stop, args.realtime))
        control.start()
        spin_until(executor, stop)  # the goals, in the main thread
        stop.set()
        control.join()
    elif args.loop == 'deadline':  # the goals' callbacks run while it waits for a deadline
        run_at_deadlines(
            node,
            lambda: not stop.is_set() and rclpy.ok(),
            lambda s: executor.spin_once(timeout_sec=s),
        )
    else:
        node.create_timer(node.period_ns * 1e-9, node.cycle, callback_group=node.cycle_group)
        spin_until(executor, stop)  # as prs3_ros.runtime spins the node
    executor.remove_node(node)
    executor.shutdown()
    node.destroy_node()
    rclpy.try_shutdown()
    return 0


if __name__ == '__main__':
    sys.exit(main())
