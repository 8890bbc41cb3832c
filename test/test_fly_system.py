"""The distributed system as real processes (the launch_testing pattern, written with pytest).

Each test starts ``scripts/formation fly`` (the launcher, which starts sim_world, six uav_agent and
six fdi_monitor processes and the bag recorder) on this session's ROS domain, talks to the running
system over DDS where the test needs it (service calls, failure reports, killing a node), then
checks the exit code, the node logs and the run folder the launcher computed from its bag.
"""

from __future__ import annotations

import csv
import json
import math
import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import pytest
from rclpy.node import NodeNameNonExistentError
from reference_runs import reference_run

from formation_core import scenario as S
from formation_ros import conversions as cv
from formation_ros import names
from formation_tools import results
from formation_tools.processes import RosProcess, find_executable
from ros_process import TestNode

pytestmark = [pytest.mark.system, pytest.mark.slow]
EQ26 = {"1": [1, 2, 3], "2": [1, 2, 4], "3": [1, 3, 6], "4": [2, 4, 5], "5": [4, 5, 6], "6": [3, 5, 6]}
EQ30 = {"2": [2, 3, 4], "3": [2, 3, 6], "4": [2, 4, 5], "5": [4, 5, 6], "6": [3, 5, 6]}
EQ31 = {"2": [2, 3, 4], "3": [2, 3, 6], "4": [2, 4], "6": [3, 6]}


def start_fly(tmp_path: Path, *args: str, env: dict | None = None) -> tuple[RosProcess, Path]:
    out = tmp_path / "run"
    proc = RosProcess([sys.executable, "-m", "formation_tools.cli", "fly", *args, "--no-figures", "--out", str(out)],
                      tmp_path / "fly.log", env=env).start()
    return proc, out


def node_logs_are_clean(run_dir: Path) -> None:
    logs = sorted((run_dir / "logs").glob("*.log"))
    assert len(logs) == 14  # sim_world, 6 agents, 6 monitors, the recorder
    for log in logs:
        text = log.read_text(errors="replace")
        assert "Traceback" not in text, f"{log.name}:\n{text[-2000:]}"


def read_states(path: Path) -> dict[str, np.ndarray]:
    rows = list(csv.DictReader(open(path)))
    return {k: np.array([float(r[k]) for r in rows]) for k in rows[0]}


# The paper flight with detection through both failures, both isolations and 10 s after the second (150 of
# its 220 s: the rest is the third turn flown on the final graph, which adds time and no new event); without
# detection, 40 s in which UAV 1 fails at 20 s and drags its neighbours away (the no-FDI path of the
# monitors, at a fifth of the cost).
PAPER_S = 150.0


def assert_same_as_the_in_process_run(run_dir: Path, sc: S.Scenario, ref_dir: Path) -> dict:
    """The flight's summary and states equal those of ``sim`` on the same scenario; returns the summary."""
    expected = results.write_run(ref_dir, reference_run(sc))
    got = json.loads((run_dir / "summary.json").read_text())
    assert got["mode"] == "lockstep"
    for key in ("failures", "detections", "false_alarms", "missed", "index_sets"):
        assert got[key] == expected[key], key
    assert [t["neighbors"] for t in got["topology"]] == [t["neighbors"] for t in expected["topology"]]
    a, b = read_states(run_dir / "states.csv"), read_states(ref_dir / "states.csv")
    assert len(a["t"]) == len(b["t"]) == 6 * (sc.n_steps + 1)  # the bag holds every step of every UAV
    for col in ("t", "uav", "x", "y", "v", "omega", "v_c", "omega_c"):
        assert np.max(np.abs(a[col] - b[col])) <= 1e-6, col
    dpsi = (a["psi"] - b["psi"] + np.pi) % (2 * np.pi) - np.pi
    assert np.max(np.abs(dpsi)) <= 1e-6
    return got


