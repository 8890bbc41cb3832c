"""``uav_agent``: one UAV's consensus controller as an rclpy node (namespace ``/uavN``).

Subscribes to its own and its current neighbours' ``/uavN/odom`` and to its own
``/uavN/adjacency``; publishes ``/uavN/cmd_vel`` (``geometry_msgs/TwistStamped``:
``linear.x = v_c``, ``angular.z = omega_c``).  On an adjacency update it
re-subscribes and rebuilds its Laplacian row.  It never reads another UAV's
adjacency or any ground truth.  The command is
:meth:`uav_agent.consensus.AgentCore.command`, the function the in-process
simulation calls.

Lockstep (default): the command of step ``k`` is computed once the odometry of
step ``k`` of every UAV it needs is in, and once it knows the adjacency its
monitor held at the end of step ``k - 1`` (from the monitor's ``fdi/index`` of
step ``k - 1``, which carries the topology epoch).  Real time: a timer on the
ROS clock uses the latest data (zero-order hold).
"""

from __future__ import annotations

from typing import Optional

from diagnostic_msgs.msg import DiagnosticArray
from geometry_msgs.msg import TwistStamped
from nav_msgs.msg import Odometry
from rclpy.clock import Clock, ClockType
from rclpy.parameter import Parameter

from formation_msgs.msg import Adjacency, FdiIndexArray, LockstepAck
from uav_agent.consensus import AgentCore
from uav_agent.reference import step_time
from uav_agent.ros_common import (FormationNode, OdometryInbox, grid_step, DIAGNOSTICS, LOCKSTEP_DEAD, LOCKSTEP_READY, BadMessage, Health, ParameterError,
                                  adjacency_topic, agent_name, cmd_topic, declare, declare_formation,
                                  fdi_index_topic, monitor_name, odom_topic, parse_id_list, qos,
                                  run_node, set_stamp)


