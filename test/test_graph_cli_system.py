"""``scripts/formation service|node|param|inject`` and ``topic pub`` against a running flight.

One lockstep flight (``fly --fail none``, 15 processes with the recorder) serves every test of the
module but the first (a ``sim_world`` alone in real time): the tests ask it what ros2's namesakes
would, change what it lets change, inject a failure and publish to it, in the order of the file; the
last one stops it (Ctrl-C) and checks that the flight recorded what the commands did.  The commands
run in-process through ``cli.main`` (argparse, domain, output and exit code as a user gets them), one
through ``scripts/formation`` itself.
"""

from __future__ import annotations

import json
import signal
import subprocess
import sys
import time
from pathlib import Path

import pytest

from formation_core import scenario as S
from formation_ros.params import parameter_file, read_parameter_file, write_parameter_file
from formation_tools import cli
from formation_tools.processes import RosProcess, find_executable, formation_script
from ros_process import TestNode

# lockstep: its claims hold whatever the load (scripts/test runs it beside other tests)
pytestmark = [pytest.mark.system, pytest.mark.slow, pytest.mark.lockstep]

UAVS = range(1, 7)
NODES = ["/sim_world"] + [f"/uav{u}/{kind}" for u in UAVS for kind in ("uav_agent", "fdi_monitor")]
PARAM_SERVICES = {"describe_parameters": "DescribeParameters", "get_parameter_types": "GetParameterTypes",
                  "get_parameters": "GetParameters", "list_parameters": "ListParameters",
                  "set_parameters": "SetParameters", "set_parameters_atomically": "SetParametersAtomically"}


#: the --timeout of the commands that wait for a node or a service, unless a test gives its own: these tests run
#: beside the detection grid's forked cases and other flights (scripts/test's first part), where the default 10 s
#: was once too short for a fresh participant to find a node and have its answer (a param get exited 1); what they
#: claim is the answer, not how soon it comes
LOADED_TIMEOUT_S = "60"


def run(capsys, *argv: str) -> tuple[int, str, str]:
    """``scripts/formation ARGV`` in-process: (exit code, stdout, stderr)."""
    capsys.readouterr()
    waits = argv[0] == "param" or argv[:2] in (("service", "call"), ("node", "info"))
    rc = cli.main([*argv, "--timeout", LOADED_TIMEOUT_S] if waits and "--timeout" not in argv else list(argv))
    out, err = capsys.readouterr()
    return rc, out, err


def sections(text: str) -> dict[str, list[str]]:
    """ros2 node info's output: section title -> its entries ('/topic: pkg/msg/Type')."""
    out: dict[str, list[str]] = {}
    current = None
    for line in text.splitlines()[1:]:
        if line.startswith("    "):
            out[current].append(line.strip())
        elif line.startswith("  ") and line.endswith(":"):
            current = line.strip()[:-1]
            out[current] = []
    return out


def flatten(params: dict, prefix: str = "") -> dict:
    out = {}
    for k, v in params.items():
        if isinstance(v, dict):
            out.update(flatten(v, f"{prefix}{k}."))
        else:
            out[f"{prefix}{k}"] = v
    return out


def status_of(node: TestNode, name: str, timeout_s: float = 20.0) -> dict:
    """The next /diagnostics report of node ``name`` (its key/values)."""
    from diagnostic_msgs.msg import DiagnosticArray

    got: dict = {}

    def on_diag(arr) -> None:
        for st in arr.status:
            if st.name == name and not got:
                got.update({kv.key: kv.value for kv in st.values})

    sub = node.node.create_subscription(DiagnosticArray, "/diagnostics", on_diag, 10)
    try:
        node.spin_until(lambda: bool(got), timeout_s, f"a /diagnostics report of {name}")
    finally:
        node.node.destroy_subscription(sub)
    return got


