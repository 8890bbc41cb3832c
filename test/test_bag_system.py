"""System tests of the bag recorder (formation_tools.bags) with real node processes.

The recorder runs as its own process from install/ (``bag_recorder``, as ``ros2 bag record``
would), next to probe_node and to publishers in the pytest process. Each bag is read back by
a second, independent reader, the ``mcap`` library with mcap-ros2-support's decoder, and
compared with what ``formation_tools.info()`` and ``read_messages()`` (rosbags) report.
"""

import signal
import time
from collections import Counter, defaultdict

import pytest
from mcap.reader import make_reader
from mcap_ros2.decoder import DecoderFactory
from nav_msgs.msg import Odometry
from rclpy.qos import DurabilityPolicy, QoSProfile, ReliabilityPolicy
from rosgraph_msgs.msg import Clock
from std_msgs.msg import String

from formation_tools.bags.info import format_info, info
from formation_tools.bags.read import read_messages
from ros_process import find_executable

pytestmark = pytest.mark.system

CHATTER = "/bag_test/chatter"      # reliable, volatile: the known sequence
LATCHED = "/bag_test/latched"      # reliable, transient local, published before recording
ODOM = "/bag_test/odom"            # best effort
PROBE = "/probe/adjacency"         # probe_node, another process
N_CHATTER = 60
N_ODOM = 20


@pytest.fixture
def recorder_exe():
    return find_executable("formation_tools", "bag_recorder")


@pytest.fixture
def probe_node_exe():
    return find_executable("formation_tools", "probe_node")


def read_mcap(bag_dir):
    """Independent read-back: per-topic (schema name, [(log_time, decoded msg)]) and the
    summary statistics of the single .mcap file of ``bag_dir``."""
    (mcap_path,) = sorted(bag_dir.glob("*.mcap"))
    topics = defaultdict(lambda: [None, []])
    log_times = []
    with open(mcap_path, "rb") as f:
        reader = make_reader(f, decoder_factories=[DecoderFactory()])
        stats = reader.get_summary().statistics
        for schema, channel, message, decoded in reader.iter_decoded_messages(log_time_order=True):
            entry = topics[channel.topic]
            entry[0] = schema.name
            entry[1].append((message.log_time, decoded))
            log_times.append(message.log_time)
            assert channel.message_encoding == "cdr"
    return dict(topics), stats, log_times


def wait_matched(ros_node, publishers, processes, timeout_s=15.0):
    ros_node.spin_until(lambda: all(p.get_subscription_count() > 0 for p in publishers),
                        timeout_s, "the recorder to subscribe", processes)


def spin_for(ros_node, seconds):
    end = time.monotonic() + seconds
    while time.monotonic() < end:
        ros_node.executor.spin_once(timeout_sec=0.02)


