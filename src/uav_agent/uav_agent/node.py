"""``uav_agent``: one UAV's consensus controller as an rclpy node (namespace ``/uavN``).

Its own topics are relative, resolved in its namespace: it publishes ``cmd_vel``
(``geometry_msgs/TwistStamped``: ``linear.x = v_c``, ``angular.z = omega_c``) and subscribes to
``odom``, ``adjacency`` (latched, from its monitor) and ``fdi/index`` (its monitor's indices,
which carry the topology epoch); it subscribes to its current neighbours' ``/uavJ/odom``.  On an
adjacency update it re-subscribes and rebuilds its Laplacian row.  It never reads another UAV's
adjacency or any ground truth.

The command is :meth:`formation_core.consensus.AgentCore.command`, what the in-process run calls;
the lockstep rule (when step ``k`` is due) is :class:`formation_core.lockstep.AgentSteps`.  Real
time: a timer on the ROS clock commands on the newest step whose odometry is all in (one broadcast, so a
monitor recomputes the command from the broadcast of its stamp; ``AgentSteps.realtime_snapshot``), and the
simulator holds the last command until a newer one comes (zero-order hold).

Communication faults (formation_core.links): the agent emulates its links at the receiver.
DDS delivers every sample reliably; the agent's :class:`~formation_core.links.LinkReceiver` picks which
sample of each neighbour a step uses (delay, loss, the last one held), as ``sim`` does; in real time
from what has arrived (a late sample: the newest one before it, ``AgentSteps.realtime_links``).  With delay or
loss on it subscribes to every UAV's odometry (a link may need an older sample than a new
subscription would replay).  ``/lockstep/radio_silent`` says from which step a UAV's radio is lost:
its samples never come, and the agent holds its last one; its own radio lost, it computes nothing.
Its ``/diagnostics`` count ``link_lost``, ``link_delivered`` and ``link_silent``.
"""

from __future__ import annotations

from collections import deque
from typing import Optional, Sequence

from nav_msgs.msg import Odometry

from formation_core.consensus import AgentCore, laws_together
from formation_core.errors import BadMessage
from formation_core.fdi.conformance import command_age_steps
from formation_core.links import LinkReceiver
from formation_core.lockstep import AgentSteps
from formation_core.plausibility import Plausibility, Screen
from formation_core.reference import step_time
from formation_msgs.msg import Adjacency, FormationStates, LockstepAck
from formation_ros import conversions as cv
from formation_ros import names, qos
from formation_ros.node import FormationNode, run_node
from formation_ros.params import declare_agent


