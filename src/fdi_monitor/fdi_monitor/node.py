"""``fdi_monitor``: one UAV's failure detection and isolation monitor as an rclpy node (namespace ``/uavN``).

Observes every UAV's ``/uavN/odom`` broadcast, publishes its indices on
``/uavN/fdi/index`` (``formation_msgs/FdiIndexArray``, one message a step), reads
the other monitors' indices (the shared flags), and on an isolation publishes
``/uavN/adjacency`` (latched: reliable, transient local) with the new
receive-from row, the re-designed stability margin and the failed ids, and a
``formation_msgs/FailureReport`` on ``/uavN/fdi/failure``.  The decisions are
:meth:`fdi_monitor.monitor.MonitorCore.step`, what the in-process simulation calls.

Lockstep: step ``k`` is processed once the odometry of step ``k`` of every UAV
and the index arrays of step ``k - 1`` of every live monitor are in; then the
index array of step ``k`` is its answer to the simulator.
"""

from __future__ import annotations

from typing import Optional

import numpy as np
from builtin_interfaces.msg import Time
from diagnostic_msgs.msg import DiagnosticArray
from nav_msgs.msg import Odometry
from rclpy.clock import Clock, ClockType
from rclpy.parameter import Parameter

from fdi_monitor.indices import METHODS, IndexEntry
from fdi_monitor.monitor import FdiConfig, Isolation, MonitorCore
from fdi_monitor.thresholds import MODELS, load_table
from formation_msgs.msg import Adjacency, FailureReport, FdiIndex, FdiIndexArray, LockstepAck
from uav_agent.reference import step_time
from uav_agent.ros_common import (FormationNode, OdometryInbox, grid_step, DIAGNOSTICS, LOCKSTEP_DEAD, LOCKSTEP_READY, BadMessage, Health,
                                  ParameterError, adjacency_topic, declare, declare_formation, failure_topic,
                                  fdi_index_topic, monitor_name, odom_topic, parse_graph, qos,
                                  run_node, set_stamp)
from uav_agent.validate import ConfigError


def entries_to_msg(msg: FdiIndexArray, owner: int, epoch: int, method: str, t_s: float,
                   entries: tuple[IndexEntry, ...]) -> FdiIndexArray:
    """One monitor's entries of one step as ``formation_msgs/FdiIndexArray``."""
    set_stamp(msg.header.stamp, t_s)
    msg.header.frame_id = "world"
    msg.owner_id, msg.epoch, msg.method = owner, epoch, method
    out = []
    for e in entries:
        m = FdiIndex()
        m.header = msg.header
        m.owner_id, m.member_ids = e.owner, list(e.members)
        m.value_m, m.normalised_m, m.threshold_m = e.value_m, e.normalised_m, e.threshold_m
        m.over_threshold, m.seconds_over_s = bool(e.over), e.seconds_over_s
        out.append(m)
    msg.indices = out
    return msg


def entries_of(msg) -> tuple[IndexEntry, ...]:
    """The entries of an ``FdiIndexArray`` (an rclpy or a rosbags message); raises BadMessage."""
    out = []
    for m in msg.indices:
        vals = (m.value_m, m.normalised_m, m.threshold_m, m.seconds_over_s)
        if not all(np.isfinite(v) for v in vals):
            raise BadMessage(f"non-finite index values {vals}")
        out.append(IndexEntry(owner=int(m.owner_id), members=tuple(int(u) for u in m.member_ids),
                              value_m=float(m.value_m), normalised_m=float(m.normalised_m),
                              threshold_m=float(m.threshold_m), over=bool(m.over_threshold),
                              seconds_over_s=float(m.seconds_over_s)))
    return tuple(out)