@pytest.mark.lockstep
@pytest.mark.timeout(900)
@pytest.mark.parametrize("fdi", [True, False], ids=["with-detection", "without-detection"])
def test_the_paper_scenario_in_lockstep_reproduces_the_in_process_run(tmp_path, fdi):
    args = ["--duration", f"{PAPER_S:g}"] if fdi else ["--no-fdi", "--fail", "1@20:stop", "--duration", "40"]
    fly, run_dir = start_fly(tmp_path, *args)
    code = fly.wait(timeout_s=600)
    assert code == 0, fly.log_tail(40)
    node_logs_are_clean(run_dir)

    sc = S.load("paper").with_overrides(fdi=fdi, duration_s=PAPER_S)
    if not fdi:
        sc = sc.with_overrides(failures=[S.Failure(1, 20.0, "stop")], duration_s=40.0)
    got = assert_same_as_the_in_process_run(run_dir, sc, tmp_path / "batch")
    if fdi:
        assert [e["sets"] for e in got["index_sets"]] == [EQ26, EQ30, EQ31]
        assert [d["uav"] for d in got["detections"]] == [1, 5]
    else:
        assert got["detections"] == [] and got["missed"] == [1] and got["formation_error_m"]["final"] > 5.0
    # the bag holds every topic the system uses, with the QoS offered
    meta = (run_dir / "bag" / "metadata.yaml").read_text()
    for topic in ("/uav1/odom", "/uav6/cmd_vel", "/uav3/fdi/index", "/uav2/adjacency", "/clock"):
        assert f"name: {topic}\n" in meta
    assert "storage_identifier: mcap" in meta and "version: 9" in meta


@pytest.mark.timeout(300)
@pytest.mark.parametrize("layout,transport", [("uav", "topics"), ("pods", "topics"), ("pods", "pod")],
                         ids=["uav", "pods", "pods-pod-transport"])
@pytest.mark.lockstep
def test_every_layout_flies_the_same_numbers_as_the_in_process_run(tmp_path, layout, transport):
    # Several nodes per process (as ROS 2 composition loads them): only the process boundary moves,
    # each node keeps its name, namespace, parameters and topics, and lockstep still equals sim. With the pod
    # transport the commands and index arrays travel as one message per pod and step, and the agents read the
    # positioning broadcast: the same numbers again.
    fly, run_dir = start_fly(tmp_path, "--layout", layout, "--transport", transport, "--fail", "2@3",
                             "--duration", "12")
    assert fly.wait(timeout_s=240) == 0, fly.log_tail(40)
    logs = sorted(p.name for p in (run_dir / "logs").glob("*.log"))
    expected_pods = 6 if layout == "uav" else min(os.cpu_count() or 1, 6)
    assert len([n for n in logs if n.startswith("pod_")]) == expected_pods
    for log in (run_dir / "logs").glob("*.log"):
        assert "Traceback" not in log.read_text(errors="replace"), log.name
    sc = S.load("paper").with_overrides(failures=[S.Failure(2, 3.0, "stop")], duration_s=12.0)
    got = assert_same_as_the_in_process_run(run_dir, sc, tmp_path / "batch")
    assert [d["uav"] for d in got["detections"]] == [2]
    assert got["resources"]["layout"] == layout and got["resources"]["processes"] == expected_pods + 2
    assert got["resources"]["transport"] == transport
    # every node still reports under its own name (and, with the pod transport, each pod's own node)
    health = got["integrity"]["dropped_by_nodes"]  # empty: nothing dropped
    assert health == {}
    pod_nodes = {f"pods/pod{i}" for i in range(1, expected_pods + 1)} if transport == "pod" else set()
    assert set(got["memory"]["rss_mb"]) == {"sim_world"} | pod_nodes | {f"uav{u}/{k}" for u in range(1, 7)
                                                                        for k in ("uav_agent", "fdi_monitor")}
    meta = (run_dir / "bag" / "metadata.yaml").read_text()
    per_uav = ("name: /uav3/cmd_vel\n" in meta, "name: /uav3/fdi/index\n" in meta)
    per_pod = ("name: /pods/pod1/answers\n" in meta, "name: /pods/pod1/fdi/index\n" in meta)
    assert (per_uav, per_pod) == (((True, True), (False, False)) if transport == "topics" else
                                  ((False, False), (True, True)))
    # with the pod transport nobody subscribed to a UAV's odometry: neither sent nor recorded (the states above
    # came from the broadcast, which carries the same values)
    assert ("name: /uav3/odom\n" in meta) == (transport == "topics")
    # the broadcast says which agent command each UAV flew over the period before: in lockstep, that of the
    # step before (none before the first; a stopped vehicle's agent still commands)
    from formation_tools.bags.read import read_messages

    flown = {cv.grid_step(m.header.stamp, sc.dt_s): cv.command_steps_of(m, sc.dt_s)
             for _t, _ty, _ns, m in read_messages(run_dir / "bag", topics=[names.STATES])}
    assert len(flown) == sc.n_steps + 1 and flown[0] == {}
    assert all(flown[k] == dict.fromkeys(range(1, 7), k - 1) for k in range(1, sc.n_steps + 1))


