"""Every conversion as a round trip: core value -> message -> core value, and what is refused."""

import math

import numpy as np
import pytest
from hypothesis import given
from hypothesis import strategies as st

from formation_core.dynamics import Failure
from formation_core.errors import BadMessage
from formation_core.fdi.agreement import freeze_graph
from formation_core.fdi.indices import IndexArray, IndexEntry
from formation_core.fdi.monitor import AdjacencyRow, FailureNotice
from formation_core.graph import StabilityReport
from formation_core.health import Health
from formation_core.leave import Leave
from formation_core.reference import step_time
from formation_ros import conversions as cv

pytestmark = pytest.mark.unit

finite = st.floats(min_value=-1e4, max_value=1e4, allow_nan=False)
steps = st.integers(min_value=0, max_value=10_000_000)
uav_ids = st.integers(min_value=1, max_value=255)


@given(k=steps)
def test_a_stamp_on_the_control_grid_gives_its_step_back(k):
    t = step_time(k, 0.05)
    stamp = cv.time_msg(t)
    assert cv.stamp_s(stamp) == t and cv.grid_step(stamp, 0.05) == k


def test_a_stamp_off_the_grid_is_a_bad_message():
    with pytest.raises(BadMessage, match="control grid"):
        cv.grid_step(cv.time_msg(0.0123), 0.05)


@given(ns=st.integers(min_value=0, max_value=2**62))
def test_nanoseconds_survive_exactly(ns):
    assert cv.stamp_ns(cv.set_stamp_ns(cv.time_msg(0.0), ns)) == ns
    assert cv.stamp_ns(cv.clock_msg_ns(ns).clock) == ns


@given(uav=uav_ids, x=finite, y=finite, psi=st.floats(min_value=-3.14, max_value=3.14), v=finite, w=finite, k=steps)
def test_odometry_round_trip(uav, x, y, psi, v, w, k):
    state = np.array([x, y, psi, v, w])
    msg = cv.odometry_msg(uav, state, step_time(k, 0.05))
    assert msg.header.frame_id == "world" and msg.child_frame_id == f"uav{uav}/base_link"
    np.testing.assert_allclose(cv.state_of(msg, uav), state, rtol=1e-12, atol=1e-12)
    assert cv.grid_step(msg.header.stamp, 0.05) == k


@given(ids=st.lists(uav_ids, min_size=0, max_size=12, unique=True), data=st.data(), k=steps)
def test_the_positioning_broadcast_round_trips_exactly(ids, data, k):
    states = np.array([[data.draw(finite) for _ in range(5)] for _ in ids], dtype=float).reshape(len(ids), 5)
    msg = cv.states_msg(ids, states, step_time(k, 0.05))
    back = cv.states_of(msg, ids)
    assert list(back) == ids and cv.grid_step(msg.header.stamp, 0.05) == k
    for r, u in enumerate(ids):
        assert back[u].tolist() == states[r].tolist()  # bit for bit: no quaternion on the way


@pytest.mark.parametrize("change, words", [
    (lambda m: m.x_m.__setitem__(1, math.nan), "non-finite states of UAV"),
    (lambda m: setattr(m, "uav_ids", [1, 1, 3]), "repeated"),
    (lambda m: setattr(m, "uav_ids", [1, 2, 9]), "allowed"),
    (lambda m: setattr(m, "y_m", [0.0]), "arrays of"),
    (lambda m: setattr(m.header, "frame_id", "map"), "frame_id"),
])
def test_a_malformed_positioning_broadcast_is_a_bad_message(change, words):
    msg = cv.states_msg([1, 2, 3], np.zeros((3, 5)), 0.0)
    change(msg)
    with pytest.raises(BadMessage, match=words):
        cv.states_of(msg, [1, 2, 3])


