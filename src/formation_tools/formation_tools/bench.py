"""``scripts/formation bench``: what a lockstep step costs, against the raw rclpy round trip.

Measured in one run, on one machine:

- ``ping_pong_rtt_ms``: a raw two-process rclpy round trip (a ``LockstepAck`` to a pong process and
  back, reliable, the stock single-threaded executor on both sides), the floor of one lockstep
  step, whose critical path is two such hops;
- the in-process ``sim`` of the scenario (the same core the nodes call);
- the lockstep skeleton (:mod:`formation_tools.skeleton`): the flight's topic graph, message types,
  QoS and recorder with no application work, per layout, and once with the graph before the
  positioning broadcast (the monitors on every ``/uavN/odom``), so that the framework's share of a
  step and the broadcast's effect on it are measured apart;
- the scenario flown by ``fly`` (lockstep, detection on, the recorder on) in each layout:
  ``ms_per_step`` (median and p95 of the simulator's step wall time, the first steps left out),
  ``real_time_factor`` (the control period over the median step), ``ratio_to_rtt``, CPU seconds per
  step (every node process between its first and last health report, so start-up is left out; the
  recorder is not counted), callbacks per step (every subscription callback of every node), and
  the largest resident memory of a node's process.

The table is printed and written, with ``nproc`` and the date, to ``bench.json`` in the bench's
run folder (``runs/<stamp>-bench``; each flight's own run folder is inside it).
"""

from __future__ import annotations

import datetime
import json
import os
import platform
import statistics
import subprocess
import sys
import time
from pathlib import Path
from typing import Optional

PING, PONG = "/bench/ping", "/bench/pong"


def pong_main() -> int:
    """The pong process: answers every ping with the same message."""
    import rclpy
    from rclpy.executors import SingleThreadedExecutor
    from rclpy.node import Node

    from formation_msgs.msg import LockstepAck
    from formation_ros import qos

    rclpy.init()
    node = Node("bench_pong")
    pub = node.create_publisher(LockstepAck, PONG, qos.EVENTS)
    node.create_subscription(LockstepAck, PING, pub.publish, qos.EVENTS)
    executor = SingleThreadedExecutor()
    executor.add_node(node)
    try:
        while rclpy.ok():
            executor.spin_once(timeout_sec=0.5)
    except (KeyboardInterrupt, Exception):
        pass
    finally:
        node.destroy_node()
        rclpy.try_shutdown()
    return 0


def ping_pong(n: int, warm_up: int = 20) -> dict:
    """``n`` round trips to a pong process after ``warm_up``; median and p95 [ms]."""
    import rclpy
    from rclpy.context import Context
    from rclpy.executors import SingleThreadedExecutor
    from rclpy.node import Node

    from formation_msgs.msg import LockstepAck
    from formation_ros import qos

    pong = subprocess.Popen([sys.executable, "-m", "formation_tools.bench", "--pong"],
                            stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL, start_new_session=True)
    ctx = Context()
    rclpy.init(context=ctx)
    node = Node("bench_ping", context=ctx)
    got: list[int] = []
    pub = node.create_publisher(LockstepAck, PING, qos.EVENTS)
    node.create_subscription(LockstepAck, PONG, lambda m: got.append(m.step), qos.EVENTS)
    executor = SingleThreadedExecutor(context=ctx)
    executor.add_node(node)
    try:
        deadline = time.monotonic() + 30
        while not (pub.get_subscription_count() and node.count_publishers(PONG)):
            if time.monotonic() > deadline:
                raise RuntimeError("the pong process did not appear within 30 s")
            executor.spin_once(timeout_sec=0.05)
        rtts = []
        for i in range(warm_up + n):
            msg = LockstepAck(participant="ping", step=i)
            t0 = time.perf_counter()
            pub.publish(msg)
            while not got or got[-1] != i:
                executor.spin_once(timeout_sec=1.0)
            if i >= warm_up:
                rtts.append(1e3 * (time.perf_counter() - t0))
    finally:
        executor.shutdown()
        node.destroy_node()
        ctx.try_shutdown()
        pong.terminate()
        pong.wait(timeout=10)
    rtts.sort()
    return {"median_ms": round(statistics.median(rtts), 4), "p95_ms": round(rtts[int(0.95 * (len(rtts) - 1))], 4),
            "round_trips": len(rtts)}


