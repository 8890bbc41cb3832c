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


CLOCK_WRITER = """
import time, rclpy
from rclpy.node import Node
from rosgraph_msgs.msg import Clock
from formation_ros import qos
rclpy.init()
node = Node("clock_test_writer")
pub = node.create_publisher(Clock, "/clock", qos.CLOCK)
k = 0
while rclpy.ok():
    k += 1
    msg = Clock()
    msg.clock.sec, msg.clock.nanosec = divmod(k * 50_000_000, 1_000_000_000)
    pub.publish(msg)
    print(pub.get_subscription_count(), flush=True)
    time.sleep(0.02)
"""


@pytest.mark.lockstep
def test_the_nodes_of_a_process_read_one_clock_and_each_node_s_time_follows_it(ros_process):
    """A pod's nodes on sim time had a /clock reader each (100 samples a step at 100 UAVs); after share_clock
    one node's time source reads it and sets every clock, and each node's time and timers on its clock follow."""
    from rclpy.parameter import Parameter

    from formation_ros.node import share_clock

    writer = ros_process([sys.executable, "-c", CLOCK_WRITER], log_name="clock_writer")
    context = Context()
    rclpy.init(context=context)
    executor = LeanExecutor(context=context)
    on_sim_time = [Parameter("use_sim_time", value=True)]
    nodes = [FormationNode(f"clock_probe_{i}", context=context, parameter_overrides=on_sim_time) for i in range(3)]
    wall = FormationNode("clock_probe_wall", context=context)  # on the wall clock: left as it is
    try:
        assert share_clock([*nodes, wall]) == 2
        assert [len(list(n.subscriptions)) for n in [*nodes, wall]] == [1, 0, 0, 0]  # the first node's reader
        ticks = []
        nodes[2].create_timer(0.2, lambda: ticks.append(nodes[2].get_clock().now().nanoseconds))
        for n in [*nodes, wall]:
            executor.add_node(n)
        deadline = time.monotonic() + 30
        while len(ticks) < 3:
            writer.check_alive()
            assert time.monotonic() < deadline, "no tick of a timer on the sim clock of a node that gave its reader up"
            executor.spin_once(timeout_sec=0.05)
        times = [n.get_clock().now().nanoseconds for n in nodes]
        assert times[0] > 0 and times == [times[0]] * 3 and times[0] % 50_000_000 == 0
        assert wall.get_clock().now().nanoseconds > 1_000_000_000 * 1_000_000  # the wall clock, not /clock
        assert ticks == sorted(ticks) and all(t % 50_000_000 == 0 for t in ticks)
        assert writer.log_text().split()[-1] == "1"  # the writer sees one reader of the process
    finally:
        executor.shutdown()
        for n in [*nodes, wall]:
            n.destroy_node()
        context.try_shutdown()