@pytest.mark.lockstep
@pytest.mark.timeout(300)
def test_with_the_pod_transport_a_uav_s_odometry_goes_to_whoever_subscribes(tmp_path):
    """No node of a pod-transport flight reads ``/uavN/odom``, so the simulator sends it only to a subscriber:
    ``topic echo /uav3/odom`` during the flight still gets UAV 3's odometry."""
    fly, run_dir = start_fly(tmp_path, "--layout", "pods", "--transport", "pod", "--fail", "none",
                             "--duration", "600")
    try:
        # at once: the echo waits for the simulator's publisher, then for the first step flown after it subscribed
        echo = subprocess.run([sys.executable, "-m", "formation_tools.cli", "topic", "echo", "/uav3/odom", "--once",
                               "--timeout", "150"], capture_output=True, text=True, timeout=200)
        assert fly.running, fly.log_tail(40)
        assert echo.returncode == 0, echo.stderr
        assert "child_frame_id: uav3/base_link" in echo.stdout, echo.stdout
    finally:
        if fly.running:
            fly.popen.send_signal(signal.SIGINT)
        fly.wait(timeout_s=120)


def fly_under_load(tmp_path: Path, busy_loops: int, timeout_s: float, *args: str) -> Path:
    """``fly *args`` while ``busy_loops`` busy loops run, each in a session of its own (the kernel's
    autogroup scheduling shares the CPU between sessions); returns the run folder of the flight,
    which exited 0 with clean logs."""
    hogs = [subprocess.Popen([sys.executable, "-c", "while True: pass"], start_new_session=True)
            for _ in range(busy_loops)]
    try:
        fly, run_dir = start_fly(tmp_path, *args)
        code = fly.wait(timeout_s=timeout_s)
    finally:
        for hog in hogs:
            hog.kill()
            hog.wait()
    assert code == 0, fly.log_tail(40)
    node_logs_are_clean(run_dir)
    return run_dir


def test_a_lockstep_flight_on_a_machine_under_full_load_gives_the_same_numbers(tmp_path):
    # Three busy loops, each in a session of its own (the kernel's autogroup scheduling shares the
    # CPU between sessions: the flight's 14 nodes, one session, get a quarter of the 2 cores), run
    # during the whole flight, an isolation and its re-subscriptions included: answers come late
    # (single steps took over 1 s here), no node is dead, and lockstep must neither declare one
    # lost nor change a number. (The 3 s stalls at a reconfiguration that once made the old 3 s
    # timeout declare an agent dead in CI were intermittent; this test did not reproduce them.)
    run_dir = fly_under_load(tmp_path, 3, 400, "--fail", "1@5", "--duration", "20")
    sc = S.load("paper").with_overrides(failures=[S.Failure(1, 5.0, "stop")], duration_s=20.0)
    got = assert_same_as_the_in_process_run(run_dir, sc, tmp_path / "batch")
    assert [d["uav"] for d in got["detections"]] == [1]
    assert not [n for n in got.get("notes", []) if "lost" in n]


def test_a_real_time_flight_on_a_loaded_machine_isolates_nothing(tmp_path):
    # The hardening issue's case: a failure-free real-time flight with both cores kept busy once
    # isolated three healthy UAVs. Late inputs now update what a node holds, monitors decide on
    # their peers' latest entries within the staleness bound, and they follow one history.
    run_dir = fly_under_load(tmp_path, 2, 240, "--realtime", "--fail", "none", "--duration", "60")
    s = json.loads((run_dir / "summary.json").read_text())
    assert s["mode"] == "realtime" and s["completed"] and s["duration_s"] == 60.0
    assert s["detections"] == [] and s["false_alarms"] == []
    # kept in formation: no UAV ever half the closest spacing (14 m) from its slot
    assert s["formation_error_m"]["max"] < 7.0
    assert s["memory"]["max_growth_mb"] < 10.0  # nothing accumulates (the 10-minute figure is in the README)


