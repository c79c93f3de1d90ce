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
from typing import Any

from rclpy.executors import Executor, SingleThreadedExecutor

__all__ = ['EXECUTOR_ENV', 'EXECUTOR_KINDS', 'make_executor']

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
