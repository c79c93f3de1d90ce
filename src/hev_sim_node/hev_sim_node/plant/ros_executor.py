"""The executor every node of the graph spins: rclpy's events executor by default.

rclpy's ``SingleThreadedExecutor`` rebuilds its wait set in Python for every callback: on
this project's 2-core benchmark machine it costs about 260 us of CPU per message and cannot
keep up with the plant's 40 messages per control step. ``rclpy.experimental.EventsExecutor``
(shipped with Jazzy's rclpy 7.1) dispatches from C++ at about 30 us per message
(``benchmarks/bench_executor.py`` measures both). ``HEV_ROS_EXECUTOR=single`` selects the
classic executor, e.g. to rule the events executor out when debugging.

:func:`run_node` is the ``main`` of every node executable (``--help``, rclpy, the executor,
signals, exit codes); :func:`declare_parameters` declares a node's
:class:`~hev_sim_node.plant.node_params.NodeSpec` as read-only ROS parameters with descriptors and
ranges and validates them there.
"""

from __future__ import annotations

import os
import signal
import sys
from typing import Any, Callable, Sequence, TypeVar

import rclpy
from rcl_interfaces.msg import FloatingPointRange, IntegerRange, ParameterDescriptor
from rclpy.exceptions import ParameterUninitializedException
from rclpy.executors import Executor, ExternalShutdownException, SingleThreadedExecutor
from rclpy.node import Node
from rclpy.parameter import Parameter
from rclpy.signals import SignalHandlerOptions

from .node_params import FLOAT_MAX, INT_MAX, NodeSpec, ParamSpec, topic_namespace, wants_help
from .node_signals import StopRequest

__all__ = ['EXECUTOR_ENV', 'EXECUTOR_KINDS', 'make_executor', 'run_node', 'shut_down',
           'declare_parameters', 'descriptor']

N = TypeVar('N', bound=Node)

EXECUTOR_ENV = 'HEV_ROS_EXECUTOR'
EXECUTOR_KINDS = ('events', 'single')


def make_executor(context: Any = None, kind: str | None = None) -> Executor:
    """A new executor: ``kind`` 'events' (default, or ``$HEV_ROS_EXECUTOR``) or 'single'.

    Falls back to the single-threaded executor when this rclpy has no events executor.

    Raises:
        ValueError: ``kind`` (or the environment variable) names no executor.
    """
    chosen = (kind if kind is not None else os.environ.get(EXECUTOR_ENV, '') or 'events')
    chosen = chosen.strip().lower()
    if chosen not in EXECUTOR_KINDS:
        raise ValueError(f'{EXECUTOR_ENV} = {chosen!r}: use one of {", ".join(EXECUTOR_KINDS)}')
    if chosen == 'events':
        try:
            from rclpy.experimental import EventsExecutor  # type: ignore[attr-defined]
        except ImportError:
            chosen = 'single'
        else:
            return EventsExecutor(context=context)
    return SingleThreadedExecutor(context=context)


def descriptor(spec: ParamSpec) -> ParameterDescriptor:
    """The read-only ROS descriptor of ``spec``: description, constraint, range."""
    d = ParameterDescriptor(name=spec.name, description=spec.description, read_only=True,
                            additional_constraints=spec.rule or spec.constraint(),
                            dynamic_typing=spec.dynamic_typing)
    if spec.kind == 'float' and (spec.low is not None or spec.high is not None):
        d.floating_point_range = [FloatingPointRange(
            from_value=float(-FLOAT_MAX if spec.low is None else spec.low),
            to_value=float(FLOAT_MAX if spec.high is None else spec.high), step=0.0)]
    elif spec.kind == 'int' and (spec.low is not None or spec.high is not None):
        d.integer_range = [IntegerRange(
            from_value=int(-INT_MAX if spec.low is None else spec.low),
            to_value=int(INT_MAX if spec.high is None else spec.high), step=1)]
    return d


