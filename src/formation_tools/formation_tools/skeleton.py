"""The lockstep skeleton: the flight's topic graph, message types and QoS, with no application work.

``scripts/formation bench`` flies it beside the real flight so that the cost of a lockstep step
splits into the framework's part (rclpy, DDS, the executor, serialisation, the recorder) and the
application's (the conversions, the lockstep rules, the core's maths, the health reports).

The stand-ins are plain rclpy nodes on the lean executor (:mod:`formation_ros.executor`), with the
names, namespaces and fan-out of the real ones (docs/design.md, "Information timing"):

- ``sim_world`` publishes ``/clock`` and every ``/uavN/odom`` of step ``k`` (and
  ``/formation/markers`` at the markers' rate), then waits for every agent's ``cmd_vel`` and every
  monitor's ``fdi/index`` of step ``k``;
- agent ``N`` answers step ``k`` once it has the odometry of step ``k`` of itself and of the UAVs
  it receives from, and its monitor's ``fdi/index`` of step ``k - 1``;
- monitor ``N`` answers once it has every UAV's odometry of step ``k`` (or the positioning broadcast)
  and the ``fdi/index`` of step ``k - 1`` of every monitor it hears (with local information, the
  default, those of its neighbourhood, ``formation_core.fdi.neighbourhood``; else every other one), with
  as many index entries as the real one publishes;
- the real bag recorder records everything, as in ``fly``.

The stand-ins of one process subscribe through one shared reader per topic, as the nodes of a pod do
(:mod:`formation_ros.shared`; ``FORMATION_SHARED_SUBSCRIPTIONS=0`` gives each its own).

The answers carry zeros: nothing is computed, converted or checked.  Each process writes its
callbacks and CPU seconds over the measured steps to a JSON file in the output folder.

``transport="pod"`` measures a transport the flight does not have (yet): one message per pod and step
each way instead of one per UAV.  Each process is one stand-in for its pod's agents and monitors: it
answers step ``k`` once it has the positioning broadcast of ``k`` and the other pods' index arrays of
``k - 1``, with one command array (``/podI/cmd``, a ``FormationStates`` whose ``v_m_s`` and
``omega_rad_s`` would carry its UAVs' commands) and one index array (``/podI/fdi/index``, as many entries
as its monitors publish); the simulator still publishes every ``/uavN/odom`` (for the recorder and a
user's ``topic echo``) and waits for the pods' two answers each.  What it leaves out is the application's
work, as the per-UAV skeleton does (docs/design.md, "Speed: the levers").
"""

from __future__ import annotations

import argparse
import faulthandler
import json
import os
import shutil
import signal
import statistics
import sys
import time
from pathlib import Path
from typing import Optional, Sequence

from formation_core.reference import step_time

#: steps left out of the statistics, as the simulator leaves them out (sim_world.node.WARM_UP_STEPS)
WARM_UP_STEPS = 10


class _Meter:
    """Callbacks and CPU seconds of one process over the measured steps."""

    def __init__(self, last_step: int, report_path: Optional[Path] = None) -> None:
        self.callbacks = 0
        self.last_step = last_step
        self.report_path = report_path
        self.cpu0: Optional[float] = None
        self.cpu1: Optional[float] = None
        self.callbacks0 = 0

    def step_seen(self, k: int) -> None:
        if k == WARM_UP_STEPS and self.cpu0 is None:
            self.cpu0, self.callbacks0 = time.process_time(), self.callbacks
        if k == self.last_step and self.cpu1 is None:
            self.cpu1 = time.process_time()
            self.callbacks_measured = self.callbacks - self.callbacks0
            self.write()  # now: the figures are final, and a slow teardown must not lose them

    def write(self, extra: Optional[dict] = None) -> None:
        if self.report_path is not None:
            self.report_path.write_text(json.dumps({**(extra or {}), **self.report()}) + "\n")

    def report(self) -> dict:
        cpu = None if self.cpu0 is None or self.cpu1 is None else self.cpu1 - self.cpu0
        return {"callbacks": self.callbacks, "callbacks_measured": getattr(self, "callbacks_measured", None),
                "cpu_s_measured": cpu, "peak_rss_mb": _peak_rss_mb()}


