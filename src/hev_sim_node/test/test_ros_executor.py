"""The executor the nodes spin: events by default, single on request, a clear error else."""

from __future__ import annotations

import pytest
import rclpy
from rclpy.context import Context
from rclpy.executors import SingleThreadedExecutor

from hev_sim_node.plant.ros_executor import EXECUTOR_ENV, make_executor


@pytest.fixture()
def context():
    ctx = Context()
    rclpy.init(context=ctx)      # a context only: no node, no participant, no traffic
    try:
        yield ctx
    finally:
        rclpy.try_shutdown(context=ctx)


def test_default_is_the_events_executor(monkeypatch, context):
    monkeypatch.delenv(EXECUTOR_ENV, raising=False)
    ex = make_executor(context)
    assert type(ex).__name__ == 'EventsExecutor'
    ex.shutdown()


def test_environment_selects_the_single_threaded_executor(monkeypatch, context):
    monkeypatch.setenv(EXECUTOR_ENV, 'single')
    ex = make_executor(context)
    assert isinstance(ex, SingleThreadedExecutor)
    ex.shutdown()


def test_unknown_kind_names_the_variable_and_value(monkeypatch):
    monkeypatch.setenv(EXECUTOR_ENV, 'turbo')
    with pytest.raises(ValueError, match=r"HEV_ROS_EXECUTOR = 'turbo': use one of events, single"):
        make_executor()
