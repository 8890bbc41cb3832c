"""System tests of formation_tools.topic (ros2 topic list / echo / hz without ros2cli).

probe_node runs as a real process publishing formation_msgs/Adjacency on /probe/adjacency;
the FdiIndexArray test publishes from the pytest process and echoes in a subprocess.
"""

import os
import sys
import time

import pytest
import yaml

from formation_msgs.msg import FdiIndex, FdiIndexArray
from formation_tools import topic
from ros_process import find_executable

pytestmark = pytest.mark.system

TOPIC = "/probe/adjacency"


@pytest.fixture
def probe(ros_node, ros_process):
    proc = ros_process([find_executable("formation_tools", "probe_node"),
                        "--ros-args", "-p", "uav_id:=3"])
    ros_node.wait_for_publisher(TOPIC, timeout_s=20.0, processes=[proc])
    return proc


def _first_block(out: str) -> dict:
    assert "---" in out, out
    return yaml.safe_load(out.split("\n---", 1)[0])


def test_echo_once_prints_yaml_block_of_adjacency(probe, capsys, monkeypatch):
    monkeypatch.delenv("FASTDDS_BUILTIN_TRANSPORTS", raising=False)
    rc = topic.echo(TOPIC, once=True, timeout_s=20)
    out = capsys.readouterr().out
    assert rc == 0, out  # the tool talked UDP only to a node with shared memory and UDP
    # and its transports were set only while its participant was made: what this process starts later is as before
    assert "FASTDDS_BUILTIN_TRANSPORTS" not in os.environ
    assert out.endswith("---\n"), out
    assert out.count("---") == 1, out
    d = _first_block(out)
    assert list(d) == ["header", "uav_id", "receive_from", "epoch", "failed_ids", "stable",
                       "stability_margin", "spanning_tree"]
    assert d["uav_id"] == 3
    assert isinstance(d["header"]["stamp"]["sec"], int) and d["header"]["stamp"]["sec"] > 0
    assert isinstance(d["header"]["stamp"]["nanosec"], int)
    assert d["header"]["frame_id"] == "world"  # built by the conversion the monitors use
    assert d["receive_from"] == [] and d["failed_ids"] == []
    assert d["epoch"] == 0
    assert d["stable"] is True and d["spanning_tree"] is True
    assert isinstance(d["stability_margin"], float) and d["stability_margin"] == -1.0
    # ros2 echo layout: nested mappings indented by two spaces, no flow style for mappings.
    assert "header:\n  stamp:\n    sec: " in out
    assert "uav_id: 3\n" in out


def test_echo_count_field_and_csv(probe, capsys):
    assert topic.echo(TOPIC, field="uav_id", count=2, timeout_s=20) == 0
    out = capsys.readouterr().out
    assert out == "3\n---\n3\n---\n", out

    assert topic.echo(TOPIC, field="header.stamp", once=True, timeout_s=20) == 0
    stamp = _first_block(capsys.readouterr().out)
    assert set(stamp) == {"sec", "nanosec"}

    assert topic.echo(TOPIC, csv=True, once=True, timeout_s=20) == 0
    lines = capsys.readouterr().out.splitlines()
    assert len(lines) == 1, lines
    # header.stamp.sec, nanosec, frame_id, uav_id, receive_from, epoch, failed_ids, stable,
    # stability_margin, spanning_tree (empty sequences are empty columns, as ros2 --csv).
    values = lines[0].split(",")
    assert len(values) == 10, values
    assert values[2:] == ["world", "3", "", "0", "", "True", "-1.0", "True"], values


