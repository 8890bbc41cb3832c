"""The pod transport's names for what a node waits for (formation_ros.podlink), on real DDS in this process.

A node of a pod with the pod transport reads its states from the positioning broadcast and the index arrays from
the pods' ``PodIndices``: when its step stalls, its health report must name those topics (the ones a user can
``ros2 topic echo``), not ``/uavN/odom`` or ``/uavN/fdi/index``, which carry nothing in such a flight.
"""

from __future__ import annotations

import pytest
import rclpy
from rclpy.context import Context

from formation_core.fdi.indices import IndexArray, IndexEntry
from formation_msgs.msg import FdiIndexArray
from formation_ros import conversions as cv
from formation_ros import names, podlink, qos, shared
from formation_ros.node import FormationNode

pytestmark = pytest.mark.system


@pytest.fixture
def pod():
    """A pod ``podA`` of a flight of pods ``podA`` and ``podB`` in this process: ``(link, hub node, make)``,
    ``make(name, namespace)`` a node of the pod; everything is destroyed after the test."""
    context = Context()
    rclpy.init(context=context)
    hub = shared.SharedSubscriptions("podlink_test", lambda name, **kw: FormationNode(name, context=context, **kw))
    shared.install(hub)
    nodes = []

    def make(name: str, namespace: str) -> FormationNode:
        nodes.append(FormationNode(name, namespace=namespace, context=context))
        return nodes[-1]

    try:
        link = podlink.PodLink("podA", ("podA", "podB"), hub.ensure_node())
        nodes.append(hub.node)
        podlink.install(link)
        yield link, hub.node, make
    finally:
        shared.install(None)
        podlink.install(None)
        for n in nodes:
            n.destroy_node()
        context.try_shutdown()


def test_a_pod_node_names_the_topics_that_carry_its_inputs(pod):
    link, _hub, make = pod
    node = make("uav_monitor", "/uav1")
    node.pub(FdiIndexArray, names.fdi_index_topic(1), qos.STREAM)  # its own: batched by the pod
    assert node.input_topic("odom", 3) == names.STATES
    assert node.input_topic("fdi_index", 1) == "/pods/podA/fdi/index"
    assert node.input_topic("fdi_index", 7) == "/pods/*/fdi/index"  # not heard from yet: any pod's
    link.on_peer("podB", cv.pod_indices_msg("podB", [IndexArray(7, 0, "residual", 0.0, ())]))
    assert node.input_topic("fdi_index", 7) == "/pods/podB/fdi/index"
    assert node.input_topic("adjacency", 1) == "/uav1/adjacency"  # not batched: its own topic


def test_a_pod_hands_an_index_array_as_the_core_s_value_and_drops_a_malformed_pod_message(pod):
    link, hub, make = pod
    monitor, agent = make("fdi_monitor", "/uav1"), make("uav_agent", "/uav1")
    out = monitor.index_arrays_pub()
    values, messages, peers = [], [], []
    agent.index_arrays_sub(names.fdi_index_topic(1), values.append)
    agent.sub(FdiIndexArray, names.fdi_index_topic(1), messages.append, qos.STREAM)  # a plain reader
    monitor.index_arrays_sub(names.fdi_index_topic(7), peers.append)
    own = IndexArray(1, 2, "residual", 0.5, (IndexEntry(1, (1, 2), 1.5, 0.75, 0.5, True, 0.05),), receive_from=(2,))
    out.publish(own)
    link.flush()  # the pod's wake-up: delivered inside the pod, then sent
    assert values == [own] and values[0] is own  # the very value: nothing converted inside the pod
    assert [cv.index_array_of(m) for m in messages] == [own]
    assert link.sent == {"commands": 0, "arrays": 1, "messages": 2}
    later = IndexArray(1, 2, "residual", 0.55, ())
    monitor.pub(FdiIndexArray, names.FDI_INDEX, qos.STREAM).publish(cv.index_array_msg(later))  # a plain writer
    link.flush()
    assert values == [own, later] and cv.index_array_of(messages[-1]) == later

    peer = IndexArray(7, 2, "residual", 0.5, ())
    link.on_peer("podB", cv.pod_indices_msg("podB", [peer]))
    assert peers == [peer]
    bad = cv.pod_indices_msg("podB", [peer])
    bad.epochs = []  # one field short: the whole message is dropped
    link.on_peer("podB", bad)
    link.on_peer("podB", cv.pod_indices_msg("podB", [own, peer]))  # claims this pod's monitor 1: that array only
    assert hub.health.counters.get("dropped_pod_indices") == 1 and hub.health.counters.get("dropped_pod_array") == 1
    assert peers == [peer, peer] and values == [own, later]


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


def test_a_pod_hands_a_command_as_its_value_and_sends_its_answers_flat(pod):
    from geometry_msgs.msg import TwistStamped
    from rclpy.serialization import deserialize_message, serialize_message

    from formation_msgs.msg import PodAnswers

    link, _hub, make = pod
    agent, monitor = make("uav_agent", "/uav3"), make("fdi_monitor", "/uav3")
    sent = []
    publish = link.cmd_pub.publish
    link.cmd_pub.publish = lambda msg: (sent.append(serialize_message(msg)), publish(msg))  # what goes on the wire
    values, messages = [], []
    monitor.sub(TwistStamped, names.cmd_topic(3), messages.append, qos.STREAM)  # a plain reader, in the pod
    link.subscribe(names.cmd_topic(3), values.append)
    command = cv.Command(3, 12.35)  # posted unfilled, filled before the pod sends (uav_agent.node.CommandBatch)
    agent.commands_pub().publish(command)
    command.fill((4.25, -0.125))
    arrays = [IndexArray(3, 0, "conformance", 12.35, ())]
    monitor.index_arrays_pub().publish(arrays[0])
    link.flush()
    assert values == [command] and values[0] is command  # the very value inside the pod
    assert [(cv.stamp_s(m.header.stamp), m.header.frame_id, m.twist.linear.x, m.twist.angular.z)
            for m in messages] == [(12.35, "uav3/base_link", 4.25, -0.125)]
    got = cv.pod_answers_of(deserialize_message(sent[-1], PodAnswers))
    assert got.commands == [(3, 12_350_000_000, 4.25, -0.125)] and got.monitors == [(3, 12_350_000_000)]
    agent.pub(TwistStamped, names.CMD_VEL, qos.STREAM).publish(cv.command_msg(3, (1.0, 0.5), 12.4))  # a plain writer
    link.flush()
    assert values[-1] == cv.Command(3, 12.4, 1.0, 0.5)
    assert cv.pod_answers_of(deserialize_message(sent[-1], PodAnswers)).commands == [(3, 12_400_000_000, 1.0, 0.5)]
    assert link.sent["commands"] == 2
