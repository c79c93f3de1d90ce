"""The executor every node of the graph spins: rclpy's events executor by default.

rclpy's ``SingleThreadedExecutor`` rebuilds its wait set in Python for every callback: on
this project's 2-core benchmark machine it costs about 260 us of CPU per message and cannot
keep up with the plant's 40 messages per control step. ``rclpy.experimental.EventsExecutor``
(shipped with Jazzy's rclpy 7.1) dispatches from C++ at about 30 us per message
(``benchmarks/bench_executor.py`` measures both). ``HEV_ROS_EXECUTOR=single`` selects the
classic executor, e.g. to rule the events executor out when debugging.
"""

from __future__ import annotations

import os
import sys
from typing import Any, Callable, Sequence, TypeVar

import rclpy
from rclpy.executors import Executor, ExternalShutdownException, SingleThreadedExecutor
from rclpy.node import Node

__all__ = ['EXECUTOR_ENV', 'EXECUTOR_KINDS', 'make_executor', 'run_node', 'shut_down']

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
            from rclpy.experimental import EventsExecutor
        except ImportError:
            chosen = 'single'
        else:
            return EventsExecutor(context=context)
    return SingleThreadedExecutor(context=context)


def run_node(prog: str, make_node: Callable[[], N], spin: Callable[[N, Executor], None],
             errors: tuple[type[BaseException], ...],
             args: Sequence[str] | None = None) -> int:
    """The ``main`` of a node executable: init rclpy, build the node, ``spin(node, executor)``
    on :func:`make_executor`, and always shut down.

    Returns 0, or 2 after one line ``<prog>: error: ...`` on stderr for an exception of
    ``errors`` (a bad value, a wrongly typed parameter). Ctrl-C ends it quietly.
    """
    rclpy.init(args=args)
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
        shut_down(node, executor)
    return code


def shut_down(node: Node | None, executor: Executor | None = None) -> None:
    """The end of every executable: the executor (if any), then the node, then rclpy."""
    if executor is not None:
        executor.shutdown(timeout_sec=1.0)
    if node is not None:
        node.destroy_node()
    rclpy.try_shutdown()