def _peak_rss_mb() -> Optional[float]:
    """This process's peak resident memory (VmHWM) [MB]."""
    try:
        for line in Path("/proc/self/status").read_text().splitlines():
            if line.startswith("VmHWM:"):
                return round(int(line.split()[1]) / 1024, 1)
    except OSError:
        pass
    return None


def _graph_nodes(context, dt_s: float, ids: Sequence[int], receive_from: dict[int, list[int]],
                 roles: Sequence[tuple[str, int]], meter: _Meter, broadcast: bool = False,
                 hears: Optional[dict[int, list[int]]] = None) -> list:
    """The agent and monitor stand-ins ``roles`` (``("uav_agent", 3)``, ``("fdi_monitor", 3)``); ``hears``:
    the monitors each monitor hears (None: every other one).  With several roles the process's shared
    readers' hub node comes last in the list."""
    from geometry_msgs.msg import TwistStamped
    from nav_msgs.msg import Odometry
    from rclpy.node import Node

    from formation_msgs.msg import FdiIndex, FdiIndexArray, FormationStates
    from formation_ros import conversions as cv
    from formation_ros import names, qos, shared

    hub = (shared.SharedSubscriptions("skeleton_" + "_".join(f"{k[0]}{u}" for k, u in roles[:2]),
                                      lambda name, namespace: Node(name, namespace=namespace, context=context))
           if len(roles) > 1 and shared.enabled() else None)

    def subscribe(node, msg_type, topic: str, callback) -> None:
        if hub is not None:
            hub.subscribe(msg_type, topic, qos.STREAM, callback, False)
        else:
            node.create_subscription(msg_type, topic, callback, qos.STREAM)

    nodes = []
    for kind, u in roles:
        node = Node(kind, namespace=names.namespace(u), context=context)
        odom: dict[int, set[int]] = {}  # step -> the UAVs whose odometry of that step is in
        index: dict[int, set[int]] = {}  # step -> the monitors whose indices of that step are in

        if kind == names.AGENT_NODE:
            needed = {u, *receive_from[u]}
            monitors_needed = {u}
            pub = node.create_publisher(TwistStamped, names.CMD_VEL, qos.STREAM)
            answer = TwistStamped()
            answer.header.frame_id = names.body_frame(u)
        else:
            needed = set(ids)
            monitors_needed = set(ids) if hears is None else {u, *hears[u]}
            pub = node.create_publisher(FdiIndexArray, names.FDI_INDEX, qos.STREAM)
            answer = FdiIndexArray()
            answer.header.frame_id = names.WORLD_FRAME
            answer.owner_id, answer.method = u, "residual"
            members = sorted({u, *receive_from[u]})
            answer.indices = [FdiIndex(owner_id=u, member_ids=[j]) for j in members]

        state = {"k": 0}

        def try_answer(state=state, odom=odom, index=index, needed=needed, monitors_needed=monitors_needed,
                       pub=pub, answer=answer, u=u, kind=kind) -> None:
            while True:
                k = state["k"]
                if odom.get(k, set()) < needed:
                    return
                if k > 0:
                    got = index.get(k - 1, set())
                    if kind == names.MONITOR_NODE:
                        got = got | {u}  # a monitor keeps what it shared
                    if got < monitors_needed:
                        return
                cv.set_stamp(answer.header.stamp, step_time(k, dt_s))
                pub.publish(answer)
                meter.step_seen(k)
                odom.pop(k, None)
                index.pop(k - 1, None)
                state["k"] = k + 1

        def on_odom(msg, j, odom=odom, try_answer=try_answer) -> None:
            meter.callbacks += 1
            odom.setdefault(cv.grid_step(msg.header.stamp, dt_s), set()).add(j)
            try_answer()

        def on_index(msg, j, index=index, try_answer=try_answer) -> None:
            meter.callbacks += 1
            index.setdefault(cv.grid_step(msg.header.stamp, dt_s), set()).add(j)
            try_answer()

        if kind == names.MONITOR_NODE and broadcast:  # the positioning broadcast: one message a step
            def on_states(msg, odom=odom, try_answer=try_answer, ids=tuple(needed)) -> None:
                meter.callbacks += 1
                odom.setdefault(cv.grid_step(msg.header.stamp, dt_s), set()).update(ids)
                try_answer()

            subscribe(node, FormationStates, names.STATES, on_states)
        else:
            for j in sorted(needed):
                subscribe(node, Odometry, names.odom_topic(j), lambda m, j=j, f=on_odom: f(m, j))
        for j in sorted(monitors_needed - ({u} if kind == names.MONITOR_NODE else set())):
            subscribe(node, FdiIndexArray, names.fdi_index_topic(j), lambda m, j=j, f=on_index: f(m, j))
        nodes.append(node)
    if hub is not None and hub.node is not None:
        nodes.append(hub.node)
    return nodes


