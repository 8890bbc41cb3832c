"""How fly deals nodes into processes, and names them; what a pod's messages carry."""

from pathlib import Path

import numpy as np
import pytest

from formation_tools.fly import pod_name, pods

pytestmark = pytest.mark.unit


def test_pods_hold_whole_uavs_and_as_many_as_the_cores():
    groups = pods(list(range(1, 101)), "pods", 2)
    assert len(groups) == 2
    assert sorted(u for g in groups for _k, u in g) == sorted(2 * list(range(1, 101)))
    assert all({k for k, x in g if x == u} == {"uav_agent", "fdi_monitor"} for g in groups for _k, u in g)


def test_a_pod_of_many_uavs_has_a_name_a_file_can_carry():
    assert pod_name([1, 3, 5]) == "pod_uav1_uav3_uav5"
    many = pod_name(list(range(1, 100, 2)))
    assert many == "pod_uav1_to_uav99_50uavs" and len(f"{many}.log") < 255


def test_the_pod_command_line_names_a_wrong_transport_argument(capsys):
    from formation_tools.pod import parse

    params, nodes, link = parse(["--params-file", "p.yaml", "--transport", "pod", "--pod", "pod2", "--pods",
                                 "pod1,pod2", "uav_agent@/uav2", "fdi_monitor@/uav2"])
    assert (params, nodes, link) == ("p.yaml", [("uav_agent", "/uav2"), ("fdi_monitor", "/uav2")],
                                     ("pod2", ["pod1", "pod2"]))
    assert parse(["--params-file", "p.yaml", "uav_agent@/uav1"])[2] is None  # per-UAV topics by default
    for argv, words in ((["--transport", "pod", "--pods", "pod1"], "--pod (missing)"),
                        (["--transport", "pod", "--pod", "pod3", "--pods", "pod1,pod2"], "--pod pod3: allowed: one of"),
                        (["--transport", "pod", "--pod", "1pod", "--pods", "1pod"], "ROS names"),
                        (["--pod", "pod1"], "with --transport pod only")):
        with pytest.raises(SystemExit) as exc:
            parse(["--params-file", "p.yaml", *argv, "uav_agent@/uav1"])
        assert exc.value.code == 2 and words in capsys.readouterr().err, argv


def test_the_flight_record_reads_a_pods_messages_as_the_per_uav_samples_they_carry():
    from types import SimpleNamespace as M

    from formation_core.fdi.indices import IndexArray
    from formation_ros import conversions as cv
    from formation_ros import names
    from formation_tools.flight_record import _per_uav

    cmd = [cv.Command(1, 0.3, 2.0, 0.1), cv.Command(3, 0.3, 1.5, -0.2), cv.Command(9, 0.3, 1.0, 0.0)]
    arrays = [IndexArray(u, 0, "residual", 0.4, ()) for u in (1, 3, 9)]
    bad = cv.pod_indices_msg("pod1", arrays[:1])
    bad.epochs = []
    short = cv.pod_answers_msg("pod1", cmd[:2], [])
    short.v_c = short.v_c[:1]  # lengths differ: the whole message
    nested = M(uav_ids=[1, 3], commands=[cv.command_msg_of(c) for c in cmd[:2]], monitor_ids=[],
               monitor_stamps=[])  # the form of older bags
    bag = [("/uav1/odom", "odom", 5, "o"),
           (names.pod_answers_topic("pod1"), "answers", 6, cv.pod_answers_msg("pod1", cmd, arrays)),
           (names.pod_answers_topic("pod1"), "answers", 7, short),
           (names.pod_answers_topic("pod1"), "answers", 8, nested),
           (names.pod_index_topic("pod1"), "indices", 8, cv.pod_indices_msg("pod1", arrays)),
           (names.pod_index_topic("pod1"), "indices", 9, bad)]  # a field short: the whole message
    got = list(_per_uav(bag, ids=(1, 2, 3)))
    assert got == [("/uav1/odom", "odom", 5, "o"), ("/uav1/cmd_vel", "answers", 6, cmd[0]),
                   ("/uav3/cmd_vel", "answers", 6, cmd[1]),
                   ("/pods/pod1/answers", "answers", 6, None),  # UAV 9 is not of the flight
                   ("/pods/pod1/answers", "answers", 7, None),
                   ("/uav1/cmd_vel", "answers", 8, cmd[0]), ("/uav3/cmd_vel", "answers", 8, cmd[1]),
                   ("/uav1/fdi/index", "indices", 8, arrays[0]), ("/uav3/fdi/index", "indices", 8, arrays[1]),
                   ("/pods/pod1/fdi/index", "indices", 8, None),  # UAV 9 is not of the flight
                   ("/pods/pod1/fdi/index", "indices", 9, None)]


