"""Each node on its own, started with a ROS parameter file: parameters, latched topics, bad input."""

from __future__ import annotations

import math

import pytest
import yaml

from formation_core import scenario as S
from formation_ros.params import parameter_file, write_parameter_file
from formation_tools.processes import find_executable

pytestmark = pytest.mark.system


@pytest.fixture
def params_file(tmp_path):
    sc = S.load("paper")
    return write_parameter_file(tmp_path / "params.yaml", parameter_file(sc, "lockstep", sc.thresholds_path))


def node_argv(pkg: str, params, ns: str | None = None, *extra: str) -> list:
    argv = [find_executable(pkg, pkg), "--ros-args", "--params-file", str(params)]
    if ns:
        argv += ["-r", f"__ns:={ns}"]
    return argv + list(extra)


def test_a_monitor_started_alone_latches_its_adjacency(ros_process, ros_node, params_file):
    from formation_msgs.msg import Adjacency
    from formation_ros import names, qos

    proc = ros_process(node_argv("fdi_monitor", params_file, "/uav2"))
    got = []
    ros_node.node.create_subscription(Adjacency, names.adjacency_topic(2), got.append, qos.LATCHED)
    ros_node.spin_until(lambda: bool(got), 30, "the latched /uav2/adjacency", [proc])
    msg = got[0]
    assert (msg.uav_id, list(msg.receive_from), msg.epoch, list(msg.failed_ids)) == (2, [1, 4], 0, [])
    assert msg.stable and math.isclose(msg.stability_margin, -1.0) and msg.spanning_tree
    assert proc.stop() == 0
    log = proc.log_text()
    assert "Traceback" not in log
    # alone, it says at once what it waits for (and is never 'ready': no broadcast publisher)
    assert ("waiting for the positioning broadcast of UAVs 1, 2, 3, 4, 5, 6 and the indices of monitors "
            "1, 3, 4, 5, 6") in log, log
    assert "/formation/states" in log and "/uav1/fdi/index" in log and "ready:" not in log, log


def test_an_agent_drops_and_counts_malformed_odometry_and_keeps_running(ros_process, ros_node, params_file):
    from diagnostic_msgs.msg import DiagnosticArray
    from nav_msgs.msg import Odometry

    from formation_ros import names, qos
    from formation_ros.conversions import odometry_msg

    proc = ros_process(node_argv("uav_agent", params_file, "/uav1"))
    pub = ros_node.node.create_publisher(Odometry, names.odom_topic(1), qos.STREAM)
    ros_node.spin_until(lambda: pub.get_subscription_count() > 0, 30, "the agent subscribing /uav1/odom", [proc])
    bad = [odometry_msg(1, [math.nan, 0.0, 0.0, 2.0, 0.0], 0.0),    # NaN
           odometry_msg(2, [0.0, 0.0, 0.0, 2.0, 0.0], 0.0),         # another UAV's frame id
           odometry_msg(1, [0.0, 0.0, 0.0, 2.0, 0.0], 0.0123)]      # stamp off the control grid
    for m in bad:
        pub.publish(m)
    status = {}

    def on_diag(arr):
        for st in arr.status:
            if st.name == "uav1/uav_agent":
                status.update({kv.key: kv.value for kv in st.values})

    ros_node.node.create_subscription(DiagnosticArray, names.DIAGNOSTICS, on_diag, 10)
    ros_node.spin_until(lambda: status.get("dropped_odom") == "3", 30, "3 dropped odometry messages on /diagnostics",
                        [proc])
    assert proc.running
    assert proc.stop() == 0
    assert "Traceback" not in proc.log_text()