def _pod_node(context, dt_s: float, pod: int, pods: int, uavs: Sequence[int], receive_from: dict[int, list[int]],
              meter: _Meter) -> list:
    """The pod-transport stand-in of pod ``pod`` of ``pods``, for the agents and monitors of ``uavs``."""
    from rclpy.node import Node

    from formation_msgs.msg import FdiIndex, FdiIndexArray, FormationStates
    from formation_ros import conversions as cv
    from formation_ros import names, qos

    node = Node(f"pod_{pod}", context=context)
    cmd_pub = node.create_publisher(FormationStates, pod_cmd_topic(pod), qos.STREAM)
    index_pub = node.create_publisher(FdiIndexArray, pod_index_topic(pod), qos.STREAM)
    n = len(uavs)
    cmd = FormationStates(uav_ids=list(uavs), x_m=[0.0] * n, y_m=[0.0] * n, psi_rad=[0.0] * n,
                          v_m_s=[0.0] * n, omega_rad_s=[0.0] * n)
    cmd.header.frame_id = names.WORLD_FRAME
    index = FdiIndexArray(owner_id=0, method="residual")
    index.header.frame_id = names.WORLD_FRAME
    index.indices = [FdiIndex(owner_id=u, member_ids=[j]) for u in uavs for j in sorted({u, *receive_from[u]})]
    others = set(range(pods)) - {pod}
    seen: set[int] = set()     # the steps whose broadcast is in
    heard: dict[int, set[int]] = {}  # step -> the other pods whose index arrays of that step are in
    state = {"k": 0}

    def try_answer() -> None:
        while True:
            k = state["k"]
            if k not in seen or (k > 0 and heard.get(k - 1, set()) < others):
                return
            for msg in (cmd, index):
                cv.set_stamp(msg.header.stamp, step_time(k, dt_s))
            cmd_pub.publish(cmd)
            index_pub.publish(index)
            meter.step_seen(k)
            seen.discard(k)
            heard.pop(k - 1, None)
            state["k"] = k + 1

    def on_states(msg) -> None:
        meter.callbacks += 1
        seen.add(cv.grid_step(msg.header.stamp, dt_s))
        try_answer()

    def on_index(msg, j) -> None:
        meter.callbacks += 1
        heard.setdefault(cv.grid_step(msg.header.stamp, dt_s), set()).add(j)
        try_answer()

    node.create_subscription(FormationStates, names.STATES, on_states, qos.STREAM)
    for j in sorted(others):
        node.create_subscription(FdiIndexArray, pod_index_topic(j), lambda m, j=j: on_index(m, j), qos.STREAM)
    return [node]


def pod_cmd_topic(pod: int) -> str:
    return f"/pod{pod}/cmd"


def pod_index_topic(pod: int) -> str:
    return f"/pod{pod}/fdi/index"


