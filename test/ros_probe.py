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
Helpers for tests that run the node and the mock CNC as real processes over real DDS.

Every test module gets a ROS_DOMAIN_ID of its own and ROS_AUTOMATIC_DISCOVERY_RANGE=LOCALHOST, so
the traffic stays on this machine and parallel runs do not hear each other.
"""

from __future__ import annotations

import collections
import contextlib
import math
import os
from pathlib import Path
import struct
import subprocess
import sys
import threading
import time

from diagnostic_msgs.msg import DiagnosticArray
from geometry_msgs.msg import PoseStamped
from prs3_ros.conversions import pose_fields_from_cdr
from prs3_ros.runtime import make_executor
from rcl_interfaces.msg import Parameter as ParameterMsg
from rcl_interfaces.msg import ParameterType, ParameterValue
from rcl_interfaces.srv import GetParameters, SetParameters
import rclpy
from rclpy.context import Context
from rclpy.exceptions import InvalidHandle
from rclpy.parameter import parameter_value_to_python
from rclpy.qos import QoSProfile
from rclpy.serialization import deserialize_message
from sensor_msgs.msg import JointState

REPO = Path(__file__).resolve().parents[1]


def domain_id(offset: int) -> int:
    """Return a domain id of the test's own: 100..199, from the pid and a per-module offset."""
    return 100 + (os.getpid() * 7 + offset) % 100


def ros_env(domain: int) -> dict[str, str]:
    env = dict(os.environ)
    env['ROS_DOMAIN_ID'] = str(domain)
    env['ROS_AUTOMATIC_DISCOVERY_RANGE'] = 'LOCALHOST'
    env['PYTHONPATH'] = str(REPO) + (
        os.pathsep + env['PYTHONPATH'] if env.get('PYTHONPATH') else ''
    )
    env['PYTHONUNBUFFERED'] = '1'
    return env


def start(module: str, args: list[str], domain: int, log: Path) -> subprocess.Popen:
    """Start ``python -m module args`` with the test's DDS environment, output to ``log``."""
    handle = open(log, 'w')
    return subprocess.Popen(
        [sys.executable, '-m', module, *args],
        env=ros_env(domain),
        stdout=handle,
        stderr=subprocess.STDOUT,
        cwd=REPO,
    )


def stop(proc: subprocess.Popen, timeout: float = 10.0) -> int:
    """SIGINT, as ros2 launch does; returns the exit code."""
    if proc.poll() is None:
        proc.send_signal(2)
        try:
            proc.wait(timeout)
        except subprocess.TimeoutExpired:
            proc.kill()
            proc.wait()
    return proc.returncode


def start_head(module: str, config: Path, domain: int, log: Path, *args: str):
    """Start the node ``module`` (plain or managed) with ``config``, starting at home."""
    ros_args = ['--ros-args', '--params-file', str(config), '-p', 'start_from:=home', *args]
    return start(module, ros_args, domain, log)


@contextlib.contextmanager
def running_node(config: Path, domain: int, log: Path, probe_type=None, args: tuple = ()):
    """
    Run ``prs3_node`` with ``config`` (starting at home) and a connected probe; yield both.

    At the end the probe is closed and the node must exit 0 on SIGINT (its log tail otherwise).
    """
    proc = start_head('prs3_ros.node', config, domain, log, *args)
    probe = (probe_type or Probe)(domain)
    try:
        probe.wait_connected()
        yield proc, probe
    finally:
        probe.close()
        code = stop(proc)
        assert code == 0, f'prs3_node exited with {code}:\n{log.read_text()[-3000:]}'


