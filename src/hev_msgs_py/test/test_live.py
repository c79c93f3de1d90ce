"""Live: a PlantState and a latched plan cross a real topic (Fast DDS) in one process.

Own ROS_DOMAIN_ID (number 77, shifted per run: hev_msgs_py.domains), localhost discovery, a
namespace unique to this run, bounded waits, clean shutdown (destroy nodes, rclpy.try_shutdown
on an own context).
"""

from __future__ import annotations

import os
import time
from collections.abc import Callable, Iterator
from typing import Any

import pytest
from conftest import TEST_DOMAIN_ID, sample_plan, sample_state

rclpy = pytest.importorskip('rclpy')

from rclpy.context import Context  # noqa: E402
from rclpy.executors import SingleThreadedExecutor  # noqa: E402
from rclpy.node import Node  # noqa: E402
from std_msgs.msg import Float64MultiArray  # noqa: E402

from hev_msgs_py.convert import from_msg, to_msg  # noqa: E402
from hev_msgs_py.qos import qos_for  # noqa: E402
from hev_msgs_py.schemas import PlannedTrajectory, PlantState  # noqa: E402
from hev_msgs_py.topics import Topics  # noqa: E402

WAIT_S = 15.0


@pytest.fixture
def ros(ros_env: int) -> Iterator[tuple[Context, SingleThreadedExecutor, list[Node]]]:
    ctx = Context()
    rclpy.init(context=ctx, domain_id=ros_env)
    executor = SingleThreadedExecutor(context=ctx)
    nodes: list[Node] = []
    try:
        yield ctx, executor, nodes
    finally:
        executor.shutdown(timeout_sec=1.0)
        for node in nodes:
            node.destroy_node()
        rclpy.try_shutdown(context=ctx)


def _spin_until(executor: SingleThreadedExecutor, done: Callable[[], bool],
                tick: Callable[[], None] | None = None) -> None:
    deadline = time.monotonic() + WAIT_S
    while not done() and time.monotonic() < deadline:
        if tick is not None:
            tick()
        executor.spin_once(timeout_sec=0.05)


def _topics() -> Topics:
    return Topics(f'/hev_msgs_test_{os.getpid()}')


def test_plant_state_over_a_topic(ros: Any) -> None:
    ctx, executor, nodes = ros
    assert ctx.get_domain_id() == TEST_DOMAIN_ID
    topics = _topics()
    pub_node = Node('hev_msgs_test_pub', context=ctx)
    sub_node = Node('hev_msgs_test_sub', context=ctx)
    nodes += [pub_node, sub_node]
    got: list[PlantState] = []
    sub_node.create_subscription(
        Float64MultiArray, topics.state, lambda m: got.append(from_msg(m, PlantState)),
        qos_for('state'),
    )
    pub = pub_node.create_publisher(Float64MultiArray, topics.state, qos_for('state'))
    executor.add_node(pub_node)
    executor.add_node(sub_node)
    state = sample_state()
    last = [0.0]

    def publish() -> None:  # volatile: repeat until discovery has matched the endpoints
        now = time.monotonic()
        if now - last[0] > 0.1:
            pub.publish(to_msg(state))
            last[0] = now

    _spin_until(executor, lambda: bool(got), publish)
    assert got, f'no PlantState on {topics.state} within {WAIT_S} s'
    assert got[0] == state


def test_plan_is_latched_for_a_late_subscriber(ros: Any) -> None:
    ctx, executor, nodes = ros
    topics = _topics()
    pub_node = Node('hev_msgs_test_planner', context=ctx)
    nodes.append(pub_node)
    pub = pub_node.create_publisher(Float64MultiArray, topics.plan, qos_for('plan'))
    plan = sample_plan(30)
    pub.publish(to_msg(plan))  # once, before anyone listens
    sub_node = Node('hev_msgs_test_late', context=ctx)
    nodes.append(sub_node)
    got: list[PlannedTrajectory] = []
    sub_node.create_subscription(
        Float64MultiArray, topics.plan, lambda m: got.append(from_msg(m, PlannedTrajectory)),
        qos_for('plan'),
    )
    executor.add_node(pub_node)
    executor.add_node(sub_node)
    _spin_until(executor, lambda: bool(got))
    assert got, f'latched plan not delivered on {topics.plan} within {WAIT_S} s'
    assert got[0] == plan and len(got) == 1
