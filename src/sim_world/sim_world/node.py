"""``sim_world``: integrates the vehicles, injects failures and keeps the clock (one node).

Publishes ``/clock``, every UAV's ``/uavN/odom`` (``nav_msgs/Odometry``, world frame, REP 103;
position noise added here, seeded), the positioning broadcast ``/formation/states``
(``formation_msgs/FormationStates``: the same states of every UAV in one message, which the
monitors observe) and ``/uavN/ground_truth`` (the same without noise, for
scoring; only when there is noise), ground-truth ``formation_msgs/FaultEvent``s on
``/sim/fault_events`` and the live picture ``/formation/markers``
(:mod:`formation_ros.markers`); subscribes to every ``/uavN/cmd_vel`` (with the pod transport, parameter
``pods``: every ``/pods/<pod>/answers`` instead, formation_ros.podlink); serves
``/sim/inject_failure`` (``formation_msgs/srv/InjectFailure``).  The physics is
:class:`formation_core.dynamics.World`, what the in-process run steps.

Lockstep (default): step ``k`` publishes the odometry of ``t_k``, then waits until every live
agent has sent its command of step ``k`` and every live monitor has published its indices of step
``k``, then integrates to ``t_k+1``.  Who owes step ``k``, and when a silent participant is
declared lost on ``/lockstep/dead``, is :class:`formation_core.lockstep.Barrier` (its process is
gone: the liveliness of its stream writer lapsed for
:data:`~formation_core.lockstep.GONE_GRACE_S`; or, for a live but hung process, no answer within
``lockstep_timeout_s``).  A lost agent's UAV is held at zero command from then on, as for a total
breakdown.  Real time: a wall-clock timer steps the world with the latest commands.

A ``radio_loss`` failure (formation_core.links): from its onset step the UAV's odometry is no longer
published and it is absent from the positioning broadcast; the simulator says so once on
``/lockstep/radio_silent`` (the agents hold its last sample instead of waiting for the next) and
waits no more for its agent and monitor (they hear nothing, so cannot answer; the barrier excuses
them, which is not a loss).  Its true state stays on ``/uavN/ground_truth``.
"""

from __future__ import annotations

import math
import time
from typing import Optional, Sequence

import numpy as np
from geometry_msgs.msg import TwistStamped
from nav_msgs.msg import Odometry
from rosgraph_msgs.msg import Clock as ClockMsg
from visualization_msgs.msg import MarkerArray

from formation_core.dynamics import Failure, World, observe
from formation_core.errors import BadMessage
from formation_core.links import RADIO_LOSS, SENSOR_BIAS, separate_ground_truth
from formation_core.lockstep import KEPT, Barrier, StepInbox
from formation_core.ranging import NO_RANGES, Ranger, ranging_round
from formation_core.reference import step_time
from formation_core.wind import field as wind_field
from formation_msgs.msg import (
    Adjacency,
    FaultEvent,
    FdiIndexArray,
    FormationStates,
    LockstepAck,
    PodAnswers,
)
from formation_msgs.srv import InjectFailure
from formation_ros import conversions as cv
from formation_ros import names, qos
from formation_ros.markers import MarkerPainter
from formation_ros.node import FormationNode, Stopped, make_executor, run_node, stop_requested
from formation_ros.params import declare_sim

#: lockstep steps left out of the step-time statistics (start-up, the first deliveries)
WARM_UP_STEPS = 10
#: how long the simulator looks for another simulator's /clock before it flies, counted from its
#: start [s]: an existing flight's transient-local ready messages can arrive before its /clock
#: writer is discovered, so "every participant is ready" alone does not mean discovery has settled.
#: In lockstep it goes on looking, for another sim_world's /clock only, while its step 0 waits: a
#: flight's participants never answer another simulator's step 0, so one that started on a taken
#: domain still refuses where discovery took longer than this (it did once, under the suite's load,
#: with 2 s), unless it declares them all lost first (the lockstep timeout, 20 s by default)
DISCOVERY_S = qos.DISCOVERY_S
#: the longest wait of one spin [s]: any answer wakes the simulator at once, so this only bounds how
#: late a lost participant, a stop or a deadline is seen (a spin costs CPU: a 2 ms wait spun some 30
#: times a step)
WAIT_S = 0.02