def _world(context, dt_s: float, ids: Sequence[int], steps: int, markers_every: int, meter: _Meter,
           participants: int, broadcast: bool = False, ready_timeout_s: float = 60.0,
           pods: Optional[int] = None) -> list[float]:
    """The simulator stand-in: steps ``0..steps`` in lockstep; returns each step's wall time [ms]."""
    from geometry_msgs.msg import TwistStamped
    from nav_msgs.msg import Odometry
    from rclpy.node import Node
    from rosgraph_msgs.msg import Clock
    from visualization_msgs.msg import Marker, MarkerArray

    from formation_msgs.msg import FdiIndexArray, FormationStates
    from formation_ros import conversions as cv
    from formation_ros import names, qos
    from formation_ros.executor import LeanExecutor

    node = Node(names.SIM_NODE, context=context)
    clock_pub = node.create_publisher(Clock, names.CLOCK, qos.CLOCK)
    odom_pubs = {u: node.create_publisher(Odometry, names.odom_topic(u), qos.STREAM) for u in ids}
    marker_pub = node.create_publisher(MarkerArray, names.MARKERS, qos.STATUS)
    states_pub = node.create_publisher(FormationStates, names.STATES, qos.STREAM) if broadcast else None
    answers: dict[int, int] = {}

    def on_answer(msg) -> None:
        meter.callbacks += 1
        k = cv.grid_step(msg.header.stamp, dt_s)
        answers[k] = answers.get(k, 0) + 1

    if pods is None:
        answer_topics = [(names.cmd_topic(u), names.fdi_index_topic(u)) for u in ids]
        for u in ids:
            node.create_subscription(TwistStamped, names.cmd_topic(u), on_answer, qos.STREAM)
            node.create_subscription(FdiIndexArray, names.fdi_index_topic(u), on_answer, qos.STREAM)
    else:
        answer_topics = [(pod_cmd_topic(i), pod_index_topic(i)) for i in range(pods)]
        for i in range(pods):
            node.create_subscription(FormationStates, pod_cmd_topic(i), on_answer, qos.STREAM)
            node.create_subscription(FdiIndexArray, pod_index_topic(i), on_answer, qos.STREAM)
    executor = LeanExecutor(context=context)
    executor.add_node(node)
    # ready: every answer topic has its writer, every odometry its readers, the recorder is on
    deadline = time.monotonic() + ready_timeout_s
    while not (all(node.count_publishers(a) and node.count_publishers(b) for a, b in answer_topics)
               and marker_pub.get_subscription_count() > 0
               and sum(p.get_subscription_count() for p in odom_pubs.values()) >= participants
               and (states_pub is None or states_pub.get_subscription_count() > (pods or 0))):
        if time.monotonic() > deadline:
            writers = [(node.count_publishers(a), node.count_publishers(b)) for a, b in answer_topics]
            raise RuntimeError(
                f"the skeleton's nodes did not connect within {ready_timeout_s:g} s: odometry readers "
                f"{sum(p.get_subscription_count() for p in odom_pubs.values())} of {participants}, markers readers "
                f"{marker_pub.get_subscription_count()}, answer writers (cmd_vel, fdi/index) {writers}")
        executor.spin_once(timeout_sec=0.05)
    t_end = time.monotonic() + 1.0  # discovery settles
    while time.monotonic() < t_end:
        executor.spin_once(timeout_sec=0.05)
    odom = {u: Odometry() for u in ids}
    for u, msg in odom.items():
        msg.header.frame_id, msg.child_frame_id = names.WORLD_FRAME, names.body_frame(u)
        msg.pose.pose.orientation.w = 1.0
    markers = MarkerArray(markers=[Marker(id=i) for i in range(len(ids) + 6)])  # as many as a picture (markers.py)
    clock = Clock()
    states = FormationStates(uav_ids=list(ids), x_m=[0.0] * len(ids), y_m=[0.0] * len(ids),
                             psi_rad=[0.0] * len(ids), v_m_s=[0.0] * len(ids), omega_rad_s=[0.0] * len(ids))
    states.header.frame_id = names.WORLD_FRAME
    wall = []
    want = 2 * (len(ids) if pods is None else pods)
    for k in range(steps + 1):
        t0 = time.monotonic()
        cv.set_stamp(clock.clock, step_time(k, dt_s))
        clock_pub.publish(clock)
        for u in ids:
            cv.set_stamp(odom[u].header.stamp, step_time(k, dt_s))
            odom_pubs[u].publish(odom[u])
        if states_pub is not None:
            cv.set_stamp(states.header.stamp, step_time(k, dt_s))
            states_pub.publish(states)
        if k % markers_every == 0:
            marker_pub.publish(markers)
        meter.step_seen(k)
        while answers.get(k, 0) < want:
            executor.spin_once(timeout_sec=0.002)
        answers.pop(k, None)
        wall.append(1e3 * (time.monotonic() - t0))
    executor.shutdown()
    node.destroy_node()
    return wall