def test_the_radio_ranges_ride_the_broadcast_exactly():
    from formation_core.ranging import Ranges

    rg = Ranges(a=(1, 1, 2), b=(2, 3, 3), r_m=(12.1, 14.25, 19.999))
    back = cv.ranges_of(cv.states_msg([1, 2, 3], np.zeros((3, 5)), 0.0, ranges=rg), [1, 2, 3])
    assert back == rg
    assert len(cv.ranges_of(cv.states_msg([1, 2, 3], np.zeros((3, 5)), 0.0), [1, 2, 3])) == 0


def test_the_steps_of_the_commands_flown_ride_the_broadcast_and_nan_is_none():
    msg = cv.states_msg([1, 2, 3], np.zeros((3, 5)), step_time(40, 0.05),
                        command_stamps=[step_time(39, 0.05), math.nan, step_time(31, 0.05)])
    assert cv.command_steps_of(msg, 0.05) == {1: 39, 3: 31}
    assert cv.command_steps_of(cv.states_msg([1, 2, 3], np.zeros((3, 5)), 2.0), 0.05) == {}  # not reported


@pytest.mark.parametrize("stamps, words", [
    ([1.95, 1.95], "3 uav_ids but 2 command_stamp_s"),
    ([1.95, 1.951, 1.9], "command_stamp_s 1.951 of UAV 2: allowed: NaN or a stamp on the grid"),
    ([1.95, 2.0, 1.9], "command_stamp_s 2.0 of UAV 2"),  # not flown before the step it is stamped
    ([1.95, math.inf, 1.9], "command_stamp_s inf of UAV 2"),
    ([-0.05, 1.95, 1.9], "command_stamp_s -0.05 of UAV 1"),
])
def test_a_malformed_command_stamp_is_a_bad_message(stamps, words):
    msg = cv.states_msg([1, 2, 3], np.zeros((3, 5)), 2.0, command_stamps=stamps)
    with pytest.raises(BadMessage, match=words):
        cv.command_steps_of(msg, 0.05)


@pytest.mark.parametrize("change, words", [
    (lambda m: setattr(m, "range_m", [1.0]), "2 range_a_ids, 2 range_b_ids and 1 range_m"),
    (lambda m: setattr(m, "range_b_ids", [2, 9]), "ranges between UAVs \\[9\\]"),
    (lambda m: setattr(m, "range_b_ids", [1, 3]), "a UAV and itself"),
    (lambda m: setattr(m, "range_m", [1.0, -2.0]), "finite and >= 0"),
    (lambda m: setattr(m, "range_m", [math.inf, 2.0]), "finite and >= 0"),
])
def test_malformed_ranges_are_a_bad_message(change, words):
    from formation_core.ranging import Ranges

    msg = cv.states_msg([1, 2, 3], np.zeros((3, 5)), 0.0, ranges=Ranges(a=(1, 2), b=(2, 3), r_m=(10.0, 11.0)))
    change(msg)
    with pytest.raises(BadMessage, match=words):
        cv.ranges_of(msg, [1, 2, 3])


@pytest.mark.parametrize("state, uav, words", [
    ([math.nan, 0, 0, 2, 0], 1, "non-finite"),
    ([0, 0, 0, 2, 0], 2, "child_frame_id"),
])
def test_malformed_odometry_is_a_bad_message(state, uav, words):
    with pytest.raises(BadMessage, match=words):
        cv.state_of(cv.odometry_msg(uav, np.array(state, dtype=float), 0.0), 1)


def test_odometry_read_back_from_its_serialized_bytes_by_rosbags():
    from rclpy.serialization import serialize_message
    from rosbags.typesys import Stores, get_typestore

    state = np.array([1.5, -2.0, 0.7, 2.0, 0.1])
    raw = serialize_message(cv.odometry_msg(3, state, 12.35))
    msg = get_typestore(Stores.ROS2_JAZZY).deserialize_cdr(raw, "nav_msgs/msg/Odometry")
    np.testing.assert_allclose(cv.state_of(msg, 3), state, atol=1e-12)
    assert cv.stamp_s(msg.header.stamp) == 12.35


