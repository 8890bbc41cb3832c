"""``fdi_monitor``: one UAV's failure detection and isolation monitor as an rclpy node (namespace ``/uavN``).

Its own topics are relative, resolved in its namespace: it publishes ``fdi/index``
(``formation_msgs/FdiIndexArray``, one message a step: its share of the flags), ``adjacency``
(latched: its agent's receive-from row, the re-checked stability margin and the failed ids) and,
on an isolation, ``fdi/failure`` (``formation_msgs/FailureReport``).  It observes the UAVs through
the positioning broadcast ``/formation/states`` (``formation_msgs/FormationStates``: every UAV's
broadcast state of a step in one message, the values of the ``/uavJ/odom`` of that step; one
callback a step instead of one per UAV, docs/design.md, "Speed: the levers"), and reads the other
monitors' ``/uavJ/fdi/index``.  The decisions are :meth:`formation_core.fdi.monitor.MonitorCore.step`, what
the in-process run calls; the lockstep rule is :class:`formation_core.lockstep.MonitorSteps`: step
``k`` is processed once the states of step ``k`` of every UAV and the index arrays of step
``k - 1`` of every live monitor are in, and its index array of step ``k`` is its answer to the
simulator.

Communication faults: a UAV absent from the broadcast of step ``k`` (its radio is lost) is silent from
``k`` on; the rule then waits neither for its state nor for its monitor's indices of ``k`` on, the
core holds its last state and isolates it after ``fdi.silence_s``.  A monitor whose own UAV is
absent computes nothing more.  A graceful leave (``leave_s``, or the service ``leave``,
``formation_msgs/srv/LeaveFormation``) is announced in its index array (``leaving``) and on
``/formation/leave`` (``formation_msgs/LeaveNotice``); every monitor removes the UAV at the next step.
"""

from __future__ import annotations

import math
from dataclasses import replace
from typing import Optional

from formation_core.errors import BadMessage
from formation_core.fdi.indices import IndexArray
from formation_core.fdi.monitor import STALE_AFTER_S, Isolation, MonitorCore
from formation_core.fdi.twin import TwinPool
from formation_core.lockstep import MonitorSteps
from formation_core.plausibility import Plausibility, Screen
from formation_core.ranging import Ranges
from formation_core.reference import step_time
from formation_msgs.msg import Adjacency, FailureReport, FormationStates, LeaveNotice, LockstepAck
from formation_msgs.srv import LeaveFormation
from formation_ros import conversions as cv
from formation_ros import names, qos, shared
from formation_ros.node import FormationNode, run_node
from formation_ros.params import declare_monitor

#: broadcasts whose ranges wait for their step at most (a flood of future stamps cannot grow the node)
MAX_PENDING_RANGES = 100
#: the twins and predictions the monitors of this process share (a pod's), by what they are built from: each
#: judged UAV's next predictions are flown once for all its judges here, and all of them in one vectorised call
#: a step, as in the in-process run (formation_core.fdi.conformance.PredictionPool)
_POOLS: dict[tuple, TwinPool] = {}
#: real time: how long the shared predictions of a step are kept [s].  Each monitor is at the newest broadcast it
#: has, so a pod's monitors are a step or two apart under load; one that comes back later flies its own
REALTIME_KEEP_S = 1.0


def process_pool(reference, gains, vehicle, dt_s: float, substeps: int, keep_steps: int = 1) -> TwinPool:
    """The :class:`TwinPool` of this process for these parameters (made on first use), its predictions kept
    ``keep_steps`` steps (the most any of its monitors asked)."""
    pool = TwinPool(reference, gains, vehicle, dt_s, substeps)
    pool = _POOLS.setdefault(pool.signature(), pool)
    pool.predictions.keep_steps = max(pool.predictions.keep_steps, keep_steps)
    return pool


