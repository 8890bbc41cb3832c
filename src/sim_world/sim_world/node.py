"""``sim_world``: integrates the vehicles, injects failures and keeps the clock (one node).

Publishes ``/clock``, every UAV's ``/uavN/odom`` (``nav_msgs/Odometry``, world
frame, REP 103; position noise added here, seeded) and ``/uavN/ground_truth``
(the same without noise, for scoring; only when there is noise), ground-truth ``formation_msgs/FaultEvent``s
on ``/sim/fault_events`` and the live picture ``/formation/markers`` (:mod:`sim_world.markers`); subscribes to ``/uavN/cmd_vel``; serves
``/sim/inject_failure`` (``formation_msgs/srv/InjectFailure``).  The physics is
:class:`sim_world.dynamics.World`, what the in-process simulation steps.

Lockstep (default): step ``k`` publishes the odometry of ``t_k``, then waits
until every live agent has sent its command of step ``k`` and every live monitor
has published its indices of step ``k``, then integrates to ``t_k+1``.  A participant is
declared lost on ``/lockstep/dead`` and no longer waited for when its process is gone (the
liveliness of its stream writer lapses, :data:`~uav_agent.ros_common.LIVELINESS_LEASE_S`, and
stays lapsed for :data:`GONE_GRACE_S` more: DDS asserts it from its own thread, and a starved
node that misses a lease comes back) or, as a backstop for a live but hung process, when it
does not answer within ``lockstep_timeout_s`` (wall clock).  A lost agent's UAV is held at
zero command from then on, as for a total breakdown.  Real time: a wall-clock timer
steps the world with the latest commands.
"""

from __future__ import annotations

import time
from typing import Optional

import numpy as np
from diagnostic_msgs.msg import DiagnosticArray
from geometry_msgs.msg import TwistStamped
from nav_msgs.msg import Odometry
from rclpy.clock import Clock, ClockType
from rclpy.parameter import Parameter
from rosgraph_msgs.msg import Clock as ClockMsg
from visualization_msgs.msg import MarkerArray

from formation_msgs.msg import Adjacency, FaultEvent, FdiIndexArray, LockstepAck
from formation_msgs.srv import InjectFailure
from sim_world.dynamics import FAILURE_KINDS, Failure, World, observe
from sim_world.markers import marker_array
from uav_agent.reference import step_time
from uav_agent.ros_common import (FormationNode, grid_step, CLOCK, DIAGNOSTICS, FAULT_EVENTS, INJECT_FAILURE, LOCKSTEP_DEAD, MARKERS,
                                  LOCKSTEP_READY, BadMessage, Health, ParameterError, adjacency_topic, agent_name, cmd_topic,
                                  command_of, declare, declare_formation, fdi_index_topic, fill_odometry, ground_truth_topic,
                                  make_executor, monitor_name, odom_topic, parse_id_list, qos, run_node, set_stamp)


#: how long a participant's writer must stay not alive before it is declared lost [s] (wall clock)
GONE_GRACE_S = 3.0


def parse_failures(text: str, ids) -> list[Failure]:
    """``'1@85:stop 5@135'`` -> failures; raises ParameterError naming the entry."""
    out = []
    for part in text.split():
        head, _, kind = part.partition(":")
        uav_s, _, time_s = head.partition("@")
        try:
            f = Failure(int(uav_s), float(time_s), kind or "stop")
        except ValueError:
            raise ParameterError(f"parameter 'failures': bad entry {part!r}; allowed: UAV@TIME[:KIND], "
                                 f"kinds {list(FAILURE_KINDS)}") from None
        if f.uav not in ids:
            raise ParameterError(f"parameter 'failures': UAV {f.uav} in {part!r}; allowed: one of {list(ids)}")
        out.append(f)
    return out