@given(uav=uav_ids, v=finite, w=finite)
def test_command_round_trip(uav, v, w):
    msg = cv.command_msg(uav, np.array([v, w]), 1.25)
    assert msg.header.frame_id == f"uav{uav}/base_link"
    np.testing.assert_array_equal(cv.command_of(msg), [v, w])


def test_a_non_finite_command_is_a_bad_message():
    with pytest.raises(BadMessage):
        cv.command_of(cv.command_msg(1, np.array([math.inf, 0.0]), 0.0))


def test_adjacency_round_trip():
    row = AdjacencyRow(uav=2, receive_from=(3, 4), epoch=1, failed=(1,),
                       report=StabilityReport(stable=True, margin=-1.0, spanning_tree=True), time_s=90.55)
    assert cv.adjacency_of(cv.adjacency_msg(row), ids=[1, 2, 3, 4, 5, 6]) == row


@pytest.mark.parametrize("receive_from, failed", [((2, 4), ()), ((9,), ()), ((3,), (7,))])
def test_an_adjacency_naming_unknown_ids_or_itself_is_a_bad_message(receive_from, failed):
    row = AdjacencyRow(uav=2, receive_from=receive_from, epoch=0, failed=failed,
                       report=StabilityReport(stable=True, margin=-1.0, spanning_tree=True), time_s=0.0)
    msg = cv.adjacency_msg(row)
    with pytest.raises(BadMessage):
        cv.adjacency_of(msg, ids=[1, 2, 3, 4, 5, 6])


entries = st.builds(IndexEntry, owner=uav_ids, members=st.lists(uav_ids, min_size=1, max_size=3).map(tuple),
                    value_m=finite, normalised_m=finite, threshold_m=finite, over=st.booleans(),
                    seconds_over_s=finite)


@given(owner=uav_ids, epoch=st.integers(min_value=0, max_value=2**32 - 1), k=steps,
       items=st.lists(entries, max_size=4).map(tuple), method=st.sampled_from(["residual", "paper"]),
       leaving=st.booleans())
def test_index_array_round_trip(owner, epoch, k, items, method, leaving):
    arr = IndexArray(owner=owner, epoch=epoch, method=method, time_s=step_time(k, 0.05), entries=items,
                     leaving=leaving)
    assert cv.index_array_of(cv.index_array_msg(arr)) == arr


def test_a_non_finite_index_is_a_bad_message():
    arr = IndexArray(1, 0, "residual", 0.0, (IndexEntry(1, (1,), math.nan, 0.0, 0.3, False, 0.0),))
    with pytest.raises(BadMessage):
        cv.index_array_of(cv.index_array_msg(arr))


index_arrays = st.builds(
    IndexArray, owner=uav_ids, epoch=st.integers(min_value=0, max_value=2**32 - 1),
    method=st.sampled_from(["residual", "paper"]), time_s=steps.map(lambda k: step_time(k, 0.05)),
    entries=st.lists(entries, max_size=4).map(tuple), leaving=st.booleans(),
    receive_from=st.lists(uav_ids, max_size=4).map(tuple),
    removed=st.lists(st.tuples(uav_ids, st.booleans()), max_size=3).map(tuple))


@given(arrays=st.lists(index_arrays, max_size=6))
def test_a_pods_index_arrays_round_trip_through_the_flat_message_and_its_bytes(arrays):
    from rclpy.serialization import deserialize_message, serialize_message

    from formation_msgs.msg import PodIndices

    msg = cv.pod_indices_msg("pod2", arrays)
    assert msg.pod == "pod2"
    assert cv.stamp_ns(msg.header.stamp) == max((round(a.time_s * 1e9) for a in arrays), default=0)
    assert cv.pod_indices_of(msg) == arrays
    assert cv.pod_indices_of(deserialize_message(serialize_message(msg), PodIndices)) == arrays
    # each array as its monitor's own FdiIndexArray would carry it in the per-UAV transport
    assert [cv.index_array_of(cv.index_array_msg(a)) for a in arrays] == arrays