def test_a_monitor_drops_a_broadcast_s_bad_ranges_alone_and_still_answers_its_step(ros_process, ros_node,
                                                                                      params_file):
    """A negative radio range (or a stamp of a command flown off the grid) is dropped and counted, and the
    monitor still steps on the broadcast's states: dropped whole, it left every lockstep monitor of a 100-UAV
    flight waiting for a step that could not come, until the simulator declared all of them lost."""
    from diagnostic_msgs.msg import DiagnosticArray

    from formation_core.ranging import Ranges
    from formation_msgs.msg import FdiIndexArray, FormationStates
    from formation_ros import names, qos
    from formation_ros.conversions import grid_step, states_msg

    sc = S.load("paper")
    proc = ros_process(node_argv("fdi_monitor", params_file, "/uav2"))
    pub = ros_node.node.create_publisher(FormationStates, names.STATES, qos.STREAM)
    answers, status = [], {}
    ros_node.node.create_subscription(FdiIndexArray, names.fdi_index_topic(2),
                                      lambda m: answers.append(grid_step(m.header.stamp, sc.dt_s)), qos.STREAM)

    def on_diag(arr):
        for st in arr.status:
            if st.name == "uav2/fdi_monitor":
                status.update({kv.key: kv.value for kv in st.values})

    ros_node.node.create_subscription(DiagnosticArray, names.DIAGNOSTICS, on_diag, 10)
    ros_node.spin_until(lambda: pub.get_subscription_count() > 0, 30, "the monitor subscribing the broadcast", [proc])
    bad = Ranges(a=(1, 2), b=(2, 3), r_m=(-0.04, 5.0))  # two UAVs within the noise of each other
    pub.publish(states_msg(sc.ids, sc.initial_states(), 0.0, ranges=bad,
                           command_stamps=[0.0123] * len(sc.ids)))  # and stamps off the grid
    ros_node.spin_until(lambda: 0 in answers, 30, "the monitor's index array of step 0", [proc])
    ros_node.spin_until(lambda: status.get("dropped_ranges") == "1" and status.get("dropped_command_stamps") == "1",
                        30, "the ranges and the command stamps counted apart on /diagnostics", [proc])
    assert "dropped_states" not in status, status
    assert proc.running and proc.stop() == 0
    assert "Traceback" not in proc.log_text()


def test_the_simulator_drops_what_is_malformed_in_a_pods_answers_and_counts_it(ros_process, ros_node, tmp_path):
    """sim_world reading a pod's flat PodAnswers (fly --transport pod) as a real process: a message whose fields
    differ in length is dropped whole; in another, a command of a UAV not of the flight, a non-finite one and one
    stamped off the control grid are dropped each, and so is the answer of an unknown monitor; the process
    goes on and counts every drop on /diagnostics."""
    from diagnostic_msgs.msg import DiagnosticArray

    from formation_core.fdi.indices import IndexArray
    from formation_msgs.msg import PodAnswers
    from formation_ros import names, qos
    from formation_ros.conversions import Command, pod_answers_msg

    sc = S.load("paper")
    params = write_parameter_file(tmp_path / "params.yaml",
                                  parameter_file(sc, "lockstep", sc.thresholds_path, pods=["pod1"]))
    proc = ros_process(node_argv("sim_world", params, None, "-p", "wait_for_recorder:=false"))
    pub = ros_node.node.create_publisher(PodAnswers, names.pod_answers_topic("pod1"), qos.STREAM)
    status = {}

    def on_diag(arr):
        for st in arr.status:
            if st.name == names.SIM_NODE:
                status.update({kv.key: kv.value for kv in st.values})

    ros_node.node.create_subscription(DiagnosticArray, names.DIAGNOSTICS, on_diag, 10)
    ros_node.spin_until(lambda: pub.get_subscription_count() > 0, 30, "the simulator reading pod1's answers", [proc])
    short = pod_answers_msg("pod1", [Command(1, 0.0, 1.0, 0.0), Command(2, 0.0, 1.0, 0.0)], [])
    short.omega_c = short.omega_c[:1]
    pub.publish(short)
    pub.publish(pod_answers_msg("pod1", [Command(9, 0.0, 1.0, 0.0), Command(2, 0.0, math.nan, 0.0),
                                         Command(3, 0.0123, 1.0, 0.0), Command(4, 0.0, 1.0, 0.0)],
                                [IndexArray(8, 0, "conformance", 0.0, ()), IndexArray(4, 0, "conformance", 0.0, ())]))
    ros_node.spin_until(lambda: status.get("dropped_cmd") == "4" and status.get("dropped_fdi_index") == "1", 30,
                        "every malformed part counted on /diagnostics", [proc])
    assert proc.running and proc.stop() == 0
    assert "Traceback" not in proc.log_text()