# -- before the flight: a simulator alone, in real time -------------------------------------------
def test_in_real_time_the_simulator_refuses_a_lockstep_timeout_and_takes_a_markers_period(tmp_path, ros_process,
                                                                                           capsys):
    sc = S.load("paper")
    params = write_parameter_file(tmp_path / "params.yaml", parameter_file(sc, "realtime", sc.thresholds_path))
    sim = ros_process([find_executable("sim_world", "sim_world"), "--ros-args", "--params-file", str(params)])
    # it waits for its participants (start_timeout_s, 60 s) and serves its parameters meanwhile
    rc, out, err = run(capsys, "param", "set", "/sim_world", "lockstep_timeout_s", "5.0", "--timeout", "30")
    assert rc == 1 and out == "", out
    assert err.startswith("Setting parameter failed: parameter 'lockstep_timeout_s': in realtime mode"), err
    rc, out, err = run(capsys, "param", "set", "/sim_world", "markers_period_s", "0.5")
    assert (rc, out) == (0, "Set parameter successful\n"), err
    rc, out, _ = run(capsys, "param", "get", "/sim_world", "lockstep_timeout_s", "--hide-type")
    assert (rc, float(out)) == (0, 20.0)  # the flight's default, unchanged
    assert sim.running
    assert sim.stop() == 0
    assert "parameter markers_period_s set to 0.5 at run time" in sim.log_text()


# -- one flight for the rest --------------------------------------------------------------------
class Flight:
    def __init__(self, tmp: Path) -> None:
        self.run_dir = tmp / "run"
        self.proc = RosProcess([sys.executable, "-m", "formation_tools.cli", "fly", "--fail", "none",
                                "--duration", "900", "--no-figures", "--out", str(self.run_dir)],
                               tmp / "fly.log").start()
        self.node = TestNode("graph_cli_probe")
        self.code = None

    def wait_for_sim_time(self, t_s: float, timeout_s: float) -> None:
        from rosgraph_msgs.msg import Clock

        from formation_ros import conversions as cv
        from formation_ros import names, qos

        seen = [0.0]
        sub = self.node.node.create_subscription(Clock, names.CLOCK, lambda m: seen.__setitem__(0, cv.clock_s(m)),
                                                 qos.CLOCK)
        try:
            self.node.spin_until(lambda: seen[0] >= t_s, timeout_s, f"sim time {t_s} s", [self.proc])
        finally:
            self.node.node.destroy_subscription(sub)

    def stop(self) -> int:
        """Ctrl-C, as at the terminal: the launcher stops every node and writes up the part flown."""
        if self.code is None:
            if self.proc.running:
                self.proc.popen.send_signal(signal.SIGINT)
            self.code = self.proc.wait(timeout_s=240)
            self.node.close()
        return self.code


@pytest.fixture(scope="module")
def flight(tmp_path_factory):
    f = Flight(tmp_path_factory.mktemp("graph_cli"))
    try:
        f.wait_for_sim_time(2.0, 180)
        yield f
    finally:
        f.stop()


