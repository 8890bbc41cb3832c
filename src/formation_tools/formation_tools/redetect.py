"""``scripts/formation redetect``: the real ``fdi_monitor`` nodes against the odometry of a recorded flight.

Starts one ``fdi_monitor`` process per UAV with the flight's own parameter file (``params.yaml``
in its run folder; ``--thresholds FILE`` swaps the threshold table), then plays the recorded
positioning broadcast (``/formation/states`` bytes; a bag recorded before it existed has it rebuilt
from the ``/uavN/odom`` of each step) step by step: step ``k`` is published once every monitor has published its
indices of step ``k - 1`` (a :class:`formation_core.lockstep.Barrier`, the simulator's own), so
the replay is deterministic and as fast as the monitors allow.  It reports the isolations the
monitors decide.  With the flight's thresholds it reproduces the flight's detections; with other
thresholds it is how the detector is tuned on recorded flights (the UAVs' motion is the
recording's: the agents do not fly again).
"""

from __future__ import annotations

import json
import sys
import time
from pathlib import Path
from typing import Optional

import rclpy
from rclpy.context import Context
from rclpy.executors import SingleThreadedExecutor
from rclpy.node import Node

from formation_core.errors import BadMessage
from formation_core.lockstep import Barrier
from formation_core.reference import step_time
from formation_msgs.msg import FailureReport, FdiIndexArray, FormationStates, LockstepAck
from formation_ros import conversions as cv
from formation_ros import names, qos
from formation_ros.params import monitor_sections, read_parameter_file, write_parameter_file
from formation_tools.bags.read import open_reader
from formation_tools.processes import RosProcess, find_executable


def redetect(run_dir: Path, thresholds: Optional[Path], out_dir: Path, timeout_s: float = 10.0) -> dict:
    """Replay ``run_dir/bag`` through fresh monitors; returns ``{"detections": [...], ...}``."""
    params = read_parameter_file(run_dir / "params.yaml")
    sections = monitor_sections(params)
    if not sections:
        raise ValueError(f"{run_dir / 'params.yaml'}: no fdi_monitor sections")
    ids = sorted(sections)
    dt = float(sections[ids[0]]["control_period_s"])
    out_dir.mkdir(parents=True, exist_ok=True)
    for p in sections.values():
        p["mode"] = "lockstep"
        p["use_sim_time"] = False
        if thresholds is not None:
            p["fdi"]["thresholds_file"] = str(Path(thresholds).resolve())
    new_params = write_parameter_file(out_dir / "params.yaml", params)
    logs = out_dir / "logs"
    logs.mkdir(exist_ok=True)
    procs = [RosProcess([find_executable("fdi_monitor", "fdi_monitor"), "--ros-args", "--params-file",
                         str(new_params), "-r", f"__ns:={names.namespace(u)}"],
                        logs / f"{names.monitor_name(u).replace('/', '_')}.log", stack_dump_on_kill=True).start()
             for u in ids]
    ctx = Context()
    rclpy.init(context=ctx)
    node = Node("redetect_player", context=ctx)
    ex = SingleThreadedExecutor(context=ctx)
    ex.add_node(node)
    ready: set[str] = set()
    barrier = Barrier([names.monitor_name(u) for u in ids], timeout_s=timeout_s)
    reports: dict[int, dict] = {}
    node.create_subscription(LockstepAck, names.LOCKSTEP_READY, lambda m: ready.add(cv.ack_of(m)[0]), qos.EVENTS_IN)
    for u in ids:
        node.create_subscription(FdiIndexArray, names.fdi_index_topic(u),
                                 lambda m, u=u: barrier.answer(names.monitor_name(u), cv.grid_step(m.header.stamp, dt)),
                                 qos.STREAM)

        def on_report(m, u=u):
            try:
                n = cv.failure_report_of(m)
            except BadMessage:
                return
            # one per UAV isolated, the first report of it (with fdi.local only its judges decide, and two UAVs
            # far apart can be isolated on one history)
            r = reports.setdefault(n.failed, {"uav": n.failed, "time_s": n.time_s, "by": list(n.reporters)})
            if n.time_s < r["time_s"]:
                r.update(time_s=n.time_s, by=list(n.reporters))
            r.setdefault("decided_by", []).append(u)

        node.create_subscription(FailureReport, names.failure_topic(u), on_report, qos.EVENTS_IN)
    pub = node.create_publisher(FormationStates, names.STATES, qos.STREAM)

    def spin_until(cond, limit_s: float) -> bool:
        deadline = time.monotonic() + limit_s
        while not cond():
            if time.monotonic() > deadline or any(not p.running for p in procs):
                return False
            ex.spin_once(timeout_sec=0.005)
        return True

    try:
        if not spin_until(lambda: all(names.monitor_name(u) in ready for u in ids), 60.0):
            raise RuntimeError(f"monitors not ready; logs in {logs}")
        steps = recorded_states(run_dir / "bag", ids, dt)
        t0 = time.monotonic()
        for k in sorted(steps):
            if k > 0 and not spin_until(lambda k=k: not barrier.owing(k - 1), timeout_s):
                raise RuntimeError(f"the monitors did not answer step {k - 1} within {timeout_s} s "
                                   f"({', '.join(barrier.owing(k - 1))}); logs in {logs}")
            barrier.begin(k - 1)
            pub.publish(steps[k])
            if k % 400 == 0:
                print(f"redetect: step {k} / {max(steps)}", file=sys.stderr)
        spin_until(lambda: not barrier.owing(max(steps)), timeout_s)
        for _ in range(20):
            ex.spin_once(timeout_sec=0.01)
        wall = time.monotonic() - t0
    finally:
        for p in procs:
            p.stop()
        ex.shutdown()
        node.destroy_node()
        rclpy.try_shutdown(context=ctx)
    result = {"run": str(run_dir), "thresholds": str(thresholds) if thresholds else "as flown",
              "steps": len(steps), "wall_time_s": round(wall, 3),
              "detections": [{k: v for k, v in r.items() if k != "decided_by"}
                             for r in sorted(reports.values(), key=lambda r: (r["time_s"], r["uav"]))]}
    (out_dir / "redetect.json").write_text(json.dumps(result, indent=2) + "\n")
    return result


def recorded_states(bag: Path, ids: list[int], dt_s: float) -> dict:
    """Step -> the positioning broadcast of that step as recorded (serialized bytes), or, in a bag
    recorded before the broadcast existed, a ``FormationStates`` rebuilt from its odometry."""
    steps: dict = {}
    with open_reader(bag) as reader:
        if any(c.topic == names.STATES for c in reader.connections):
            for m in reader.entries(topics=[names.STATES]):
                steps.setdefault(cv.grid_step(m.msg.header.stamp, dt_s), m.raw)
            return steps
        topic_uav = {names.odom_topic(u): u for u in ids}
        by_step: dict[int, dict] = {}
        for m in reader.entries(topics=list(topic_uav)):
            by_step.setdefault(cv.grid_step(m.msg.header.stamp, dt_s), {})[topic_uav[m.topic]] = cv.state_of(m.msg)
    for k, states in by_step.items():
        if len(states) == len(ids):
            steps[k] = cv.states_msg(ids, [states[u] for u in ids], step_time(k, dt_s))
    return steps