def paper_with(tmp_path: Path, **fdi) -> Path:
    """The paper scenario with ``fdi`` keys overridden, written beside its threshold table in ``tmp_path``."""
    import shutil

    import yaml

    raw = yaml.safe_load((S.scenarios_dir() / "paper.yaml").read_text())
    raw["fdi"].update(fdi)
    shutil.copy(S.scenarios_dir() / "paper.thresholds.yaml", tmp_path / "paper.thresholds.yaml")
    path = tmp_path / "paper_override.yaml"
    path.write_text(yaml.safe_dump(raw, sort_keys=False))
    return path


def monitors_heard(sc: S.Scenario) -> dict[int, tuple[int, ...]]:
    """Each monitor's neighbourhood under fdi.local: the monitors whose index arrays it subscribes to."""
    from formation_core.fdi.neighbourhood import neighbourhood

    ref = sc.reference()
    slots = {u: ref.slots0[k] for k, u in enumerate(ref.ids)}
    return {u: neighbourhood(u, sc.receive_from, slots, sc.fdi.detect_range_m).hears for u in sc.ids}


@pytest.mark.parametrize("local", [True, False], ids=["local", "formation_wide"])
def test_a_real_time_flight_with_one_failure_and_faulty_links_isolates_exactly_that_uav_on_one_graph(
        tmp_path, ros_node, local):
    from formation_tools.bags.read import read_messages

    # the link model in real time too: each agent picks, of what has arrived, the sample its link gives;
    # and a leave while UAV 3's timer runs, which the monitors agree on and which does not restart it
    scenario = ["paper"] if local else [str(paper_with(tmp_path, local=False))]
    fly, run_dir = start_fly(tmp_path, *scenario, "--realtime", "--fail", "3@4", "--duration", "15", "--delay", "2",
                             "--loss", "0.05", "--leave", "5@8")
    # what each monitor listens to while it flies: with fdi.local (the default) the index arrays of its
    # neighbourhood and no failure report (a removal spreads through the arrays); formation-wide every
    # monitor's arrays and reports, to settle one history (formation_core.fdi.agreement)
    wait_for_sim_time(ros_node, 1.0, 120, [fly])
    sc = S.load("paper")
    hears = monitors_heard(sc)
    for u in sc.ids:
        others = set(sc.ids) - {u}
        want = (set(hears[u]), set()) if local else (others, others)
        got: dict = {}

        def listened(u=u, want=want, got=got) -> bool:
            # the probe node learns the monitors' subscriptions by discovery, a node and its readers at a time:
            # in CI it had not seen /uav6/fdi_monitor yet at 1 s of sim time (NodeNameNonExistentError)
            try:
                topics = {t for t, _ in ros_node.node.get_subscriber_names_and_types_by_node(
                    names.MONITOR_NODE, names.namespace(u))}
            except NodeNameNonExistentError:
                return False
            got.update(topics=topics, sets=({v for v in sc.ids if names.fdi_index_topic(v) in topics},
                                            {v for v in sc.ids if names.failure_topic(v) in topics}))
            return got["sets"] == want

        deadline = time.monotonic() + 10.0
        while not listened() and time.monotonic() < deadline:
            fly.check_alive()
            ros_node.executor.spin_once(timeout_sec=0.05)
        assert got.get("sets") == want, (u, got.get("topics"))
    assert sum(map(len, hears.values())) < 30  # some monitor is left out (1, 4 and 6 hear four of five)
    assert fly.wait(timeout_s=120) == 0, fly.log_tail(40)
    node_logs_are_clean(run_dir)
    s = json.loads((run_dir / "summary.json").read_text())
    assert [d["uav"] for d in s["detections"]] == [3] and s["false_alarms"] == []
    counts = s["links"]["counts"]
    assert all(c["lost"] > 0 and c["delivered"] > 10 * c["lost"] for c in counts.values()), counts
    assert 5.0 <= s["detections"][0]["delay_s"] <= 5.0 + 2.0  # T_buffer, plus the real-time slack of evaluate
    assert s["formation_error_m"]["final"] < 1.0  # re-formed: 7 % of the closest spacing
    last = {}
    for _t, _ty, _ns, m in read_messages(run_dir / "bag", topics=[names.adjacency_topic(u) for u in range(1, 7)]):
        row = cv.adjacency_of(m)
        last[row.uav] = row
    assert [lv["uav"] for lv in s["leaves"]] == [5] and 8.0 <= s["leaves"][0]["time_s"] <= 8.5  # a step or so late
    survivors = [u for u in range(1, 7) if u not in (3, 5)]
    assert all(last[u].failed == (3,) and last[u].epoch == 2 for u in survivors)
    # every monitor's own row is its row of the one agreed graph
    assert {str(u): sorted(last[u].receive_from) for u in survivors} == s["topology"][-1]["neighbors"]