def in_process(scenario: str, duration: Optional[float]) -> dict:
    """The in-process run of ``scenario``: wall time and real-time factor."""
    from formation_core import batch
    from formation_core import scenario as S

    sc = S.load(scenario)
    if duration is not None:
        sc = sc.with_overrides(duration_s=duration)
    t0 = time.perf_counter()
    batch.run(sc)
    wall = time.perf_counter() - t0
    return {"case": "sim (in-process)", "duration_s": sc.duration_s, "wall_s": round(wall, 3),
            "real_time_factor": round(sc.duration_s / wall, 1), "ms_per_step": round(1e3 * wall / (sc.n_steps + 1), 4)}


def fly_case(formation: Path, scenario: str, layout: str, executor: str, duration: Optional[float], out: Path,
             rtt_ms: float, transport: str = "topics") -> dict:
    """One lockstep flight of ``scenario`` in ``layout`` with every node on ``executor`` (``transport``: ``pod``
    for one message per pod and step, ``fly --transport pod``); the figures from its ``summary.json``."""
    argv = [str(formation), "fly", scenario, "--layout", layout, "--transport", transport, "--no-figures",
            "--out", str(out)]
    if duration is not None:
        argv += ["--duration", f"{duration:g}"]
    t0 = time.monotonic()
    proc = subprocess.run(argv, stdout=subprocess.DEVNULL, stderr=subprocess.PIPE, text=True,
                          env={**os.environ, "FORMATION_EXECUTOR": executor})
    wall = time.monotonic() - t0
    if proc.returncode != 0:
        raise RuntimeError(f"fly --layout {layout} --transport {transport} ({executor} executor) exited "
                           f"{proc.returncode}: {proc.stderr.strip()[-600:]}")
    s = json.loads((out / "summary.json").read_text())
    res, steps = s.get("resources", {}), round(s["duration_s"] / s["dt_s"]) + 1
    median, p95 = res.get("step_ms_median"), res.get("step_ms_p95")
    if median is None:
        raise RuntimeError(f"{out}: the simulator reported no step times")
    return {"case": f"fly --layout {layout}, {executor} executor"
                    + (", one message per pod and step" if transport == "pod" else ""),
            "layout": layout, "executor": executor, "transport": transport,
            "processes": res.get("processes"),
            "duration_s": s["duration_s"], "steps": steps,
            "ms_per_step": {"median": round(median, 3), "p95": round(p95, 3)},
            "real_time_factor": round(s["dt_s"] * 1e3 / median, 2), "ratio_to_rtt": round(median / rtt_ms, 1),
            "cpu_s_per_step": round(res.get("node_cpu_s", 0.0) / steps, 5),
            "callbacks_per_step": round(res.get("callbacks", 0) / steps, 1),
            "peak_rss_mb_per_process": s.get("memory", {}).get("peak_mb"),
            "flight_wall_s": round(wall, 1), "run_dir": str(out)}


def table(result: dict) -> str:
    """The bench as the table the README quotes."""
    rtt = result["ping_pong_rtt_ms"]
    span = "" if result["duration_s"] is None else f", {result['duration_s']:g} s"
    lines = [f"bench {result['date']} on {result['machine']} (nproc {result['nproc']}), scenario "
             f"{result['scenario']}{span}",
             f"ping_pong_rtt_ms: median {rtt['median_ms']:.3f}, p95 {rtt['p95_ms']:.3f} "
             f"({rtt['round_trips']} round trips)",
             *([f"load average (1, 5, 15 min) before {result['load_average']['before']}, after "
                f"{result['load_average']['after']}"] if "load_average" in result else []),
             "",
             "| case | processes | ms/step median | p95 | x real time | / RTT | CPU s/step | callbacks/step "
             "| peak RSS MB |",
             "|---|---|---|---|---|---|---|---|---|"]
    for c in result["cases"]:
        if "layout" in c:
            rtt_ratio = "" if c.get("ratio_to_rtt") is None else f"{c['ratio_to_rtt']:.0f}"
            lines.append(f"| {c['case']} | {c['processes']} | {c['ms_per_step']['median']:.2f} | "
                         f"{c['ms_per_step']['p95']:.2f} | {c['real_time_factor']:.2f} | {rtt_ratio} | "
                         f"{c['cpu_s_per_step']:.4f} | {c['callbacks_per_step']:.0f} | "
                         f"{c['peak_rss_mb_per_process']} |")
        else:
            lines.append(f"| {c['case']} | 1 | {c['ms_per_step']:.3f} | | {c['real_time_factor']:.0f} | | | | |")
    return "\n".join(lines)