def test_node_list_and_node_info_show_the_flight_as_ros2_node_does(flight, capsys):
    rc, out, _ = run(capsys, "node", "list")
    lines = out.splitlines()
    assert rc == 0 and lines == sorted(lines)
    assert set(NODES) <= set(lines), sorted(set(NODES) - set(lines))
    assert not [n for n in lines if "/_" in n], lines  # hidden nodes (these commands' own) left out

    rc, out, _ = run(capsys, "node", "info", "/uav2/uav_agent")
    assert rc == 0 and out.splitlines()[0] == "/uav2/uav_agent"
    info = sections(out)
    assert list(info) == ["Subscribers", "Publishers", "Service Servers", "Service Clients", "Action Servers",
                          "Action Clients"]
    receive_from = S.load("paper").receive_from[2]
    assert {"/uav2/odom: nav_msgs/msg/Odometry", "/uav2/adjacency: formation_msgs/msg/Adjacency",
            "/uav2/fdi/index: formation_msgs/msg/FdiIndexArray"} <= set(info["Subscribers"])
    assert {f"/uav{j}/odom: nav_msgs/msg/Odometry" for j in receive_from} <= set(info["Subscribers"])
    assert {"/uav2/cmd_vel: geometry_msgs/msg/TwistStamped",
            "/diagnostics: diagnostic_msgs/msg/DiagnosticArray"} <= set(info["Publishers"])
    assert {f"/uav2/uav_agent/{s}: rcl_interfaces/srv/{t}" for s, t in PARAM_SERVICES.items()} \
        <= set(info["Service Servers"])
    assert info["Subscribers"] == sorted(info["Subscribers"])

    rc, out, _ = run(capsys, "node", "info", "/sim_world")
    info = sections(out)
    assert rc == 0 and "/sim/inject_failure: formation_msgs/srv/InjectFailure" in info["Service Servers"]
    assert {f"/uav{u}/odom: nav_msgs/msg/Odometry" for u in UAVS} <= set(info["Publishers"])

    t0 = time.monotonic()
    rc, out, err = run(capsys, "node", "info", "/uav9/uav_agent", "--timeout", "2")
    assert (rc, out) == (1, "") and time.monotonic() - t0 < 10
    assert "node /uav9/uav_agent: not found on ROS domain" in err and "within 2 s" in err, err


