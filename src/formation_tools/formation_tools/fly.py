"""``scripts/formation fly``: the distributed system, one OS process per node.

Writes a ROS parameter file from the scenario, starts the bag recorder, then
``sim_world``, one ``uav_agent`` and one ``fdi_monitor`` per UAV (13 processes
for the paper scenario, each with its own log file), shows live progress, and
shuts everything down cleanly at the end or on Ctrl-C (SIGINT, then SIGTERM,
then SIGKILL).  ``summary.json``, ``states.csv``, ``fdi.csv`` and the figures are
then computed from the bag.
"""

from __future__ import annotations

import math
import shutil
import sys
import time
from dataclasses import dataclass, field
from pathlib import Path
from typing import Optional

import yaml

from formation_tools.processes import RosProcess, find_executable
from formation_tools.scenario import Scenario
from uav_agent.ros_common import format_graph

#: wall seconds a lockstep participant may stay silent before the simulator gives up on it
LOCKSTEP_TIMEOUT_S = 20.0


def parameters(sc: Scenario, mode: str, thresholds_file: Path) -> dict:
    """The ROS parameter file of a flight: one section per node (fully qualified name)."""
    ref = sc.reference()
    common = {
        "use_sim_time": True,
        "uav_ids": list(sc.ids),
        "slots_m": [float(x) for xy in ref.slots0 for x in xy],
        "turns": "; ".join(f"{t.start_s!r} {math.degrees(t.angle_rad)!r} {math.degrees(t.rate_rad_s)!r}"
                           for t in sc.turns),
        "formation_speed_m_s": float(sc.speed_m_s),
        "centre0_m": [float(c) for c in sc.centre0],
        "gains": {"alpha": sc.gains.alpha, "beta": sc.gains.beta, "gamma": sc.gains.gamma},
        "vehicle": {"alpha_v_s": sc.vehicle.alpha_v_s, "alpha_w_s": sc.vehicle.alpha_w_s, "d_m": sc.vehicle.d_m,
                    "v_c_max_m_s": sc.vehicle.v_c_max_m_s, "omega_c_max_rad_s": sc.vehicle.omega_c_max_rad_s},
        "control_period_s": float(sc.dt_s),
        "physics_substeps": int(sc.substeps),
        "mode": mode,
        "lockstep_timeout_s": LOCKSTEP_TIMEOUT_S,
    }
    out = {"/sim_world": {"ros__parameters": {
        **common,
        "initial_states": [float(x) for x in sc.initial_states().ravel()],
        "failures": " ".join(f"{f.uav}@{f.time_s!r}:{f.kind}" for f in sc.failures),
        "noise": {"position_sigma_m": float(sc.noise_sigma_m), "seed": int(sc.seed)},
        "duration_s": float(sc.duration_s),
        "wait_for_recorder": True,  # /clock and /formation/markers are volatile: the bag must have them all
    }}}
    for u in sc.ids:
        out[f"/uav{u}/uav_agent"] = {"ros__parameters": {
            **common, "uav_id": u, "receive_from": ",".join(str(j) for j in sc.receive_from[u])}}
        out[f"/uav{u}/fdi_monitor"] = {"ros__parameters": {
            **common, "uav_id": u, "graph": format_graph(sc.receive_from),
            "fdi": {"enabled": sc.fdi.enabled, "method": sc.fdi.method, "buffer_s": sc.fdi.buffer_s,
                    "detect_range_m": sc.fdi.detect_range_m, "threshold_model": sc.fdi.thresholds.model,
                    "settle_s": sc.fdi.thresholds.settle_s, "thresholds_file": str(thresholds_file)}}}
    return out


class _NoAliases(yaml.SafeDumper):
    """rcl's parameter-file parser refuses YAML aliases: write every section out in full."""

    def ignore_aliases(self, data) -> bool:
        return True


@dataclass
class Flight:
    """The processes of one flight and what the launcher saw of them."""

    run_dir: Path
    processes: dict[str, RosProcess] = field(default_factory=dict)
    recorder: Optional[RosProcess] = None
    died: dict[str, int] = field(default_factory=dict)
    #: nodes that did not stop on SIGINT or SIGTERM after the flight and were killed: a hang in
    #: their teardown, reported as a warning (their flight was over; the recorder, stopped last,
    #: keeps all they delivered)
    hung: list[str] = field(default_factory=list)

    def start(self, name: str, argv: list, log_dir: Path) -> RosProcess:
        proc = RosProcess(argv, log_dir / f"{name.replace('/', '_')}.log", stack_dump_on_kill=True).start()
        self.processes[name] = proc
        return proc

    def check(self, report) -> None:
        """Note every node that died on its own (not sim_world finishing)."""
        for name, proc in self.processes.items():
            if name in self.died or proc.running:
                continue
            code = proc.popen.returncode
            if name == "sim_world" and code == 0:
                continue
            self.died[name] = code
            report(f"fly: {name} died (exit code {code}); log {proc.log_path}")

    def stop_all(self) -> dict[str, int]:
        codes = {}
        for proc in self.processes.values():
            proc.interrupt()  # SIGINT to all at once, then wait and escalate one by one
        for name, proc in self.processes.items():
            codes[name] = proc.stop(sigint_timeout_s=10.0)
        if self.recorder is not None:
            codes["bag_recorder"] = self.recorder.stop(sigint_timeout_s=30.0)
        return codes