@pytest.mark.timeout(300)
@pytest.mark.parametrize("transport", ["topics", "pod"])
def test_a_real_time_flight_of_12_uavs_in_pods_isolates_the_failed_one_from_local_information(tmp_path, transport):
    """In real time the monitors of a pod are at different steps: they once shared one prediction pool, which
    dropped the predictions of a monitor one step behind (a KeyError stopped both pods at the start of the
    first 12-UAV real-time flight). Each keeps its own there; and with fdi.local each hears its neighbourhood.
    With the pod transport the commands and arrays of a pod go out as they come, one message per wake-up."""
    from formation_tools.bench import scale_scenario

    path = scale_scenario(12, tmp_path / "scenarios")  # a generated wedge, its thresholds at the floor
    sc = S.load(str(path))
    hears = monitors_heard(sc)
    assert min(len(h) for h in hears.values()) < 6  # a monitor hears fewer than half of the 11 others
    fly, run_dir = start_fly(tmp_path, str(path), "--realtime", "--layout", "pods", "--transport", transport,
                             "--fail", "4@4", "--duration", "14")
    assert fly.wait(timeout_s=240) == 0, fly.log_tail(40)
    for log in (run_dir / "logs").glob("*.log"):
        assert "Traceback" not in log.read_text(errors="replace"), log.name
    s = json.loads((run_dir / "summary.json").read_text())
    assert s["mode"] == "realtime" and s["completed"]
    assert [d["uav"] for d in s["detections"]] == [4] and s["false_alarms"] == [], (s["detections"], s["false_alarms"])
    assert 5.0 <= s["detections"][0]["delay_s"] <= 7.0
    final = {int(u): row for u, row in s["topology"][-1]["neighbors"].items()}
    assert 4 not in final and all(4 not in row for row in final.values())
    pods = "\n".join(p.read_text(errors="replace") for p in (run_dir / "logs").glob("pod_*.log"))
    for u in sc.ids:  # each monitor says what it listens to when it starts
        assert (f"the indices of monitors {', '.join(map(str, hears[u]))} (" in pods), u


def wait_for_sim_time(node: TestNode, t_s: float, timeout_s: float, processes) -> None:
    from rosgraph_msgs.msg import Clock

    from formation_ros import conversions as cv
    from formation_ros import names, qos

    seen = [0.0]
    sub = node.node.create_subscription(Clock, names.CLOCK, lambda m: seen.__setitem__(0, cv.clock_s(m)), qos.CLOCK)
    try:
        node.spin_until(lambda: seen[0] >= t_s, timeout_s, f"sim time {t_s} s", processes)
    finally:
        node.node.destroy_subscription(sub)