def test_param_list_get_and_set_of_running_nodes(flight, capsys):
    from visualization_msgs.msg import MarkerArray

    from formation_ros import conversions as cv
    from formation_ros import names, qos

    flown = read_parameter_file(flight.run_dir / "params.yaml")
    monitor = flatten(flown[names.parameter_section("/uav3/fdi_monitor")]["ros__parameters"])
    rc, out, _ = run(capsys, "param", "list", "/uav3/fdi_monitor")
    listed = [line[2:] for line in out.splitlines()]
    assert rc == 0 and all(line.startswith("  ") for line in out.splitlines())
    assert listed == sorted(listed) and set(monitor) | {"use_sim_time"} <= set(listed), set(monitor) - set(listed)
    rc, out, _ = run(capsys, "param", "list", "/uav3/fdi_monitor", "--param-type")
    assert rc == 0 and "  fdi.buffer_s (type: double)" in out.splitlines() and "  uav_ids (type: integer array)" in out

    rc, out, _ = run(capsys, "param", "get", "/uav3/fdi_monitor", "fdi.buffer_s")
    assert (rc, out) == (0, f"Double value is: {monitor['fdi.buffer_s']}\n")
    rc, out, err = run(capsys, "param", "get", "/uav3/fdi_monitor", "uav_ids")
    assert (rc, out) == (0, f"Integer values are: {monitor['uav_ids']}\n"), err
    rc, out, _ = run(capsys, "param", "get", "/uav3/fdi_monitor", "graph", "--hide-type")
    assert (rc, out) == (0, monitor["graph"] + "\n")
    rc, out, err = run(capsys, "param", "get", "/uav3/fdi_monitor", "no_such_parameter")
    assert (rc, out) == (1, "") and "has no parameter 'no_such_parameter'" in err, err

    # the detector's tuning is refused with the reason, and stays as flown
    rc, out, err = run(capsys, "param", "set", "/uav3/fdi_monitor", "fdi.buffer_s", "3.0")
    assert (rc, out) == (1, "")
    assert err.startswith("Setting parameter failed: parameter 'fdi.buffer_s' cannot change during a flight"), err
    assert "Settable at run time on /uav3/fdi_monitor: none" in err, err
    rc, out, _ = run(capsys, "param", "get", "/uav3/fdi_monitor", "fdi.buffer_s", "--hide-type")
    assert (rc, float(out)) == (0, monitor["fdi.buffer_s"])
    rc, _, err = run(capsys, "param", "set", "/uav1/uav_agent", "use_sim_time", "false")
    assert rc == 1 and "'use_sim_time' cannot change" in err and "/clock" in err, err

    # the simulator's two: the lockstep timeout (an integer is sent as the double it is) ...
    rc, out, err = run(capsys, "param", "set", "/sim_world", "lockstep_timeout_s", "45")
    assert (rc, out) == (0, "Set parameter successful\n"), err
    rc, out, _ = run(capsys, "param", "get", "/sim_world", "lockstep_timeout_s")
    assert (rc, out) == (0, "Double value is: 45.0\n")
    rc, _, err = run(capsys, "param", "set", "/sim_world", "markers_period_s", "-1.0")  # its range, by rclpy
    assert rc == 1 and "Setting parameter failed" in err and "markers_period_s" in err, err

    # ... and the period of the live picture, which takes effect at once
    stamps: list[float] = []
    flight.node.node.create_subscription(MarkerArray, names.MARKERS, lambda m: stamps.append(
        cv.stamp_s(m.markers[0].header.stamp)), qos.STATUS)
    flight.node.spin_until(lambda: len(stamps) >= 3, 60, "three /formation/markers", [flight.proc])
    before = [round(b - a, 6) for a, b in zip(stamps, stamps[1:])]
    rc, out, _ = run(capsys, "param", "get", "/sim_world", "markers_period_s", "--hide-type")
    assert rc == 0 and set(before) == {float(out)} and float(out) != 1.0, (before, out)
    rc, out, err = run(capsys, "param", "set", "/sim_world", "markers_period_s", "1.0")
    assert (rc, out) == (0, "Set parameter successful\n"), err
    deadline = time.monotonic() + 1.0  # take what was sent while the command ran, at the old period
    while time.monotonic() < deadline:
        flight.node.executor.spin_once(timeout_sec=0.05)
    stamps.clear()
    flight.node.spin_until(lambda: len(stamps) >= 4, 60, "four /formation/markers after the change", [flight.proc])
    after = [round(b - a, 6) for a, b in zip(stamps[1:], stamps[2:])]  # the first may be one of the old period
    assert set(after) == {1.0}, stamps

    # the others are refused; through scripts/formation itself: the exit code and the message a user gets
    t0 = time.monotonic()
    done = subprocess.run([str(formation_script()), "param", "set", "/sim_world", "duration_s", "10.0"],
                          capture_output=True, text=True, timeout=120)
    # nothing on stdout: the tool's participant uses no shared memory (topic.tool_transports), whose port-lock wait
    # under the first part's load Fast DDS once logged there (RTPS_TRANSPORT_SHM ... open_and_lock_file failed)
    assert done.returncode == 1 and done.stdout == "", done
    assert "parameter 'duration_s' cannot change during a flight" in done.stderr, done.stderr
    assert "Settable at run time on /sim_world: lockstep_timeout_s, markers_period_s" in done.stderr, done.stderr
    assert time.monotonic() - t0 < 60
    rc, _, err = run(capsys, "param", "list", "/uav9/fdi_monitor", "--timeout", "2")
    assert rc == 1 and "node /uav9/fdi_monitor: not found on ROS domain" in err, err