def test_echo_fdi_index_array_in_subprocess(ros_node, ros_process):
    pub = ros_node.node.create_publisher(FdiIndexArray, "/t/fdi", 10)
    msg = FdiIndexArray(owner_id=4, epoch=7, method="residual", indices=[
        FdiIndex(owner_id=4, member_ids=[1, 2], value_m=1.5, normalised_m=0.75,
                 threshold_m=0.5, over_threshold=True, seconds_over_s=2.25),
        FdiIndex(owner_id=4, member_ids=[2, 3, 5], value_m=0.25, normalised_m=0.125,
                 threshold_m=0.5, over_threshold=False, seconds_over_s=0.0),
    ])
    ros_node.node.create_timer(0.1, lambda: pub.publish(msg))
    proc = ros_process([sys.executable, "-c",
                        "from formation_tools.topic import echo; "
                        "raise SystemExit(echo('/t/fdi', once=True, timeout_s=20))"],
                       log_name="echo_fdi")
    ros_node.spin_until(lambda: not proc.running, 25.0, "the echo subprocess to exit")
    rc = proc.wait(timeout_s=5.0)
    log = proc.log_text()
    assert rc == 0, log
    assert "Traceback" not in log, log
    d = _first_block(log)
    assert d["owner_id"] == 4 and d["epoch"] == 7 and d["method"] == "residual"
    assert isinstance(d["indices"], list) and len(d["indices"]) == 2
    first, second = d["indices"]
    assert first["member_ids"] == [1, 2] and second["member_ids"] == [2, 3, 5]
    assert first["value_m"] == 1.5 and second["value_m"] == 0.25
    assert isinstance(first["value_m"], float) and isinstance(second["seconds_over_s"], float)
    assert first["over_threshold"] is True and second["over_threshold"] is False
    assert first["threshold_m"] == 0.5 and second["normalised_m"] == 0.125
    assert set(first["header"]) == {"stamp", "frame_id"}


#: run in its own process, as a user's command is: a tool's session hears the probe, then says which Fast DDS
#: shared-memory files its process maps while the session is open, then whether the environment is as it was
_SESSION_MAPS = """
import os
from formation_tools import processes, topic
processes.COMMAND_IS_PROCESS = True  # as scripts/formation's commands (cli.main)
before = dict(os.environ)
session = topic._Session("maps")
try:
    session.spin_for(0.5)
    print("publishers", session.node.count_publishers("/probe/adjacency"), flush=True)
    deadline = 40
    while session.node.count_publishers("/probe/adjacency") == 0 and deadline:
        session.spin_for(0.5)
        deadline -= 1
    print("publishers", session.node.count_publishers("/probe/adjacency"), flush=True)
    maps = sorted({line.split()[-1] for line in open("/proc/self/maps") if "/dev/shm/fastrtps" in line})
    print("maps", maps, flush=True)
finally:
    session.close()
print("environment kept", dict(os.environ) == before, flush=True)
"""


def test_a_tool_talks_udp_only_under_localhost_discovery(probe, ros_node, ros_process, monkeypatch, tmp_path):
    """Localhost discovery makes rmw_fastrtps add shared memory to a participant whatever
    FASTDDS_BUILTIN_TRANSPORTS says; a command's session takes its UDP-only profile instead, finds the probe (a
    node with the default transports) and maps no shared-memory file of Fast DDS."""
    assert os.environ["ROS_AUTOMATIC_DISCOVERY_RANGE"] == "LOCALHOST"  # what fly and this suite use
    for name in ("FASTDDS_BUILTIN_TRANSPORTS", "FASTRTPS_DEFAULT_PROFILES_FILE"):
        monkeypatch.delenv(name, raising=False)  # the user names none
    tmp = tmp_path / "tmp"  # the profile's temporary file goes here, and is gone once the participant exists
    tmp.mkdir()
    proc = ros_process([sys.executable, "-c", _SESSION_MAPS], log_name="session_maps", env={"TMPDIR": str(tmp)})
    ros_node.spin_until(lambda: not proc.running, 40.0, "the session subprocess to exit")
    assert proc.wait(timeout_s=5.0) == 0, proc.log_text()
    assert list(tmp.iterdir()) == []
    lines = proc.log_text().splitlines()
    assert "publishers 1" in lines, lines
    maps = [line for line in lines if line.startswith("maps ")]
    assert maps == ["maps []"], lines
    assert "environment kept True" in lines, lines