class MonitorNode(FormationNode):
    def __init__(self, **node_kw) -> None:
        super().__init__(names.MONITOR_NODE, **node_kw)
        m = declare_monitor(self)
        self.p, self.uav = m.formation, m.uav
        ids = self.p.ids
        fdi = m.fdi
        if self.p.mode != "lockstep":
            # real time: late inputs make errors the noise estimate does not see, and velocity gaps the
            # horizon would amplify; not measured yet, so real time keeps the floor and the index it had.
            # With fdi.local (the default) a monitor hears its neighbourhood, as in lockstep: a removal
            # spreads through the index arrays. With fdi.local: false it hears every monitor and settles
            # on one history from their announcements (formation_core.fdi.agreement)
            fdi = replace(fdi, floor_never_under_calibration=True, horizon_s=0.0)
        # in lockstep every monitor of the process is at the same step (the pool keeps only the last two); in
        # real time each is at its own, and the pool keeps REALTIME_KEEP_S of steps (once each monitor kept its
        # own: the pod flew every judged UAV's predictions once per judge, 40 % of its CPU at 12 UAVs)
        keep = 1 if self.p.mode == "lockstep" else max(1, int(round(REALTIME_KEEP_S / self.p.dt_s)))
        twins = process_pool(self.p.reference, self.p.gains, self.p.vehicle, self.p.dt_s, self.p.substeps, keep)
        self.core = MonitorCore(self.uav, m.graph, self.p.reference, fdi, self.p.vehicle, self.p.gains,
                                self.p.dt_s, self.p.substeps, twins=twins, delay_steps=m.delay_steps,
                                ranging_every=m.ranging_every)
        self.core.leave_s = m.leave_s
        #: step -> the radio ranges of its broadcast and the steps of the commands flown before it
        self.broadcast_extras: dict[int, tuple[Optional[Ranges], Optional[dict[int, int]]]] = {}
        # fdi.local: the states of the UAVs it sees and the indices of the monitors it hears, no more
        # (formation_core.fdi.neighbourhood); otherwise every UAV and every monitor
        self.hears = self.core.hears
        self.steps = MonitorSteps(self.core.sees, (*self.hears, self.uav), self.health, own=self.uav,
                                  screen=Screen(Plausibility(self.p.vehicle, self.p.reference, self.p.dt_s),
                                                self.health),
                                  out=lambda: self.core.removed,
                                  clock_step=self.clock_step(self.p.dt_s, self.p.mode))
        self.lockstep = self.p.mode == "lockstep"

        self.index_pub = self.index_arrays_pub()  # takes IndexArray values (FdiIndexArray on the topic)
        self.adj_pub = self.pub(Adjacency, names.ADJACENCY, qos.LATCHED)
        self.fail_pub = self.pub(FailureReport, names.FDI_FAILURE, qos.EVENTS)
        self.leave_pub = self.pub(LeaveNotice, names.LEAVE_NOTICES, qos.EVENTS)
        self.create_service(LeaveFormation, names.LEAVE, self.on_leave_request)
        inputs = [self.sub(FormationStates, names.STATES, self.on_states, qos.STREAM)]
        inputs += [self.index_arrays_sub(names.fdi_index_topic(u), lambda a, u=u: self.on_index(u, a))
                   for u in self.hears]
        self.sub(LockstepAck, names.LOCKSTEP_DEAD, self.on_dead, qos.EVENTS_IN)
        if not self.lockstep and not self.core.local:  # real time, formation-wide: one agreed history
            for u in ids:
                if u != self.uav:
                    self.sub(FailureReport, names.failure_topic(u), lambda msg, u=u: self.on_peer_failure(u, msg),
                             qos.EVENTS_IN)
        self.stale_steps = max(1, round(STALE_AFTER_S / self.p.dt_s))
        # said at once: a monitor started alone is otherwise silent until its inputs have publishers
        self.get_logger().info(
            f"waiting for the positioning broadcast of UAVs {', '.join(map(str, self.core.sees))} and the indices "
            f"of monitors {', '.join(map(str, self.hears))} "
            f"({', '.join(dict.fromkeys([names.STATES, *(self.input_topic('fdi_index', u) for u in self.hears)]))}); "
            f"'ready' is logged when every one has a publisher"
            + ("; in lockstep the first step also needs sim_world's first broadcast" if self.lockstep else ""))
        self.publish_adjacency(0.0, None)
        self.announce_ready_when(lambda: inputs, names.monitor_name(self.uav),
                                 f"method {m.fdi.method}, FDI {'on' if m.fdi.enabled else 'off'}, mode {self.p.mode}")
        self.start_health(self.health_values,
                          self.waiting_for if self.lockstep else None, lambda: self.steps.k)
        if not self.lockstep:
            self.create_timer(self.p.dt_s, self.realtime_tick)

    def health_values(self) -> dict:
        """What the health report carries; the noise estimate warns when it exceeds the calibration."""
        self.health.warning = self.core.noise_warning()
        return {"step": self.steps.k, "epoch": self.core.epoch, "isolated": ",".join(map(str, self.core.isolated)),
                **self.core.noise_values(), **({"refused": self.core.refused_text()} if self.core.refused else {})}

    # -- inputs -----------------------------------------------------------------------------------
    def on_states(self, msg: FormationStates) -> None:
        """The positioning broadcast of one step; one with malformed states (NaN, a repeated or unknown id,
        arrays of different lengths, a stamp off the grid) is dropped and counted whole.  Its radio ranges and
        the steps of the commands flown are measurements of their own: malformed (a negative range, a stamp
        off the grid), they alone are dropped and counted (``dropped_ranges``, ``dropped_command_stamps``), and
        the step goes on without them.  Dropped with the states, a bad range left every lockstep monitor
        waiting for a step that could not come."""
        try:
            # converted once for all the monitors of a pod (formation_ros.shared.once), with the screen's one
            # array test of the whole broadcast (formation_core.plausibility)
            k, states, failing = self.take_broadcast(msg, self.p.ids, self.p.dt_s, self.steps.screen.bounds)
        except BadMessage as exc:
            self.drop("states", exc, names.STATES)
            return
        ranges = self._part("ranges", cv.ranges_of, msg, self.p.ids)
        flown = self._part("command_stamps", cv.command_steps_of, msg, self.p.dt_s)
        if k >= self.steps.k and len(self.broadcast_extras) < MAX_PENDING_RANGES:
            # the step's radio ranges (formation_core.ranging) and the steps of the commands flown before it
            # (fdi/conformance.py) come with its broadcast
            self.broadcast_extras[k] = (ranges, flown)
        # a UAV it observes absent from the broadcast: its radio is lost (MonitorSteps.add_broadcast)
        if self.steps.add_broadcast(k, states, failing):
            self.try_steps()

    def _part(self, reason: str, convert, msg, *args):
        """``convert(msg, *args)`` (once for the pod), or None, dropped and counted, when it is malformed."""
        try:
            return shared.once(self.shared, convert, msg, *args)
        except BadMessage as exc:
            self.drop(reason, exc, names.STATES)
            return None

    def waiting_for(self) -> list[tuple[str, int]]:
        """The inputs the current step lacks; a UAV's state comes with the positioning broadcast."""
        return [("states" if kind == "odom" else kind, u) for kind, u in self.steps.waiting_for()]

    def on_index(self, owner: int, arr: IndexArray) -> None:
        """Monitor ``owner``'s index array of a step (converted from its message: FormationNode.index_arrays_sub)."""
        try:
            if arr.owner != owner:
                raise BadMessage(f"owner_id {arr.owner} on {names.fdi_index_topic(owner)}")
            k = cv.grid_step_s(arr.time_s, self.p.dt_s)
        except BadMessage as exc:
            self.drop("fdi_index", exc)
            return
        if self.steps.add_shared(owner, k, (arr.epoch, arr.entries, arr.leaving, arr.receive_from, arr.removed)):
            self.settle(self.try_steps)  # once a pod's batch of arrays is in (formation_ros.podlink)

    def on_leave_request(self, req, resp):
        """``/uavN/leave``: announce the leave at the first step at or after ``time_s`` (the next step
        for a time already past); refused for a time that is not finite or a UAV out already."""
        now = step_time(self.steps.k, self.p.dt_s)
        t = float(req.time_s)
        if not math.isfinite(t):
            resp.accepted, resp.message = False, f"time_s {t!r}: allowed: a finite time [s]"
        elif self.core.announced or self.uav in self.core.removed:
            resp.accepted, resp.message = False, f"UAV {self.uav} is out of the formation already"
        else:
            self.core.leave_s = max(t, now)
            resp.accepted, resp.message = True, f"UAV {self.uav} leaves at {self.core.leave_s:.3f} s"
            self.get_logger().info(resp.message)
        return resp

    def on_peer_failure(self, owner: int, msg: FailureReport) -> None:
        try:
            notice = cv.failure_report_of(msg)
        except BadMessage as exc:
            self.drop("failure_report", exc, names.failure_topic(owner))
            return
        if self.core.hear([notice]):
            self.health.count("followed_agreement")
            self.get_logger().warn(
                f"followed the agreed history after monitor {owner}'s isolation of UAV {notice.failed} at "
                f"{notice.time_s:.2f} s: isolated {self.core.isolated}, now receive from {self.core.neighbours}")
            self.publish_adjacency(notice.time_s, None)

    def on_dead(self, msg: LockstepAck) -> None:
        participant, step = cv.ack_of(msg)
        for u in self.hears:
            if participant == names.monitor_name(u) and self.steps.lose(u):
                self.get_logger().warn(f"monitor {participant} lost at step {step}: not waiting for it")
        self.try_steps()

    # -- steps ------------------------------------------------------------------------------------
    def try_steps(self) -> None:
        if self.lockstep:
            for k, states, shared in self.steps.due():
                self.process(k, states, shared)  # its index array of step k is the simulator's answer

    def realtime_tick(self) -> None:
        latest = self.steps.odometry.latest
        seen = self.core.sees  # fdi.local: the UAVs of its neighbourhood; else every UAV
        if len(latest) < len(seen):
            self.health.count("waiting_for_odometry")
            return
        # one broadcast carries every present UAV, so they share the newest step; a UAV absent from it
        # (its radio is lost) is left out, and the core holds its last state
        k = max(latest[u][0] for u in seen)
        if k < self.steps.k or self.uav not in latest or latest[self.uav][0] < k:
            return
        states = {u: latest[u][1] for u in seen if latest[u][0] == k}
        # the latest entries of each live monitor, within the staleness bound; a decision taken with
        # some left out says so (FailureReport.stale_ids)
        shared, stale = self.steps.latest_shared(k, self.stale_steps)
        stale = tuple(u for u in stale if u not in self.core.removed)
        if stale:
            self.health.count("steps_with_stale_peers")
        self.process(k, states, shared, stale)
        self.steps.k = k + 1
        self.steps.odometry.prune(k)  # real time keeps only the latest
        self.steps.shared.prune(k)

    def process(self, k: int, states: dict, shared: dict, stale: tuple = ()) -> None:
        t = step_time(k, self.p.dt_s)
        leaving = [owner for owner, value in shared.items() if value[2]]
        shared = {owner: (value[0], value[1], value[3], value[4]) for owner, value in shared.items()}
        ranges, flown = self.broadcast_extras.pop(k, (None, None))
        step = self.core.step(t, states, shared, stale, leaving, ranges=ranges, flown=flown)
        if len(self.core.sees) != len(self.steps.observed):  # an Eq. 32 link reached past what it saw
            self.steps.observed = tuple(self.core.sees)
            self.get_logger().info(f"t={t:.2f} s: now sees UAVs {', '.join(map(str, self.core.sees))}")
        for old in [j for j in self.broadcast_extras if j < k]:
            del self.broadcast_extras[old]
        if step.announces:
            self.leave_pub.publish(cv.leave_notice_msg(self.uav, t))
            self.get_logger().info(f"t={t:.2f} s: UAV {self.uav} leaves the formation")
        self.index_pub.publish(IndexArray(self.uav, step.epoch, self.core.config.method, t, step.entries,
                                          step.leaving, step.row, step.removed))
        self.steps.add_shared(self.uav, k, (step.epoch, step.entries, step.leaving, step.row, step.removed))
        # the step's ranging evidence and the next predictions count first at the next step: made once the
        # answer is out, while the simulator integrates (MonitorCore.settle)
        self.after_answer(self.core.settle)
        if step.left:
            self.get_logger().info(f"t={t:.2f} s: UAV(s) {list(step.left)} left the formation; now receive from "
                                   f"{self.core.neighbours}")
        if step.heard:
            self.health.count("removals_heard", len(step.heard))
            self.get_logger().info(f"t={t:.2f} s: heard that UAV(s) {list(step.heard)} were removed; now receive "
                                   f"from {self.core.neighbours}")
        if step.isolation is not None or step.left or step.heard:
            self.publish_adjacency(t, step.isolation)
        self.health.count("steps")

    def publish_adjacency(self, t_s: float, iso: Optional[Isolation]) -> None:
        row = self.core.adjacency(t_s, None if iso is None else iso.report)
        self.adj_pub.publish(cv.adjacency_msg(row))
        if iso is None:
            return
        rep = row.report
        self.get_logger().info(
            f"t={t_s:.2f} s: isolated UAV {iso.failed} (indices of {list(iso.reporters)}); now receive from "
            f"{list(row.receive_from)}; gains {'stable' if rep.stable else 'UNSTABLE'}, margin {rep.margin:.3f}"
            + ("" if rep.spanning_tree else "; no spanning tree")
            + (f"; the entries of monitors {list(iso.stale)} were stale or missing" if iso.stale else ""))
        self.fail_pub.publish(cv.failure_report_msg(iso.notice))


def main(args: Optional[list[str]] = None) -> int:
    return run_node(MonitorNode, args)


if __name__ == "__main__":
    raise SystemExit(main())
