"""How fly deals nodes into processes, and names them."""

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

    from formation_ros import names
    from formation_tools.flight_record import _per_uav

    cmd = [M(name=f"cmd{u}") for u in (1, 3)]
    arrays = [M(owner_id=1), M(owner_id=3), M(owner_id=9)]
    bag = [("/uav1/odom", "odom", 5, "o"),
           (names.pod_answers_topic("pod1"), "answers", 6, M(uav_ids=[1, 3], commands=cmd)),
           (names.pod_answers_topic("pod1"), "answers", 7, M(uav_ids=[1, 3], commands=cmd[:1])),  # lengths differ
           (names.pod_index_topic("pod1"), "indices", 8, M(arrays=arrays))]
    got = list(_per_uav(bag, ids=(1, 2, 3)))
    assert got == [("/uav1/odom", "odom", 5, "o"), ("/uav1/cmd_vel", "answers", 6, cmd[0]),
                   ("/uav3/cmd_vel", "answers", 6, cmd[1]), ("/pods/pod1/answers", "answers", 7, None),
                   ("/uav1/fdi/index", "indices", 8, arrays[0]), ("/uav3/fdi/index", "indices", 8, arrays[1]),
                   ("/pods/pod1/fdi/index", "indices", 8, None)]  # UAV 9 is not of the flight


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