EXECUTORS = ("single", "lean")
#: the flight of each ``bench --uavs`` case [s] (``--quick``: 2 s)
SCALE_DURATION_S = 10.0


def scale_scenario(n: int, folder: Path) -> Path:
    """A generated scenario of ``n`` UAVs (``scenario new``'s defaults, no failure) with a floor-only
    threshold table (:func:`formation_tools.calibrate.floor_table`), written into ``folder``."""
    import yaml

    from formation_core import generate
    from formation_core import scenario as S
    from formation_tools.calibrate import floor_table

    folder.mkdir(parents=True, exist_ok=True)
    name = f"bench{n}"
    path = folder / f"{name}.yaml"
    path.write_text(generate.generate(name, n, failures=(), command=f"scripts/formation bench --uavs {n}").text)
    sc = S.load(str(path), require_thresholds=False)
    (folder / f"{name}.thresholds.yaml").write_text(yaml.safe_dump(floor_table(sc), sort_keys=False))
    return path


def scale_case(formation: Path, n: int, duration: float, out: Path, progress=print,
               layout: str = "processes") -> dict:
    """``n`` UAVs: the in-process sim, the lockstep skeleton (the framework's part of a step: the same topic
    graph, QoS, layout and recorder with nodes that compute nothing, :mod:`formation_tools.skeleton`) and the
    lockstep ``fly`` (in ``layout``, one process per node by default, the recorder on) of a generated
    scenario: ms a step, real-time factor, CPU a step and resident memory per UAV (in a pod, its share of the
    pod's processes)."""
    from formation_core import scenario as S
    from formation_tools import skeleton as skel

    path = scale_scenario(n, out / "scenarios")
    sc = S.load(str(path))
    dt_s = sc.dt_s
    progress(f"bench: {n} UAVs: the in-process sim ...")
    sim = in_process(str(path), duration)
    progress(f"bench: {n} UAVs: the lockstep skeleton, --layout {layout} ...")
    frame = skel.run(sc, layout, round(duration / dt_s), out / f"skeleton-{n}uavs-{layout}")
    batched = None
    if layout == "pods":  # the framework's part with one message per pod and step (fly --transport pod's)
        progress(f"bench: {n} UAVs: the lockstep skeleton, --layout pods, one message per pod and step ...")
        batched = skel.run(sc, layout, round(duration / dt_s), out / f"skeleton-{n}uavs-pod-transport",
                           transport="pod")
    progress(f"bench: {n} UAVs: fly --layout {layout} ...")
    folder = out / (f"fly-{n}uavs" if layout == "processes" else f"fly-{n}uavs-{layout}")
    fly = fly_case(formation, str(path), layout, "lean", duration, folder, 1.0)
    podded = None
    if layout == "pods":  # the same flight, one message per pod and step each way (fly --transport pod)
        progress(f"bench: {n} UAVs: fly --layout pods --transport pod ...")
        podded = fly_case(formation, str(path), layout, "lean", duration, out / f"fly-{n}uavs-pods-pod-transport",
                          1.0, transport="pod")
    s = json.loads((folder / "summary.json").read_text())
    rss = s.get("memory", {}).get("rss_mb", {})
    if layout == "processes":
        per_uav = [sum(rss[f"uav{u}/{k}"][-1] for k in ("uav_agent", "fdi_monitor")) for u in range(1, n + 1)
                   if all(f"uav{u}/{k}" in rss for k in ("uav_agent", "fdi_monitor"))]
    else:  # every node of a pod reports its process's memory: count each process once, shared by its UAVs
        from formation_tools.fly import pods

        groups = [[f"uav{u}/{kind}" for kind, u in group] for group in pods(list(range(1, n + 1)), layout,
                                                                              os.cpu_count() or 1)]
        total = [max(rss[node][-1] for node in g if node in rss) for g in groups if any(node in rss for node in g)]
        per_uav = [sum(total) / n] if len(total) == len(groups) else []
    return {"uavs": n, "layout": layout, "processes": fly["processes"], "duration_s": duration, "dt_s": dt_s,
            "sim_ms_per_step": sim["ms_per_step"], "sim_real_time_factor": sim["real_time_factor"],
            "fly_ms_per_step": fly["ms_per_step"], "fly_real_time_factor": fly["real_time_factor"],
            "fly_cpu_s_per_step": fly["cpu_s_per_step"], "callbacks_per_step": fly["callbacks_per_step"],
            "skeleton_ms_per_step": frame["ms_per_step"], "skeleton_cpu_s_per_step": frame["cpu_s_per_step"],
            **({"pod_transport_skeleton_ms_per_step": batched["ms_per_step"],
                "pod_transport_skeleton_cpu_s_per_step": batched["cpu_s_per_step"]} if batched else {}),
            **({"pod_transport_fly_ms_per_step": podded["ms_per_step"],
                "pod_transport_fly_real_time_factor": podded["real_time_factor"],
                "pod_transport_fly_cpu_s_per_step": podded["cpu_s_per_step"]} if podded else {}),
            "rss_mb_per_uav": round(sum(per_uav) / len(per_uav), 1) if per_uav else None,
            "rss_mb_sim_world": rss.get("sim_world", [None])[-1], "flight_wall_s": fly["flight_wall_s"],
            "run_dir": fly["run_dir"]}