def test_record_all_and_read_back_with_mcap(ros_node, ros_process, recorder_exe,
                                            probe_node_exe, tmp_path):
    node = ros_node.node
    probe = ros_process([probe_node_exe, "--ros-args", "-p", "uav_id:=3"])
    latched = node.create_publisher(
        String, LATCHED, QoSProfile(depth=5, durability=DurabilityPolicy.TRANSIENT_LOCAL))
    latched.publish(String(data="latched-1"))  # before the recorder exists
    chatter = node.create_publisher(String, CHATTER, QoSProfile(depth=100))
    odom = node.create_publisher(
        Odometry, ODOM, QoSProfile(depth=100, reliability=ReliabilityPolicy.BEST_EFFORT))
    ros_node.wait_for_publisher(PROBE, processes=[probe])

    bag_dir = tmp_path / "bag"
    rec = ros_process([recorder_exe, "-a", "-o", bag_dir], log_name="bag_recorder")
    wait_matched(ros_node, [latched, chatter, odom], [rec, probe])
    ros_node.spin_until(lambda: node.count_subscribers(PROBE) > 0, 15.0,
                        "the recorder to subscribe to probe/adjacency", [rec, probe])

    sent = [f"msg-{i:03d}" for i in range(N_CHATTER)]
    for i, text in enumerate(sent):
        chatter.publish(String(data=text))
        if i < N_ODOM:
            m = Odometry()
            m.header.frame_id = "odom"
            m.header.stamp.sec = i
            m.pose.pose.position.x = 0.5 * i
            m.twist.twist.linear.y = -float(i)
            odom.publish(m)
        spin_for(ros_node, 0.01)
    spin_for(ros_node, 1.0)  # let the recorder take the last ones, and probe publish more

    returncode = rec.stop()
    log = rec.log_text()
    assert returncode == 0, f"exit code {returncode}; log:\n{log}"
    assert "Traceback" not in log, log
    assert f"to {bag_dir}" in log and "recorded " in log, log
    assert probe.stop() == 0

    d = info(bag_dir)
    topics, stats, log_times = read_mcap(bag_dir)

    # Every topic, type and count agrees between info() (metadata.yaml) and the mcap reader.
    assert {t["name"] for t in d["topics"]} == set(topics)
    for t in d["topics"]:
        schema_name, msgs = topics[t["name"]]
        assert schema_name == t["type"], t
        assert len(msgs) == t["count"], t
        assert t["serialization_format"] == "cdr"
    assert stats.message_count == d["message_count"] == len(log_times)
    assert log_times == sorted(log_times)
    assert stats.message_start_time == d["start_ns"] and stats.message_end_time == d["end_ns"]

    # What -a records, and what it leaves out.
    assert {CHATTER, LATCHED, ODOM, PROBE} <= set(topics)
    assert "/rosout" not in topics and "/parameter_events" not in topics
    types = {t["name"]: t["type"] for t in d["topics"]}
    assert types[PROBE] == "formation_msgs/msg/Adjacency"
    assert types[CHATTER] == "std_msgs/msg/String"
    assert types[ODOM] == "nav_msgs/msg/Odometry"

    # The known sequence: complete, in order, right values.
    assert [m.data for _, m in topics[CHATTER][1]] == sent
    assert [m.data for _, m in topics[LATCHED][1]] == ["latched-1"]
    odoms = [m for _, m in topics[ODOM][1]]
    assert 1 <= len(odoms) <= N_ODOM  # best effort: loopback delivers them all in practice
    for m in odoms:
        i = m.header.stamp.sec
        assert m.header.frame_id == "odom"
        assert m.pose.pose.position.x == 0.5 * i and m.twist.twist.linear.y == -float(i)
    adjacency = [m for _, m in topics[PROBE][1]]
    assert len(adjacency) >= 5
    assert all(m.uav_id == 3 and m.stable and m.spanning_tree for m in adjacency)

    # QoS: the publishers' offered profiles are in the bag, as ros2 bag record writes them.
    offered = {t["name"]: t["offered_qos_profiles"] for t in d["topics"]}
    assert [q["durability"] for q in offered[LATCHED]] == ["transient_local"]
    assert [q["reliability"] for q in offered[ODOM]] == ["best_effort"]
    assert [q["reliability"] for q in offered[CHATTER]] == ["reliable"]
    assert [q["durability"] for q in offered[CHATTER]] == ["volatile"]

    # The project's own reader (rosbags, custom types registered) sees the same bag.
    ours = list(read_messages(bag_dir))
    assert [t for _, _, t, _ in ours] == log_times
    assert Counter(topic for topic, _, _, _ in ours) == Counter(
        {name: len(msgs) for name, (_, msgs) in topics.items()})
    assert [m.data for topic, _, _, m in ours if topic == CHATTER] == sent
    assert all(m.uav_id == 3 for topic, _, _, m in ours if topic == PROBE)
    assert [m.data for topic, _, _, m in read_messages(bag_dir, topics=[LATCHED])] == \
        ["latched-1"]


