"""``scripts/formation redetect``: the real ``fdi_monitor`` nodes against the odometry of a recorded flight.

Starts one ``fdi_monitor`` process per UAV with the flight's own parameter file (``params.yaml``
in its run folder; ``--thresholds FILE`` swaps the threshold table), then plays the recorded
``/uavN/odom`` bytes step by step: step ``k`` is published once every monitor has published its
indices of step ``k - 1``, the monitors' own lockstep rule, so the replay is deterministic and as
fast as the monitors allow.  It reports the isolations the monitors decide.  With the flight's
thresholds it reproduces the flight's detections; with other thresholds it is how the detector is
tuned on recorded flights (the UAVs' motion is the recording's: the agents do not fly again).
"""

from __future__ import annotations

import json
import sys
import time
from pathlib import Path
from typing import Optional

import yaml

from formation_tools import fly as fly_mod
from formation_tools.processes import RosProcess, find_executable


def redetect(run_dir: Path, thresholds: Optional[Path], out_dir: Path, timeout_s: float = 10.0) -> dict:
    """Replay ``run_dir/bag`` through fresh monitors; returns ``{"detections": [...], ...}``."""
    import rclpy
    from rclpy.context import Context
    from rclpy.executors import SingleThreadedExecutor
    from rclpy.node import Node
    from rosbags.rosbag2 import Reader

    from formation_msgs.msg import FailureReport, FdiIndexArray, LockstepAck
    from nav_msgs.msg import Odometry
    from uav_agent.ros_common import (LOCKSTEP_READY, failure_topic, fdi_index_topic, grid_step, monitor_name,
                                      odom_topic, qos, stamp_s)

    params = yaml.safe_load((run_dir / "params.yaml").read_text())
    mon_keys = sorted(k for k in params if k.endswith("/fdi_monitor"))
    if not mon_keys:
        raise ValueError(f"{run_dir / 'params.yaml'}: no fdi_monitor sections")
    ids = [int(k.split("/")[1][3:]) for k in mon_keys]
    dt = float(params[mon_keys[0]]["ros__parameters"]["control_period_s"])
    out_dir.mkdir(parents=True, exist_ok=True)
    for k in mon_keys:
        p = params[k]["ros__parameters"]
        p["mode"] = "lockstep"
        p["use_sim_time"] = False
        if thresholds is not None:
            p["fdi"]["thresholds_file"] = str(Path(thresholds).resolve())
    new_params = out_dir / "params.yaml"
    new_params.write_text(yaml.dump(params, Dumper=fly_mod._NoAliases, sort_keys=False, width=120))
    logs = out_dir / "logs"
    logs.mkdir(exist_ok=True)
    procs = [RosProcess([find_executable("fdi_monitor", "fdi_monitor"), "--ros-args", "--params-file",
                         str(new_params), "-r", f"__ns:=/uav{u}"], logs / f"uav{u}_fdi_monitor.log", stack_dump_on_kill=True).start()
             for u in ids]
    ctx = Context()
    rclpy.init(context=ctx)
    node = Node("redetect_player", context=ctx)
    ex = SingleThreadedExecutor(context=ctx)
    ex.add_node(node)
    ready: set[str] = set()
    answered: dict[int, int] = {}
    reports: dict[int, dict] = {}
    node.create_subscription(LockstepAck, LOCKSTEP_READY, lambda m: ready.add(m.participant), qos("events"))
    for u in ids:
        node.create_subscription(FdiIndexArray, fdi_index_topic(u),
                                 lambda m, u=u: answered.__setitem__(u, grid_step(m.header.stamp, dt)),
                                 qos("stream"))

        def on_report(m, u=u):
            r = reports.setdefault(int(m.epoch), {"uav": int(m.failed_id), "time_s": stamp_s(m.isolation_time),
                                                  "by": sorted(int(i) for i in m.reporting_ids)})
            r.setdefault("decided_by", []).append(u)

        node.create_subscription(FailureReport, failure_topic(u), on_report, qos("events"))
    pubs = {u: node.create_publisher(Odometry, odom_topic(u), qos("stream")) for u in ids}

    def spin_until(cond, limit_s: float) -> bool:
        deadline = time.monotonic() + limit_s
        while not cond():
            if time.monotonic() > deadline or any(not p.running for p in procs):
                return False
            ex.spin_once(timeout_sec=0.005)
        return True

    try:
        if not spin_until(lambda: all(monitor_name(u) in ready for u in ids), 60.0):
            raise RuntimeError(f"monitors not ready; logs in {logs}")
        steps: dict[int, dict[int, bytes]] = {}
        with Reader(run_dir / "bag") as reader:
            conns = [c for c in reader.connections if c.topic in {odom_topic(u) for u in ids}]
            topic_uav = {odom_topic(u): u for u in ids}
            for conn, _t, raw in reader.messages(connections=conns):
                msg = _deserialize(Odometry, raw)
                steps.setdefault(grid_step(msg.header.stamp, dt), {})[topic_uav[conn.topic]] = bytes(raw)
        t0 = time.monotonic()
        for k in sorted(steps):
            if k > 0 and not spin_until(lambda: all(answered.get(u, -1) >= k - 1 for u in ids), timeout_s):
                raise RuntimeError(f"the monitors did not answer step {k - 1} within {timeout_s} s; logs in {logs}")
            for u, raw in sorted(steps[k].items()):
                pubs[u].publish(raw)
            if k % 400 == 0:
                print(f"redetect: step {k} / {max(steps)}", file=sys.stderr)
        spin_until(lambda: all(answered.get(u, -1) >= max(steps) for u in ids), timeout_s)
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
              "detections": [{k: v for k, v in r.items() if k != "decided_by"} for _e, r in sorted(reports.items())]}
    (out_dir / "redetect.json").write_text(json.dumps(result, indent=2) + "\n")
    return result


def _deserialize(msg_type, raw: bytes):
    from rclpy.serialization import deserialize_message

    return deserialize_message(bytes(raw), msg_type)