def test_service_list_call_and_inject_on_the_running_flight(flight, capsys):
    from formation_msgs.msg import FailureReport
    from formation_ros import names, qos

    rc, out, _ = run(capsys, "service", "list", "-t")
    lines = out.splitlines()
    assert rc == 0 and lines == sorted(lines)
    assert "/sim/inject_failure [formation_msgs/srv/InjectFailure]" in lines
    assert {f"{n}/{s} [rcl_interfaces/srv/{t}]" for n in NODES for s, t in PARAM_SERVICES.items()} <= set(lines)
    rc, out, _ = run(capsys, "service", "list")
    assert rc == 0 and "/sim/inject_failure" in out.splitlines()

    # a generic call prints the request and the response, as ros2 service call does
    rc, out, _ = run(capsys, "service", "call", "/sim/inject_failure", "formation_msgs/srv/InjectFailure",
                     "{uav_id: 2, kind: melt}")
    assert rc == 0
    request = ("requester: making request: formation_msgs.srv.InjectFailure_Request(uav_id=2, kind='melt', "
               "time_s=0.0, value=0.0)")
    assert request in out.splitlines(), out
    response = out.split("response:\n", 1)[1].splitlines()[0]
    assert response.startswith("formation_msgs.srv.InjectFailure_Response(accepted=False, message=")
    assert "melt" in response and "stop" in response, response  # the reason names the kinds allowed
    rc, out, err = run(capsys, "service", "call", "/sim/inject_failure", "formation_msgs/srv/InjectFailure",
                       "{uav: 2, kind: stop}")
    assert (rc, out) == (2, "") and "has no field 'uav'; allowed: uav_id, kind, time_s, value" in err, err
    rc, out, err = run(capsys, "service", "call", "/sim/inject_failure", "formation_msgs/srv/InjectFailure",
                       "{uav_id: 300}")
    assert rc == 2 and "field 'uav_id': got 300; allowed: an integer from 0 to 255 (uint8)" in err, err
    t0 = time.monotonic()
    rc, out, err = run(capsys, "service", "call", "/sim/no_such_service", "formation_msgs/srv/InjectFailure",
                       "--timeout", "2")
    assert rc == 1 and "service /sim/no_such_service: not found on ROS domain" in err, err
    assert time.monotonic() - t0 < 10

    # the short form: refusals print the simulator's reason and exit 1
    reports = []
    for u in UAVS:
        flight.node.node.create_subscription(FailureReport, names.failure_topic(u), reports.append, qos.EVENTS_IN)
    rc, out, err = run(capsys, "inject", "9", "stop")
    assert (rc, out) == (1, "") and "inject: refused: unknown UAV 9" in err, err
    rc, out, err = run(capsys, "inject", "4", "stop")
    assert rc == 0 and out.startswith("inject: UAV 4 fails (stop) at "), (out, err)
    rc, out, err = run(capsys, "inject", "4", "freeze")
    assert (rc, out) == (1, "") and "inject: refused: UAV 4 already fails" in err, err
    rc, _, err = run(capsys, "inject", "0", "stop")
    assert rc == 2 and "UAV: got 0; allowed: a UAV id from 1 to 255" in err, err
    # and the injection took effect: the monitors isolate UAV 4 (T_buffer 5 s later)
    flight.node.spin_until(lambda: any(r.failed_id == 4 for r in reports), 120, "a FailureReport of UAV 4",
                           [flight.proc])