def _cpu(value) -> str:
    return "-" if value is None else f"{value:.3f}"


def scale_table(result: dict) -> str:
    """``bench --uavs``: one row per formation size."""
    lines = [f"bench --uavs {result['date']} on {result['machine']} (nproc {result['nproc']}), generated scenarios "
             f"(wedge, 2 neighbours), {result['duration_s']:g} s flights, --layout "
             f"{result['scale'][0].get('layout', 'processes') if result['scale'] else ''}; load average before "
             f"{result['load_average']['before']}, after {result['load_average']['after']}", "",
             "| UAVs | processes | sim ms/step | sim x real time | skeleton ms/step median "
             "| skeleton, one message per pod, ms/step median | fly ms/step median | p95 "
             "| fly x real time | fly, one message per pod, ms/step median | x real time "
             "| CPU s/step (skeleton, fly) | callbacks/step | RSS MB per UAV (agent + monitor) "
             "| RSS MB sim_world |",
             "|---|---|---|---|---|---|---|---|---|---|---|---|---|---|---|"]
    for c in result["scale"]:
        frame = c.get("skeleton_ms_per_step", {}).get("median")
        batched = c.get("pod_transport_skeleton_ms_per_step", {}).get("median")
        podded = c.get("pod_transport_fly_ms_per_step", {}).get("median")
        podded_rt = c.get("pod_transport_fly_real_time_factor")
        lines.append(f"| {c['uavs']} | {c['processes']} | {c['sim_ms_per_step']:.2f} | {c['sim_real_time_factor']:g} | "
                     f"{'' if frame is None else f'{frame:.1f}'} | {'' if batched is None else f'{batched:.1f}'} | "
                     f"{c['fly_ms_per_step']['median']:.1f} | {c['fly_ms_per_step']['p95']:.1f} | "
                     f"{c['fly_real_time_factor']:.2f} | {'' if podded is None else f'{podded:.1f}'} | "
                     f"{'' if podded_rt is None else f'{podded_rt:.2f}'} | {_cpu(c.get('skeleton_cpu_s_per_step'))}, "
                     f"{c['fly_cpu_s_per_step']:.3f} | "
                     f"{c['callbacks_per_step']:.0f} | {c['rss_mb_per_uav']} | {c['rss_mb_sim_world']} |")
    return "\n".join(lines)


def run_scale(uavs: tuple[int, ...], quick: bool = False, out: Optional[Path] = None, progress=print,
              layout: str = "processes") -> dict:
    """``bench --uavs N ...``: :func:`scale_case` for each ``N``, one after another, flown in ``layout``."""
    from formation_tools import domains, results
    from formation_tools.processes import formation_script

    out = out or results.default_run_dir("scale", "bench")
    out.mkdir(parents=True, exist_ok=True)
    if "ROS_DOMAIN_ID" not in os.environ:  # the discovery range is left to fly: subnet for a large formation
        domains.isolate_environment(domains.claim(), localhost=False)
    duration = 2.0 if quick else SCALE_DURATION_S
    load_before = [round(x, 2) for x in os.getloadavg()]
    cases = [scale_case(formation_script(), n, duration, out, progress, layout) for n in uavs]
    result = {"date": datetime.date.today().isoformat(), "nproc": os.cpu_count(), "machine": platform.machine(),
              "python": platform.python_version(), "duration_s": duration, "quick": quick, "scale": cases,
              "load_average": {"before": load_before, "after": [round(x, 2) for x in os.getloadavg()]}}
    (out / "bench.json").write_text(json.dumps(result, indent=2) + "\n")
    from formation_tools.figures import scale_curve

    result["figure"] = str(scale_curve(result, out / "scale.png"))
    result["out"] = str(out)
    return result