class AgentNode(FormationNode):
    def __init__(self, **node_kw) -> None:
        super().__init__(names.AGENT_NODE, **node_kw)
        a = declare_agent(self)
        self.p, self.uav = a.formation, a.uav
        self.core = AgentCore(self.uav, a.receive_from, self.p.reference, self.p.gains, self.p.vehicle)
        self.link = LinkReceiver(self.uav, a.links)
        self.hears_all = a.links.active
        self.steps = AgentSteps(self.uav, self.core.needed, lambda: self.core.epoch, self.adopt, self.health,
                                link=self.link, sources=self.subscribed, leave=self.on_leave,
                                screen=Screen(Plausibility(self.p.vehicle, self.p.reference, self.p.dt_s), self.health),
                                clock_step=self.clock_step(self.p.dt_s, self.p.mode))
        self.lockstep = self.p.mode == "lockstep"
        #: a pod in lockstep with the pod transport: its agents' commands are computed together (CommandBatch)
        self.batch = command_batch(self.pod_link) if self.lockstep and self.pod_link is not None else None

        self.cmd_pub = self.commands_pub()  # takes cv.Command values (TwistStamped on the topic)
        self.sub(Adjacency, names.ADJACENCY, self.on_adjacency, qos.LATCHED)
        self.index_arrays_sub(names.FDI_INDEX, self.on_monitor)
        self.sub(LockstepAck, names.LOCKSTEP_DEAD, self.on_dead, qos.EVENTS_IN)
        self.sub(LockstepAck, names.RADIO_SILENT, self.on_radio_silent, qos.EVENTS_IN)
        self.odom_subs: dict[int, object] = {}
        #: the pod transport (formation_ros.podlink): the states come from the positioning broadcast, which
        #: carries the values of every /uavN/odom of its step; the last broadcasts are kept for a new neighbour
        self.from_broadcast = self.pod_link is not None
        self.recent: deque = deque(maxlen=qos.RESUBSCRIBE.depth)
        if self.from_broadcast:
            self.odom_subs[0] = self.sub(FormationStates, names.STATES, self.on_states, qos.STREAM)
            self.heard: set[int] = set()
        self.resubscribe()
        self.announce_ready_when(lambda: list(self.odom_subs.values()), names.agent_name(self.uav),
                                 f"receive from {list(self.core.neighbours)}, mode {self.p.mode}")
        self.start_health(lambda: {"step": self.steps.k, "epoch": self.core.epoch,
                                   "neighbours": ",".join(map(str, self.core.neighbours)),
                                   "link_lost": self.link.counts.lost, "link_delivered": self.link.counts.delivered,
                                   "link_silent": self.link.counts.silent,
                                   "departing": str(self.core.departing).lower()},
                          self.steps.waiting_for if self.lockstep else None, lambda: self.steps.k)
        if not self.lockstep:
            #: real time: the steps of odometry kept to command on one broadcast (AgentSteps.realtime_snapshot)
            self.keep_steps = command_age_steps(self.p.dt_s)
            self.create_timer(self.p.dt_s, self.realtime_tick)

    # -- subscriptions ----------------------------------------------------------------------
    def subscribed(self) -> tuple[int, ...]:
        """The UAVs whose odometry it reads: every UAV with delay or loss on, else itself and its neighbours."""
        return self.p.ids if self.hears_all else self.core.needed()

    def resubscribe(self) -> None:
        """Subscribe to the odometry of itself and its current neighbours, and only those (of every UAV
        with delay or loss on)."""
        need = set(self.subscribed())
        if self.from_broadcast:  # a new one's last states, as a new subscription's history would give them
            for u in sorted(need - self.heard):
                for k, states in self.recent:
                    if u in states:
                        self.steps.add_odometry(u, k, states[u])
            self.heard = need
            return
        for u in list(self.odom_subs):
            if u not in need:
                self.destroy_subscription(self.odom_subs.pop(u))
        for u in sorted(need - set(self.odom_subs)):
            topic = names.ODOM if u == self.uav else names.odom_topic(u)
            self.odom_subs[u] = self.sub(Odometry, topic, lambda msg, u=u: self.on_odom(u, msg), qos.RESUBSCRIBE)

    def on_odom(self, uav: int, msg: Odometry) -> None:
        if self.take_odometry(uav, msg, self.p.dt_s, self.steps):
            self.try_steps()

    def on_states(self, msg: FormationStates) -> None:
        """The pod transport: the positioning broadcast of one step, in place of the odometry of each UAV the
        agent reads; a malformed one (formation_ros.conversions.states_of) is dropped and counted whole."""
        try:
            k, states, failing = self.take_broadcast(msg, self.p.ids, self.p.dt_s, self.steps.screen.bounds)
        except BadMessage as exc:
            self.drop("states", exc, names.STATES)
            return
        self.recent.append((k, states))
        new = [self.steps.add_odometry(u, k, states[u], failing) for u in self.heard if u in states]
        if any(new):
            self.try_steps()

    def on_adjacency(self, msg: Adjacency) -> None:
        try:
            row = cv.adjacency_of(msg, self.p.ids)
            if row.uav != self.uav:
                raise BadMessage(f"adjacency for UAV {row.uav} on this UAV's topic")
        except BadMessage as exc:
            self.drop("adjacency", exc, names.adjacency_topic(self.uav))
            return
        self.steps.add_row(row.epoch, row.receive_from)
        if not self.lockstep and (row.epoch, tuple(sorted(row.receive_from))) != (self.core.epoch,
                                                                                  self.core.neighbours):
            # real time: the monitor's latest row, whatever its epoch (it may follow an agreed history
            # back to an epoch it had passed: docs/design.md, "Real time: stale data and one history")
            self.adopt(row.epoch, row.receive_from)
        self.try_steps()

    def on_monitor(self, arr) -> None:
        """Its monitor's index array of a step (a formation_core.fdi.indices.IndexArray)."""
        try:
            if arr.owner != self.uav:
                raise BadMessage(f"index array of monitor {arr.owner} on this UAV's topic")
            k = cv.grid_step_s(arr.time_s, self.p.dt_s)
        except BadMessage as exc:
            self.drop("fdi_index", exc, names.fdi_index_topic(self.uav))
            return
        if self.lockstep:  # real time adopts each adjacency as it comes
            self.steps.add_monitor_epoch(k, arr.epoch, arr.leaving)
            self.settle(self.try_steps)

    def on_dead(self, msg: LockstepAck) -> None:
        participant, step = cv.ack_of(msg)
        if participant == names.monitor_name(self.uav) and not self.steps.monitor_lost:
            self.steps.monitor_lost = True
            self.get_logger().warn(f"monitor {participant} lost at step {step}: keeping the current graph")
            self.try_steps()

    def on_radio_silent(self, msg: LockstepAck) -> None:
        participant, step = cv.ack_of(msg)
        try:
            uav = int(participant)
            if uav not in self.p.ids:
                raise ValueError
        except ValueError:
            self.drop("radio_silent", BadMessage(f"participant {participant!r} is not a UAV id"), names.RADIO_SILENT)
            return
        self.steps.add_silence(uav, step)
        what = "this UAV computes nothing more" if uav == self.uav else "holding its last sample"
        self.get_logger().info(f"UAV {uav}'s radio is lost from step {step}: {what}")
        self.try_steps()

    def on_leave(self) -> None:
        self.core.leave()
        self.get_logger().info(f"leaving the formation at step {self.steps.k}: flying away")
        self.resubscribe()

    def adopt(self, epoch: int, row: Sequence[int]) -> None:
        if self.core.departing:
            return
        if self.core.set_neighbours(row, epoch):
            self.get_logger().info(f"adjacency epoch {epoch}: receive from {list(self.core.neighbours)}")
            self.resubscribe()

    # -- control --------------------------------------------------------------------------------
    def try_steps(self) -> None:
        """Lockstep: publish the command of every step whose inputs are complete, in order."""
        if self.lockstep:
            for k, states in self.steps.due():
                times = {u: step_time(m, self.p.dt_s) for u, m in self.steps.picks.items()}
                self.publish_command(step_time(k, self.p.dt_s), states, times)

    def realtime_tick(self) -> None:
        if self.link.model.active:  # the link model at the receiver, as in lockstep, on what has arrived
            picked = self.steps.realtime_links()
            if picked is None:
                self.health.count("waiting_for_odometry")
                return
            k, states, steps = picked
            self.publish_command(step_time(k, self.p.dt_s), states,
                                 {u: step_time(m, self.p.dt_s) for u, m in steps.items()})
            return
        if not self.steps.odometry.latest:
            return
        if self.steps.missing():
            self.health.count("waiting_for_odometry")
            return
        # the newest step whose odometry is all in (no newer one since the last command: the simulator holds it)
        picked = self.steps.realtime_snapshot(self.keep_steps)
        if picked is not None:
            self.publish_command(step_time(picked[0], self.p.dt_s), picked[1])

    def publish_command(self, t_s: float, states: dict, sample_times: Optional[dict] = None) -> None:
        if self.batch is not None:  # a pod in lockstep: filled in with the pod's other agents' (CommandBatch)
            value = cv.Command(self.uav, t_s)
            self.batch.ask(self.core, t_s, states, sample_times, value)
        else:
            value = cv.Command(self.uav, t_s, *self.core.command(t_s, states, sample_times))
        self.cmd_pub.publish(value)
        self.health.count("commands")