#: PodIndices as it was before its flat form: a bag recorded then carries this definition
NESTED_POD_INDICES = """std_msgs/Header header
string pod
FdiIndexArray[] arrays
"""


def test_a_bag_of_either_form_of_the_pods_index_arrays_reads_back_the_same_arrays(tmp_path):
    """A real MCAP bag with the nested PodIndices of older flights (its definition embedded in the bag, as the
    recorder embeds it) and one with the flat form: the flight record's reader gives the same arrays from each."""
    from ament_index_python.packages import get_package_share_directory
    from rclpy.serialization import serialize_message
    from rosbags.rosbag2 import StoragePlugin, Writer
    from rosbags.typesys import Stores, get_types_from_msg, get_typestore

    from formation_core.fdi.indices import IndexArray, IndexEntry
    from formation_ros import conversions as cv
    from formation_ros import names
    from formation_tools.bags.read import read_messages
    from formation_tools.bags.typestore import typestore
    from formation_tools.flight_record import _per_uav

    arrays = [IndexArray(2, 1, "residual", 12.35, (IndexEntry(2, (1, 2), 2.5, 1.25, 0.75, True, 0.2),),
                         receive_from=(1, 3), removed=((4, False),)),
              IndexArray(5, 1, "residual", 12.35, (), leaving=True)]
    kind, topic = "formation_msgs/msg/PodIndices", names.pod_index_topic("pod1")
    old_store = get_typestore(Stores.ROS2_JAZZY)  # the store of a workspace before the flat form
    share = Path(get_package_share_directory("formation_msgs")) / "msg"
    for name in ("FdiIndex", "FdiIndexArray"):
        old_store.register(get_types_from_msg((share / f"{name}.msg").read_text(), f"formation_msgs/msg/{name}"))
    old_store.register(get_types_from_msg(NESTED_POD_INDICES, kind))
    assert old_store.hash_rihs01(kind) != typestore().hash_rihs01(kind)
    Nested = old_store.types[kind]
    Array, Index = old_store.types["formation_msgs/msg/FdiIndexArray"], old_store.types["formation_msgs/msg/FdiIndex"]
    Header, Time = old_store.types["std_msgs/msg/Header"], old_store.types["builtin_interfaces/msg/Time"]

    def nested(a):
        msg = cv.index_array_msg(a)  # the rclpy message, copied field by field into the old store's classes
        head = Header(stamp=Time(sec=msg.header.stamp.sec, nanosec=msg.header.stamp.nanosec), frame_id="world")
        return Array(header=head, owner_id=a.owner, epoch=a.epoch, method=a.method, leaving=a.leaving,
                     indices=[Index(header=head, owner_id=i.owner_id, member_ids=np.array(i.member_ids, np.uint8),
                                    value_m=i.value_m, normalised_m=i.normalised_m, threshold_m=i.threshold_m,
                                    over_threshold=i.over_threshold, seconds_over_s=i.seconds_over_s)
                              for i in msg.indices],
                     receive_from=np.array(msg.receive_from, np.uint8),
                     removed_ids=np.array(msg.removed_ids, np.uint8),
                     removed_left=np.array(msg.removed_left, dtype=bool))

    bags = {}
    for form, store, raw in (
            ("nested", old_store, lambda: old_store.serialize_cdr(
                Nested(header=Header(stamp=Time(sec=12, nanosec=350_000_000), frame_id=""), pod="pod1",
                       arrays=[nested(a) for a in arrays]), kind)),
            ("flat", typestore(), lambda: serialize_message(cv.pod_indices_msg("pod1", arrays)))):
        bags[form] = tmp_path / form
        with Writer(bags[form], version=8, storage_plugin=StoragePlugin.MCAP) as writer:
            conn = writer.add_connection(topic, kind, typestore=store, serialization_format="cdr")
            writer.write(conn, 12_350_000_000, bytes(raw()))
    for form, bag in bags.items():
        got = [msg for _t, _k, _ns, msg in _per_uav(read_messages(bag, topics=[topic]), ids=range(1, 7))]
        assert got == arrays, form


