"""A bag recorded by ``fly``: read back by an independent reader, and played back over DDS."""

from __future__ import annotations

import sys
from collections import Counter

import pytest

from formation_tools.bags.info import info
from formation_tools.bags.read import open_reader, read_messages
from formation_tools.processes import RosProcess

# lockstep: its claims hold whatever the load (scripts/test runs it beside other tests)
pytestmark = [pytest.mark.system, pytest.mark.slow, pytest.mark.lockstep]


@pytest.fixture(scope="module")
def flight_bag(tmp_path_factory):
    tmp = tmp_path_factory.mktemp("fly")
    # the residual index: redetect's tuning test below swaps its threshold table (the default conformance
    # index has none to swap, only the noise floor)
    proc = RosProcess([sys.executable, "-m", "formation_tools.cli", "fly", "--fail", "2@1", "--duration", "8",
                       "--method", "residual", "--no-figures", "--out", str(tmp / "run")], tmp / "fly.log").start()
    assert proc.wait(timeout_s=240) == 0, proc.log_tail(40)
    return tmp / "run" / "bag"


def test_an_independent_mcap_reader_sees_what_bag_info_reports(flight_bag):
    from mcap.reader import make_reader
    from mcap_ros2.decoder import DecoderFactory

    report = info(flight_bag)
    assert report["storage_id"] == "mcap"
    counts: Counter = Counter()
    types = {}
    (mcap_file,) = flight_bag.glob("*.mcap")
    with open(mcap_file, "rb") as fh:
        reader = make_reader(fh, decoder_factories=[DecoderFactory()])
        for schema, channel, _message, decoded in reader.iter_decoded_messages():
            counts[channel.topic] += 1
            types[channel.topic] = schema.name
            if channel.topic == "/uav2/fdi/failure":
                assert decoded.failed_id == 2
    reported = {t["name"]: t for t in report["topics"]}
    assert {k for k, v in reported.items() if v["count"]} == set(counts)
    for topic, n in counts.items():
        assert reported[topic]["count"] == n, topic
        assert reported[topic]["type"] == types[topic], topic
    assert counts["/uav1/odom"] == 8 * 20 + 1 and counts["/clock"] == 8 * 20 + 1
    assert counts["/formation/markers"] == 8 * 5 + 1  # the live picture at 5 Hz of sim time


def test_bag_play_delivers_every_message_in_the_recorded_order(flight_bag, ros_node, ros_process):
    from nav_msgs.msg import Odometry
    from rclpy.qos import DurabilityPolicy, QoSProfile, ReliabilityPolicy

    from formation_msgs.msg import Adjacency
    from formation_ros.conversions import stamp_ns

    topics = {"/uav1/odom": Odometry, "/uav1/adjacency": Adjacency}
    expected = {t: [stamp_ns(m.header.stamp) for _t, _ty, _ns, m in read_messages(flight_bag, [t])]
                for t in topics}
    assert len(expected["/uav1/adjacency"]) == 2  # epoch 0 and the update after UAV 2's isolation
    got = {t: [] for t in topics}
    qos = QoSProfile(depth=10000, reliability=ReliabilityPolicy.RELIABLE, durability=DurabilityPolicy.VOLATILE)
    for t, ty in topics.items():
        ros_node.node.create_subscription(ty, t, lambda m, t=t: got[t].append(stamp_ns(m.header.stamp)), qos)
    # --delay as ros2 bag play users give it: it counts from the player's publishers, made once the
    # process has started and opened the bag. DDS discovery between two fresh processes usually takes
    # under 1 s here, but a lost first announcement is repeated only 3 s later, and a volatile
    # subscription misses what is published before it matched (seen: nothing received with 2 s).
    player = ros_process([sys.executable, "-m", "formation_tools.cli", "bag", "play", str(flight_bag),
                          "--topics", *topics, "--rate", "4", "--delay", "6", "--wait-for-all-acked", "10000"])
    # the process's start comes before the delay: under the suite's load it took more than 6 s (CI)
    ros_node.spin_until(lambda: all(ros_node.node.count_publishers(t) > 0 for t in topics), 60,
                        "the player's publishers", [player])
    ros_node.spin_until(lambda: all(len(got[t]) >= len(expected[t]) for t in topics), 60,
                        f"every played message ({sum(map(len, expected.values()))})", [])
    assert player.wait(timeout_s=30) == 0
    assert "not every subscriber acknowledged" not in player.log_text()
    for t in topics:
        assert got[t] == expected[t], t


def test_redetect_reproduces_the_flights_detections_and_tunes_with_other_thresholds(flight_bag, tmp_path):
    import json

    import yaml

    from formation_tools.redetect import redetect

    run_dir = flight_bag.parent
    flown = json.loads((run_dir / "summary.json").read_text())["detections"]
    assert [d["uav"] for d in flown] == [2]
    again = redetect(run_dir, None, tmp_path / "same")
    assert [(d["uav"], d["time_s"], d["by"]) for d in again["detections"]] == \
        [(d["uav"], d["time_s"], d["by"]) for d in flown]
    # a table whose residual thresholds are out of reach: the same flight, nothing isolated
    table = yaml.safe_load((run_dir / "thresholds.yaml").read_text())
    for row in table["residual"]["scheduled"].values():
        row["straight_m"] = 1000.0
        row["turn"] = [[t, 1000.0] for t, _ in row["turn"]]
    loose = tmp_path / "loose.yaml"
    loose.write_text(yaml.safe_dump(table))
    assert redetect(run_dir, loose, tmp_path / "loose")["detections"] == []