class CommandBatch:
    """The lockstep commands of a pod's agents, computed together (formation_core.consensus.law_commands:
    the same numbers as each alone).  An agent posts its command (a cv.Command) at once, unfilled (NaN: were it
    ever sent so, the simulator would drop it), and the pod fills
    in every one asked before it takes them (formation_ros.podlink.PodLink.before_send): in a pod of 50 agents,
    one call a step instead of 50."""

    def __init__(self, link) -> None:
        self.link = link
        self.asked: list[tuple] = []

    def ask(self, core: AgentCore, t_s: float, states: dict, sample_times: Optional[dict], msg: cv.Command) -> None:
        """Fill ``msg`` with ``core.command(t_s, states, sample_times)``: before the pod sends it, with the
        others asked, when it is the plain law (AgentCore.law, taken now: the row in force now); else now."""
        law = core.law(t_s, states, sample_times)
        if law is None:  # departing, or a delayed sample
            msg.fill(core.command(t_s, states, sample_times))
            return
        if not self.asked:
            self.link.before_send(self.fill)
        self.asked.append((core, t_s, law, msg))

    def fill(self) -> None:
        asked, self.asked = self.asked, []
        formations: dict[tuple, list[int]] = {}
        for i, (core, _t, _law, _msg) in enumerate(asked):
            formations.setdefault((id(core.reference), core.gains, core.vehicle), []).append(i)
        for rows in formations.values():
            core = asked[rows[0]][0]
            commands = laws_together([(asked[i][1], *asked[i][2]) for i in rows], core.reference, core.gains,
                                     core.vehicle)
            for i, u in zip(rows, commands):
                asked[i][3].fill(u)


def command_batch(link) -> CommandBatch:
    """The :class:`CommandBatch` of the pod transport ``link`` (made on first use, kept by the link)."""
    batch = link.helpers.get("command_batch")
    if batch is None:
        batch = link.helpers["command_batch"] = CommandBatch(link)
    return batch


def main(args: Optional[list[str]] = None) -> int:
    return run_node(AgentNode, args)


if __name__ == "__main__":
    raise SystemExit(main())