class SimNode(FormationNode):
    def __init__(self) -> None:
        super().__init__("sim_world")
        self.p = declare_formation(self)
        ids = self.p.ids
        init = declare(self, "initial_states", Parameter.Type.DOUBLE_ARRAY,
                       "initial (x, y, psi, v, omega) of each UAV in uav_ids order [m, m, rad, m/s, rad/s]")
        if len(init) != 5 * len(ids):
            raise ParameterError(f"parameter 'initial_states': got {len(init)} numbers; allowed: 5 per UAV = "
                                 f"{5 * len(ids)}")
        failures = parse_failures(declare(self, "failures", "", "scheduled failures, 'UAV@TIME[:KIND]' "
                                          "separated by spaces, e.g. '1@85:stop 5@135:stop'"), ids)
        self.sigma = declare(self, "noise.position_sigma_m", 0.0, "noise on every broadcast position [m]",
                             lo=0.0, hi=10.0)
        seed = declare(self, "noise.seed", 1, "noise seed", lo=0, hi=2**31 - 1)
        self.duration = declare(self, "duration_s", 220.0, "flight duration [s]", lo=0.001, hi=36000.0)
        self.agents = parse_id_list(declare(self, "agents", ",".join(map(str, ids)),
                                            "UAVs whose agent takes part (is waited for in lockstep)"), "agents", ids)
        self.monitors = parse_id_list(declare(self, "monitors", ",".join(map(str, ids)),
                                              "UAVs whose monitor takes part"), "monitors", ids)
        self.wait_for_recorder = declare(self, "wait_for_recorder", False,
                                         "wait, before the first step, until a recorder subscribes to every topic")
        self.start_timeout = declare(self, "start_timeout_s", 60.0,
                                     "wall time to wait for every participant to be ready [s]", lo=0.1, hi=3600.0)
        self.ids = ids
        self.world = World(ids, np.array(init).reshape(len(ids), 5), self.p.vehicle, failures)
        self.rng = np.random.default_rng(seed) if self.sigma > 0 else None
        self.health = Health("sim_world")
        self.wall = Clock(clock_type=ClockType.STEADY_TIME)
        self.n_steps = int(round(self.duration / self.p.dt_s))
        self.k = 0

        self.clock_pub = self.pub(ClockMsg, CLOCK, qos("clock"))
        self.odom_pubs = {u: self.pub(Odometry, odom_topic(u), qos("stream")) for u in ids}
        # Without noise the odometry is the ground truth: /uavN/ground_truth only exists with noise.
        self.truth_pubs = ({u: self.pub(Odometry, ground_truth_topic(u), qos("stream")) for u in ids}
                           if self.sigma > 0 else {})
        self.fault_pub = self.pub(FaultEvent, FAULT_EVENTS, qos("events"))
        self.dead_pub = self.pub(LockstepAck, LOCKSTEP_DEAD, qos("events"))
        self.diag_pub = self.pub(DiagnosticArray, DIAGNOSTICS, 10)
        self.marker_pub = self.pub(MarkerArray, MARKERS, 10)
        self.markers_every = max(1, int(round(declare(self, "markers_period_s", 0.2,
                                                      "sim-time period of /formation/markers [s]", lo=0.0, hi=3600.0)
                                              / self.p.dt_s)))
        # what the picture shows of the graph: every monitor's latched adjacency
        self.initial_rows: dict[int, list[int]] = {}
        self.rows: dict[int, tuple[int, list[int]]] = {}
        self.isolated: set[int] = set()
        for u in ids:
            self.sub(Adjacency, adjacency_topic(u), self.on_adjacency, qos("latched"))
        for u in ids:
            self.sub(TwistStamped, cmd_topic(u), lambda m, u=u: self.on_cmd(u, m), qos("stream"),
                     liveliness=lambda info, u=u: self.on_liveliness(agent_name(u), info))
        for u in self.monitors:  # a monitor's answer to step k is its index array of step k
            self.sub(FdiIndexArray, fdi_index_topic(u), lambda m, u=u: self.on_index(u, m), qos("stream"),
                     liveliness=lambda info, u=u: self.on_liveliness(monitor_name(u), info))
        self.sub(LockstepAck, LOCKSTEP_READY, self.on_ready, qos("events"))
        self.create_service(InjectFailure, INJECT_FAILURE, self.on_inject)
        self.cmd: dict[tuple[int, int], np.ndarray] = {}
        # Real time, before an agent's first command: each autopilot holds its speed and turn rate.
        self.latest_cmd = {u: self.world.states[r, 3:5].copy() for r, u in enumerate(ids)}
        self.acks: set[tuple[str, int]] = set()
        self.ready: set[str] = set()
        self.lost: set[str] = set()
        self.gone: dict[str, float] = {}  # participants whose writer's liveliness lapsed -> since (monotonic)
        self.wall_total, self.slowest = 0.0, (0.0, 0)  # lockstep: wall time of the steps [s], (slowest, its k)
        self.announced: set[int] = set()
        self.create_timer(1.0, self.publish_health, clock=self.wall)

    # -- inputs -------------------------------------------------------------------------------------
    def on_cmd(self, uav: int, msg: TwistStamped) -> None:
        try:
            u = command_of(msg)
            k = grid_step(msg.header.stamp, self.p.dt_s)
        except BadMessage as exc:
            self.health.drop("cmd", f"/uav{uav}/cmd_vel: {exc}")
            return
        if k < self.k:
            self.health.count("cmd_late")
            return
        self.cmd[(uav, k)] = u
        self.latest_cmd[uav] = u

    def on_index(self, uav: int, msg: FdiIndexArray) -> None:
        try:
            self.acks.add((monitor_name(uav), grid_step(msg.header.stamp, self.p.dt_s)))
        except BadMessage as exc:
            self.health.drop("fdi_index", str(exc))

    def on_liveliness(self, name: str, info) -> None:
        """A participant's process is gone when the last writer of its answer topic stops being
        alive (lease lapsed: killed) or goes away (exited); it comes back if one is alive again."""
        if info.alive_count == 0 and (info.alive_count_change < 0 or info.not_alive_count_change > 0):
            self.gone.setdefault(name, time.monotonic())
        elif info.alive_count > 0:
            self.gone.pop(name, None)

    def on_ready(self, msg: LockstepAck) -> None:
        self.ready.add(msg.participant)

    def on_adjacency(self, msg: Adjacency) -> None:
        row = [int(j) for j in msg.receive_from]
        if msg.epoch == 0:
            self.initial_rows.setdefault(int(msg.uav_id), row)
        if int(msg.uav_id) not in self.rows or self.rows[int(msg.uav_id)][0] <= msg.epoch:
            self.rows[int(msg.uav_id)] = (int(msg.epoch), row)
        self.isolated.update(int(f) for f in msg.failed_ids)

    def publish_markers(self, t: float) -> None:
        ref = self.p.reference.sample(t)
        current = {u: row for u, (_e, row) in self.rows.items() if u not in self.isolated}
        stamp = self.get_clock().now().to_msg()
        set_stamp(stamp, t)
        pts = self.world.states[:, :2]
        self.marker_pub.publish(marker_array(stamp, self.ids, pts, ref.centre + ref.slots, self.initial_rows,
                                             current, {f.uav for f in self.world.failed_at(t)}, self.isolated))

    def on_inject(self, req, resp):
        now = step_time(self.k, self.p.dt_s)
        if req.uav_id not in self.ids:
            resp.accepted, resp.message = False, f"unknown UAV {req.uav_id}; UAVs are {list(self.ids)}"
        elif req.kind not in FAILURE_KINDS:
            resp.accepted, resp.message = False, f"unknown kind {req.kind!r}; allowed {list(FAILURE_KINDS)}"
        elif req.uav_id in self.world.failures:
            resp.accepted, resp.message = False, f"UAV {req.uav_id} already fails at {self.world.failures[req.uav_id].time_s} s"
        else:
            t = max(float(req.time_s), now) if req.time_s > 0 else now
            self.world.inject(Failure(int(req.uav_id), t, req.kind))
            resp.accepted, resp.message = True, f"UAV {req.uav_id} fails ({req.kind}) at {t:.3f} s"
            self.get_logger().info(resp.message)
        return resp

    # -- stepping -------------------------------------------------------------------------------------
    def participants(self) -> list[str]:
        return [agent_name(u) for u in self.agents] + [monitor_name(u) for u in self.monitors]

    def publish_step(self, k: int) -> None:
        t = step_time(k, self.p.dt_s)
        clk = ClockMsg()
        set_stamp(clk.clock, t)
        self.clock_pub.publish(clk)
        obs = observe(self.world.states, self.rng, self.sigma)
        for r, u in enumerate(self.ids):
            if self.truth_pubs:
                self.truth_pubs[u].publish(fill_odometry(Odometry(), u, self.world.states[r], t))
            self.odom_pubs[u].publish(fill_odometry(Odometry(), u, obs[r], t))
        for f in self.world.failed_at(t):
            if f.uav not in self.announced:
                self.announced.add(f.uav)
                ev = FaultEvent(uav_id=f.uav, kind=f.kind)
                set_stamp(ev.header.stamp, t)
                set_stamp(ev.onset, f.time_s)
                self.fault_pub.publish(ev)
                self.get_logger().info(f"t={t:.2f} s: UAV {f.uav} failed ({f.kind})")
        if k % self.markers_every == 0:
            self.publish_markers(t)

    def step_complete(self, k: int) -> list[str]:
        """The participants still owing step ``k``."""
        missing = []
        for u in self.agents:
            name = agent_name(u)
            if name not in self.lost and (u, k) not in self.cmd:
                missing.append(name)
        for u in self.monitors:
            name = monitor_name(u)
            if name not in self.lost and (name, k) not in self.acks:
                missing.append(name)
        return missing

    def declare_lost(self, name: str, k: int, why: str = "") -> None:
        self.lost.add(name)
        self.dead_pub.publish(LockstepAck(participant=name, step=k))
        t = step_time(k, self.p.dt_s)
        why = why or f"did not answer step {k} within {self.p.timeout_s:g} s"
        self.get_logger().error(f"t={t:.2f} s: {name} {why}; no longer waiting for it")
        for u in self.agents:
            if name == agent_name(u) and u not in self.world.failures:
                self.world.inject(Failure(u, t, "stop"))  # no commands any more: held at zero
                self.get_logger().error(f"UAV {u} receives no commands: held at zero command from {t:.2f} s")

    def integrate(self, k: int, commands: np.ndarray) -> None:
        self.world.step(step_time(k, self.p.dt_s), commands, self.p.dt_s, self.p.substeps)
        for key in [key for key in self.cmd if key[1] <= k]:
            del self.cmd[key]
        self.acks = {a for a in self.acks if a[1] > k}

    def spin_until(self, executor, done, timeout_s: float) -> bool:
        deadline = time.monotonic() + timeout_s
        while not done():
            if time.monotonic() > deadline:
                return False
            executor.spin_once(timeout_sec=0.002)
        return True

    def run(self) -> None:
        executor = make_executor()
        executor.add_node(self)
        want = self.participants()
        ok = self.spin_until(executor, lambda: all(n in self.ready for n in want), self.start_timeout)
        if not ok:
            for name in want:
                if name not in self.ready:
                    self.declare_lost(name, 0, f"was not ready within {self.start_timeout:g} s")
        if self.wait_for_recorder and not self.spin_until(
                executor, lambda: self.marker_pub.get_subscription_count() > 0, self.start_timeout):
            self.get_logger().error("no recorder subscribed to /formation/markers; flying anyway")
        self.get_logger().info(f"all {len(want) - len(self.lost)} participants ready; flying "
                               f"{self.duration:g} s in {self.p.mode} mode")
        if self.p.mode == "lockstep":
            self.run_lockstep(executor)
        else:
            self.run_realtime(executor)
        self.flush(timeout_s=5.0)  # a recorder that fell behind takes the last steps before we exit
        done = f"flight done: {self.n_steps} steps, t = {step_time(self.n_steps, self.p.dt_s):g} s"
        if self.p.mode == "lockstep" and self.n_steps:
            done += (f"; {1e3 * self.wall_total / (self.n_steps + 1):.1f} ms a step, the slowest "
                     f"{1e3 * self.slowest[0]:.0f} ms at t = {step_time(self.slowest[1], self.p.dt_s):g} s")
        self.get_logger().info(done)

    def wait_for_step(self, executor, k: int) -> None:
        """Spin until every participant not lost has answered step ``k``; declare lost those that
        are gone, and after ``lockstep_timeout_s`` those that are still silent."""
        start = time.monotonic()
        deadline, warn_at = start + self.p.timeout_s, start + 1.0
        while missing := self.step_complete(k):
            now = time.monotonic()
            # a lapse that lasts GONE_GRACE_S: a starved process can miss a lease, a killed one never comes back
            for name in [n for n in missing if n in self.gone and now - self.gone[n] > GONE_GRACE_S]:
                self.declare_lost(name, k, f"is gone (the liveliness of its writer lapsed {now - self.gone[name]:.1f} s ago)"
                                           f" at step {k}")
            if now > warn_at:
                warn_at = float("inf")
                self.get_logger().warn(f"t={step_time(k, self.p.dt_s):.2f} s: step {k} still waits after 1 s "
                                       f"for {', '.join(missing)}")
            if now > deadline:
                for name in self.step_complete(k):
                    self.declare_lost(name, k)
            executor.spin_once(timeout_sec=0.002)

    def run_lockstep(self, executor) -> None:
        for k in range(self.n_steps + 1):
            self.k = k
            t0 = time.monotonic()
            self.publish_step(k)
            self.wait_for_step(executor, k)
            wall = time.monotonic() - t0
            self.wall_total += wall
            if wall > self.slowest[0]:
                self.slowest = (wall, k)
            if k == self.n_steps:
                break
            cmds = np.array([self.cmd.get((u, k), np.zeros(2)) for u in self.ids])
            self.integrate(k, cmds)

    def run_realtime(self, executor) -> None:
        t0 = time.monotonic()
        for k in range(self.n_steps + 1):
            self.k = k
            self.publish_step(k)
            if k == self.n_steps:
                break
            self.spin_until(executor, lambda: False, max(0.0, t0 + (k + 1) * self.p.dt_s - time.monotonic()))
            self.integrate(k, np.array([self.latest_cmd[u] for u in self.ids]))

    def publish_health(self) -> None:
        self.health.values.update(step=str(self.k), lost=",".join(sorted(self.lost)),
                                  slowest_step_ms=f"{1e3 * self.slowest[0]:.0f}",
                                  failed=",".join(map(str, sorted(self.world.failures))))
        self.diag_pub.publish(self.health.to_msg(self.get_clock().now().to_msg()))


def main(args: Optional[list[str]] = None) -> int:
    return run_node(SimNode, args)


if __name__ == "__main__":
    raise SystemExit(main())