def process_main(argv: Optional[Sequence[str]] = None) -> int:
    """One skeleton process: ``--world`` or ``--roles uav_agent:1,fdi_monitor:1,...``."""
    import rclpy
    from rclpy.context import Context
    from rclpy.signals import SignalHandlerOptions

    from formation_ros.executor import LeanExecutor

    ap = argparse.ArgumentParser(prog="python -m formation_tools.skeleton")
    ap.add_argument("--graph", required=True, help="JSON: dt_s, ids, receive_from, steps, markers_every")
    ap.add_argument("--world", action="store_true")
    ap.add_argument("--roles", default="")
    ap.add_argument("--pod", type=int, default=0, help="with the pod transport: this process's pod")
    ap.add_argument("--report", required=True, type=Path)
    args = ap.parse_args(argv)
    g = json.loads(args.graph)
    dt_s, ids, steps = float(g["dt_s"]), [int(u) for u in g["ids"]], int(g["steps"])
    receive_from = {int(u): [int(j) for j in row] for u, row in g["receive_from"].items()}
    meter = _Meter(steps, args.report)
    faulthandler.register(signal.SIGUSR1, all_threads=True)  # RosProcess asks for the stacks before SIGKILL
    stop = {"now": False}
    signal.signal(signal.SIGINT, lambda *_: stop.update(now=True))
    signal.signal(signal.SIGTERM, lambda *_: stop.update(now=True))
    context = Context()
    rclpy.init(context=context, signal_handler_options=SignalHandlerOptions.NO)
    report: dict = {}
    try:
        pods = g.get("pods")
        if args.world:
            readers = int(g["odom_readers"])
            report["step_ms"] = _world(context, dt_s, ids, steps, int(g["markers_every"]), meter, readers,
                                       bool(g["broadcast"]), pods=pods)
        else:
            roles = [(kind, int(u)) for kind, u in (r.split(":") for r in args.roles.split(","))]
            hears = None if g.get("hears") is None else {int(u): list(h) for u, h in g["hears"].items()}
            if pods is not None:
                nodes = _pod_node(context, dt_s, args.pod, pods, sorted({u for _k, u in roles}), receive_from, meter)
            else:
                nodes = _graph_nodes(context, dt_s, ids, receive_from, roles, meter, bool(g["broadcast"]), hears)
            executor = LeanExecutor(context=context)
            for n in nodes:
                executor.add_node(n)
            while not stop["now"]:
                executor.spin_once(timeout_sec=0.1)
            executor.shutdown()
            for n in nodes:
                n.destroy_node()
    finally:
        meter.write(report)
        context.try_shutdown()
    return 0