def param_value(value) -> ParameterValue:
    """Return a ParameterValue of the type a Python value has (a ParameterValue is kept)."""
    if isinstance(value, ParameterValue):
        return value
    t = ParameterType
    if isinstance(value, bool):
        return ParameterValue(type=t.PARAMETER_BOOL, bool_value=value)
    if isinstance(value, int):
        return ParameterValue(type=t.PARAMETER_INTEGER, integer_value=value)
    if isinstance(value, float):
        return ParameterValue(type=t.PARAMETER_DOUBLE, double_value=value)
    if isinstance(value, str):
        return ParameterValue(type=t.PARAMETER_STRING, string_value=value)
    values = list(value)
    if values and all(isinstance(v, str) for v in values):
        return ParameterValue(type=t.PARAMETER_STRING_ARRAY, string_array_value=values)
    if values and all(isinstance(v, int) and not isinstance(v, bool) for v in values):
        return ParameterValue(type=t.PARAMETER_INTEGER_ARRAY, integer_array_value=values)
    return ParameterValue(
        type=t.PARAMETER_DOUBLE_ARRAY, double_array_value=[float(v) for v in values]
    )


def assert_command_limits(joints, limits, bounds):
    """
    Check received joint commands ``[(stamp_ns, position, velocity)]`` against their limits.

    Finite, inside each joint's ``(min, max)`` of ``bounds``, velocities within the limit, and
    accelerations measured from consecutive commands' velocities over their stamps (in integer
    nanoseconds: seconds since the epoch in float64 would be only 0.24 us exact) within theirs.
    Returns ``(positions, velocities)``.
    """
    import numpy as np

    pos = np.array([j[1] for j in joints])
    vel = np.array([j[2] for j in joints])
    assert np.isfinite(pos).all() and np.isfinite(vel).all()
    for i, (lo, hi) in enumerate(bounds):
        assert (pos[:, i] >= lo - 1e-12).all() and (pos[:, i] <= hi + 1e-12).all(), i
    vmax = np.array(limits.max_velocity)
    assert (np.abs(vel) <= vmax * (1 + 1e-9)).all(), np.abs(vel).max(axis=0)
    gaps = np.diff(np.array([j[0] for j in joints], dtype=np.int64)) * 1e-9
    used = gaps > 0.0
    assert used.sum() > 0.9 * len(gaps)
    acc = np.diff(vel, axis=0)[used] / gaps[used, None]
    amax = np.array(limits.max_acceleration)
    assert (np.abs(acc) <= amax * (1 + 1e-6)).all(), np.abs(acc).max(axis=0)
    return pos, vel


class StallWatch:
    """
    Record the windows in which the machine stalled its processes.

    A process of its own (so this one's callbacks and GIL do not count) sleeps 1 ms at a time; a
    wake-up more than ``threshold_s`` late is a stall, kept as ``(start, end)`` in ns of the
    system clock (ROS time: the stamps' clock). A loaded machine stalls processes now and then;
    a VM whose host throttles it stalls them all at once, real-time ones too. ``prefix`` runs it
    under another scheduling (``['chrt', '-f', '90']``: only stalls of the whole machine count).
    """

    CODE = (
        'import sys, time\n'
        'threshold = int(float(sys.argv[1]) * 1e9)\n'
        'last = time.time_ns()\n'
        'while True:\n'
        '    time.sleep(0.001)\n'
        '    now = time.time_ns()\n'
        '    if now - last > threshold:\n'
        '        print(last, now, flush=True)\n'
        '    last = now\n'
    )

    def __init__(self, threshold_s: float = 0.02, prefix: tuple = ()) -> None:
        self._proc = subprocess.Popen(
            [*prefix, sys.executable, '-c', self.CODE, str(threshold_s)],
            stdout=subprocess.PIPE,
            text=True,
        )
        self.windows: list[tuple[int, int]] = []

    def close(self) -> list[tuple[int, int]]:
        """Stop watching; return the stalls seen."""
        if self._proc.returncode is not None:
            return list(self.windows)
        self._proc.terminate()
        out, _ = self._proc.communicate(timeout=10)
        self.windows = [tuple(int(v) for v in line.split()) for line in out.splitlines()]
        return list(self.windows)