class MonitorNode(FormationNode):
    def __init__(self) -> None:
        super().__init__("fdi_monitor")
        self.p = declare_formation(self)
        ids = self.p.ids
        self.uav = declare(self, "uav_id", Parameter.Type.INTEGER, "the monitored UAV's id", lo=1, hi=255)
        if self.uav not in ids:
            raise ParameterError(f"parameter 'uav_id': got {self.uav}; allowed: one of uav_ids {list(ids)}")
        rows = parse_graph(declare(self, "graph", Parameter.Type.STRING,
                                   "the initial receive-from sets of all UAVs, 'i:j,k' separated by spaces"),
                           "graph", ids)
        enabled = declare(self, "fdi.enabled", True, "isolate failed UAVs (false: only compute the indices)")
        method = declare(self, "fdi.method", "residual", "index method", choices=METHODS)
        model = declare(self, "fdi.threshold_model", "scheduled", "threshold model", choices=MODELS)
        settle = declare(self, "fdi.settle_s", 10.0, "manoeuvre settle time after a turn [s]", lo=0.0, hi=1e4)
        path = declare(self, "fdi.thresholds_file", Parameter.Type.STRING,
                       "threshold table written by scripts/formation calibrate (YAML)")
        try:
            table = load_table(path, method, model, ids, settle)
        except ConfigError as exc:
            raise ParameterError(f"parameter 'fdi.thresholds_file': {exc}") from None
        config = FdiConfig(enabled=enabled, method=method,
                           buffer_s=declare(self, "fdi.buffer_s", 5.0, "T_buffer [s]", lo=1e-3, hi=1e4),
                           detect_range_m=declare(self, "fdi.detect_range_m", 20.0,
                                                  "detection range R of Eq. 32 [m]", lo=1e-3, hi=1e6),
                           thresholds=table)
        self.core = MonitorCore(self.uav, rows, self.p.reference, config, self.p.vehicle, self.p.gains,
                                self.p.dt_s, self.p.substeps)
        self.name_ = monitor_name(self.uav)
        self.health = Health(self.name_)
        self.wall = Clock(clock_type=ClockType.STEADY_TIME)

        self.index_pub = self.pub(FdiIndexArray, fdi_index_topic(self.uav), qos("stream"))
        self.adj_pub = self.pub(Adjacency, adjacency_topic(self.uav), qos("latched"))
        self.fail_pub = self.pub(FailureReport, failure_topic(self.uav), qos("events"))
        self.ready_pub = self.pub(LockstepAck, LOCKSTEP_READY, qos("events"))
        self.diag_pub = self.pub(DiagnosticArray, DIAGNOSTICS, 10)
        self.odom_subs = [self.sub(Odometry, odom_topic(u), lambda m, u=u: self.on_odom(u, m),
                                                   qos("stream")) for u in ids]
        self.index_subs = [self.sub(FdiIndexArray, fdi_index_topic(u),
                                                    lambda m, u=u: self.on_index(u, m), qos("stream"))
                           for u in ids if u != self.uav]
        self.sub(LockstepAck, LOCKSTEP_DEAD, self.on_dead, qos("events"))
        self.inbox = OdometryInbox(self.p.dt_s, self.health)
        self.shared: dict[tuple[int, int], tuple[int, tuple[IndexEntry, ...]]] = {}
        self.latest_shared: dict[int, tuple[int, tuple[IndexEntry, ...]]] = {}
        self.lost: set[int] = set()
        self.k = 0
        self.ready = False
        self.publish_adjacency(0.0, None)
        self.create_timer(0.1, self.check_ready, clock=self.wall)
        self.create_timer(1.0, self.publish_health, clock=self.wall)
        if self.p.mode == "realtime":
            self.create_timer(self.p.dt_s, self.realtime_tick)

    # -- inputs -----------------------------------------------------------------------------------
    def on_odom(self, uav: int, msg: Odometry) -> None:
        if self.inbox.add(uav, msg, self.k):
            self.try_steps()

    def on_index(self, owner: int, msg: FdiIndexArray) -> None:
        try:
            if msg.owner_id != owner:
                raise BadMessage(f"owner_id {msg.owner_id} on /uav{owner}/fdi/index")
            entries = entries_of(msg)
            k = grid_step(msg.header.stamp, self.p.dt_s)
        except BadMessage as exc:
            self.health.drop("fdi_index", str(exc))
            return
        if k < self.k - 1:
            self.health.count("index_history")
            return
        self.shared[(owner, k)] = (int(msg.epoch), entries)
        self.latest_shared[owner] = (int(msg.epoch), entries)
        self.try_steps()

    def on_dead(self, msg: LockstepAck) -> None:
        for u in self.p.ids:
            if msg.participant == monitor_name(u) and u != self.uav and u not in self.lost:
                self.lost.add(u)
                self.get_logger().warn(f"monitor {msg.participant} lost at step {msg.step}: not waiting for it")
        self.try_steps()

    # -- steps ------------------------------------------------------------------------------------
    def try_steps(self) -> None:
        if self.p.mode != "lockstep":
            return
        while True:
            k = self.k
            states = self.inbox.step(self.p.ids, k)
            if states is None:
                return
            shared = {}
            if k > 0:
                for u in self.p.ids:
                    if u in self.lost:
                        continue
                    got = self.shared.get((u, k - 1))
                    if got is None:
                        return
                    shared[u] = got
            self.process(k, states, shared)  # its index array of step k is the simulator's answer
            self.k += 1
            self.inbox.prune(self.k)
            for key in [key for key in self.shared if key[1] < self.k - 1]:
                del self.shared[key]

    def realtime_tick(self) -> None:
        if len(self.inbox.latest) < len(self.p.ids):
            self.health.count("waiting_for_odometry")
            return
        k = min(self.inbox.latest[u][0] for u in self.p.ids)
        if k < self.k:
            return
        states = {u: self.inbox.latest[u][1] for u in self.p.ids}
        shared = {u: v for u, v in self.latest_shared.items() if u not in self.lost}
        self.process(k, states, shared)
        self.k = k + 1

    def process(self, k: int, states: dict, shared: dict) -> None:
        t = step_time(k, self.p.dt_s)
        step = self.core.step(t, states, shared)
        msg = entries_to_msg(FdiIndexArray(), self.uav, step.epoch, self.core.config.method, t, step.entries)
        self.index_pub.publish(msg)
        self.shared[(self.uav, k)] = (step.epoch, step.entries)
        self.latest_shared[self.uav] = (step.epoch, step.entries)
        if step.isolation is not None:
            self.publish_adjacency(t, step.isolation)
        self.health.count("steps")

    def publish_adjacency(self, t_s: float, iso: Optional[Isolation]) -> None:
        rep = self.core.stability() if iso is None else iso.report
        msg = Adjacency()
        set_stamp(msg.header.stamp, t_s)
        msg.header.frame_id = "world"
        msg.uav_id, msg.receive_from, msg.epoch = self.uav, self.core.neighbours, self.core.epoch
        msg.failed_ids = list(self.core.isolated)
        msg.stable, msg.stability_margin, msg.spanning_tree = rep.stable, rep.margin, rep.spanning_tree
        self.adj_pub.publish(msg)
        if iso is None:
            return
        self.get_logger().info(
            f"t={t_s:.2f} s: isolated UAV {iso.failed} (indices of {list(iso.reporters)}); now receive from "
            f"{self.core.neighbours}; gains {'stable' if rep.stable else 'UNSTABLE'}, margin {rep.margin:.3f}"
            + ("" if rep.spanning_tree else "; no spanning tree"))
        rpt = FailureReport()
        rpt.header = msg.header
        rpt.failed_id, rpt.reporting_ids, rpt.epoch = iso.failed, list(iso.reporters), iso.epoch
        rpt.isolation_time = Time(sec=msg.header.stamp.sec, nanosec=msg.header.stamp.nanosec)
        self.fail_pub.publish(rpt)

    # -- housekeeping -----------------------------------------------------------------------------
    def check_ready(self) -> None:
        if self.ready:
            return
        if all(s.get_publisher_count() > 0 for s in self.odom_subs + self.index_subs):
            self.ready = True
            self.ready_pub.publish(LockstepAck(participant=self.name_, step=0))
            self.get_logger().info(f"ready: method {self.core.config.method}, "
                                   f"FDI {'on' if self.core.config.enabled else 'off'}, mode {self.p.mode}")

    def waiting_for(self) -> list[str]:
        """Lockstep: the inputs step ``k`` still lacks."""
        k = self.k
        out = [f"/uav{u}/odom" for u in self.inbox.missing(self.p.ids, k)]
        if k > 0:
            out += [f"/uav{u}/fdi/index" for u in self.p.ids if u not in self.lost and (u, k - 1) not in self.shared]
        return out

    def publish_health(self) -> None:
        if self.p.mode == "lockstep" and self.ready:  # the simulator logs whom it waits for; this, for what
            self.health.note_progress(self.k, self.waiting_for)
        self.health.values.update(step=str(self.k), epoch=str(self.core.epoch),
                                  isolated=",".join(map(str, self.core.isolated)))
        self.diag_pub.publish(self.health.to_msg(self.get_clock().now().to_msg()))


def main(args: Optional[list[str]] = None) -> int:
    return run_node(MonitorNode, args)


if __name__ == "__main__":
    raise SystemExit(main())