class AgentNode(FormationNode):
    def __init__(self) -> None:
        super().__init__("uav_agent")
        self.p = declare_formation(self)
        self.uav = declare(self, "uav_id", Parameter.Type.INTEGER, "this agent's UAV id", lo=1, hi=255)
        if self.uav not in self.p.ids:
            raise ParameterError(f"parameter 'uav_id': got {self.uav}; allowed: one of uav_ids {list(self.p.ids)}")
        row = parse_id_list(declare(self, "receive_from", Parameter.Type.STRING,
                                    "initial receive-from set N_i, ids separated by commas"), "receive_from",
                            [u for u in self.p.ids if u != self.uav])
        self.core = AgentCore(self.uav, row, self.p.reference, self.p.gains, self.p.vehicle)
        self.name_ = agent_name(self.uav)
        self.health = Health(self.name_)
        self.wall = Clock(clock_type=ClockType.STEADY_TIME)

        self.cmd_pub = self.pub(TwistStamped, cmd_topic(self.uav), qos("stream"))
        self.ready_pub = self.pub(LockstepAck, LOCKSTEP_READY, qos("events"))
        self.diag_pub = self.pub(DiagnosticArray, DIAGNOSTICS, 10)
        self.sub(Adjacency, adjacency_topic(self.uav), self.on_adjacency, qos("latched"))
        self.sub(FdiIndexArray, fdi_index_topic(self.uav), self.on_monitor, qos("stream"))
        self.sub(LockstepAck, LOCKSTEP_DEAD, self.on_dead, qos("events"))
        self.odom_subs: dict[int, object] = {}
        self.inbox = OdometryInbox(self.p.dt_s, self.health)
        self.adjacency: dict[int, list[int]] = {}     # epoch -> receive-from row
        self.monitor_epoch: dict[int, int] = {}       # step -> epoch of the monitor's entries
        self.monitor_lost = False
        self.k = 0
        self.ready = False
        self.resubscribe()
        self.create_timer(0.1, self.check_ready, clock=self.wall)
        self.create_timer(1.0, self.publish_health, clock=self.wall)
        if self.p.mode == "realtime":
            self.create_timer(self.p.dt_s, self.realtime_tick)

    # -- subscriptions ----------------------------------------------------------------------
    def resubscribe(self) -> None:
        """Subscribe to the odometry of itself and its current neighbours, and only those."""
        need = set(self.core.needed())
        for u in list(self.odom_subs):
            if u not in need:
                self.destroy_subscription(self.odom_subs.pop(u))
        for u in sorted(need - set(self.odom_subs)):
            self.odom_subs[u] = self.sub(
                Odometry, odom_topic(u), lambda msg, u=u: self.on_odom(u, msg), qos("resubscribe"))
        self.health.values["neighbours"] = ",".join(map(str, self.core.neighbours))

    def on_odom(self, uav: int, msg: Odometry) -> None:
        if self.inbox.add(uav, msg, self.k):
            self.try_steps()

    def on_adjacency(self, msg: Adjacency) -> None:
        if msg.uav_id != self.uav:
            self.health.drop("adjacency", f"adjacency for UAV {msg.uav_id} on /uav{self.uav}/adjacency")
            return
        row = [int(j) for j in msg.receive_from]
        if any(j == self.uav or j not in self.p.ids for j in row):
            self.health.drop("adjacency", f"adjacency row {row} has unknown ids")
            return
        self.adjacency[int(msg.epoch)] = row
        if self.p.mode == "realtime":
            self.adopt(int(msg.epoch))
        self.try_steps()

    def on_monitor(self, msg: FdiIndexArray) -> None:
        if msg.owner_id != self.uav:
            self.health.drop("fdi_index", f"index array of monitor {msg.owner_id} on this UAV's topic")
            return
        try:
            k = grid_step(msg.header.stamp, self.p.dt_s)
        except BadMessage as exc:
            self.health.drop("fdi_index", str(exc))
            return
        self.monitor_epoch[k] = int(msg.epoch)
        self.try_steps()

    def on_dead(self, msg: LockstepAck) -> None:
        if msg.participant == monitor_name(self.uav) and not self.monitor_lost:
            self.monitor_lost = True
            self.get_logger().warn(f"monitor {msg.participant} lost at step {msg.step}: keeping the current graph")
            self.try_steps()

    def adopt(self, epoch: int) -> None:
        if epoch > self.core.epoch and epoch in self.adjacency:
            if self.core.set_neighbours(self.adjacency[epoch], epoch):
                self.get_logger().info(f"adjacency epoch {epoch}: receive from {list(self.core.neighbours)}")
                self.resubscribe()

    # -- control --------------------------------------------------------------------------------
    def try_steps(self) -> None:
        """Lockstep: compute every step whose inputs are complete, in order."""
        if self.p.mode != "lockstep":
            return
        while True:
            k = self.k
            if k > 0 and not self.monitor_lost:
                epoch = self.monitor_epoch.get(k - 1)
                if epoch is None:
                    return
                if epoch > self.core.epoch:
                    if epoch not in self.adjacency:
                        return
                    self.adopt(epoch)
            states = self.inbox.step(self.core.needed(), k)
            if states is None:
                return
            self.publish_command(step_time(k, self.p.dt_s), states)
            self.k += 1
            self.inbox.prune(self.k)
            self.monitor_epoch.pop(k - 1, None)

    def realtime_tick(self) -> None:
        if not self.inbox.latest:
            return
        states = {u: self.inbox.latest[u][1] for u in self.core.needed() if u in self.inbox.latest}
        if len(states) < len(self.core.needed()):
            self.health.count("waiting_for_odometry")
            return
        k = max(self.inbox.latest[u][0] for u in states)
        self.publish_command(step_time(k, self.p.dt_s), states)

    def publish_command(self, t_s: float, states: dict) -> None:
        u = self.core.command(t_s, states)
        msg = TwistStamped()
        set_stamp(msg.header.stamp, t_s)
        msg.header.frame_id = f"uav{self.uav}/base_link"
        msg.twist.linear.x, msg.twist.angular.z = float(u[0]), float(u[1])
        self.cmd_pub.publish(msg)
        self.health.count("commands")

    # -- housekeeping ------------------------------------------------------------------------------
    def check_ready(self) -> None:
        if self.ready:
            return
        subs = list(self.odom_subs.values())
        if all(s.get_publisher_count() > 0 for s in subs):
            self.ready = True
            self.ready_pub.publish(LockstepAck(participant=self.name_, step=0))
            self.get_logger().info(f"ready: receive from {list(self.core.neighbours)}, mode {self.p.mode}")

    def waiting_for(self) -> list[str]:
        """Lockstep: the inputs step ``k`` still lacks."""
        k = self.k
        out = [f"/uav{u}/odom" for u in self.inbox.missing(self.core.needed(), k)]
        if k > 0 and not self.monitor_lost:
            epoch = self.monitor_epoch.get(k - 1)
            if epoch is None:
                out.append(f"/uav{self.uav}/fdi/index")
            elif epoch > self.core.epoch and epoch not in self.adjacency:
                out.append(f"/uav{self.uav}/adjacency")
        return out

    def publish_health(self) -> None:
        if self.p.mode == "lockstep" and self.ready:  # the simulator logs whom it waits for; this, for what
            self.health.note_progress(self.k, self.waiting_for)
        self.health.values.update(step=str(self.k), epoch=str(self.core.epoch))
        self.diag_pub.publish(self.health.to_msg(self.get_clock().now().to_msg()))


def main(args: Optional[list[str]] = None) -> int:
    return run_node(AgentNode, args)


if __name__ == "__main__":
    raise SystemExit(main())