class SimNode(FormationNode):
    def __init__(self) -> None:
        super().__init__(names.SIM_NODE)
        s = declare_sim(self)
        self.p = s.formation
        self.ids = ids = self.p.ids
        self.agents, self.monitors = s.agents, s.monitors
        self.sigma, self.duration = s.noise_sigma_m, s.duration_s
        self.wait_for_recorder, self.start_timeout = s.wait_for_recorder, s.start_timeout_s
        # the wind of the in-process run, from the same seed (formation_core.wind); a process fault
        # (crash, hang) is fly's to cause: here it is only announced, and its agent's silence holds the UAV
        self.world = World(ids, np.array(s.initial_states).reshape(len(ids), 5), self.p.vehicle,
                           [f for f in s.failures if not f.spec.process],
                           wind=wind_field(s.wind, s.wind.seed, self.p.dt_s))
        self.process_faults = {f.uav: f for f in s.failures if f.spec.process}
        self.rng = np.random.default_rng(s.seed) if self.sigma > 0 else None
        # radio ranging from the true positions, from the same seed as the in-process run (formation_core.ranging)
        self.ranger = Ranger(ids, s.range_m, s.ranging, s.seed) if s.ranging.enabled else None
        self.ranging_every = s.ranging_every
        self.n_steps = int(round(self.duration / self.p.dt_s))
        self.markers_every = max(1, int(round(s.markers_period_s / self.p.dt_s)))
        self.painter = MarkerPainter()
        self.k = 0
        self.lockstep = self.p.mode == "lockstep"
        self.started_at = time.monotonic()

        self.clock_pub = self.pub(ClockMsg, names.CLOCK, qos.CLOCK)
        self.odom_pubs = {u: self.pub(Odometry, names.odom_topic(u), qos.STREAM) for u in ids}
        # one message object per stream, refilled at every step (publish serializes it at once):
        # building a nav_msgs/Odometry costs more than filling one
        self.odom_msgs = {u: Odometry() for u in ids}
        self.truth_msgs = {u: Odometry() for u in ids}
        self.states_msg = FormationStates()
        # Without noise the odometry is the ground truth: /uavN/ground_truth only exists with noise.
        self.truth_pubs = ({u: self.pub(Odometry, names.ground_truth_topic(u), qos.STREAM) for u in ids}
                           if separate_ground_truth(self.sigma, [f.kind for f in s.failures]) else {})
        self.silent: set[int] = set()  # UAVs whose radio is lost
        self.states_pub = self.pub(FormationStates, names.STATES, qos.STREAM)
        self.fault_pub = self.pub(FaultEvent, names.FAULT_EVENTS, qos.EVENTS)
        self.dead_pub = self.pub(LockstepAck, names.LOCKSTEP_DEAD, qos.EVENTS)
        self.silent_pub = self.pub(LockstepAck, names.RADIO_SILENT, qos.EVENTS)
        self.marker_pub = self.pub(MarkerArray, names.MARKERS, qos.STATUS)
        # what the picture shows of the graph: every monitor's latched adjacency
        self.initial_rows: dict[int, list[int]] = {}
        self.rows: dict[int, tuple[int, list[int]]] = {}
        self.failed_by: dict[int, set[int]] = {}  # monitor -> the UAVs it holds isolated
        for u in ids:
            self.sub(Adjacency, names.adjacency_topic(u), self.on_adjacency, qos.LATCHED)
        #: the pod transport (fly --transport pod): pod -> the participants its messages answered for, whose
        #: process the liveliness of the pod's writer tells
        self.pods: dict[str, set[str]] = {pod: set() for pod in s.pods}
        for pod in s.pods:
            self.sub(PodAnswers, names.pod_answers_topic(pod), lambda m, p=pod: self.on_pod_answers(p, m), qos.STREAM,
                     liveliness=lambda info, p=pod: self.on_pod_liveliness(p, info))
        for u in ids if not s.pods else ():
            self.sub(TwistStamped, names.cmd_topic(u), lambda m, u=u: self.on_cmd(u, m), qos.STREAM,
                     liveliness=lambda info, u=u: self.on_liveliness(names.agent_name(u), info))
        for u in self.monitors if not s.pods else ():  # a monitor's answer to step k is its index array of step k
            self.sub(FdiIndexArray, names.fdi_index_topic(u), lambda m, u=u: self.on_index(u, m), qos.STREAM,
                     liveliness=lambda info, u=u: self.on_liveliness(names.monitor_name(u), info))
        self.sub(LockstepAck, names.LOCKSTEP_READY, self.on_ready, qos.EVENTS_IN)
        self.create_service(InjectFailure, names.INJECT_FAILURE, self.on_inject)
        self.commands: StepInbox = StepInbox(self.health, "cmd")
        # Real time, before an agent's first command: each autopilot holds its speed and turn rate.
        self.latest_cmd = {u: self.world.states[r, 3:5].copy() for r, u in enumerate(ids)}
        # the stamp of the agent command each UAV flew over the last period [s] (NaN: none of its agent's),
        # reported in the next broadcast (FormationStates.command_stamp_s: the setpoint its autopilot flies)
        self.flown_stamps = np.full(len(ids), math.nan)
        participants = [names.agent_name(u) for u in self.agents] + [names.monitor_name(u) for u in self.monitors]
        self.barrier = Barrier(participants, timeout_s=self.p.timeout_s, health=self.health)
        # what `param set` may change in flight: neither enters the states, the commands or the decisions
        self.allow_runtime_change("markers_period_s", lambda v: setattr(
            self, "markers_every", max(1, int(round(v / self.p.dt_s)))))
        self.allow_runtime_change("lockstep_timeout_s", lambda v: setattr(self.barrier, "timeout_s", float(v)),
                                  lambda: None if self.lockstep else "in realtime mode the simulator waits for "
                                  "nobody, so this timeout has no effect; it is settable in lockstep only")
        self.ready: set[str] = set()
        self.wall_total, self.slowest = 0.0, (0.0, 0)  # lockstep: wall time of the steps [s], (slowest, its k)
        self.step_ms: list[float] = []  # lockstep: wall time of each step [ms]
        self.announced: set[int] = set()
        self.start_health(lambda: {"step": self.k, "lost": ",".join(sorted(self.barrier.lost)),
                                   "slowest_step_ms": f"{1e3 * self.slowest[0]:.0f}",
                                   "failed": ",".join(map(str, sorted(self.world.failures))),
                                   **self.step_statistics()})

    # -- inputs -------------------------------------------------------------------------------------
    def on_cmd(self, uav: int, msg: TwistStamped, topic: str = "") -> None:
        try:
            u, k = cv.command_of(msg), cv.grid_step(msg.header.stamp, self.p.dt_s)
        except BadMessage as exc:
            self.drop("cmd", exc, topic or names.cmd_topic(uav))
            return
        self.on_command(uav, k, u)

    def on_command(self, uav: int, k: int, u: np.ndarray) -> None:
        """Agent ``uav``'s command ``u`` of step ``k`` (checked)."""
        if self.commands.add(uav, k, u, self.k) == KEPT and self.lockstep and uav in self.agents:
            self.barrier.answer(names.agent_name(uav), k)
        self.latest_cmd[uav] = self.commands.latest[uav][1]  # real time: the newest, a late one included

    def on_index(self, uav: int, msg: FdiIndexArray) -> None:
        self.on_answered(uav, msg.header.stamp, names.fdi_index_topic(uav))

    def on_answered(self, uav: int, stamp, topic: str) -> None:
        """Monitor ``uav`` answered the step of ``stamp`` (its index array's)."""
        self.on_answered_s(uav, cv.stamp_s(stamp), topic)

    def on_answered_s(self, uav: int, t_s: float, topic: str) -> None:
        """Monitor ``uav`` answered the step of time ``t_s`` [s] (its index array's)."""
        try:
            k = cv.grid_step_s(t_s, self.p.dt_s)
        except BadMessage as exc:
            self.drop("fdi_index", exc, topic)
            return
        if self.lockstep:
            self.barrier.answer(names.monitor_name(uav), k)

    def on_pod_answers(self, pod: str, msg: PodAnswers) -> None:
        """A pod's answers (formation_ros.podlink): each command as its agent's ``cmd_vel``, each monitor as having
        answered the step of its stamp (its array is on the pod's ``fdi/index``, which the simulator does not
        take); an entry of a UAV not of the flight, a command that is not finite or a stamp off the control grid
        is dropped and counted, and so is the whole message when its fields differ in length."""
        topic = names.pod_answers_topic(pod)
        try:
            answers = cv.pod_answers_of(msg)
        except BadMessage as exc:
            self.drop("cmd", exc, topic)
            return
        for uav, ns, v_c, omega_c in answers.commands:
            if uav not in self.latest_cmd:
                self.drop("cmd", BadMessage(f"a command of UAV {uav}; allowed: UAVs {list(self.ids)}"), topic)
                continue
            self.pods[pod].add(names.agent_name(uav))
            try:  # checked as an agent's cmd_vel (on_cmd)
                u, k = cv.command_values(v_c, omega_c), cv.grid_step_s(cv.ns_s(ns), self.p.dt_s)
            except BadMessage as exc:
                self.drop("cmd", exc, topic)
                continue
            self.on_command(uav, k, u)
        for uav, ns in answers.monitors:
            if uav not in self.monitors:
                self.drop("fdi_index", BadMessage(f"an answer of monitor {uav}; allowed: monitors "
                                                  f"{list(self.monitors)}"), topic)
                continue
            self.pods[pod].add(names.monitor_name(uav))
            self.on_answered_s(uav, cv.ns_s(ns), topic)

    def on_pod_liveliness(self, pod: str, info) -> None:
        """The liveliness of a pod's writer is that of every participant it answered for."""
        for name in sorted(self.pods[pod]):
            self.on_liveliness(name, info)

    def on_liveliness(self, name: str, info) -> None:
        """A participant's process is gone when the last writer of its answer topic stops being
        alive (lease lapsed: killed) or goes away (exited); it comes back if one is alive again."""
        if info.alive_count == 0 and (info.alive_count_change < 0 or info.not_alive_count_change > 0):
            self.barrier.writer_gone(name)
        elif info.alive_count > 0:
            self.barrier.writer_alive(name)

    def on_ready(self, msg: LockstepAck) -> None:
        self.ready.add(cv.ack_of(msg)[0])

    def on_adjacency(self, msg: Adjacency) -> None:
        try:
            row = cv.adjacency_of(msg, self.ids)
        except BadMessage as exc:
            self.drop("adjacency", exc)
            return
        if row.epoch == 0:
            self.initial_rows.setdefault(row.uav, list(row.receive_from))
        # a monitor's latest row is its graph (in real time a monitor may follow an agreed history
        # back to an epoch it had passed: docs/design.md)
        self.rows[row.uav] = (row.epoch, list(row.receive_from))
        self.failed_by[row.uav] = set(row.failed)

    @property
    def isolated(self) -> set[int]:
        return set().union(*self.failed_by.values())

    def publish_markers(self, t: float) -> None:
        ref = self.p.reference.sample(t)
        isolated = self.isolated
        current = {u: row for u, (_e, row) in self.rows.items() if u not in isolated}
        self.marker_pub.publish(self.painter.paint(cv.time_msg(t), self.ids, self.world.states[:, :2],
                                                   ref.centre + ref.slots, self.initial_rows, current,
                                                   {f.uav for f in self.world.failed_at(t)}, isolated))

    def on_inject(self, req, resp):
        """``/sim/inject_failure``: an unknown UAV or kind, a time that is not finite, or a UAV that
        fails already is refused with the reason."""
        try:
            f = cv.failure_of_request(req, step_time(self.k, self.p.dt_s))
            if f.uav not in self.ids:
                raise ValueError(f"unknown UAV {f.uav}; UAVs are {list(self.ids)}")
            if f.uav in self.world.failures:
                raise ValueError(f"UAV {f.uav} already fails at {self.world.failures[f.uav].time_s} s")
            if f.spec.process:
                raise ValueError(f"kind {f.kind!r} is a process fault: the launcher causes it (fly --fail "
                                 f"{f.uav}@TIME:{f.kind}); the simulator cannot stop another process")
            if f.kind in (RADIO_LOSS, SENSOR_BIAS) and not self.truth_pubs:
                raise ValueError(f"kind {f.kind} must be scheduled before the flight (--fail "
                                 f"UAV@TIME:{f.kind}): the flight record needs the ground-truth topics it starts")
        except ValueError as exc:
            resp.accepted, resp.message = False, str(exc)
            return resp
        self.world.inject(f)
        value = "" if f.value is None else f" {f.value:g} {f.spec.unit}"
        resp.accepted, resp.message = True, f"UAV {f.uav} fails ({f.kind}{value}) at {f.time_s:.3f} s"
        self.get_logger().info(resp.message)
        return resp

    # -- stepping -------------------------------------------------------------------------------------
    def publish_step(self, k: int) -> None:
        t = step_time(k, self.p.dt_s)
        self.clock_pub.publish(cv.clock_msg(t))
        obs = observe(self.world.states, self.rng, self.sigma, self.world.fix_offsets(t))
        failed = self.world.failed_at(t)
        for f in failed:
            if f.kind == RADIO_LOSS and f.uav not in self.silent:
                self.silent.add(f.uav)
                self.silent_pub.publish(cv.ack_msg(str(f.uav), k))
                self.barrier.excuse(names.agent_name(f.uav))
                self.barrier.excuse(names.monitor_name(f.uav))
        # the stream the step waits on goes first: with the pod transport every agent and monitor reads the
        # broadcast, and at 100 UAVs the odometry ahead of it was about 6 ms of this node's CPU a step (no change
        # in the step time could be measured at 50 UAVs: docs/design.md, "Speed: the levers")
        if self.pods:
            self.publish_states(t, obs)
        for r, u in enumerate(self.ids):
            if self.truth_pubs:
                self.truth_pubs[u].publish(cv.odometry_msg(u, self.world.states[r], t, self.truth_msgs[u]))
            # with the pod transport no node reads a UAV's odometry (the broadcast carries the same values): it is
            # sent only while something subscribes to it (a user's topic echo), and the recorder leaves it out
            if u not in self.silent and (not self.pods or self.odom_pubs[u].get_subscription_count()):
                self.odom_pubs[u].publish(cv.odometry_msg(u, obs[r], t, self.odom_msgs[u]))
        if not self.pods:
            self.publish_states(t, obs)
        for f in failed + [f for f in self.process_faults.values() if f.time_s <= t]:
            if f.uav not in self.announced:
                self.announced.add(f.uav)
                self.fault_pub.publish(cv.fault_event_msg(f, t))
                self.get_logger().info(f"t={t:.2f} s: UAV {f.uav} failed ({f.kind})")
        if k % self.markers_every == 0:
            self.publish_markers(t)

    def publish_states(self, t: float, obs) -> None:
        """The positioning broadcast of time ``t``: the observed states of the UAVs not silent, and the ranges."""
        rows = [r for r, u in enumerate(self.ids) if u not in self.silent]
        ranges = NO_RANGES  # none, or none at this step (ranging.period_s: the monitors hold the last round's)
        if self.ranger is not None and ranging_round(self.k, self.ranging_every):
            ranges = self.ranger.measure(self.world.states, tuple(self.silent))
        self.states_pub.publish(cv.states_msg([self.ids[r] for r in rows], obs[rows], t, self.states_msg, ranges,
                                              self.flown_stamps[rows]))

    def declare_lost(self, name: str, k: int, why: str) -> None:
        self.barrier.lose(name)
        self.dead_pub.publish(cv.ack_msg(name, k))
        t = step_time(k, self.p.dt_s)
        self.get_logger().error(f"t={t:.2f} s: {name} {why}; no longer waiting for it")
        for u in self.agents:
            if name == names.agent_name(u) and (u not in self.world.failures or self.world.failures[u].time_s > t):
                self.world.inject(Failure(u, t, "stop"))  # no commands any more: held at zero
                self.get_logger().error(f"UAV {u} receives no commands: held at zero command from {t:.2f} s")

    def integrate(self, k: int, commands: np.ndarray, stamps: Sequence[Optional[int]]) -> None:
        """Fly the period after step ``k`` under ``commands``, the agents' commands of the steps ``stamps``
        (None: none of its agent's)."""
        self.world.step(step_time(k, self.p.dt_s), commands, self.p.dt_s, self.p.substeps)
        self.flown_stamps = np.array([math.nan if m is None else step_time(m, self.p.dt_s) for m in stamps])
        self.commands.prune(k + 1)

    def spin_until(self, executor, done, timeout_s: float) -> bool:
        """Spin until ``done()`` or ``timeout_s``; what has arrived is taken at least once, however late: a
        real-time simulator behind the wall clock had ``timeout_s`` 0 at every step, took no input while it
        caught up, and flew every UAV on the commands it had (3 s of a flight under load in CI)."""
        deadline = time.monotonic() + timeout_s
        spun = False
        while not done():
            left = deadline - time.monotonic()
            if left < 0 and spun:
                return False
            if stop_requested():
                raise Stopped
            executor.spin_once(timeout_sec=min(WAIT_S, max(0.0, left)))
            spun = True
        return True

    def run(self) -> None:
        executor = make_executor()
        executor.add_node(self)
        want = self.barrier.participants
        if not self.spin_until(executor, lambda: all(n in self.ready for n in want), self.start_timeout):
            for name in want:
                if name not in self.ready:
                    self.declare_lost(name, 0, f"was not ready within {self.start_timeout:g} s")
        self.spin_until(executor, lambda: self.other_simulator() or time.monotonic() - self.started_at >= DISCOVERY_S,
                        DISCOVERY_S)
        if self.other_simulator():
            self.refuse_to_fly()
        if self.wait_for_recorder and not self.spin_until(
                executor, lambda: self.marker_pub.get_subscription_count() > 0, self.start_timeout):
            self.get_logger().error("no recorder subscribed to /formation/markers; flying anyway")
        self.get_logger().info(f"all {len(want) - len(self.barrier.lost)} participants ready; flying "
                               f"{self.duration:g} s in {self.p.mode} mode")
        if self.lockstep:
            self.run_lockstep(executor)
        else:
            self.run_realtime(executor)
        self.flush(timeout_s=5.0)  # a recorder that fell behind takes the last steps before we exit
        done = f"flight done: {self.n_steps} steps, t = {step_time(self.n_steps, self.p.dt_s):g} s"
        if self.lockstep and self.n_steps:
            done += (f"; {1e3 * self.wall_total / (self.n_steps + 1):.1f} ms a step, the slowest "
                     f"{1e3 * self.slowest[0]:.0f} ms at t = {step_time(self.slowest[1], self.p.dt_s):g} s")
        self.get_logger().info(done)

    def other_simulator(self, named: bool = False) -> bool:
        """Another writer of /clock on this domain (this one is the first); ``named``: another ``sim_world``'s only.
        Before the flight any other writer refuses it (a ``bag play`` of ``/clock`` would set the nodes' clocks
        too); once it has published, only another simulator does (a user's ``topic pub /clock`` during a long
        step 0 is no reason to end a flight)."""
        if not named:
            return self.count_publishers(names.CLOCK) > 1
        return sum(info.node_name == names.SIM_NODE for info in self.get_publishers_info_by_topic(names.CLOCK)) > 1

    def refuse_to_fly(self, when: str = "") -> None:
        """Stop with exit code 3: another simulator flies on this domain (``when``: what this one had done)."""
        self.get_logger().fatal(f"another simulator publishes {names.CLOCK} on this ROS domain{when}: not flying "
                                "(give each flight a domain of its own)")
        raise SystemExit(3)

    def step_statistics(self) -> dict:
        """Lockstep: the median and 95th percentile of the step's wall time after the first
        :data:`WARM_UP_STEPS` (start-up, first deliveries) [ms], and how many steps they cover."""
        measured = self.step_ms[WARM_UP_STEPS:]
        if not measured:
            return {}
        p50, p95 = np.percentile(measured, [50, 95])
        return {"step_ms_median": f"{p50:.3f}", "step_ms_p95": f"{p95:.3f}", "steps_measured": len(measured)}

    def wait_for_step(self, executor, k: int) -> None:
        """Spin until every participant not lost has answered step ``k``, declaring lost those the
        barrier gives up on."""
        while self.barrier.owing():
            for name, why in self.barrier.poll():
                self.declare_lost(name, k, why)
            if (slow := self.barrier.slow()) is not None:
                self.get_logger().warn(f"t={step_time(k, self.p.dt_s):.2f} s: step {k} still waits after 1 s "
                                       f"for {', '.join(slow)}")
            if stop_requested():
                raise Stopped
            if k == 0 and self.other_simulator(named=True):  # its participants are another flight's (DISCOVERY_S)
                self.refuse_to_fly(" (found while step 0 waited for its answers)")
            executor.spin_once(timeout_sec=WAIT_S)

    def run_lockstep(self, executor) -> None:
        for k in range(self.n_steps + 1):
            self.k = k
            t0 = time.monotonic()
            self.barrier.begin(k)
            self.publish_step(k)
            self.wait_for_step(executor, k)
            wall = time.monotonic() - t0
            self.step_ms.append(1e3 * wall)
            self.wall_total += wall
            if wall > self.slowest[0]:
                self.slowest = (wall, k)
            if k == self.n_steps:
                break
            got = [self.commands.get(u, k) for u in self.ids]
            self.integrate(k, np.array([np.zeros(2) if c is None else c for c in got]),
                           [None if c is None else k for c in got])

    def run_realtime(self, executor) -> None:
        t0 = time.monotonic()
        for k in range(self.n_steps + 1):
            self.k = k
            self.publish_step(k)
            if k == self.n_steps:
                break
            left = t0 + (k + 1) * self.p.dt_s - time.monotonic()
            if left < 0:  # behind the wall clock: the step is flown at once, on the inputs that came
                self.health.count("steps_late")
            self.spin_until(executor, lambda: False, max(0.0, left))
            self.integrate(k, np.array([self.latest_cmd[u] for u in self.ids]),
                           [self.commands.latest[u][0] if u in self.commands.latest else None for u in self.ids])


def main(args: Optional[list[str]] = None) -> int:
    return run_node(SimNode, args)


if __name__ == "__main__":
    raise SystemExit(main())
