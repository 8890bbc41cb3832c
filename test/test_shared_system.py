"""One reader per topic for the nodes of a process (formation_ros.shared), on real DDS.

A publisher process sends numbered samples on a transient-local stream; nodes in the pytest process
subscribe through one hub.  Each node gets every sample once and in order, the hub holds the only
reader, a node that joins late gets the writer's history first (as its own reader would), and a
node that leaves stops nothing for the others.
"""

from __future__ import annotations

import sys
import time

import pytest
import rclpy
from rclpy.context import Context

from formation_msgs.msg import LockstepAck
from formation_ros import qos, shared
from formation_ros.executor import LeanExecutor
from formation_ros.node import FormationNode
from ros_process import RosProcessError

pytestmark = pytest.mark.system

TOPIC = "/shared_test/acks"
PUBLISHER = f"""
import time, rclpy
from rclpy.node import Node
from formation_msgs.msg import LockstepAck
from formation_ros import qos
rclpy.init()
node = Node("shared_test_writer")
pub = node.create_publisher(LockstepAck, "{TOPIC}", qos.STREAM)
step = 0
while rclpy.ok():
    if pub.get_subscription_count() > 0:
        pub.publish(LockstepAck(participant="writer", step=step))
        step += 1
    time.sleep(0.02)
"""


CONVERTED: list[int] = []  # every conversion the probes asked for and were not given a pod's result for


def _step_of(msg) -> int:
    CONVERTED.append(msg.step)
    return msg.step


class Probe(FormationNode):
    def __init__(self, name: str, context):
        super().__init__(name, context=context)
        self.steps: list[int] = []
        # a conversion made once for the pod (formation_ros.shared.once), as a monitor converts its arrays
        self.reader = self.sub(LockstepAck, TOPIC, lambda m: self.steps.append(shared.once(self.shared, _step_of, m)),
                               qos.STREAM)


def test_the_nodes_of_a_process_share_one_reader_and_each_gets_every_sample_in_order(ros_process):
    writer = ros_process([sys.executable, "-c", PUBLISHER], log_name="writer")
    context = Context()
    rclpy.init(context=context)
    hub = shared.SharedSubscriptions("process_test", lambda name, **kw: FormationNode(name, context=context, **kw))
    shared.install(hub)
    executor = LeanExecutor(context=context)
    nodes = []
    try:
        a, b = Probe("probe_a", context), Probe("probe_b", context)
        shared.install(None)  # as run_node does once its nodes are made: they keep their hub
        nodes = [a, b, hub.node]
        for n in nodes:
            executor.add_node(n)

        def spin_until(cond, what, timeout_s=30.0):
            deadline = time.monotonic() + timeout_s
            while not cond():
                writer.check_alive()
                if time.monotonic() > deadline:
                    raise RosProcessError(f"timed out after {timeout_s} s waiting for {what}")
                executor.spin_once(timeout_sec=0.05)

        spin_until(lambda: len(a.steps) >= 20 and len(b.steps) >= 20, "20 samples in each node")
        assert len(list(hub.node.subscriptions)) == 1 and not list(a.subscriptions) and not list(b.subscriptions)
        assert a.steps[:20] == b.steps[:20] == list(range(a.steps[0], a.steps[0] + 20))
        assert a.reader.get_publisher_count() == 1
        # one conversion a sample for the two nodes, not one each
        assert sorted(CONVERTED) == sorted(set(a.steps) | set(b.steps)) and a.shared is b.shared is hub

        shared.install(hub)
        late = Probe("probe_late", context)  # joins with the writer's history in the hub
        nodes.append(late)
        executor.add_node(late)
        spin_until(lambda: len(late.steps) >= len(a.steps[:30]) + 5 and len(a.steps) >= 30, "the late node")
        assert late.steps[:30] == a.steps[:30], "the history first, in order, then the stream without a gap"
        assert late.steps == sorted(set(late.steps)) == list(range(late.steps[0], late.steps[-1] + 1))
        assert len(list(hub.node.subscriptions)) == 1

        a.destroy_subscription(a.reader)  # one leaves: the others go on
        n_a, n_b = len(a.steps), len(b.steps)
        spin_until(lambda: len(b.steps) >= n_b + 10, "b after a left")
        assert len(a.steps) == n_a and len(list(hub.node.subscriptions)) == 1
        assert b.health.counters["callbacks"] == len(b.steps)
        b.destroy_subscription(b.reader)
        late.destroy_subscription(late.reader)
        assert list(hub.node.subscriptions) == []  # the last user gone, the reader goes
    finally:
        shared.install(None)
        executor.shutdown()
        for n in nodes:
            n.destroy_node()
        context.try_shutdown()
