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
How the package's executables start, spin and stop.

* Start-up errors are one line and exit code 2: a ``--params-file`` that is missing or is not
  YAML is caught before ``rclpy.init`` (rcl would log its own error and raise a traceback), and a
  :class:`~prs3_ros.config.ConfigError` from building the node is printed, not raised.
* The executor is rclpy's ``EventsExecutor`` (a C++ event queue: a third of the CPU of the
  ``SingleThreadedExecutor``, whose wait set is rebuilt in Python for every callback; see the
  README's Speed section), spun in slices of :data:`SPIN_SLICE_S` (:func:`spin_until`) so the
  loop sees the flag below. Where the EventsExecutor is missing, the ``SingleThreadedExecutor``.
* Once the node is built, ``gc.freeze()``: the garbage collector's full collections no longer
  walk the hundreds of thousands of objects rclpy, numpy and ruckig leave, each a pause of
  milliseconds that a cycle would have waited for.
* SIGINT and SIGTERM only set a flag. rclpy's own handlers shut the context down under a running
  executor, which races with callbacks still publishing (``RCLError: publisher's context is
  invalid``, or a wait set on a dead context) and made the tools exit 1 now and then. Here the
  loop ends, then the node is destroyed and rclpy shut down, in that order: exit code 0, always.
"""

from __future__ import annotations

import gc
import sys
from typing import Callable, Sequence

from .parameters import ConfigError, read_parameter_file
from .signals import catch_signals

__all__ = [
    'EXIT_CONFIG',
    'SPIN_SLICE_S',
    'check_params_files',
    'make_executor',
    'run',
    'spin_until',
    'split_ros_args',
]

#: Exit code of a start-up refused for its configuration (as argparse uses for bad arguments).
EXIT_CONFIG = 2


def split_ros_args(argv: Sequence[str]) -> tuple[list[str], list[str]]:
    """Return ``(own arguments, ROS arguments from --ros-args on)`` of a command line."""
    argv = list(argv)
    if '--ros-args' in argv:
        i = argv.index('--ros-args')
        return argv[:i], argv[i:]
    return argv, []


def check_params_files(ros_args: Sequence[str]) -> None:
    """Raise :class:`ConfigError` for a ``--params-file`` that cannot be read or parsed."""
    args = list(ros_args)
    for i, arg in enumerate(args):
        if arg == '--params-file':
            if i + 1 >= len(args):
                raise ConfigError('--params-file needs a path', parameter='--params-file')
            read_parameter_file(args[i + 1])


def make_executor(context):
    """Return rclpy's EventsExecutor for ``context``, else a SingleThreadedExecutor."""
    try:
        from rclpy.experimental import EventsExecutor
    except ImportError:  # an rclpy without it
        from rclpy.executors import SingleThreadedExecutor

        return SingleThreadedExecutor(context=context)
    return EventsExecutor(context=context)


#: How long the executor runs callbacks in C++ before :func:`spin_until` looks at its flags.
SPIN_SLICE_S = 0.05


def spin_until(
    executor,
    stop,
    until: Callable | None = None,
    *,
    context=None,
    slice_s: float = SPIN_SLICE_S,
) -> None:
    """
    Run ``executor``'s callbacks until ``stop`` is set, ``context`` shuts down or ``until()``.

    ``context``: rclpy's default context where None.

    The executor runs for ``slice_s`` at a time (``spin_until_future_complete`` on a future that
    completes when the loop is to end), not one callback per call: ``spin_once`` returns to Python
    after every callback, and that round trip (about 16 us, ``rclpy.ok()`` and the executor's own
    context check) was paid for every goal of a 1 kHz stream or a flood. ``stop`` and ``until``
    are seen within ``slice_s`` even where the callbacks overrun: the EventsExecutor's timeout is
    not reached while a timer's callback takes longer than its period (a 1 ms timer whose callback
    took 1.2 ms kept it inside one slice for a minute, and SIGTERM went unseen). So a guard timer
    on the executor's first node, on the steady clock (``use_sim_time`` does not stop it), looks
    every ``slice_s`` and completes the slice's future, which stops the executor after the
    callback it is in. It runs among the node's callbacks, in this thread: a watcher thread
    instead took the GIL from the control loop every slice (under SCHED_FIFO it made the node late
    on 0.56-0.73 % of its 1 kHz cycles against 0.15 %). An executor without a node has no
    callback to overrun, nor a guard.
    """
    import rclpy
    from rclpy.clock import Clock, ClockType
    from rclpy.executors import ExternalShutdownException
    from rclpy.task import Future

    ok = (context if context is not None else rclpy.get_default_context()).ok

    def ended() -> bool:
        return stop.is_set() or not ok() or (until is not None and bool(until()))

    current: list = [None]  # the slice's future

    def look() -> None:
        future = current[0]
        if future is not None and not future.done() and ended():
            future.set_result(True)

    nodes = list(executor.get_nodes())
    guard = None
    if nodes:
        guard = nodes[0].create_timer(
            slice_s, look, clock=Clock(clock_type=ClockType.STEADY_TIME)
        )
    try:
        while not ended():
            # a fresh future each slice: the executor leaves a done callback on the one it is given
            current[0] = Future()
            try:
                executor.spin_until_future_complete(current[0], timeout_sec=slice_s)
            except ExternalShutdownException:  # the context went down during the slice
                return
    finally:
        if guard is not None:
            nodes[0].destroy_timer(guard)


