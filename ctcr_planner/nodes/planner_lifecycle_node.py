"""planner_lifecycle_node: planner_node as a managed (lifecycle) node, for Nav2-style bring-up.

The same planner (parameters, topics, service, action, /diagnostics: see planner_node) in an rclpy
LifecycleNode named ``planner_node``, driven through the standard lifecycle_msgs services
(``~/change_state``, ``~/get_state``, ...; a lifecycle manager such as Nav2's calls them):

- unconfigured (at start): parameters only; no robot, no topics, no service, no action.
- configure: loads the robot (robot_file), checks reference_controls against it, creates the
  interfaces and builds the default solver (the transition returns once it is built, so the first
  request costs no build; FAILURE if the robot or the solver cannot be had).
- activate: requests are served.
- deactivate: the running, queued and waiting requests are answered CANCELLED; new requests are
  refused (INVALID_REQUEST "refused: ...", action goals rejected); the solver stays built.
- cleanup: the interfaces and the worker go, the robot and the solvers are released.
- shutdown (from any state), or the end of the process: as cleanup.

A second executable rather than a parameter of planner_node: being managed changes the node's
interface (its lifecycle services and transition events, and no planning until activated), which
launch files and lifecycle managers are written against; a parameter would make one executable's
interface depend on a value. planner_node, which serves at once, stays what the demo, the tests
and a user who only wants plans start.
"""

from __future__ import annotations

from rclpy.lifecycle import LifecycleNode, LifecycleState, TransitionCallbackReturn

from .common import STARTUP_ERRORS, array_parameter, declare_parameters, run_node, usage_text
from .planner_node import INTERFACES, PlannerBase
from .planner_parameters import PARAMETERS
from .planner_queue import SHUTTING_DOWN

INACTIVE = "planner_node is not active (lifecycle): activate it to plan"
LIFECYCLE_INTERFACES = (
    ("service", "~/change_state", "lifecycle_msgs/srv/ChangeState"),
    ("service", "~/get_state", "lifecycle_msgs/srv/GetState"),
    ("publishes", "~/transition_event", "lifecycle_msgs/TransitionEvent"),
)
SUCCESS, FAILURE = TransitionCallbackReturn.SUCCESS, TransitionCallbackReturn.FAILURE


class PlannerLifecycleNode(PlannerBase, LifecycleNode):
    """The managed planner node; see the module docstring. ``**kwargs`` go to rclpy's
    LifecycleNode."""

    def __init__(self, **kwargs):
        LifecycleNode.__init__(self, "planner_node", **kwargs)
        self._init_planner()
        declare_parameters(self, PARAMETERS[1:])
        self._refusal = INACTIVE

    @property
    def configured(self) -> bool:
        return bool(self._removals)

    def on_configure(self, state: LifecycleState) -> TransitionCallbackReturn:
        try:
            self._load_robot()
        except STARTUP_ERRORS as exc:
            self.get_logger().error(f"configure: cannot load the robot: {exc}")
            return FAILURE
        reference = array_parameter(self, "reference_controls")
        reason = reference and self._reference_problem(reference)
        if reason:
            self.get_logger().error(f"configure: reference_controls: {reason}")
            self._release()
            return FAILURE
        self._open(prebuild_in_worker=False)
        if self.diagnostics.solver != "ready":
            self._close("configure failed")
            self._release()
            return FAILURE
        return SUCCESS

    def on_activate(self, state: LifecycleState) -> TransitionCallbackReturn:
        self._refusal = None
        self.get_logger().info("active: serving requests")
        return super().on_activate(state)

    def on_deactivate(self, state: LifecycleState) -> TransitionCallbackReturn:
        self._refusal = INACTIVE
        self._stop_requests("the planner was deactivated")
        self.get_logger().info("inactive: requests are refused")
        return super().on_deactivate(state)

    def on_cleanup(self, state: LifecycleState) -> TransitionCallbackReturn:
        self._close("the planner is being cleaned up")
        self._release()
        return SUCCESS

    def on_shutdown(self, state: LifecycleState) -> TransitionCallbackReturn:
        if self.configured:
            self._close(SHUTTING_DOWN)
            self._release()
        return SUCCESS

    def _release(self) -> None:
        """Forget the robot and the solvers (a configure loads and builds them again)."""
        self.robot = None
        self._planners = {}
        self._init_state()   # the joint state and the trajectories it predicts from
        self._streamed_plan = None
        self._refusal = INACTIVE
        self.solver_ready.clear()

    def destroy_node(self):
        """Answer every request (as planner_node does), then destroy the node."""
        if self.configured:
            self._close(SHUTTING_DOWN)
        super().destroy_node()


def main(args=None) -> int:
    summary = __doc__.split("\n\n")[0]
    usage = usage_text("planner_lifecycle_node", summary, PARAMETERS,
                       INTERFACES + LIFECYCLE_INTERFACES)
    return run_node(PlannerLifecycleNode, usage, args)
