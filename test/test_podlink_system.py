"""The pod transport's names for what a node waits for (formation_ros.podlink), on real DDS in this process.

A node of a pod with the pod transport reads its states from the positioning broadcast and the index arrays from
the pods' ``PodIndices``: when its step stalls, its health report must name those topics (the ones a user can
``ros2 topic echo``), not ``/uavN/odom`` or ``/uavN/fdi/index``, which carry nothing in such a flight.
"""

from __future__ import annotations

import pytest
import rclpy
from rclpy.context import Context

from formation_msgs.msg import FdiIndexArray, PodIndices
from formation_ros import names, podlink, qos, shared
from formation_ros.node import FormationNode

pytestmark = pytest.mark.system


def test_a_pod_node_names_the_topics_that_carry_its_inputs():
    context = Context()
    rclpy.init(context=context)
    hub = shared.SharedSubscriptions("podlink_test", lambda name, **kw: FormationNode(name, context=context, **kw))
    shared.install(hub)
    nodes = []
    try:
        link = podlink.PodLink("podA", ("podA", "podB"), hub.ensure_node())
        podlink.install(link)
        node = FormationNode("uav_monitor", namespace="/uav1", context=context)
        nodes = [node, hub.node]
        node.pub(FdiIndexArray, names.fdi_index_topic(1), qos.STREAM)  # its own: batched by the pod
        assert node.input_topic("odom", 3) == names.STATES
        assert node.input_topic("fdi_index", 1) == "/pods/podA/fdi/index"
        assert node.input_topic("fdi_index", 7) == "/pods/*/fdi/index"  # not heard from yet: any pod's
        link.on_peer("podB", PodIndices(pod="podB", arrays=[FdiIndexArray(owner_id=7)]))
        assert node.input_topic("fdi_index", 7) == "/pods/podB/fdi/index"
        assert node.input_topic("adjacency", 1) == "/uav1/adjacency"  # not batched: its own topic
    finally:
        shared.install(None)
        podlink.install(None)
        for n in nodes:
            n.destroy_node()
        context.try_shutdown()


def test_without_the_pod_transport_the_inputs_are_the_uav_topics():
    context = Context()
    rclpy.init(context=context)
    node = FormationNode("uav_agent", namespace="/uav2", context=context)
    try:
        assert node.input_topic("odom", 3) == "/uav3/odom"
        assert node.input_topic("fdi_index", 2) == "/uav2/fdi/index"
    finally:
        node.destroy_node()
        context.try_shutdown()