def test_a_flat_pod_message_is_filled_anew_when_reused():
    one = IndexArray(3, 1, "residual", 1.0, (IndexEntry(3, (2, 3), 1.0, 0.5, 0.4, True, 0.1),), receive_from=(2,))
    two = IndexArray(4, 1, "residual", 1.05, ())
    msg = cv.pod_indices_msg("pod1", [one, two])
    assert cv.pod_indices_of(cv.pod_indices_msg("pod1", [two], msg)) == [two]


def test_the_nested_pod_message_of_older_bags_is_read_too():
    from types import SimpleNamespace as M

    arrays = [IndexArray(2, 0, "paper", 0.5, (IndexEntry(2, (1, 2), 2.0, 1.0, 0.7, True, 0.05),)),
              IndexArray(5, 1, "paper", 0.5, (), leaving=True)]
    old = M(pod="pod1", arrays=[cv.index_array_msg(a) for a in arrays])
    assert cv.pod_indices_of(old) == arrays


def _flat(**change):
    arr = IndexArray(1, 0, "residual", 0.5, (IndexEntry(1, (1, 2), 1.0, 0.5, 0.3, True, 0.05),
                                             IndexEntry(1, (1, 3), 2.0, 1.0, 0.3, True, 0.05)),
                     receive_from=(2, 3), removed=((4, False),))
    msg = cv.pod_indices_msg("pod1", [arr])
    for field, value in change.items():
        setattr(msg, field, value)
    return msg


@pytest.mark.parametrize("change, words", [
    ({"epochs": []}, "epochs has 0 values for 1 arrays"),
    ({"methods": ["residual", "paper"]}, "methods has 2 values for 1 arrays"),
    ({"threshold_m": [0.3]}, "threshold_m has 1 values for 2 entries"),
    ({"index_counts": [3]}, "index_counts: the counts add up to 3 but there are 2 values"),
    ({"member_counts": [2, 3]}, "member_ids: the counts add up to 5 but there are 4 values"),
    ({"receive_from_counts": [1]}, "receive_from_counts: the counts add up to 1 but there are 2 values"),
    ({"removed_left": []}, "removed_ids has 1 ids but removed_left 0 flags"),
    ({"value_m": [1.0, math.nan]}, "non-finite index values"),
    ({"seconds_over_s": [math.inf, 0.0]}, "non-finite index values"),
])
def test_a_malformed_flat_pod_message_is_a_bad_message_that_names_the_field(change, words):
    with pytest.raises(BadMessage, match=words):
        cv.pod_indices_of(_flat(**change))


commands = st.builds(cv.Command, uav_ids, steps.map(lambda k: step_time(k, 0.05)), finite, finite)


@given(cmds=st.lists(commands, max_size=8), arrays=st.lists(index_arrays, max_size=4))
def test_a_pods_answers_round_trip_through_the_flat_message_and_its_bytes(cmds, arrays):
    from rclpy.serialization import deserialize_message, serialize_message

    from formation_msgs.msg import PodAnswers

    msg = cv.pod_answers_msg("pod2", cmds, arrays)
    want = cv.PodAnswersValue(commands=[(c.uav, round(c.t_s * 1e9), c.v_c, c.omega_c) for c in cmds],
                              monitors=[(a.owner, round(a.time_s * 1e9)) for a in arrays])
    assert msg.pod == "pod2"
    assert cv.stamp_ns(msg.header.stamp) == max([round(c.t_s * 1e9) for c in cmds]
                                                + [round(a.time_s * 1e9) for a in arrays], default=0)
    assert cv.pod_answers_of(msg) == want
    assert cv.pod_answers_of(deserialize_message(serialize_message(msg), PodAnswers)) == want
    # each command as its agent's own TwistStamped would carry it in the per-UAV transport
    for c in cmds:
        back = cv.command_msg_of(c)
        assert cv.command_value_of(back, c.uav) == c and np.array_equal(cv.command_of(back), cv.command_of_value(c))
    assert cv.pod_answers_of(cv.pod_answers_msg("pod2", cmds[:1], [], msg)).commands == want.commands[:1]  # reused