def test_plot_of_a_bag_rebuilds_the_run_folder_and_draws_it(flight_bag):
    import json

    from formation_tools import cli

    assert cli.main(["plot", str(flight_bag)]) == 0
    again = flight_bag.parent / "from_bag"
    flown = json.loads((flight_bag.parent / "summary.json").read_text())
    rebuilt = json.loads((again / "summary.json").read_text())
    for key in ("failures", "detections", "index_sets", "topology"):
        assert rebuilt[key] == flown[key], key
    assert (again / "states.csv").read_text() == (flight_bag.parent / "states.csv").read_text()
    for fig in ("trajectories", "distances", "headings", "detection", "indices"):
        assert (again / "figures" / f"{fig}.png").stat().st_size > 10_000


def test_the_run_folder_built_from_a_bag_takes_only_the_simulators_samples(flight_bag, tmp_path):
    # Five NaN odometry samples and a second sample of a step, recorded as the nodes received them,
    # must neither crash the run-folder builder nor enter the states: dropped and counted.
    import math

    import numpy as np
    from rclpy.serialization import serialize_message
    from rosbags.rosbag2 import StoragePlugin, Writer

    from formation_core import scenario as S
    from formation_ros.conversions import odometry_msg
    from formation_tools.bags.typestore import typestore
    from formation_tools.flight_record import from_bag

    store, bag = typestore(), tmp_path / "bag"
    with open_reader(flight_bag) as reader, Writer(bag, version=9, storage_plugin=StoragePlugin.MCAP) as writer:
        conns = {c.id: writer.add_connection(c.topic, c.msgtype, typestore=store,
                                             offered_qos_profiles=c.ext.offered_qos_profiles)
                 for c in reader.connections}
        odom3 = next(conns[c.id] for c in reader.connections if c.topic == "/uav3/odom")
        for m in reader.entries():
            writer.write(conns[m.connection.id], m.log_time_ns, m.raw)
        t_ns = reader.start_time_ns
        for k in range(5):
            bad = odometry_msg(3, np.array([math.nan, 0.0, 0.0, 2.0, 0.0]), 0.05 * (k + 10))
            writer.write(odom3, t_ns + k, serialize_message(bad))
        last_ns = max(m.log_time_ns for m in reader.entries())
        # a second sample of step 40 after the simulator's (the bag does not say which writer sent
        # which sample: the run folder takes each step's first well-formed one)
        writer.write(odom3, last_ns + 1, serialize_message(odometry_msg(3, np.array([30.0, 0, 0, 2, 0]), 2.0)))
    sc = S.load("paper").with_overrides(failures=[], duration_s=8.0)
    clean, dirty = from_bag(flight_bag, sc, "lockstep"), from_bag(bag, sc, "lockstep")
    np.testing.assert_array_equal(dirty.states, clean.states)
    assert [i.failed for i in dirty.isolations] == [i.failed for i in clean.isolations] == [2]
    assert "/uav3/odom: 6 recorded samples not taken" in " ".join(dirty.notes), dirty.notes


@pytest.mark.parametrize("args, words", [
    (["--rate", "0"], "--rate: got 0.0; allowed: a finite number > 0"),
    (["--rate", "nan"], "--rate: got nan; allowed: a finite number > 0"),  # NaN played every message at once
    (["--wait-for-all-acked", "-1"], "--wait-for-all-acked: got -1; allowed: milliseconds >= 0"),
    # past the end: 0 messages played and exit 0, and with --loop a core spun for ever
    (["--start-offset", "100"], "--start-offset: got 100 s; allowed: at most the bag's length, "),
    (["--start-offset", "100", "--loop"], "(nothing would play)"),
])
def test_bad_play_options_name_the_option_and_what_is_allowed(flight_bag, args, words, capsys):
    from formation_tools import cli

    assert cli.main(["bag", "play", str(flight_bag), *args]) == 2
    assert words in capsys.readouterr().err


def test_topics_not_in_the_bag_are_named_and_nothing_joins_the_domain(flight_bag, capsys, monkeypatch):
    """Refused before the player joins the domain, like a bad --start-offset: no participant is made."""
    import rclpy

    from formation_tools import cli

    def no_init(*_args, **_kwargs):
        raise AssertionError("rclpy.init called for a refused play")

    monkeypatch.setattr(rclpy, "init", no_init)
    assert cli.main(["bag", "play", str(flight_bag), "--topics", "/formation/states", "/nope", "/nope2"]) == 2
    assert "bag play: topics not in the bag: ['/nope', '/nope2']" in capsys.readouterr().out


def test_an_empty_bag_plays_nothing_and_a_loop_of_nothing_stops(flight_bag, tmp_path, capsys):
    """An empty bag is no error (rosbags gives it a start after its end), and a loop over topics whose last
    message is before --start-offset played nothing for ever, spinning a core."""
    from rosbags.rosbag2 import StoragePlugin, Writer

    from formation_tools import cli

    with Writer(tmp_path / "empty", version=9, storage_plugin=StoragePlugin.MCAP):
        pass
    assert cli.main(["bag", "play", str(tmp_path / "empty")]) == 0
    assert "0 messages played" in capsys.readouterr().out
    # /lockstep/ready: the nodes' twelve notices, all before the first step; an offset past the last of them
    with open_reader(flight_bag) as reader:
        last = max(m.log_time_ns for m in reader.entries(["/lockstep/ready"]))
        offset, length = (last - reader.start_time_ns) / 1e9 + 0.5, (reader.end_time_ns - reader.start_time_ns) / 1e9
    assert offset < length  # inside the bag: the check before playing lets it through
    assert cli.main(["bag", "play", str(flight_bag), "--topics", "/lockstep/ready", "--start-offset", f"{offset:.3f}",
                     "--loop"]) == 2
    shown = f"{float(f'{offset:.3f}'):g}"  # as play prints the option it was given
    assert f"no message of /lockstep/ready from --start-offset {shown} s on: nothing to loop" in capsys.readouterr().err