#: lockstep steps of a skeleton case (the full bench; ``--quick`` flies a tenth of a full one)
SKELETON_STEPS = 1000


def run(scenario: str = "paper", layouts: tuple[str, ...] = ("processes", "uav", "pods"),
        executors: tuple[str, ...] = EXECUTORS, quick: bool = False, out: Optional[Path] = None,
        progress=print, skeleton: bool = True) -> dict:
    """The whole bench; returns what ``bench.json`` holds."""
    from formation_core import scenario as S
    from formation_tools import domains, results
    from formation_tools import skeleton as skel
    from formation_tools.processes import formation_script

    duration = 2.0 if quick else None
    out = out or results.default_run_dir(scenario, "bench")
    out.mkdir(parents=True, exist_ok=True)
    formation = formation_script()
    if "ROS_DOMAIN_ID" not in os.environ:  # the flights below then fly on this domain too, one after another
        domains.isolate_environment(domains.claim(), localhost="ROS_AUTOMATIC_DISCOVERY_RANGE" not in os.environ)
    load_before = [round(x, 2) for x in os.getloadavg()]
    progress("bench: ping-pong round trips (two processes) ...")
    rtt = ping_pong(100 if quick else 1000)
    cases = []
    progress("bench: the in-process sim ...")
    cases.append(in_process(scenario, duration))
    if skeleton:
        sc, steps = S.load(scenario), (SKELETON_STEPS // 10 if quick else SKELETON_STEPS)
        graphs = [(layout, True) for layout in layouts] + [(layouts[0], False)]
        for layout, broadcast in graphs:
            progress(f"bench: the lockstep skeleton, --layout {layout}{'' if broadcast else ', no broadcast'} ...")
            cases.append(skel.run(sc, layout, steps, out / f"skeleton-{layout}{'' if broadcast else '-odometry'}",
                                  broadcast=broadcast, rtt_ms=rtt["median_ms"]))
        if "pods" in layouts:  # one message per pod and step each way, as fly --transport pod sends them
            progress("bench: the lockstep skeleton, --layout pods, one message per pod and step ...")
            cases.append(skel.run(sc, "pods", steps, out / "skeleton-pod-transport", rtt_ms=rtt["median_ms"],
                                  transport="pod"))
    for executor in executors:
        for layout in layouts:
            progress(f"bench: fly --layout {layout}, {executor} executor ...")
            cases.append(fly_case(formation, scenario, layout, executor, duration, out / f"fly-{layout}-{executor}",
                                  rtt["median_ms"]))
    if "pods" in layouts:  # and with one message per pod and step each way (fly --transport pod)
        progress("bench: fly --layout pods --transport pod, lean executor ...")
        cases.append(fly_case(formation, scenario, "pods", "lean", duration, out / "fly-pods-lean-pod-transport",
                              rtt["median_ms"], transport="pod"))
    result = {"date": datetime.date.today().isoformat(), "nproc": os.cpu_count(), "machine": platform.machine(),
              "python": platform.python_version(), "scenario": scenario, "duration_s": duration, "quick": quick,
              "ping_pong_rtt_ms": rtt, "cases": cases,
              # the 1, 5 and 15 min load averages: a bench on a machine busy with other work is slower
              "load_average": {"before": load_before, "after": [round(x, 2) for x in os.getloadavg()]}}
    (out / "bench.json").write_text(json.dumps(result, indent=2) + "\n")
    result["out"] = str(out)
    return result


if __name__ == "__main__":
    if sys.argv[1:] == ["--pong"]:
        sys.exit(pong_main())
    print("usage: scripts/formation bench [--quick]", file=sys.stderr)
    sys.exit(2)