def fly(sc: Scenario, mode: str, run_dir: Path, progress: bool = True) -> tuple[Flight, float]:
    """Fly ``sc`` as separate processes; returns the flight and its wall time [s]."""
    import rclpy
    from rclpy.executors import SingleThreadedExecutor
    from rclpy.node import Node

    from formation_msgs.msg import FailureReport, FaultEvent, LockstepAck
    from rosgraph_msgs.msg import Clock as ClockMsg
    from uav_agent.ros_common import CLOCK, FAULT_EVENTS, LOCKSTEP_DEAD, failure_topic, qos, stamp_s

    run_dir.mkdir(parents=True, exist_ok=True)
    log_dir = run_dir / "logs"
    log_dir.mkdir(exist_ok=True)
    thresholds = run_dir / "thresholds.yaml"
    if sc.thresholds_path is not None:
        shutil.copyfile(sc.thresholds_path, thresholds)
    if sc.path is not None:
        shutil.copyfile(sc.path, run_dir / "scenario.yaml")
    params = run_dir / "params.yaml"
    params.write_text("# ROS parameter file of this flight, written by scripts/formation fly\n"
                      + yaml.dump(parameters(sc, mode, thresholds.resolve()), Dumper=_NoAliases, sort_keys=False,
                                  width=120))

    say = (lambda msg: print(msg, file=sys.stderr, flush=True))
    flight = Flight(run_dir)
    flight.recorder = RosProcess([find_executable("formation_tools", "bag_recorder"), "-a", "-o",
                                  str(run_dir / "bag")], log_dir / "bag_recorder.log").start()
    args = ["--ros-args", "--params-file", str(params)]
    flight.start("sim_world", [find_executable("sim_world", "sim_world"), *args], log_dir)
    for u in sc.ids:
        flight.start(f"uav{u}/uav_agent", [find_executable("uav_agent", "uav_agent"), *args, "-r", f"__ns:=/uav{u}"],
                     log_dir)
        flight.start(f"uav{u}/fdi_monitor", [find_executable("fdi_monitor", "fdi_monitor"), *args,
                                              "-r", f"__ns:=/uav{u}"], log_dir)
    say(f"fly: {sc.name}, {len(flight.processes)} node processes ({mode}), logs in {log_dir}")

    rclpy.init()
    node = Node("fly_progress")
    seen = {"t": 0.0}
    events: list[str] = []
    node.create_subscription(ClockMsg, CLOCK, lambda m: seen.__setitem__("t", stamp_s(m.clock)), qos("clock"))
    node.create_subscription(FaultEvent, FAULT_EVENTS,
                             lambda m: events.append(f"UAV {m.uav_id} failed ({m.kind}) at {stamp_s(m.onset):.2f} s"),
                             qos("events"))
    reported: set[int] = set()

    def on_failure(m) -> None:
        if m.epoch not in reported:
            reported.add(m.epoch)
            events.append(f"UAV {m.failed_id} isolated at {stamp_s(m.isolation_time):.2f} s")

    for u in sc.ids:
        node.create_subscription(FailureReport, failure_topic(u), on_failure, qos("events"))
    node.create_subscription(LockstepAck, LOCKSTEP_DEAD, lambda m: events.append(f"{m.participant} lost"),
                             qos("events"))
    executor = SingleThreadedExecutor()
    executor.add_node(node)
    t0 = time.monotonic()
    last = 0.0
    tty = sys.stderr.isatty()
    try:
        sim = flight.processes["sim_world"]
        while sim.running:
            executor.spin_once(timeout_sec=0.1)
            flight.check(say)
            while events:
                say(("\n" if tty else "") + f"fly: {events.pop(0)}")
            now = time.monotonic()
            if progress and now - last > (0.5 if tty else 10.0):
                last = now
                rtf = seen["t"] / (now - t0) if now > t0 else 0.0
                line = f"fly: t = {seen['t']:6.1f} / {sc.duration_s:g} s  (x{rtf:.1f} real time)"
                print(("\r" + line) if tty else line, end="" if tty else "\n", file=sys.stderr, flush=True)
        wall = time.monotonic() - t0
        for _ in range(5):
            executor.spin_once(timeout_sec=0.05)
        while events:
            say(f"fly: {events.pop(0)}")
        if tty:
            print(file=sys.stderr)
    except KeyboardInterrupt:
        say("\nfly: interrupted, stopping every node")
        wall = time.monotonic() - t0
    finally:
        flight.check(say)
        codes = flight.stop_all()
        executor.shutdown()
        node.destroy_node()
        rclpy.try_shutdown()
    for name, code in codes.items():
        if code == -9 and name not in flight.died and name != "bag_recorder":
            flight.hung.append(name)
            say(f"fly: warning: {name} did not stop on SIGINT or SIGTERM and was killed; its Python "
                f"stacks are at the end of {flight.processes[name].log_path}")
        elif code not in (0, -2, 130) and name not in flight.died and name != "bag_recorder":
            flight.died[name] = code
            say(f"fly: {name} exited with code {code} at shutdown; log {flight.processes[name].log_path}")
    if codes.get("bag_recorder") not in (0, None):
        flight.died["bag_recorder"] = codes["bag_recorder"]
        say(f"fly: the bag recorder exited with code {codes['bag_recorder']}; log {log_dir / 'bag_recorder.log'}")
    return flight, wall
