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
``prs3_lifecycle_node``: the spindle-head node as a managed (lifecycle) node.

The same node as ``prs3_node`` (:class:`~prs3_ros.node.Prs3Node`), driven through the standard
lifecycle services (``ros2 lifecycle set /prs3_kinematics configure``):

* unconfigured: parameters only (set them freely; they are checked at configure);
* **configure**: builds the mechanism, the controller, the topics and the services from the
  parameters (a configuration the node cannot run on fails the transition, with the reason in the
  log); /diagnostics report "inactive";
* **activate**: commands (from the measured joints with ``start_from: joint_states``, the
  default, as the plain node does); the head's topics are lifecycle publishers, silent otherwise;
* **deactivate**: a moving head first brakes to rest within its limits, its stop published, then
  the commands stop; goals are refused until activated again;
* **cleanup** destroys what configure built; **shutdown** from any state (from active, a moving
  head brakes to rest first, as for deactivate; so it does on SIGINT and SIGTERM).
"""

from __future__ import annotations

import sys

from rclpy.lifecycle import LifecycleNodeMixin, LifecycleState, TransitionCallbackReturn

from .config import build_settings
from .controller import MeasurementRejected
from .node import Prs3Node, RUNNING, stop_motion, WAITING
from .parameters import ConfigError
from .runtime import run

__all__ = ['Prs3LifecycleNode', 'main']


class Prs3LifecycleNode(LifecycleNodeMixin, Prs3Node):
    """The spindle-head node with a lifecycle; see the module docstring."""

    def __init__(self, **kwargs) -> None:
        """Declare the parameters; nothing else until configure (keywords as Prs3Node's)."""
        Prs3Node.__init__(self, configure=False, **kwargs)
        LifecycleNodeMixin.__init__(self, enable_communication_interface=True)

    # the head's outputs are lifecycle publishers: they publish only while active
    def _make_publisher(self, *args, **kwargs):
        return self.create_lifecycle_publisher(*args, **kwargs)

    def _destroy_publisher(self, publisher) -> None:
        self.destroy_lifecycle_publisher(publisher)

    def destroy_node(self) -> None:
        """
        Destroy the node and its lifecycle state machine, so that it leaves the ROS graph now.

        rclpy's mixin leaves the state machine, which holds the node's handle, to the garbage
        collector: until then the destroyed node and its lifecycle services stay in the graph of
        every process on the domain, beside any new ``prs3_kinematics`` started there.
        """
        super().destroy_node()
        state_machine = getattr(self, '_state_machine', None)
        if state_machine is not None:
            # a transition asked for afterwards meets None (an AttributeError), not a destroyed
            # state machine (which crashed the process: exit 139)
            self._state_machine = None
            state_machine.destroy_when_not_in_use()

    # ------------------------------------------------------------------ transitions
    def on_configure(self, state: LifecycleState) -> TransitionCallbackReturn:
        """Build everything from the parameters; a bad configuration fails the transition."""
        try:
            settings = build_settings(self._current())
        except ConfigError as exc:
            self.get_logger().error(f'configure refused: {exc}')
            return TransitionCallbackReturn.FAILURE
        self._commanding = False
        self._build(settings)
        return super().on_configure(state)

    def on_activate(self, state: LifecycleState) -> TransitionCallbackReturn:
        """Start commanding: from a fresh measurement, waiting for one, or from where it is."""
        result = super().on_activate(state)  # the lifecycle publishers first
        if result != TransitionCallbackReturn.SUCCESS:
            return result
        self.controller.resume()
        if self._settings.start_from == 'joint_states':
            measured = self._fresh_measurement()
            if measured is None:
                self.mode = WAITING
            else:
                self._restart_at(measured)
        else:
            self.mode = RUNNING
        self._commanding = True
        self.get_logger().info(f'active: {self.mode}')
        return TransitionCallbackReturn.SUCCESS

    def _restart_at(self, measured) -> None:
        try:
            self.controller.start_at(measured)
            self.mode = RUNNING
        except MeasurementRejected as exc:  # wait for another
            self.get_logger().warning(f'activate: not starting at {measured}: {exc}')
            self.mode = WAITING

    def on_deactivate(self, state: LifecycleState) -> TransitionCallbackReturn:
        """Brake to rest within the limits (publishing the stop), then stop commanding."""
        self.brake_to_rest('deactivate')
        self._commanding = False
        self.get_logger().info('inactive: commands stopped')
        return super().on_deactivate(state)

    def on_cleanup(self, state: LifecycleState) -> TransitionCallbackReturn:
        """Destroy what configure built."""
        if self._built:
            self._teardown()
        return super().on_cleanup(state)

    def on_shutdown(self, state: LifecycleState) -> TransitionCallbackReturn:
        """Brake a moving head to rest (from active), stop commanding, destroy what was built."""
        self.brake_to_rest('shutdown')
        self._commanding = False
        if self._built:
            self._teardown()
        return super().on_shutdown(state)

    def on_error(self, state: LifecycleState) -> TransitionCallbackReturn:
        """Stop commanding; the node can be configured again after an error."""
        self._commanding = False
        if self._built:
            self._teardown()
        return TransitionCallbackReturn.SUCCESS


def main(args: list[str] | None = None) -> int:
    """Run ``prs3_lifecycle_node``; exit code 0 on SIGINT/SIGTERM, 2 for refused start-up."""
    argv = sys.argv[1:] if args is None else list(args)
    return run('prs3_lifecycle_node', argv, Prs3LifecycleNode, on_stop=stop_motion)


if __name__ == '__main__':
    sys.exit(main())