def test_info_reports_mcap_duration_and_counts(ros_node, ros_process, recorder_exe, tmp_path):
    """Named topic (not there yet when recording starts), stopped with SIGTERM."""
    bag_dir = tmp_path / "timed"
    topic = "/bag_test/timed"
    rec = ros_process([recorder_exe, topic, "-o", bag_dir], log_name="bag_recorder")
    pub = ros_node.node.create_publisher(String, topic, QoSProfile(depth=50))
    other = ros_node.node.create_publisher(String, "/bag_test/not_named", 10)
    wait_matched(ros_node, [pub], [rec])

    n = 10
    t_before = time.time_ns()
    pub_times = []
    for i in range(n):
        pub_times.append(time.time_ns())
        pub.publish(String(data=f"t{i}"))
        other.publish(String(data="ignored"))
        spin_for(ros_node, 0.1)
    spin_for(ros_node, 0.5)
    t_after = time.time_ns()

    rec.popen.send_signal(signal.SIGTERM)
    returncode = rec.wait(timeout_s=10.0)
    log = rec.log_text()
    assert returncode == 0, f"exit code {returncode}; log:\n{log}"
    assert "recording 1 topics to" in log, log

    d = info(bag_dir)
    assert d["storage_id"] == "mcap"
    assert d["files"] == ["timed.mcap"] and d["bag_size_bytes"] == (bag_dir / "timed.mcap").stat().st_size
    assert d["message_count"] == n
    assert [(t["name"], t["type"], t["count"]) for t in d["topics"]] == \
        [(topic, "std_msgs/msg/String", n)]
    # Wall-clock receive times: inside the publishing window, spanning at least its length
    # less the one-way latency of the first message.
    assert t_before <= d["start_ns"] <= d["end_ns"] <= t_after
    assert d["duration_ns"] == d["end_ns"] - d["start_ns"]
    assert d["duration_ns"] >= (pub_times[-1] - pub_times[0]) - 100_000_000
    _, stats, log_times = read_mcap(bag_dir)
    assert (min(log_times), max(log_times)) == (d["start_ns"], d["end_ns"])
    assert stats.message_count == n

    text = format_info(d)
    lines = text.splitlines()
    assert lines[0] == ""
    assert "Files:             timed.mcap" in lines
    assert "Storage id:        mcap" in lines
    assert f"Messages:          {n}" in lines
    secs = d["duration_ns"] // 10**9, d["duration_ns"] % 10**9
    assert f"Duration:          {secs[0]}.{secs[1]:09d}s" in lines
    start_line = next(x for x in lines if x.startswith("Start:             "))
    assert start_line.endswith(f"({d['start_ns'] // 10**9}.{d['start_ns'] % 10**9:09d})")
    assert any(x.startswith("End:               ") for x in lines)
    assert any(x.startswith("Bag size:          ") and x.endswith("KiB") for x in lines)
    assert (f"Topic information: Topic: {topic} | Type: std_msgs/msg/String | Count: {n} | "
            "Serialization Format: cdr") in lines


def test_use_sim_time_stamps_with_clock(ros_node, ros_process, recorder_exe, tmp_path):
    """--use-sim-time: log times come from /clock (published best effort, like a simulator)."""
    bag_dir = tmp_path / "sim"
    topic = "/bag_test/sim"
    rec = ros_process([recorder_exe, topic, "/clock", "-o", bag_dir, "--use-sim-time"],
                      log_name="bag_recorder")
    # publishers that appear after the recorder started: its discovery must not wait for sim time
    ros_node.spin_until(lambda: "recording" in rec.log_text(), 30, "the recorder to start", [rec])
    clock = ros_node.node.create_publisher(
        Clock, "/clock", QoSProfile(depth=10, reliability=ReliabilityPolicy.BEST_EFFORT))
    pub = ros_node.node.create_publisher(String, topic, QoSProfile(depth=50))
    wait_matched(ros_node, [pub, clock], [rec])

    for i in range(10):
        c = Clock()
        c.clock.sec = 1000 + i
        clock.publish(c)
        spin_for(ros_node, 0.05)
        pub.publish(String(data=f"s{i}"))
        spin_for(ros_node, 0.05)
    spin_for(ros_node, 0.5)
    assert rec.stop() == 0, rec.log_text()

    stamps = [t for _, _, t, _ in read_messages(bag_dir, topics=[topic])]
    assert len(stamps) == 10
    # Sim time, not wall time (wall time is ~1.8e18 ns); the first messages may come before
    # the recorder's clock has seen /clock (time 0), as with ros2 bag record.
    assert all(t < 1010 * 10**9 for t in stamps)
    assert sum(t >= 1000 * 10**9 for t in stamps) >= 5


def test_exclude_regex_leaves_out_the_topics_it_matches_whole(ros_node, ros_process, recorder_exe, tmp_path):
    """``-a --exclude-regex``, as ``ros2 bag record``: what ``fly --transport pod`` records without the per-UAV
    odometry; the match is of the whole name (``/chatter_more`` is recorded)."""
    node = ros_node.node
    pubs = {t: node.create_publisher(String, t, QoSProfile(depth=10)) for t in (CHATTER, CHATTER + "_more", LATCHED)}
    bag_dir = tmp_path / "bag"
    rec = ros_process([recorder_exe, "-a", "--exclude-regex", f"{CHATTER}|{LATCHED}", "-o", bag_dir],
                      log_name="bag_recorder")
    ros_node.spin_until(lambda: node.count_subscribers(CHATTER + "_more") > 0, 15.0,
                        "the recorder to subscribe to the topic not excluded", [rec])
    for _ in range(5):
        for pub in pubs.values():
            pub.publish(String(data="x"))
        spin_for(ros_node, 0.1)
    spin_for(ros_node, 0.5)
    assert node.count_subscribers(CHATTER) == 0 and node.count_subscribers(LATCHED) == 0
    assert rec.stop() == 0
    assert {t["name"] for t in info(bag_dir)["topics"]} == {CHATTER + "_more"}

    bad = ros_process([recorder_exe, "-a", "--exclude-regex", "(", "-o", tmp_path / "bag2"], log_name="bad")
    assert bad.wait(timeout_s=20.0) == 2
    assert "--exclude-regex" in bad.log_text() and "'('" in bad.log_text(), bad.log_text()
    assert not (tmp_path / "bag2").exists()


