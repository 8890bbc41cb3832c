"""The lean executor (formation_ros.executor) serves what it polls apart: services and QoS event handlers."""

from __future__ import annotations

import time

import pytest
import rclpy
from rclpy.context import Context
from rclpy.node import Node

from formation_ros.executor import SLOW_POLL_S, LeanExecutor

pytestmark = pytest.mark.system


def test_a_node_of_services_only_is_served_and_spin_once_keeps_its_timeout(ros_node):
    """A bare rclpy node has only its parameter services: the lean executor's main wait set is then empty
    (rcl refuses to wait on one), so it sleeps to the next poll instead, and the services are answered from
    another participant within a poll or two."""
    from rcl_interfaces.srv import GetParameters

    ctx = Context()
    rclpy.init(context=ctx)
    node = Node("lean_probe", context=ctx)
    node.declare_parameter("answer", 42)
    executor = LeanExecutor(context=ctx)
    executor.add_node(node)
    try:
        t0 = time.monotonic()
        executor.spin_once(timeout_sec=1.0)
        assert time.monotonic() - t0 <= SLOW_POLL_S + 0.1  # capped at the next poll, not an error
        client = ros_node.node.create_client(GetParameters, "/lean_probe/get_parameters")
        deadline = time.monotonic() + 20
        while not client.service_is_ready():
            assert time.monotonic() < deadline, "the service never showed in the graph"
            executor.spin_once(timeout_sec=0.05)
            ros_node.executor.spin_once(timeout_sec=0.05)
        future = client.call_async(GetParameters.Request(names=["answer"]))
        asked = time.monotonic()
        while not future.done():
            assert time.monotonic() - asked < 5.0, "the request was never answered"
            executor.spin_once(timeout_sec=0.05)
            ros_node.executor.spin_once(timeout_sec=0.01)
        assert future.result().values[0].integer_value == 42
    finally:
        node.destroy_node()
        rclpy.shutdown(context=ctx)