def test_an_agent_holds_an_implausible_neighbour_state_drops_a_future_one_and_counts_both(
        ros_process, ros_node, params_file):
    """formation_core.plausibility through a real agent process: UAV 1 receives from 2 and 3 (the paper's
    graph); at step 1 UAV 2's state is 10 km away and UAV 3 also sends a sample stamped 5 s ahead."""
    import numpy as np
    from diagnostic_msgs.msg import DiagnosticArray
    from geometry_msgs.msg import TwistStamped
    from nav_msgs.msg import Odometry

    from formation_core.consensus import AgentCore
    from formation_core.fdi.indices import IndexArray
    from formation_core.reference import step_time
    from formation_msgs.msg import FdiIndexArray
    from formation_ros import names, qos
    from formation_ros.conversions import command_of, grid_step, index_array_msg, odometry_msg

    sc = S.load("paper")
    ref, dt = sc.reference(), sc.dt_s
    proc = ros_process(node_argv("uav_agent", params_file, "/uav1"))
    pubs = {u: ros_node.node.create_publisher(Odometry, names.odom_topic(u), qos.STREAM) for u in (1, 2, 3)}
    index_pub = ros_node.node.create_publisher(FdiIndexArray, names.fdi_index_topic(1), qos.STREAM)
    commands, status = {}, {}
    ros_node.node.create_subscription(
        TwistStamped, names.cmd_topic(1), lambda m: commands.__setitem__(grid_step(m.header.stamp, dt),
                                                                              command_of(m)), qos.STREAM)

    def on_diag(arr):
        for st in arr.status:
            if st.name == "uav1/uav_agent":
                status.update({kv.key: kv.value for kv in st.values})

    ros_node.node.create_subscription(DiagnosticArray, names.DIAGNOSTICS, on_diag, 10)
    ros_node.spin_until(lambda: all(p.get_subscription_count() > 0 for p in (*pubs.values(), index_pub)), 30,
                        "the agent subscribing its odometry and its monitor's indices", [proc])
    states = {k: {u: sc.initial_states()[sc.ids.index(u)] + np.array([0.0, 2.0 * step_time(k, dt), 0, 0, 0])
                  for u in (1, 2, 3)} for k in (0, 1)}
    for u in (1, 2, 3):
        pubs[u].publish(odometry_msg(u, states[0][u], step_time(0, dt)))
    ros_node.spin_until(lambda: 0 in commands, 30, "the command of step 0", [proc])
    index_pub.publish(index_array_msg(IndexArray(1, 0, "residual", step_time(0, dt), ())))
    far = states[1][2] + np.array([10_000.0, 0, 0, 0, 0])
    pubs[3].publish(odometry_msg(3, states[1][3], step_time(100, dt)))  # 5 s ahead of the agent's step
    for u, x in ((1, states[1][1]), (2, far), (3, states[1][3])):
        pubs[u].publish(odometry_msg(u, x, step_time(1, dt)))
    ros_node.spin_until(lambda: 1 in commands, 30, "the command of step 1", [proc])
    core = AgentCore(1, sc.receive_from[1], ref, sc.gains, sc.vehicle)
    held = {1: states[1][1], 2: states[0][2], 3: states[1][3]}  # UAV 2's last good state, as the core holds it
    np.testing.assert_allclose(commands[1], core.command(step_time(1, dt), held), rtol=0, atol=1e-12)
    ros_node.spin_until(lambda: status.get("dropped_odom_out_of_range") == "1"
                        and status.get("dropped_odom_future") == "1", 30,
                        "one out-of-range and one future sample counted on /diagnostics", [proc])
    assert proc.running and proc.stop() == 0
    assert "Traceback" not in proc.log_text()


@pytest.mark.parametrize("override, words", [
    (["-p", "uav_id:=0"], ["uav_id", "0"]),
    (["-p", "gains.beta:=-1.0"], ["gains.beta"]),
    (["-p", "uav_id:=9"], ["uav_id", "9", "uav_ids"]),
])
def test_a_bad_parameter_stops_the_node_with_a_message_naming_it(ros_process, params_file, override, words):
    proc = ros_process(node_argv("uav_agent", params_file, "/uav1", *override))
    code = proc.wait(timeout_s=30)
    text = proc.log_text()
    assert code == 2 and "Traceback" not in text
    for w in words:
        assert w in text


def test_a_missing_parameter_is_named(ros_process, tmp_path):
    proc = ros_process([find_executable("sim_world", "sim_world"), "--ros-args", "-p", "uav_ids:=[1,2]"])
    assert proc.wait(timeout_s=30) == 2
    assert "parameter 'slots_m' is required" in proc.log_text()