def test_the_pod_topics_are_named_and_written_by_the_pods_own_node():
    from formation_ros import names

    assert names.pod_answers_topic("pod2") == "/pods/pod2/answers"
    assert names.pod_of_topic("/pods/pod2/fdi/index") == "pod2" and names.pod_of_topic("/pods/pod2/x") is None
    assert names.stream_writer("/pods/pod2/answers") == "/pods/pod2"
    from formation_ros.podlink import batched_uav

    assert [batched_uav(t) for t in ("/uav7/cmd_vel", "/uav7/fdi/index", "/uav7/odom", "/pods/p/cmd_vel")] == \
        [7, 7, None, None]


@pytest.mark.parametrize("layout", ["processes", "uav"])
def test_the_pod_transport_without_pods_is_refused_before_anything_starts(layout, capsys):
    from formation_tools import cli

    assert cli.main(["fly", "--transport", "pod", "--layout", layout, "--duration", "1"]) == 2
    assert f"--transport pod sends one message per pod and step: it needs --layout pods (got --layout {layout})" \
        in capsys.readouterr().err


#: PodAnswers as it was before its flat form
NESTED_POD_ANSWERS = """std_msgs/Header header
string pod
uint8[] uav_ids
geometry_msgs/TwistStamped[] commands
uint8[] monitor_ids
builtin_interfaces/Time[] monitor_stamps
"""


def test_a_bag_of_either_form_of_the_pods_answers_gives_the_same_flight(tmp_path):
    """A real MCAP bag with the nested PodAnswers of older flights and one with the flat form: the flight record's
    reader gives the same commands, each as its agent's cmd_vel, from each."""
    from rclpy.serialization import serialize_message
    from rosbags.rosbag2 import StoragePlugin, Writer
    from rosbags.typesys import Stores, get_types_from_msg, get_typestore

    from formation_core import scenario as S
    from formation_ros import conversions as cv
    from formation_ros import names
    from formation_tools.bags.read import read_messages
    from formation_tools.bags.typestore import typestore
    from formation_tools.flight_record import _per_uav

    sc = S.load("paper")
    kind, topic = "formation_msgs/msg/PodAnswers", names.pod_answers_topic("pod1")
    old_store = get_typestore(Stores.ROS2_JAZZY)
    old_store.register(get_types_from_msg(NESTED_POD_ANSWERS, kind))
    assert old_store.hash_rihs01(kind) != typestore().hash_rihs01(kind)
    Nested, Twist = old_store.types[kind], old_store.types["geometry_msgs/msg/TwistStamped"]
    T = old_store.types
    Header, Time = T["std_msgs/msg/Header"], T["builtin_interfaces/msg/Time"]
    steps = [[cv.Command(u, 0.05 * k, 1.0 + 0.1 * u + 0.01 * k, 0.02 * u) for u in sc.ids] for k in range(3)]

    def twist(c):
        sec, ns = divmod(round(c.t_s * 1e9), 1_000_000_000)
        return Twist(header=Header(stamp=Time(sec=sec, nanosec=ns), frame_id=f"uav{c.uav}/base_link"),
                     twist=T["geometry_msgs/msg/Twist"](linear=T["geometry_msgs/msg/Vector3"](x=c.v_c, y=0.0, z=0.0),
                                                        angular=T["geometry_msgs/msg/Vector3"](x=0.0, y=0.0,
                                                                                              z=c.omega_c)))

    records = {}
    for form, store in (("nested", old_store), ("flat", typestore())):
        bag = tmp_path / form
        with Writer(bag, version=8, storage_plugin=StoragePlugin.MCAP) as writer:
            conn = writer.add_connection(topic, kind, typestore=store, serialization_format="cdr")
            for k, cmds in enumerate(steps):
                if form == "flat":
                    raw = serialize_message(cv.pod_answers_msg("pod1", cmds, []))
                else:
                    raw = old_store.serialize_cdr(Nested(header=Header(stamp=Time(sec=0, nanosec=50_000_000 * k),
                                                                       frame_id=""), pod="pod1",
                                                         uav_ids=np.array(sc.ids, np.uint8),
                                                         commands=[twist(c) for c in cmds],
                                                         monitor_ids=np.array([], np.uint8), monitor_stamps=[]), kind)
                writer.write(conn, 50_000_000 * k + 1, bytes(raw))
        records[form] = [(t, msg) for t, _k, _ns, msg in _per_uav(read_messages(bag, topics=[topic]), ids=sc.ids)]
    want = [(names.cmd_topic(c.uav), c) for cmds in steps for c in cmds]
    assert records["nested"] == want and records["flat"] == want