@pytest.mark.lockstep
def test_inject_failure_on_a_running_system_is_isolated(tmp_path, ros_node):
    from formation_msgs.msg import FailureReport
    from formation_msgs.srv import InjectFailure
    from formation_ros import names, qos

    fly, run_dir = start_fly(tmp_path, "--fail", "none", "--duration", "30")
    reports = []
    for u in range(1, 7):
        ros_node.node.create_subscription(FailureReport, names.failure_topic(u), reports.append, qos.EVENTS_IN)
    wait_for_sim_time(ros_node, 8.0, 120, [fly])
    client = ros_node.node.create_client(InjectFailure, names.INJECT_FAILURE)
    ros_node.spin_until(client.service_is_ready, 20, "the inject_failure service", [fly])

    def call(**kw):
        fut = client.call_async(InjectFailure.Request(**kw))
        ros_node.spin_until(fut.done, 20, "an inject_failure response", [fly])
        return fut.result()

    bad = call(uav_id=9, kind="stop", time_s=0.0)
    assert not bad.accepted and "unknown UAV 9" in bad.message
    for kw, words in (({"kind": "stop", "time_s": math.nan}, "finite"), ({"kind": "melt", "time_s": 0.0}, "melt")):
        bad = call(uav_id=2, **kw)  # refused with the reason, and nothing injected (UAV 2 flies on)
        assert not bad.accepted and words in bad.message, bad.message
    ok = call(uav_id=4, kind="stop", time_s=0.0)
    assert ok.accepted, ok.message
    ros_node.spin_until(lambda: any(r.failed_id == 4 for r in reports), 120, "a FailureReport of UAV 4", [fly])
    assert fly.wait(timeout_s=180) == 0, fly.log_tail(40)
    node_logs_are_clean(run_dir)
    s = json.loads((run_dir / "summary.json").read_text())
    assert [f["uav"] for f in s["failures"]] == [4], s["failures"]
    assert [d["uav"] for d in s["detections"]] == [4] and s["false_alarms"] == [], (s["detections"], s["false_alarms"])
    assert 5.0 <= s["detections"][0]["delay_s"] <= 7.0, s["detections"]
    seen = [(r.failed_id, r.epoch, list(r.reporting_ids)) for r in reports]
    assert {r.failed_id for r in reports} == {4}, seen
    assert {r.epoch for r in reports} == {1}, seen


def kill_node(command_line: str) -> None:
    """SIGKILL the one node process whose command line contains ``command_line``."""
    victim = subprocess.run(["pgrep", "-f", command_line], capture_output=True, text=True).stdout.split()
    assert len(victim) == 1, victim
    os.kill(int(victim[0]), signal.SIGKILL)


def fly_and_kill(tmp_path: Path, ros_node: TestNode, duration_s: float, at_s: float,
                 command_line: str) -> tuple[int, str, Path, float]:
    """A failure-free flight of ``duration_s`` whose process with ``command_line`` (``{run}``: its run folder) is
    killed at sim time ``at_s``: the launcher's exit code and log, the run folder and how long the launcher ran
    on after the kill [s]."""
    fly, run_dir = start_fly(tmp_path, "--fail", "none", "--duration", f"{duration_s:g}")
    wait_for_sim_time(ros_node, at_s, 120, [fly])
    kill_node(command_line.format(run=run_dir))
    killed_at = time.monotonic()
    code = fly.wait(timeout_s=300)
    return code, fly.log_text(), run_dir, time.monotonic() - killed_at


@pytest.mark.lockstep
def test_a_killed_agent_is_reported_and_isolated_and_the_others_re_form(tmp_path, ros_node):
    code, log, run_dir, after_s = fly_and_kill(tmp_path, ros_node, 45, 8.0,
                                               "uav_agent --ros-args --params-file {run}/params.yaml -r __ns:=/uav3")
    assert code != 0, "the launcher must report a node that died"
    assert "uav3/uav_agent died" in log
    assert after_s < 240  # the run did not hang
    s = json.loads((run_dir / "summary.json").read_text())
    assert [(f["uav"], f["kind"]) for f in s["failures"]] == [(3, "stop")]  # held at zero command
    assert [d["uav"] for d in s["detections"]] == [3] and s["false_alarms"] == []
    assert 5.0 <= s["detections"][0]["delay_s"] <= 7.0
    assert s["formation_error_m"]["final"] < 0.1
    assert any("uav3/uav_agent lost" in n for n in s["notes"])
    for log_file in (run_dir / "logs").glob("*.log"):
        if log_file.name != "uav3_uav_agent.log":
            assert "Traceback" not in log_file.read_text(errors="replace"), log_file.name