def test_recorder_refuses_existing_output_dir(ros_process, recorder_exe, tmp_path):
    bag_dir = tmp_path / "existing"
    bag_dir.mkdir()
    (bag_dir / "keep.txt").write_text("do not touch")

    proc = ros_process([recorder_exe, "-a", "-o", bag_dir], log_name="bag_recorder")
    returncode = proc.wait(timeout_s=20.0)
    log = proc.log_text()

    assert returncode == 2, log
    assert str(bag_dir) in log and "already exists" in log, log
    assert "Traceback" not in log, log
    assert sorted(p.name for p in bag_dir.iterdir()) == ["keep.txt"]


def test_a_recorder_whose_dds_teardown_hangs_has_closed_its_bag_first(ros_node, ros_process, recorder_exe, tmp_path):
    """In CI a recorder hung in ``destroy_subscription`` after a flight until it was killed, and the flight's bag
    was lost: the bag is now closed before any DDS teardown, and the teardown is bounded."""
    import os

    from formation_ros.node import TEARDOWN_TIMEOUT_MARK
    from formation_ros.teardown import FORCED_EXIT_CODE
    from formation_tools.bags.record import BAG_CLOSED, RECORDER_TEARDOWN_S

    bag_dir = tmp_path / "hung"
    rec = ros_process([recorder_exe, CHATTER, "-o", bag_dir], log_name="bag_recorder",
                      env={**os.environ, "FORMATION_RECORDER_TEARDOWN_HANG_S": "600"})
    ros_node.spin_until(lambda: "recording" in rec.log_text(), 30, "the recorder to start", [rec])
    pub = ros_node.node.create_publisher(String, CHATTER, QoSProfile(depth=50))
    wait_matched(ros_node, [pub], [rec])
    for i in range(10):
        pub.publish(String(data=f"m{i}"))
        spin_for(ros_node, 0.02)
    spin_for(ros_node, 0.5)
    t0 = time.monotonic()
    code = rec.stop(sigint_timeout_s=RECORDER_TEARDOWN_S + 20.0)
    log = rec.log_text()
    # its bag was closed: a forced end (the alarm's code), not a crash's exit 1
    assert code == FORCED_EXIT_CODE and TEARDOWN_TIMEOUT_MARK in log and BAG_CLOSED in log, (code, log[-3000:])
    assert time.monotonic() - t0 < RECORDER_TEARDOWN_S + 10.0  # bounded, not the 600 s hang
    assert [m.data for _, _, _, m in read_messages(bag_dir, topics=[CHATTER])] == [f"m{i}" for i in range(10)]


def test_a_publisher_the_recording_cannot_match_is_met_by_a_new_subscription(ros_node, ros_process, recorder_exe,
                                                                             tmp_path):
    """A best-effort publisher that comes to a topic recorded reliably (a user's ``topic pub``, a sensor
    driver): the recorder sees the topic's publishers change, reads their QoS, subscribes again best effort,
    and the new publisher's samples are in the bag as well as the first one's."""
    topic = "/bag_test/mixed"
    bag_dir = tmp_path / "bag"
    reliable = ros_node.node.create_publisher(String, topic, QoSProfile(depth=10))
    rec = ros_process([recorder_exe, topic, "-o", bag_dir], log_name="bag_recorder")
    wait_matched(ros_node, [reliable], [rec])
    reliable.publish(String(data="reliable"))
    best_effort = ros_node.node.create_publisher(
        String, topic, QoSProfile(depth=10, reliability=ReliabilityPolicy.BEST_EFFORT))
    wait_matched(ros_node, [best_effort], [rec])  # matches only a best-effort subscription: the new one
    ros_node.spin_until(lambda: "a new publisher needs best_effort" in rec.log_text(), 10, "the recorder to say so",
                        [rec])
    spin_for(ros_node, 0.3)
    for i in range(5):
        best_effort.publish(String(data=f"best effort {i}"))
        reliable.publish(String(data=f"reliable {i}"))
        spin_for(ros_node, 0.05)
    spin_for(ros_node, 0.5)
    assert rec.stop() == 0, rec.log_text()
    got = [msg.data for _, _, _, msg in read_messages(bag_dir, topics=[topic])]
    assert "reliable" in got and sum(x.startswith("best effort") for x in got) >= 3, got
    assert sum(x.startswith("reliable ") for x in got) >= 3, got