def test_echo_times_out_without_publisher(capsys):
    t0 = time.monotonic()
    rc = topic.echo("/nobody/publishes/this", once=True, timeout_s=2.0)
    elapsed = time.monotonic() - t0
    err = capsys.readouterr().err
    assert rc == 1
    assert elapsed < 6.0, elapsed
    assert "topic /nobody/publishes/this: no publisher within 2 s" in err, err


def test_list_topics_with_types(probe, capsys):
    assert topic.list_topics(True, wait_s=2.0) == 0
    lines = capsys.readouterr().out.splitlines()
    assert "/probe/adjacency [formation_msgs/msg/Adjacency]" in lines, lines
    assert lines == sorted(lines)

    assert topic.list_topics(False, wait_s=2.0) == 0
    assert "/probe/adjacency" in capsys.readouterr().out.splitlines()


def test_hz_reports_probe_rate(probe, capsys):
    assert topic.hz(TOPIC, duration_s=4.0, timeout_s=10.0) == 0
    out = capsys.readouterr().out
    rates = [float(line.split(":")[1]) for line in out.splitlines()
             if line.startswith("average rate:")]
    assert rates, out
    assert 7.0 < rates[-1] < 13.0, out
    assert "\tmin: " in out and " std dev: " in out and " window: " in out


def test_hz_of_a_transient_local_topic_is_its_rate_not_the_burst_of_its_history(ros_node, capsys):
    import threading

    from formation_ros import qos

    # a stream as the flight's: reliable, transient local, keep last 100, with 100 samples held already
    pub = ros_node.node.create_publisher(FdiIndexArray, "/t/stream", qos.STREAM)
    for _ in range(100):
        pub.publish(FdiIndexArray(owner_id=1))
    stop = threading.Event()

    def ten_hz() -> None:
        while not stop.wait(0.1):
            pub.publish(FdiIndexArray(owner_id=1))

    thread = threading.Thread(target=ten_hz)
    thread.start()
    try:
        assert topic.hz("/t/stream", duration_s=3.5, timeout_s=10.0) == 0
    finally:
        stop.set()
        thread.join()
    out = capsys.readouterr().out
    rates = [float(line.split(":")[1]) for line in out.splitlines() if line.startswith("average rate:")]
    assert rates and all(6.0 < r < 14.0 for r in rates), out  # the history of 100 would give 1000s of Hz


@pytest.mark.unit
def test_a_command_whose_teardown_hangs_prints_its_stacks_and_ends(tmp_path):
    """rclpy's teardown once never came back (a ``topic hz`` after its Ctrl-C, in CI): a command run as the process
    prints every thread's stack after topic.TEARDOWN_S and exits 1, its output already out, instead of holding
    the terminal (a teardown stuck in DDS's C code no second Ctrl-C interrupts)."""
    import subprocess

    env = {**os.environ, "FORMATION_TOPIC_TEARDOWN_HANG_S": "120"}
    t0 = time.monotonic()
    done = subprocess.run([sys.executable, "-m", "formation_tools.cli", "topic", "list"], env=env, cwd=tmp_path,
                          capture_output=True, text=True, timeout=90)
    assert done.returncode == 1, done
    assert "/parameter_events" in done.stdout  # the list was printed before the teardown
    assert "most recent call first" in done.stderr and "close" in done.stderr, done.stderr
    assert time.monotonic() - t0 < topic.TEARDOWN_S + 60


def test_message_to_dict_and_flatten_pure():
    msg = FdiIndexArray(method="it's", indices=[FdiIndex(member_ids=[9])])
    d = topic.message_to_dict(msg)
    assert d["indices"][0]["member_ids"] == [9]
    assert isinstance(d["indices"][0]["member_ids"], list)
    assert topic.flatten({"a": {"b": 1, "c": []}, "d": [2, 3]}) == [1, "", 2, 3]
    assert yaml.safe_load(topic.format_message(msg))["method"] == "it's"