def test_the_nested_pod_answers_of_older_bags_are_read_too():
    from types import SimpleNamespace as M

    old = M(pod="pod1", uav_ids=[2, 5], monitor_ids=[2], monitor_stamps=[cv.time_msg(1.45)],
            commands=[cv.command_msg(2, (3.0, 0.1), 1.5), cv.command_msg(5, (2.0, 0.0), 1.5)])
    assert cv.pod_answers_of(old) == ([(2, 1_500_000_000, 3.0, 0.1), (5, 1_500_000_000, 2.0, 0.0)],
                                      [(2, 1_450_000_000)])
    old.commands = old.commands[:1]
    with pytest.raises(BadMessage, match="commands has 1 values for 2 uav_ids"):
        cv.pod_answers_of(old)


@pytest.mark.parametrize("change, words", [
    ({"v_c": [1.0]}, "v_c has 1 values for 2 uav_ids"),
    ({"command_stamps_ns": [0, 0, 0]}, "command_stamps_ns has 3 values for 2 uav_ids"),
    ({"omega_c": []}, "omega_c has 0 values for 2 uav_ids"),
    ({"monitor_stamps_ns": []}, "monitor_stamps_ns has 0 values for 1 monitor_ids"),
])
def test_malformed_pod_answers_are_a_bad_message_that_names_the_field(change, words):
    msg = cv.pod_answers_msg("pod1", [cv.Command(1, 0.5, 1.0, 0.0), cv.Command(2, 0.5, 1.0, 0.0)],
                             [IndexArray(1, 0, "conformance", 0.45, ())])
    for field, value in change.items():
        setattr(msg, field, value)
    with pytest.raises(BadMessage, match=words):
        cv.pod_answers_of(msg)


def test_failure_report_round_trip():
    graph = freeze_graph({2: [3, 4], 3: [2, 6], 4: [2], 6: [3], 5: []})
    n = FailureNotice(failed=5, time_s=140.5, epoch=2, reporters=(4, 5, 6), before=(1,), receive_from=graph,
                      stale=(3,))
    assert cv.failure_report_of(cv.failure_report_msg(n)) == n
    assert n.decision.epoch == 2 and n.decision.history == (1, 5)


def test_a_failure_report_whose_graph_does_not_pair_up_is_a_bad_message():
    msg = cv.failure_report_msg(FailureNotice(failed=5, time_s=1.0, epoch=1, reporters=(4,), before=(),
                                              receive_from=freeze_graph({1: [2], 2: [1]})))
    msg.edge_from = [2, 3]
    with pytest.raises(BadMessage):
        cv.failure_report_of(msg)
    msg.edge_from, msg.edge_to = [9], [1]  # 9 is no survivor
    with pytest.raises(BadMessage):
        cv.failure_report_of(msg)


@pytest.mark.parametrize("kind", ["stop", "freeze"])
def test_fault_event_round_trip(kind):
    f = Failure(3, 62.5, kind)
    msg = cv.fault_event_msg(f, 62.55)
    assert cv.fault_event_of(msg) == f and cv.stamp_s(msg.header.stamp) == 62.55


def test_an_inject_request_round_trip_and_its_time_rules():
    from formation_msgs.srv import InjectFailure

    f = Failure(4, 30.0, "freeze")
    req = cv.inject_request(f, InjectFailure.Request())
    assert cv.failure_of_request(req, now_s=10.0) == f
    assert cv.failure_of_request(req, now_s=40.0).time_s == 40.0   # a past time means now
    req.time_s = 0.0
    assert cv.failure_of_request(req, now_s=12.5) == Failure(4, 12.5, "freeze")