def declare_parameters(node: Node, spec: NodeSpec) -> dict[str, Any]:
    """Declare every parameter of ``spec`` on ``node`` (read-only, with its descriptor and
    range) and return the values validated by :meth:`NodeSpec.validate`.

    A value given on the command line is checked against the spec before it is declared, so
    a bad one raises :class:`~hev_sim_node.plant.node_params.NodeParameterError` naming it (not
    rclpy's range message); a value of the wrong type is left to rclpy's
    ``InvalidParameterTypeException`` (it names the parameter, the value and the type).
    """
    overrides = getattr(node, '_parameter_overrides', {})
    values: dict[str, Any] = {}
    for p in spec.params:
        given = overrides.get(p.name)
        if given is not None and (p.dynamic_typing or p.type_fits(given.value)):
            p.validate(given.value)
        if p.kind == 'str[]' and not p.default:
            node.declare_parameter(p.name, Parameter.Type.STRING_ARRAY, descriptor(p))
        else:
            default = list(p.default) if isinstance(p.default, tuple) else p.default
            node.declare_parameter(p.name, default, descriptor(p))
        try:
            value = node.get_parameter(p.name).value
        except ParameterUninitializedException:
            value = ()
        values[p.name] = () if value is None and p.kind == 'str[]' else value
    return spec.validate(values)


def node_topic_namespace(node: Node, alias: str) -> str:
    """The namespace of ``node``'s topics (:func:`~.node_params.topic_namespace`), with a
    warning when the deprecated ``namespace`` parameter ``alias`` is what sets it."""
    if alias:
        node.get_logger().warning(  # type: ignore[no-untyped-call]  # rclpy: unannotated
            "parameter 'namespace' is deprecated: use the standard remap "
            f'--ros-args -r __ns:={alias}')
    return topic_namespace(alias, node.get_namespace())


def run_node(prog: str, make_node: Callable[[], N], spin: Callable[[N, Executor], object],
             errors: tuple[type[BaseException], ...],
             args: Sequence[str] | None = None, *, spec: NodeSpec | None = None,
             stop: StopRequest | None = None,
             on_exit: Callable[[N], object] | None = None) -> int:
    """The ``main`` of a node executable: ``--help``, init rclpy, build the node,
    ``spin(node, executor)`` on :func:`make_executor`, and always shut down.

    ``-h``/``--help`` before ``--ros-args`` prints ``spec.usage()`` and returns 0 without
    starting ROS. With ``stop`` SIGINT and SIGTERM set ``stop.requested`` (the spin loop
    polls it, and the node closes its files) instead of rclpy's handlers. ``on_exit(node)``
    runs before the shutdown, also after an error.

    Returns 0, or 2 after one line ``<prog>: error: ...`` on stderr for an exception of
    ``errors`` (a bad value, a wrongly typed parameter). Ctrl-C ends it quietly.
    """
    argv = list(sys.argv[1:] if args is None else args)
    if wants_help(argv):
        print(spec.usage() if spec is not None else f'usage: {prog} [--ros-args ...]')
        return 0
    ros_args = None if args is None else list(args)
    if stop is not None:
        rclpy.init(args=ros_args, signal_handler_options=SignalHandlerOptions.NO)
        previous = {s: signal.signal(s, stop) for s in (signal.SIGINT, signal.SIGTERM)}
    else:
        rclpy.init(args=ros_args)
        previous = {}
    node: N | None = None
    executor: Executor | None = None
    code = 0
    try:
        node = make_node()
        executor = make_executor()
        executor.add_node(node)
        spin(node, executor)
    except (KeyboardInterrupt, ExternalShutdownException):
        pass
    except errors as exc:
        print(f'{prog}: error: {" ".join(str(exc).split())}', file=sys.stderr)
        code = 2
    finally:
        try:
            if node is not None and on_exit is not None:
                on_exit(node)
        finally:
            shut_down(node, executor)
            for s, handler in previous.items():
                signal.signal(s, handler)
    return code


def shut_down(node: Node | None, executor: Executor | None = None) -> None:
    """The end of every executable: the executor (if any), then the node, then rclpy."""
    if executor is not None:
        executor.shutdown(timeout_sec=1.0)
    if node is not None:
        node.destroy_node()  # type: ignore[no-untyped-call]  # rclpy: unannotated
    rclpy.try_shutdown()  # type: ignore[attr-defined]  # not in rclpy's __all__