def held_up_windows(stalls, command_stamps_ns, gap_ns: int) -> list[tuple[int, int]]:
    """
    Return the windows (ns) in which the node could not follow on time.

    The machine's stalls (:class:`StallWatch`) and the pauses longer than ``gap_ns`` between the
    node's commands (its cycles starved): after either the commands catch up.
    """
    s = command_stamps_ns
    return list(stalls) + [(a, b) for a, b in zip(s, s[1:]) if b - a > gap_ns]


def outside_windows(
    t_ns: int, windows, before_ns: int = 5_000_000, after_ns: int = 300_000_000
) -> bool:
    """Tell whether ``t_ns`` lies outside every window and the catching up after it."""
    return not any(a - before_ns <= t_ns <= b + after_ns for a, b in windows)


def stamp_ns(stamp) -> int:
    return stamp.sec * 1_000_000_000 + stamp.nanosec


#: What the probe keeps of a PoseStamped: ``.pose.position.x`` ... as on the message.
Point = collections.namedtuple('Point', 'x y z')
Quaternion = collections.namedtuple('Quaternion', 'x y z w')
Pose = collections.namedtuple('Pose', 'position orientation')
StampedPose = collections.namedtuple('StampedPose', 'pose')

_CDR_LE = b'\x00\x01'  # plain CDR, little endian: what Fast DDS sends


def _align(offset: int, size: int) -> int:
    """Return ``offset`` (from the start of CDR data, after the encapsulation) aligned."""
    return offset + (-offset) % size


def _doubles(data: bytes, offset: int) -> tuple[tuple, int]:
    """Read a CDR sequence of doubles at ``offset``; return it and the offset after it."""
    offset = _align(offset, 4)
    (count,) = struct.unpack_from('<I', data, 4 + offset)
    offset += 4
    if count:
        offset = _align(offset, 8)
    values = struct.unpack_from(f'<{count}d', data, 4 + offset)
    return values, offset + 8 * count


def joint_state_from_cdr(data: bytes) -> tuple[int, tuple, tuple]:
    """
    Return ``(stamp ns, position, velocity)`` of a serialized JointState.

    Plain little-endian CDR is read directly; any other encoding goes through rclpy.
    """
    if data[:2] != _CDR_LE:
        msg = deserialize_message(data, JointState)
        return stamp_ns(msg.header.stamp), tuple(msg.position), tuple(msg.velocity)
    sec, nanosec, frame_len = struct.unpack_from('<iII', data, 4)
    offset = 12 + frame_len
    offset = _align(offset, 4)
    (names,) = struct.unpack_from('<I', data, 4 + offset)
    offset += 4
    for _ in range(names):
        offset = _align(offset, 4)
        (length,) = struct.unpack_from('<I', data, 4 + offset)
        offset += 4 + length
    position, offset = _doubles(data, offset)
    velocity, _ = _doubles(data, offset)
    return sec * 1_000_000_000 + nanosec, position, velocity


def pose_from_cdr(data: bytes) -> tuple[int, tuple, tuple]:
    """Return ``(stamp ns, (x, y, z), (qx, qy, qz, qw))`` of a serialized PoseStamped."""
    fields = pose_fields_from_cdr(data)
    return fields[0] * 1_000_000_000 + fields[1], fields[3:6], fields[6:10]