@pytest.mark.lockstep
def test_ctrl_c_stops_every_node_and_keeps_the_part_flown(tmp_path, ros_node):
    from mcap.reader import make_reader

    fly, run_dir = start_fly(tmp_path, "--fail", "2@2", "--duration", "60")
    wait_for_sim_time(ros_node, 10.0, 120, [fly])
    fly.popen.send_signal(signal.SIGINT)  # what Ctrl-C at the terminal sends the launcher
    assert fly.wait(timeout_s=120) == 130, fly.log_tail(40)
    log = fly.log_text()
    assert "Traceback" not in log and "interrupted at t =" in log and "NOT COMPLETE" in log
    s = json.loads((run_dir / "summary.json").read_text())
    assert s["interrupted"] is True and s["completed"] is False and "Ctrl-C" in s["stop_reason"]
    assert 9.0 <= s["duration_s"] < 60.0 and s["planned_duration_s"] == 60.0  # the last step fully recorded
    assert [d["uav"] for d in s["detections"]] == [2]  # what was flown is scored as usual
    steps = len(list(csv.DictReader(open(run_dir / "states.csv")))) // 6
    with open(next((run_dir / "bag").glob("*.mcap")), "rb") as fh:  # the bag, closed properly
        clocks = sum(1 for _s, ch, _m in make_reader(fh).iter_messages(topics=["/clock"]))
    assert steps >= 9.0 / 0.05 and clocks >= steps


@pytest.mark.lockstep
def test_a_flight_cut_short_by_the_simulator_dying_says_so(tmp_path, ros_node):
    fly, run_dir = start_fly(tmp_path, "--fail", "none", "--duration", "60")
    wait_for_sim_time(ros_node, 5.0, 120, [fly])
    kill_node(f"sim_world --ros-args --params-file {run_dir}/params.yaml")
    assert fly.wait(timeout_s=120) == 1, fly.log_tail(40)
    s = json.loads((run_dir / "summary.json").read_text())
    assert s["completed"] is False and s["interrupted"] is False
    assert "sim_world died (exit code -9)" in s["stop_reason"]
    assert 4.0 <= s["duration_s"] < 60.0  # the last step fully recorded before the kill at t >= 5 s
    assert "NOT COMPLETE" in fly.log_text()


@pytest.mark.lockstep
def test_a_flight_whose_nodes_all_pass_their_teardown_limit_is_complete_with_each_reported_forced(tmp_path):
    """In a clean-clone run a simulator ended its flight, then passed its 1 s teardown limit under load; the limit's
    exit 1 looked like a crash and ``fly`` called the flight NOT COMPLETE (2026-12-24). A teardown that passes its
    limit after a finished run now ends with a code of its own: here every node's teardown hangs (a test hook,
    FORMATION_TEARDOWN_HANG_S), the simulator's too, before ``fly`` has stopped anything."""
    from formation_ros.node import TEARDOWN_TIMEOUT_MARK

    fly, run_dir = start_fly(tmp_path, "--fail", "2@1", "--duration", "4", env={"FORMATION_TEARDOWN_HANG_S": "60"})
    assert fly.wait(timeout_s=300) == 0, fly.log_tail(40)
    s = json.loads((run_dir / "summary.json").read_text())
    assert s["completed"] is True and not s["stop_reason"] and s["duration_s"] == 4.0, s
    nodes = [names.SIM_NODE, *(f(u) for f in (names.agent_name, names.monitor_name) for u in range(1, 7))]
    assert sorted(s["shutdown"]["forced"]) == sorted(nodes) and s["shutdown"]["killed"] == [], s["shutdown"]
    assert "died" not in fly.log_text() and "NOT COMPLETE" not in fly.log_text(), fly.log_tail(40)
    assert f"fly: warning: {names.SIM_NODE} took over its time limit to tear down" in fly.log_text()
    for name in nodes:  # each one's stacks are in its log, and no crash
        text = (run_dir / "logs" / f"{name.replace('/', '_')}.log").read_text(errors="replace")
        assert TEARDOWN_TIMEOUT_MARK in text and "Traceback" not in text, f"{name}:\n{text[-2000:]}"


