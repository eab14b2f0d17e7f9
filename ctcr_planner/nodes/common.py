"""What the nodes share: declared-parameter tables, the ``--help`` text, robot files, ``main``.

Each node lists its parameters once as :class:`ParamSpec` entries; the same table declares them
(with a ParameterDescriptor: description, range, read-only) and renders the ``--help`` text, so
the two cannot drift apart.
"""

from __future__ import annotations

import sys
from collections.abc import Callable, Sequence
from dataclasses import dataclass
from pathlib import Path

import rclpy
from rcl_interfaces.msg import FloatingPointRange, IntegerRange, ParameterDescriptor
from rclpy.exceptions import ParameterException
from rclpy.node import Node
from rclpy.parameter import Parameter
from rclpy.signals import SignalHandlerOptions
from rclpy.utilities import remove_ros_args

from ctcr_planner.bag.spin import spin_until_stopped, stop_signals
from ctcr_planner.config import config_dir

PACKAGE = "ctcr_planner"
DEFAULT_ROBOT_FILE = "robots/table1.yaml"
# What a node's constructor may raise for bad parameters or files: a one-line error, exit 1.
STARTUP_ERRORS = (ParameterException, OSError, ValueError)


@dataclass(frozen=True)
class ParamSpec:
    """One declared parameter: name, default (its type is the parameter's type), description,
    optional numeric range (from, to), allowed string values, and whether it is read-only."""

    name: str
    default: object
    description: str
    value_range: tuple[float, float] | None = None
    choices: tuple[str, ...] = ()
    read_only: bool = False

    def descriptor(self) -> ParameterDescriptor:
        descriptor = ParameterDescriptor(name=self.name, description=self.description,
                                         read_only=self.read_only)
        if self.choices:
            descriptor.additional_constraints = "one of: " + ", ".join(self.choices)
        if self.value_range is not None:
            low, high = self.value_range
            if isinstance(self.default, int):
                descriptor.integer_range = [IntegerRange(from_value=int(low), to_value=int(high))]
            else:
                descriptor.floating_point_range = [FloatingPointRange(from_value=float(low),
                                                                      to_value=float(high))]
        return descriptor

    def help_line(self) -> str:
        details = []
        if self.value_range is not None:
            details.append(f"range [{self.value_range[0]:g}, {self.value_range[1]:g}]")
        if self.choices:
            details.append("one of " + "|".join(self.choices))
        if self.read_only:
            details.append("read-only")
        suffix = f" ({'; '.join(details)})" if details else ""
        return f"  {self.name} (default {self.default!r}){suffix}\n      {self.description}"


def declare_parameters(node: Node, specs: Sequence[ParamSpec]) -> None:
    """Declare every parameter of the table on ``node``. A default of ``()`` declares a string
    array, one of ``[]`` a float array, that is empty (unset) unless given (rclpy cannot infer a
    type from an empty list)."""
    empty_arrays = {tuple: Parameter.Type.STRING_ARRAY, list: Parameter.Type.DOUBLE_ARRAY}
    for spec in specs:
        empty = type(spec.default) in empty_arrays and len(spec.default) == 0
        default = empty_arrays[type(spec.default)] if empty else spec.default
        node.declare_parameter(spec.name, default, spec.descriptor())


def array_parameter(node: Node, name: str) -> list:
    """The value of an array parameter declared with an empty default (``()`` or ``[]``): [] while
    unset."""
    return list(node.get_parameter_or(name, Parameter(name, value=[])).value)


def _spec(specs: Sequence[ParamSpec], name: str) -> ParamSpec:
    return next(s for s in specs if s.name == name)


def check_choice(specs: Sequence[ParamSpec], name: str, value) -> str | None:
    """Reason why ``value`` is not an allowed choice of parameter ``name`` (None if it is)."""
    spec = _spec(specs, name)
    if spec.choices and value not in spec.choices:
        return f"{name} must be one of {list(spec.choices)}, got {value!r}"
    return None


def check_range(specs: Sequence[ParamSpec], name: str, value) -> str | None:
    """Reason why ``value`` (NaN included) is outside the range of parameter ``name`` (None if
    inside): for message fields that stand for a parameter, checked like the parameter."""
    low, high = _spec(specs, name).value_range
    if not low <= value <= high:
        return f"{name} must be in [{low:g}, {high:g}], got {value!r}"
    return None


def usage_text(executable: str, summary: str, specs: Sequence[ParamSpec],
               topics: Sequence[tuple[str, str, str]]) -> str:
    """The ``--help`` text: summary, how to pass parameters, the parameter table and the topics
    as (direction, name, type) rows."""
    lines = [f"usage: ros2 run {PACKAGE} {executable} [--ros-args -p NAME:=VALUE ... "
             "--params-file FILE]", "", summary, "", "parameters:"]
    lines += [spec.help_line() for spec in specs]
    lines += ["", "interfaces:"]
    lines += [f"  {direction:<10} {name:<20} {type_name}" for direction, name, type_name in topics]
    return "\n".join(lines)


def wants_help(argv: Sequence[str]) -> bool:
    """True if the non-ROS arguments ask for help."""
    return any(arg in ("-h", "--help") for arg in remove_ros_args(list(argv))[1:])


def resolve_robot_file(value: str) -> Path:
    """A robot YAML path: absolute, relative to the working directory, or relative to the shipped
    configuration (:func:`ctcr_planner.config.config_dir`)."""
    path = Path(value).expanduser()
    if path.is_absolute() or path.exists():
        return path
    return config_dir() / path


def run_node(node_factory: Callable[[], Node], usage: str, args=None,
             startup_errors: tuple[type[BaseException], ...] = STARTUP_ERRORS,
             done: Callable[[Node], bool] = lambda node: False,
             exit_status: Callable[[Node], int] = lambda node: 0) -> int:
    """``main`` of a node: ``--help`` (before any ROS start-up), else init, spin, clean shutdown.

    rclpy's signal handlers are off: from ``rclpy.init`` on, SIGINT/SIGTERM only set a flag
    (:func:`ctcr_planner.bag.spin.stop_signals`) that ends the spin loop, also when they arrive
    while the node is being constructed (it is finished, then destroyed); the node is destroyed
    (its timers, the planner's worker thread, the recorder's bag) while the context is still
    valid, and the context is shut down last, so nothing publishes into a shut-down context. The
    loop also ends when ``done(node)`` holds. Returns the exit status: ``exit_status(node)`` (0
    by default, also after SIGINT/SIGTERM), or 1 when the node cannot start (one of
    ``startup_errors``: bad parameter, robot file or bag), with a one-line error.
    """
    if wants_help(sys.argv if args is None else args):
        print(usage)
        return 0
    with stop_signals() as stop:
        rclpy.init(args=args, signal_handler_options=SignalHandlerOptions.NO)
        try:
            node = node_factory()
        except startup_errors as exc:
            print(f"error: cannot start: {exc}", file=sys.stderr)
            rclpy.try_shutdown()
            return 1
        try:
            spin_until_stopped(node, stop, done=lambda: done(node))
            return exit_status(node)
        finally:
            node.destroy_node()
            rclpy.try_shutdown()