class Probe:
    """An in-test rclpy node (private Context): publishes goals, records the node's outputs."""

    def __init__(self, domain: int, namespace: str = '', *, poses: bool = True) -> None:
        self.context = Context()
        rclpy.init(context=self.context, domain_id=domain)
        self.node = rclpy.create_node(
            'prs3_test_probe', namespace=namespace or None, context=self.context
        )
        self.lock = threading.Lock()
        self.error: Exception | None = None
        self.joints: list[tuple[int, tuple, tuple]] = []
        self.recv_times: list[float] = []  # time.monotonic() at arrival of each joint command
        self.offsets: dict[int, tuple[float, float, float]] = {}
        self.poses: dict[int, StampedPose] = {}
        self.diagnostics: list = []  # the head's statuses (and any but a control loop's)
        self.loop_diagnostics: list = []  # "<node>: control loop" statuses
        # what is stamped before this (the node's clock: ROS time, the system clock the probe
        # shares) is dropped on arrival: a probe that a loaded machine holds up delivers seconds
        # of messages late, and after clear() they would pass for the node's answer to a goal
        # sent after it (a move of an earlier test taken as this test's, once in CI)
        self.since_ns = 0
        qos = QoSProfile(depth=1000)
        # the 500 Hz topics raw, decoded by struct (48 % of a core with rclpy's messages, 29 %)
        self.node.create_subscription(
            JointState, 'joint_commands', self._on_joints, qos, raw=True
        )
        if poses:  # 500 Hz topics cost the probe CPU: leave them out where a test needs none
            self.node.create_subscription(
                PoseStamped, 'parasitic_offset', self._on_offset, qos, raw=True
            )
            self.node.create_subscription(
                PoseStamped, 'platform_pose', self._on_pose, qos, raw=True
            )
        self.node.create_subscription(DiagnosticArray, '/diagnostics', self._on_diag, qos)
        self.goal_pub = self.node.create_publisher(
            PoseStamped, 'pose_goal', QoSProfile(depth=1000)
        )
        self.joint_state_pub = self.node.create_publisher(
            JointState, 'joint_states', QoSProfile(depth=10)
        )
        # the node's executor (rclpy's EventsExecutor where there is one): on three 500 Hz
        # topics and /diagnostics, rclpy's SingleThreadedExecutor with Python messages took
        # 104 % of a core, which on a 2-core machine starved the node it judges and left the
        # probe seconds behind, dropping what its queues could not hold; the EventsExecutor
        # took 48 %, and with the topics taken as bytes 29 %
        self.executor = make_executor(self.context)
        self.executor.add_node(self.node)
        self._stop = threading.Event()
        self._thread = threading.Thread(target=self._spin, daemon=True)
        self._thread.start()

    def _spin(self) -> None:
        try:
            while not self._stop.is_set() and self.context.ok():
                try:
                    self.executor.spin_once(timeout_sec=0.05)
                except InvalidHandle:
                    # (the SingleThreadedExecutor, where rclpy has no EventsExecutor) an entity
                    # the test destroyed while the executor waited on it: rclpy's race, not a
                    # callback's failure (it ended this thread once, and every later wait_for
                    # of the module failed)
                    continue
        except (
            Exception
        ) as exc:  # a callback failed: keep it for wait_for; at shutdown, nothing to say
            if self.context.ok():
                self.error = exc

    def fresh(self, stamp_ns: int) -> bool:
        """Tell whether a message stamped ``stamp_ns`` is no older than the last clear()."""
        return stamp_ns >= self.since_ns

    def _on_joints(self, data: bytes) -> None:
        now = time.monotonic()
        stamp, position, velocity = joint_state_from_cdr(data)
        with self.lock:  # (checked under the lock: a clear() cannot come in between)
            if not self.fresh(stamp):
                return
            self.joints.append((stamp, position, velocity))
            self.recv_times.append(now)

    def _on_offset(self, data: bytes) -> None:
        stamp, (x, y, _), (_, _, qz, qw) = pose_from_cdr(data)
        with self.lock:
            if not self.fresh(stamp):
                return
            self.offsets[stamp] = (x, y, 2.0 * math.atan2(qz, qw))

    def _on_pose(self, data: bytes) -> None:
        stamp, position, orientation = pose_from_cdr(data)
        with self.lock:
            if not self.fresh(stamp):
                return
            self.poses[stamp] = StampedPose(Pose(Point(*position), Quaternion(*orientation)))

    def _on_diag(self, msg: DiagnosticArray) -> None:
        stamp = stamp_ns(msg.header.stamp)
        with self.lock:
            if not self.fresh(stamp):
                return
            for status in msg.status:
                level = (
                    status.level
                    if isinstance(status.level, int)
                    else int.from_bytes(status.level, 'little')
                )
                values = {kv.key: kv.value for kv in status.values}
                entry = (
                    time.monotonic(),
                    level,
                    status.message,
                    values,
                    stamp,
                )
                if status.name.endswith(': control loop'):  # timing, at 1 Hz
                    self.loop_diagnostics.append(entry)
                else:
                    self.diagnostics.append(entry)

    # ------------------------------------------------------------------ helpers
    def wait_for(self, predicate, timeout: float, what: str) -> None:
        end = time.monotonic() + timeout
        while time.monotonic() < end:
            if self.error is not None:
                raise AssertionError(f"the probe's callback failed: {self.error!r}")
            with self.lock:
                if predicate():
                    return
            time.sleep(0.02)
        raise AssertionError(f'timed out after {timeout} s waiting for {what}')

    def wait_connected(self, timeout: float = 20.0) -> None:
        """Until the node listens to our goals and we hear its joint commands."""
        self.wait_for(
            lambda: self.goal_pub.get_subscription_count() > 0 and len(self.joints) > 5,
            timeout,
            'the node to connect',
        )

    def clear(self) -> None:
        """Forget what was recorded, and drop what arrives later stamped before now."""
        with self.lock:
            self.since_ns = time.time_ns()
            self.joints.clear()
            self.recv_times.clear()
            self.offsets.clear()
            self.poses.clear()
            self.diagnostics.clear()
            self.loop_diagnostics.clear()

    def commands_through(self, stamp_ns: int) -> bool:
        """
        Tell whether a joint command stamped at ``stamp_ns`` or later has been heard.

        What to wait for before judging the commands up to a status or a goal: the probe's queue
        of the 500 Hz commands may run behind the rest of what it hears.
        """
        return bool(self.joints) and self.joints[-1][0] >= stamp_ns

    def snapshot(self):
        with self.lock:
            return list(self.joints), dict(self.offsets), dict(self.poses), list(self.diagnostics)

    def settled(self, target, tol: float = 1e-6, cycles: int = 20) -> bool:
        """Tell whether the last ``cycles`` joint commands sit on ``target`` at rest."""
        tail = self.joints[-cycles:]
        return len(tail) == cycles and all(
            max(abs(a - b) for a, b in zip(pos, target)) <= tol and max(map(abs, vel)) == 0.0
            for _, pos, vel in tail
        )

    def call(self, srv_type, name: str, request, timeout: float = 30.0):
        """Call a service and return its response (AssertionError when it does not answer)."""
        client = self.node.create_client(srv_type, name)
        try:
            assert client.wait_for_service(timeout_sec=timeout), f'no service {name}'
            future = client.call_async(request)
            end = time.monotonic() + timeout
            while not future.done() and time.monotonic() < end:
                time.sleep(0.01)
            assert future.done(), f'{name} did not answer'
            return future.result()
        finally:
            self.node.destroy_client(client)

    def set_param(self, node: str, name: str, value, timeout: float = 30.0):
        """Set one parameter of ``node`` (its full name); return the SetParametersResult."""
        req = SetParameters.Request(parameters=[ParameterMsg(name=name, value=param_value(value))])
        return self.call(SetParameters, f'{node}/set_parameters', req, timeout).results[0]

    def get_param(self, node: str, name: str, timeout: float = 30.0):
        """Return one parameter of ``node`` as a Python value."""
        req = GetParameters.Request(names=[name])
        return parameter_value_to_python(
            self.call(GetParameters, f'{node}/get_parameters', req, timeout).values[0]
        )

    def close(self) -> None:
        """
        Stop the spinning thread, then the executor, then the node and the context.

        In that order: the EventsExecutor removes a destroyed node's entities on its own thread,
        and a thread that saw the context end first left them to it for good (one close in three
        leaked the node with its DDS readers, which went on taking the domain's traffic).
        """
        self._stop.set()
        self._thread.join(timeout=5.0)
        self.executor.shutdown()
        self.node.destroy_node()
        rclpy.try_shutdown(context=self.context)