def test_a_simulator_whose_participants_are_another_flight_s_refuses_when_it_finds_that_flight_late(
        ros_process, ros_node, params_file):
    """A simulator started on a taken domain saw every participant ready (the other flight's transient-local
    announcements) but not, in its look before flying, the other simulator's /clock: under the suite's load that
    discovery once took longer than the look, and the intruder flew its 80 s beside the flight. In lockstep it goes on
    looking while step 0 waits for answers that never come, and refuses (exit 3) once it sees another sim_world's /clock
    (a /clock writer that is no simulator does not end it)."""
    import time

    from rclpy.node import Node
    from rosgraph_msgs.msg import Clock as ClockMsg

    from formation_msgs.msg import LockstepAck
    from formation_ros import conversions as cv
    from formation_ros import names, qos

    sc = S.load("paper")
    ready = [ros_node.node.create_publisher(LockstepAck, names.LOCKSTEP_READY, qos.EVENTS)
             for _ in range(2 * len(sc.ids))]
    for pub, name in zip(ready, [names.agent_name(u) for u in sc.ids] + [names.monitor_name(u) for u in sc.ids]):
        pub.publish(cv.ack_msg(name, 0))  # "another flight's" participants, all ready, none answering
    proc = ros_process(node_argv("sim_world", params_file, None, "-p", "wait_for_recorder:=false"))
    deadline = time.monotonic() + 60
    while "participants ready; flying" not in proc.log_text():  # its look found no other /clock: there is none yet
        proc.check_alive()
        assert time.monotonic() < deadline, proc.log_tail(20)
        ros_node.executor.spin_once(timeout_sec=0.1)
    # a /clock writer that is no simulator (a user's topic pub) ends no flight once it has begun ...
    ros_node.node.create_publisher(ClockMsg, names.CLOCK, qos.CLOCK)
    t_end = time.monotonic() + 2.0
    while time.monotonic() < t_end:
        ros_node.executor.spin_once(timeout_sec=0.1)
    assert proc.running, proc.log_tail(20)
    # ... another sim_world's does: the other flight's simulator, discovered late
    other = Node(names.SIM_NODE, context=ros_node.node.context)
    try:
        other.create_publisher(ClockMsg, names.CLOCK, qos.CLOCK)
        while proc.running and time.monotonic() < deadline:
            ros_node.executor.spin_once(timeout_sec=0.1)
        code = proc.wait(timeout_s=5)
    finally:
        other.destroy_node()
    log = proc.log_text()
    assert code == 3 and "found while step 0 waited for its answers" in log, log
    assert "t=0.05 s" not in log and "Traceback" not in log  # it never flew past step 0


def test_a_node_that_stops_on_an_error_keeps_its_exit_code_however_short_its_teardown_limit(
        ros_process, ros_node, params_file):
    """Under the suite's load a simulator that refused to fly (exit 3) took over its 1 s teardown limit destroying its
    node, and the limit's forced exit (1) lost the reason. A node that stops on an error leaves with its participant
    instead of destroying it entity by entity, so with a limit no teardown meets (10 ms here) the code stays."""
    import time

    from rclpy.node import Node
    from rosgraph_msgs.msg import Clock as ClockMsg

    from formation_ros import names, qos

    tiny = {"FORMATION_TEARDOWN_LIMIT_S": "0.01"}
    missing = ros_process([find_executable("sim_world", "sim_world"), "--ros-args", "-p", "uav_ids:=[1,2]"], env=tiny)
    other = Node(names.SIM_NODE, context=ros_node.node.context)  # another flight's simulator, flying
    try:
        other.create_publisher(ClockMsg, names.CLOCK, qos.CLOCK)
        # no participant comes: it looks for another simulator once its start timeout (2 s here) is over
        refused = ros_process(node_argv("sim_world", params_file, None, "-p", "wait_for_recorder:=false",
                                        "-p", "start_timeout_s:=2.0"), env=tiny)
        deadline = time.monotonic() + 60
        while refused.running and time.monotonic() < deadline:
            ros_node.executor.spin_once(timeout_sec=0.1)
        code = refused.wait(timeout_s=5)
    finally:
        other.destroy_node()
    assert code == 3 and "another simulator publishes /clock" in refused.log_text(), refused.log_tail(20)
    assert missing.wait(timeout_s=30) == 2 and "parameter 'slots_m' is required" in missing.log_text()
    for proc in (refused, missing):
        assert "Timeout" not in proc.log_text() and "Traceback" not in proc.log_text()