def test_topic_pub_reaches_the_flights_subscribers_with_their_qos(flight, capsys):
    from formation_msgs.msg import FdiIndexArray

    # a command on UAV 5's cmd_vel: the simulator's subscription (reliable, transient local, a 2 s
    # liveliness lease) matches the QoS offered, and its one-writer guard drops and counts the samples
    # (as a second writer's; or as replayed, when the publisher is gone by the time the simulator takes them)
    def refused() -> int:
        st = status_of(flight.node, "sim_world")
        return int(st.get("dropped_foreign_writer", "0")) + int(st.get("replayed", "0"))

    dropped = refused()
    rc, out, err = run(capsys, "topic", "pub", "/uav5/cmd_vel", "geometry_msgs/msg/TwistStamped",
                       "{twist: {linear: {x: 9.0}}}", "--times", "2", "--rate", "10")
    assert rc == 0, err
    lines = out.split("\n\n")
    assert lines[0].startswith("publisher: beginning loop\npublishing #1: geometry_msgs.msg.TwistStamped(")
    assert lines[1].startswith("publishing #2: ") and "linear=geometry_msgs.msg.Vector3(x=9.0" in lines[1]
    flight.node.spin_until(lambda: refused() == dropped + 2, 30, "the simulator refusing the 2 samples")

    # a message built from the YAML, nested list included, as many times as asked
    got = []
    flight.node.node.create_subscription(FdiIndexArray, "/graph_cli/fdi", got.append, 10)
    rc, out, err = run(capsys, "topic", "pub", "/graph_cli/fdi", "formation_msgs/msg/FdiIndexArray",
                       "{header: auto, owner_id: 3, method: residual, indices: [{member_ids: [1, 3], value_m: 2}]}",
                       "-t", "3", "-r", "5")
    assert rc == 0 and out.count("publishing #") == 3, err
    flight.node.spin_until(lambda: len(got) == 3, 20, "three FdiIndexArray on /graph_cli/fdi")
    flight.node.executor.spin_once(timeout_sec=0.5)
    assert len(got) == 3
    m = got[0]
    assert (m.owner_id, m.method, list(m.indices[0].member_ids), m.indices[0].value_m) == (3, "residual", [1, 3], 2.0)
    assert abs(m.header.stamp.sec - time.time()) < 60  # 'header: auto': stamped when sent

    # what is not there, or not that type, or not a field, is named
    t0 = time.monotonic()
    rc, _, err = run(capsys, "topic", "pub", "/graph_cli/nobody", "std_msgs/msg/String", "{data: hi}", "--once",
                     "--timeout", "2")
    assert rc == 1 and "topic /graph_cli/nobody: no subscription on ROS domain" in err, err
    assert time.monotonic() - t0 < 10
    rc, _, err = run(capsys, "topic", "pub", "/uav5/cmd_vel", "nav_msgs/msg/Odometry", "--once")
    assert rc == 1 and "carries geometry_msgs/msg/TwistStamped, not nav_msgs/msg/Odometry" in err, err
    rc, _, err = run(capsys, "topic", "pub", "/uav5/cmd_vel", "geometry_msgs/msg/TwistStamped", "{twist: {linear: 3}}")
    assert rc == 2 and "field 'twist.linear': got 3; allowed: a mapping of the fields of geometry_msgs/msg/Vector3" \
        in err, err
    rc, _, err = run(capsys, "topic", "pub", "/x", "geometry_msgs/msg/NoSuchType", "--once")
    assert rc == 2 and "no such message type" in err, err


@pytest.mark.parametrize("command", [["topic", "echo", "/formation/states"], ["topic", "hz", "/formation/states"]])
def test_ctrl_c_ends_a_topic_command_cleanly_while_it_takes_messages(flight, tmp_path, command):
    """Ctrl-C while the command takes the broadcast, 20 a second: exit 0, no traceback (Ctrl-C only sets a flag,
    and the command stops between spins: topic.py, ``_Session``)."""
    proc = RosProcess([sys.executable, "-m", "formation_tools.cli", *command], tmp_path / "topic.log").start()
    try:
        deadline = time.monotonic() + 60
        while ("uav_ids" if command[1] == "echo" else "average rate") not in proc.log_text():
            assert proc.running and time.monotonic() < deadline, proc.log_text()[-2000:]
            time.sleep(0.1)
        proc.popen.send_signal(signal.SIGINT)
        assert proc.wait(timeout_s=30) == 0, proc.log_text()[-2000:]
    finally:
        proc.stop()
    assert "Traceback" not in proc.log_text()


def test_the_flight_recorded_what_the_commands_did(flight):
    assert flight.stop() == 130, flight.proc.log_tail(40)  # Ctrl-C
    s = json.loads((flight.run_dir / "summary.json").read_text())
    assert [(f["uav"], f["kind"]) for f in s["failures"]] == [(4, "stop")]  # the one injection accepted
    assert [d["uav"] for d in s["detections"]] == [4] and s["false_alarms"] == []
    sim_log = (flight.run_dir / "logs" / "sim_world.log").read_text()
    assert "parameter lockstep_timeout_s set to 45.0 at run time" in sim_log
    assert "parameter markers_period_s set to 1.0 at run time" in sim_log
    for log in (flight.run_dir / "logs").glob("*.log"):
        assert "Traceback" not in log.read_text(errors="replace"), log.name