@given(uav=uav_ids, k=steps)
def test_leave_notice_round_trip(uav, k):
    lv = Leave(uav, step_time(k, 0.05))
    assert cv.leave_notice_of(cv.leave_notice_msg(lv.uav, lv.time_s)) == lv


def test_ack_and_clock_round_trips():
    assert cv.ack_of(cv.ack_msg("uav3/uav_agent", 42)) == ("uav3/uav_agent", 42)
    assert cv.clock_s(cv.clock_msg(90.55)) == 90.55


def test_diagnostics_carry_every_counter_and_value_and_warn_on_drops():
    from diagnostic_msgs.msg import DiagnosticStatus

    h = Health("uav1/uav_agent")
    h.count("commands", 3)
    h.values["epoch"] = "1"
    msg = cv.diagnostics_msg(h, cv.time_msg(1.0))
    assert msg.status[0].level == DiagnosticStatus.OK
    assert cv.diagnostic_values(msg) == {"uav1/uav_agent": {"commands": "3", "epoch": "1"}}
    h.drop("odom", "/uav1/odom: non-finite")
    msg = cv.diagnostics_msg(h, cv.time_msg(2.0))
    assert msg.status[0].level == DiagnosticStatus.WARN and "non-finite" in msg.status[0].message
    assert cv.diagnostic_values(msg)["uav1/uav_agent"]["dropped_odom"] == "1"


def test_a_health_report_filled_again_in_the_held_message_says_what_a_new_one_says():
    h = Health("uav2/fdi_monitor")
    held: dict = {}
    for step in range(3):
        h.count("steps")
        h.values["epoch"] = str(step // 2)
        if step == 2:
            h.drop("states", "/formation/states: NaN")
            h.values["isolated"] = "5"
        again = cv.diagnostics_msg(h, cv.time_msg(float(step)), held)
        fresh = cv.diagnostics_msg(h, cv.time_msg(float(step)))
        assert again is held["arr"] and again == fresh  # the same message, and the same content as a new one
        assert cv.diagnostic_values(again)["uav2/fdi_monitor"]["steps"] == str(step + 1)
    assert set(held["pairs"]) == {"steps", "epoch", "dropped_states", "isolated"}


@pytest.mark.parametrize("name", ["nav_msgs/msg/Odometry", "nav_msgs/Odometry"])
def test_a_message_type_name_gives_its_class(name):
    from nav_msgs.msg import Odometry

    assert cv.message_class(name) is Odometry


def test_a_malformed_type_name_is_refused():
    with pytest.raises(ValueError, match="pkg/msg/Type"):
        cv.message_class("Odometry")


@pytest.mark.parametrize("kind, value", [("drift", 0.03), ("degraded", 0.25), ("stop", None), ("crash", None)])
def test_a_fault_event_and_an_inject_request_carry_the_value(kind, value):
    from formation_msgs.srv import InjectFailure

    f = Failure(3, 62.5, kind, value)
    assert cv.fault_event_of(cv.fault_event_msg(f, 62.5)) == f
    req = cv.inject_request(f, InjectFailure.Request())
    assert cv.failure_of_request(req, now_s=0.0) == f


def test_an_inject_request_with_value_0_or_nan_takes_the_default_and_a_bad_one_is_refused():
    from formation_core.dynamics import FAILURES
    from formation_msgs.srv import InjectFailure

    for v in (0.0, float("nan")):
        req = InjectFailure.Request(uav_id=2, kind="degraded", time_s=5.0, value=v)
        assert cv.failure_of_request(req, now_s=0.0).value == FAILURES["degraded"].default
    with pytest.raises(ValueError, match="got 1.5; allowed for kind 'degraded'"):
        cv.failure_of_request(InjectFailure.Request(uav_id=2, kind="degraded", time_s=5.0, value=1.5), now_s=0.0)