@pytest.mark.lockstep
def test_a_flight_whose_bag_recorder_dies_stops_at_once_and_says_why(tmp_path, ros_node):
    # a flight's results come from its bag: without the recorder the simulator waited its start timeout (600 s) for
    # the recorder's subscriptions, or flew on unrecorded, and the results were read from whatever bag was there
    code, log, run_dir, after_s = fly_and_kill(tmp_path, ros_node, 60, 3.0, "bag_recorder -a.* -o {run}/bag")
    assert code == 1, log[-3000:]
    assert after_s < 30.0  # stopped, not flown to the end (60 s of flight: over 40 s here)
    assert "the bag recorder exited (code -9) before the flight's end: stopping the flight" in log, log[-3000:]
    assert f"error: no bag was written to {run_dir / 'bag'}" in log and "Traceback" not in log


@pytest.mark.lockstep
def test_two_flights_at_once_each_fly_their_own_domain_and_a_third_on_a_taken_one_is_refused(tmp_path):
    # ROS_DOMAIN_ID unset, as in a user's shell: each flight claims a free domain of its own
    unset = {"ROS_DOMAIN_ID": ""}
    # the first flight is the longer one: the checks below run while it flies (80 s of sim time is
    # some 40 s of wall time at x2, beside the second flight, where the checks take about 20 s)
    runs = [(tmp_path / "a", ["--fail", "2@5", "--duration", "80"]),
            (tmp_path / "b", ["--fail", "5@8", "--duration", "20"])]
    flights = [start_fly(d, *a, env=unset) for d, a in runs]
    a_dir = flights[0][1]
    deadline = time.monotonic() + 120
    sim_log = a_dir / "logs" / "sim_world.log"
    while not (sim_log.is_file() and "participants ready; flying" in sim_log.read_text(errors="replace")):
        assert time.monotonic() < deadline and flights[0][0].running, flights[0][0].log_tail(20)
        time.sleep(0.2)
    taken = json.loads((a_dir / "summary.json").read_text())["domain_id"]
    # a second terminal's topic command finds the running flight through runs/latest
    (tmp_path / "runs").mkdir()
    (tmp_path / "runs" / "latest").symlink_to(a_dir)
    echo = subprocess.run([sys.executable, "-m", "formation_tools.cli", "topic", "echo", "/clock", "--once",
                           "--timeout", "30"], cwd=tmp_path, env={**os.environ, **unset},
                          capture_output=True, text=True, timeout=60)
    assert echo.returncode == 0 and f"ROS domain {taken} (the flight in runs/latest)" in echo.stderr, echo.stderr
    third, third_dir = start_fly(tmp_path / "c", "--domain", str(taken), "--duration", "20", env=unset)
    assert third.wait(timeout_s=60) == 1
    assert f"another flight is on ROS domain {taken}" in third.log_text()
    assert not list((third_dir / "logs").glob("*.log"))  # nothing was started
    # a simulator started by hand on the taken domain refuses before its first step
    assert flights[0][0].running, "the first flight ended before the checks that need it: fly it longer"
    by_hand = [find_executable("sim_world", "sim_world"), "--ros-args", "--params-file", str(a_dir / "params.yaml")]
    sim = RosProcess(by_hand, tmp_path / "sim_by_hand.log", env={"ROS_DOMAIN_ID": str(taken)}).start()
    assert sim.wait(timeout_s=90) == 3, sim.log_tail(20)
    assert "another simulator publishes /clock" in sim.log_text()
    domains = set()
    for (fly, run_dir), (_d, args) in zip(flights, runs):
        assert fly.wait(timeout_s=400) == 0, fly.log_tail(40)
        node_logs_are_clean(run_dir)
        uav, t = (int(x) for x in args[1].split("@"))
        sc = S.load("paper").with_overrides(failures=[S.Failure(uav, float(t), "stop")], duration_s=float(args[3]))
        got = assert_same_as_the_in_process_run(run_dir, sc, run_dir.parent / "batch")  # its own flight only
        assert [f["uav"] for f in got["failures"]] == [uav] and [d["uav"] for d in got["detections"]] == [uav]
        domains.add(got["domain_id"])
    assert len(domains) == 2 and int(os.environ["ROS_DOMAIN_ID"]) not in domains