def test_a_real_time_simulator_behind_the_wall_clock_still_takes_the_commands_that_come(
        ros_process, ros_node, tmp_path):
    """A real-time simulator flies each step at its wall time; behind it, it used to fly the step at once without
    looking at what had come, so while it caught up every UAV flew the commands it had (3 s of a CI flight under
    load, its formation not re-formed). At a 1 ms control period this simulator is behind at almost every step
    (it counts them, steps_late); UAV 1's agent (this test) commands 4 m/s, and the UAV speeds up."""
    from diagnostic_msgs.msg import DiagnosticArray
    from geometry_msgs.msg import TwistStamped

    from formation_msgs.msg import FormationStates, LockstepAck
    from formation_ros import conversions as cv
    from formation_ros import names, qos

    sc = S.load("paper")
    params = write_parameter_file(tmp_path / "params.yaml", parameter_file(sc, "realtime", sc.thresholds_path))
    ready = ros_node.node.create_publisher(LockstepAck, names.LOCKSTEP_READY, qos.EVENTS)
    ready.publish(cv.ack_msg(names.agent_name(1), 0))  # the one participant: UAV 1's agent
    cmd = ros_node.node.create_publisher(TwistStamped, names.cmd_topic(1), qos.STREAM)
    speeds, status = [], {}

    def on_states(msg):
        t = cv.stamp_s(msg.header.stamp)
        speeds.append(cv.states_of(msg)[1][3])
        cmd.publish(cv.command_msg(1, (4.0, 0.0), t))  # UAV 1's command of this step

    def on_diag(arr):
        status.update(cv.diagnostic_values(arr).get(names.SIM_NODE, {}))

    ros_node.node.create_subscription(FormationStates, names.STATES, on_states, qos.STREAM)
    ros_node.node.create_subscription(DiagnosticArray, names.DIAGNOSTICS, on_diag, 10)
    proc = ros_process(node_argv("sim_world", params, None, "-p", "wait_for_recorder:=false", "-p", "agents:='1'",
                                 "-p", "monitors:=''", "-p", "control_period_s:=0.001", "-p", "duration_s:=2.5"))
    ros_node.spin_until(lambda: len(speeds) > 100 and int(status.get("steps_late", 0)) > 100, 60,
                        "the simulator flying behind the wall clock (steps_late)", [proc])
    ros_node.spin_until(lambda: speeds[-1] > 3.0, 30, f"UAV 1 speeding up (at {speeds[-1]:.2f} m/s)", [proc])
    assert speeds[0] == pytest.approx(2.0)  # the paper's initial speed
    assert proc.wait(timeout_s=60) == 0
    log = proc.log_text()
    assert "flight done" in log and "receives no commands" not in log and "Traceback" not in log, proc.log_tail(20)


def test_topic_echo_of_odometry_parses_back_to_its_fields(ros_process, ros_node):
    import sys

    from nav_msgs.msg import Odometry

    from formation_ros import names, qos
    from formation_ros.conversions import odometry_msg

    pub = ros_node.node.create_publisher(Odometry, names.odom_topic(1), qos.STREAM)
    echo = ros_process([sys.executable, "-m", "formation_tools.cli", "topic", "echo", "/uav1/odom", "--once",
                        "--timeout", "30"])
    ros_node.spin_until(lambda: pub.get_subscription_count() > 0, 30, "the echo subscribing", [echo])
    pub.publish(odometry_msg(1, [1.5, -2.0, math.pi / 2, 2.0, 0.1], 12.35))
    assert echo.wait(timeout_s=30) == 0
    doc = yaml.safe_load(echo.log_text().split("---")[0])
    assert doc["header"]["frame_id"] == "world" and doc["child_frame_id"] == "uav1/base_link"
    assert doc["header"]["stamp"] == {"sec": 12, "nanosec": 350000000}
    assert doc["pose"]["pose"]["position"] == {"x": 1.5, "y": -2.0, "z": 0.0}
    assert doc["pose"]["pose"]["orientation"]["z"] == pytest.approx(math.sin(math.pi / 4))
    assert doc["twist"]["twist"]["linear"]["x"] == 2.0 and doc["twist"]["twist"]["angular"]["z"] == 0.1
    assert len(doc["pose"]["covariance"]) == 36