def run(sc, layout: str, steps: int, out: Path, broadcast: bool = True, rtt_ms: Optional[float] = None,
        transport: str = "uav") -> dict:
    """Fly the skeleton of scenario ``sc`` in ``layout`` (the groups of :func:`formation_tools.fly.pods`)
    for ``steps`` steps; the figures the bench tabulates.  ``broadcast``: the monitors observe the
    positioning broadcast, as the real ones do; without it, every UAV's odometry (the graph before
    the broadcast, kept to measure that lever).  The monitors hear what the scenario's monitors hear
    (their neighbourhoods with ``fdi.local``, the default; every other monitor without).  ``transport="pod"``:
    one message per pod and step each way (module docstring); the layout's groups are the pods."""
    if transport not in ("uav", "pod"):
        raise ValueError(f"transport {transport!r}: allowed: 'uav' (the flight's per-UAV topics) or 'pod'")
    from formation_core.fdi.monitor import MonitorCore
    from formation_ros import shared
    from formation_tools.fly import pods
    from formation_tools.processes import RosProcess, find_executable

    out.mkdir(parents=True, exist_ok=True)
    shutil.rmtree(out / "bag", ignore_errors=True)  # the skeleton's bag is only its recorder's load
    groups = pods(list(sc.ids), layout, os.cpu_count() or 1)
    hears = None
    if sc.fdi.decides_locally:
        ref = sc.reference()
        hears = {str(u): list(MonitorCore(u, sc.receive_from, ref, sc.fdi, sc.vehicle, sc.gains, sc.dt_s,
                                          sc.substeps).hears) for u in sc.ids}
    # the odometry's readers, which the simulator waits for: the recorder, and the agents (and without the
    # broadcast the monitors) that read it, one reader per process with shared readers, else one per node
    readers = 0
    for u in sc.ids:
        nodes = [(i, kind, a) for i, group in enumerate(groups) for kind, a in group
                 if (kind == "uav_agent" and (u == a or u in sc.receive_from[a]))
                 or (kind == "fdi_monitor" and not broadcast)]
        readers += 1 + (0 if transport == "pod" else
                        len({i for i, _k, _a in nodes}) if shared.enabled() else len(nodes))
    graph = json.dumps({"dt_s": sc.dt_s, "ids": list(sc.ids), "steps": steps,
                        "receive_from": {str(u): list(sc.receive_from[u]) for u in sc.ids},
                        "markers_every": max(1, round(0.1 / sc.dt_s)), "broadcast": broadcast, "hears": hears,
                        "odom_readers": readers, "pods": len(groups) if transport == "pod" else None})
    base = [sys.executable, "-m", "formation_tools.skeleton", "--graph", graph]
    recorder = RosProcess([find_executable("formation_tools", "bag_recorder"), "-a", "-o", str(out / "bag")],
                          out / "bag_recorder.log").start()
    for stale in out.glob("*.json"):
        stale.unlink()
    procs = []
    for i, group in enumerate(groups):
        roles = ",".join(f"{kind}:{u}" for kind, u in group)
        procs.append(RosProcess([*base, "--roles", roles, "--pod", str(i), "--report", str(out / f"nodes-{i}.json")],
                                out / f"nodes-{i}.log", stack_dump_on_kill=True).start())
    world = RosProcess([*base, "--world", "--report", str(out / "world.json")], out / "world.log",
                       stack_dump_on_kill=True).start()
    try:
        code = world.wait(timeout_s=60.0 + steps * 1.0)
    finally:
        for p in procs:
            p.interrupt()
        for p in procs:
            p.stop()
        recorder.stop(sigint_timeout_s=30.0)
    if code != 0:
        raise RuntimeError(f"the skeleton's simulator exited {code}; log {out / 'world.log'}:\n{world.log_tail()}\n"
                           f"recorder: {recorder.log_tail(5)}")
    missing = [i for i in range(len(groups)) if not (out / f"nodes-{i}.json").exists()]
    if missing:
        raise RuntimeError(f"the skeleton's processes {missing} wrote no report though the flight ended; "
                           + "; ".join(f"{out / f'nodes-{i}.log'} (exit {procs[i].returncode}):\n{procs[i].log_tail()}"
                                       for i in missing))
    reports = [json.loads((out / f"nodes-{i}.json").read_text()) for i in range(len(groups))]
    w = json.loads((out / "world.json").read_text())
    measured = w["step_ms"][WARM_UP_STEPS:]
    measured_steps = steps - WARM_UP_STEPS
    cpu = [r["cpu_s_measured"] for r in reports + [w]]
    cbs = [r["callbacks_measured"] for r in reports + [w]]
    median = statistics.median(measured)
    p95 = sorted(measured)[int(0.95 * (len(measured) - 1))]
    graph_note = "" if broadcast else ", monitors on every /uavN/odom (no broadcast)"
    graph_note += ", one message per pod and step (pod transport)" if transport == "pod" else ""
    return {"case": f"skeleton --layout {layout}, lean executor{graph_note}", "layout": layout, "executor": "lean",
            "skeleton": True, "processes": len(groups) + 1, "steps": steps + 1,
            "ms_per_step": {"median": round(median, 3), "p95": round(p95, 3)},
            "real_time_factor": round(sc.dt_s * 1e3 / median, 2),
            "ratio_to_rtt": None if not rtt_ms else round(median / rtt_ms, 1),
            "cpu_s_per_step": round(sum(c for c in cpu if c is not None) / measured_steps, 5),
            "callbacks_per_step": round(sum(c for c in cbs if c is not None) / measured_steps, 1),
            "peak_rss_mb_per_process": max(r["peak_rss_mb"] for r in reports + [w]), "run_dir": str(out)}


if __name__ == "__main__":
    sys.exit(process_main())