def run(
    name: str,
    argv: Sequence[str],
    make_node: Callable,
    *,
    until: Callable | None = None,
    spin: Callable | None = None,
    on_stop: Callable | None = None,
) -> int:
    """
    Run an executable's node until SIGINT, SIGTERM or ``until(node)``; return the exit code.

    :param name: the executable's name, for messages.
    :param argv: the command line after the program name (own arguments already removed).
    :param make_node: builds the node once rclpy is initialised; a :class:`ConfigError` it raises
        ends the program with one line and :data:`EXIT_CONFIG`.
    :param until: polled every :data:`SPIN_SLICE_S` at least; True ends the loop.
    :param spin: ``spin(node, stop)`` replaces the default loop (``stop`` is the
        ``threading.Event`` the signals set); it must return soon after ``stop`` is set.
    :param on_stop: ``on_stop(node)`` runs after SIGINT/SIGTERM ended the loop, before the node
        is destroyed, with rclpy still up (the head node brakes to rest there).
    """
    import rclpy
    from rclpy.executors import ExternalShutdownException
    from rclpy.signals import SignalHandlerOptions

    _, ros_args = split_ros_args(argv)
    try:
        check_params_files(ros_args)
    except ConfigError as exc:
        print(f'{name}: error: {exc}', file=sys.stderr)
        return EXIT_CONFIG
    stop = catch_signals()
    try:
        rclpy.init(args=[name] + list(ros_args), signal_handler_options=SignalHandlerOptions.NO)
    except Exception as exc:  # noqa: B902 - rcl's errors (bad --ros-args) as one line
        print(f'{name}: error: {str(exc).splitlines()[0]}', file=sys.stderr)
        return EXIT_CONFIG
    node = None
    try:
        try:
            node = make_node()
        except ConfigError as exc:
            print(f'{name}: error: {exc}', file=sys.stderr)
            return EXIT_CONFIG
        # everything built so far (rclpy, numpy, ruckig, the node) is moved out of the garbage
        # collector's reach: a full collection then scans only what the loop allocates since,
        # instead of pausing a cycle for milliseconds
        gc.collect()
        gc.freeze()
        if spin is not None:
            spin(node, stop)
        else:
            executor = make_executor(node.context)
            executor.add_node(node)
            try:
                spin_until(
                    executor,
                    stop,
                    None if until is None else (lambda: until(node)),
                    context=node.context,
                )
            finally:
                executor.remove_node(node)
                executor.shutdown()
                # the C++ EventsExecutor lets go of the node's handles only when it is destroyed:
                # with it alive, destroy_node() could wait for them forever, holding the GIL (seen
                # in prs3_mock_cnc under full CPU load: launch then had to SIGTERM it)
                del executor
        if on_stop is not None and stop.is_set() and rclpy.ok():
            on_stop(node)
    except (KeyboardInterrupt, ExternalShutdownException):
        pass
    finally:
        if node is not None:
            node.destroy_node()
        rclpy.try_shutdown()
        # frozen objects are never collected, not even at exit, where nanobind (ruckig) would
        # then report its live instances as leaks
        node = None
        gc.unfreeze()
        gc.collect()
    return 0