def test_a_node_held_for_release_joins_the_domain_only_when_released_and_says_so(ros_process, ros_node,
                                                                                 params_file, tmp_path):
    """fly starts every process at once, held before it joins the domain (formation_ros.node.RELEASE_ENV):
    until the launcher creates the release file it makes no participant, then it writes ``<file>.up``."""
    import sys
    import time

    from formation_ros.node import RELEASE_ENV

    release = tmp_path / "release-uav2"
    proc = ros_process(node_argv("fdi_monitor", params_file, "/uav2"), env={RELEASE_ENV: str(release)})

    def seen() -> bool:
        return ("fdi_monitor", "/uav2") in ros_node.node.get_node_names_and_namespaces()

    t_end = time.monotonic() + 6.0  # imports done, and over one discovery period (Fast DDS re-announces every 3 s)
    while time.monotonic() < t_end:
        ros_node.executor.spin_once(timeout_sec=0.1)
        assert not seen(), "a held node joined the domain"
    assert proc.running and not (tmp_path / "release-uav2.up").exists()
    release.touch()
    ros_node.spin_until(lambda: seen() and (tmp_path / "release-uav2.up").exists(), 30,
                        "the released monitor in the graph, and its .up file", [proc])
    assert proc.stop() == 0
    # Ctrl-C while held: no stack, exit 130; also when SIGINT came ignored from its parent, as it does to every
    # process started from a shell script's background job (`fly ... &`): the held agent then heard no stop
    # until the SIGTERM 10 s later (this test, in a suite started that way)
    for ignored in (False, True):
        argv = node_argv("uav_agent", params_file, "/uav3")
        if ignored:
            argv = [sys.executable, "-c", "import os, signal, sys; signal.signal(signal.SIGINT, signal.SIG_IGN); "
                    "os.execv(sys.argv[1], sys.argv[1:])", *argv]
        held = ros_process(argv, env={RELEASE_ENV: str(tmp_path / f"never-{ignored}")})
        deadline = time.monotonic() + 60  # its imports first: a SIGINT before its handler exists is not this claim
        while "held until the launcher releases" not in held.log_text() and time.monotonic() < deadline:
            time.sleep(0.1)
        t0 = time.monotonic()
        assert held.stop() == 130 and "Traceback" not in held.log_text(), (ignored, held.log_tail(10))
        assert time.monotonic() - t0 < 5.0, ignored  # the SIGINT itself, not the SIGTERM 10 s after it


BURST_SCRIPT = """
import sys, rclpy
from rclpy.node import Node
from formation_msgs.msg import LockstepAck
from formation_ros import conversions as cv, names, qos
rclpy.init()
node = Node("ready_burst")
pubs = [node.create_publisher(LockstepAck, names.LOCKSTEP_READY, qos.EVENTS) for _ in range(int(sys.argv[1]))]
for i, pub in enumerate(pubs):
    pub.publish(cv.ack_msg(f"p{i}", 0))
print("published", flush=True)
rclpy.spin(node)
"""


def test_a_reader_of_one_off_events_keeps_every_writer_s_sample_however_many_come_at_once(ros_process, ros_node):
    """200 nodes announce ``/lockstep/ready`` at once in a 100-UAV flight. A reader's keep-last depth counts the
    samples of every writer of the topic together, so the simulator's reader of depth 100 (``qos.EVENTS``) dropped
    two nodes' announcements, and the simulator waited its whole start timeout for them. Its readers keep all
    (``qos.EVENTS_IN``): 150 writers' samples, taken only after they have all arrived, are all there."""
    import sys
    import time

    from formation_msgs.msg import LockstepAck
    from formation_ros import conversions as cv
    from formation_ros import names, qos

    n = 150
    got: dict[str, set] = {"EVENTS": set(), "EVENTS_IN": set()}
    for name in got:
        ros_node.node.create_subscription(LockstepAck, names.LOCKSTEP_READY,
                                          lambda m, name=name: got[name].add(cv.ack_of(m)[0]), getattr(qos, name))
    proc = ros_process([sys.executable, "-c", BURST_SCRIPT, str(n)], log_name="ready_burst")
    deadline = time.monotonic() + 60
    while "published" not in proc.log_text():  # not spinning: the samples pile up in the readers' histories
        proc.check_alive()
        assert time.monotonic() < deadline, "the writers never published"
        time.sleep(0.2)
    time.sleep(3.0)
    ros_node.spin_until(lambda: len(got["EVENTS_IN"]) == n, 30, f"the {n} writers' samples", [proc])
    t_end = time.monotonic() + 1.0
    while time.monotonic() < t_end:
        ros_node.executor.spin_once(timeout_sec=0.05)
    assert got["EVENTS_IN"] == {f"p{i}" for i in range(n)}
    assert len(got["EVENTS"]) <= 100 < n  # the burst did overflow a depth-100 reader: the case above is the real one
