"""YAML to message (what ``service call`` and ``topic pub`` send) and the QoS ``topic pub`` offers; no rclpy.init."""

import pytest

from formation_core.errors import ConfigError
from formation_tools import graph_cli as g

pytestmark = pytest.mark.unit


def test_a_request_nested_messages_and_lists_of_messages_are_filled_from_yaml():
    from nav_msgs.msg import Odometry

    from formation_msgs.msg import FdiIndexArray
    from formation_msgs.srv import InjectFailure

    req = g.fill_message(InjectFailure.Request(), g.parse_values("{uav_id: 4, kind: stop}"))
    assert (req.uav_id, req.kind, req.time_s) == (4, "stop", 0.0)
    arr = g.fill_message(FdiIndexArray(), g.parse_values(
        "{owner_id: 2, header: {frame_id: world}, indices: [{member_ids: [1, 2], value_m: 1}, {owner_id: 5}]}"))
    assert (arr.owner_id, arr.header.frame_id, len(arr.indices)) == (2, "world", 2)
    assert list(arr.indices[0].member_ids) == [1, 2] and arr.indices[0].value_m == 1.0  # an integer for a double
    assert isinstance(arr.indices[0].value_m, float) and arr.indices[1].owner_id == 5
    odom = g.fill_message(Odometry(), {"pose": {"covariance": [0.5] * 36}})
    assert list(odom.pose.covariance) == [0.5] * 36
    assert g.parse_values("") == {} and g.parse_values("{}") == {}


def test_header_auto_and_stamp_now_are_left_to_the_sender():
    from builtin_interfaces.msg import Time

    from formation_msgs.msg import FaultEvent

    setters = []
    msg = g.fill_message(FaultEvent(), {"header": "auto", "onset": "now", "uav_id": 3}, stamp_now=setters)
    assert len(setters) == 2 and msg.header.stamp.sec == 0
    for s in setters:
        s(Time(sec=12, nanosec=5))
    assert (msg.header.stamp.sec, msg.onset.sec, msg.onset.nanosec, msg.uav_id) == (12, 12, 5, 3)
    with pytest.raises(ConfigError, match="header"):  # only topic pub stamps; elsewhere 'auto' is not a Header
        g.fill_message(FaultEvent(), {"header": "auto"})


@pytest.mark.parametrize("values, words", [
    ({"uav": 4}, "InjectFailure_Request has no field 'uav'; allowed: uav_id, kind, time_s, value"),
    ({"uav_id": 300}, "field 'uav_id': got 300; allowed: an integer from 0 to 255 (uint8)"),
    ({"uav_id": -1}, "got -1; allowed: an integer from 0 to 255"),
    ({"uav_id": 2.5}, "field 'uav_id': got 2.5; allowed: an integer"),
    ({"uav_id": True}, "field 'uav_id': got True"),
    ({"time_s": "soon"}, "field 'time_s': got 'soon'; allowed: a number (double)"),
    ({"kind": ["stop"]}, "field 'kind': got ['stop']; allowed: a string"),
])
def test_a_value_that_does_not_fit_its_field_is_named_with_what_is_allowed(values, words):
    from formation_msgs.srv import InjectFailure

    with pytest.raises(ConfigError) as exc:
        g.fill_message(InjectFailure.Request(), values)
    assert words in str(exc.value)


def test_nested_and_sized_fields_are_checked_too():
    from nav_msgs.msg import Odometry

    from formation_msgs.msg import FdiIndexArray

    with pytest.raises(ConfigError, match=r"FdiIndex has no field 'members' \(in 'indices.0'\); allowed: header"):
        g.fill_message(FdiIndexArray(), {"indices": [{"members": [1]}]})
    with pytest.raises(ConfigError, match=r"field 'indices': got 3; allowed: a list of formation_msgs/FdiIndex"):
        g.fill_message(FdiIndexArray(), {"indices": 3})
    with pytest.raises(ConfigError, match=r"field 'indices.0.member_ids.1': got 'x'; allowed: an integer"):
        g.fill_message(FdiIndexArray(), {"indices": [{"member_ids": [1, "x"]}]})
    with pytest.raises(ConfigError, match=r"field 'pose.covariance': got 2 items; allowed: exactly 36 double"):
        g.fill_message(Odometry(), {"pose": {"covariance": [1.0, 2.0]}})
    with pytest.raises(ConfigError, match=r"field 'header': got 4; allowed: a mapping of the fields of std_msgs"):
        g.fill_message(FdiIndexArray(), {"header": 4})


@pytest.mark.parametrize("text", ["[1, 2]", "just words", "{a: [1, 2}"])
def test_values_that_are_not_a_yaml_mapping_are_refused(text):
    with pytest.raises(ConfigError, match="allowed: a YAML mapping"):
        g.parse_values(text)


def test_an_interface_type_that_does_not_exist_is_named():
    from formation_msgs.srv import InjectFailure

    assert g.interface_class("formation_msgs/srv/InjectFailure", "srv") is InjectFailure
    assert g.interface_class("formation_msgs/InjectFailure", "srv") is InjectFailure
    with pytest.raises(ConfigError, match="no such service type"):
        g.interface_class("formation_msgs/srv/Nothing", "srv")
    with pytest.raises(ConfigError, match="allowed: pkg/msg/Type"):
        g.interface_class("formation_msgs/srv/InjectFailure", "msg")
    with pytest.raises(ConfigError, match="no such message type"):
        g.interface_class("geometry_msgs/msg/Twisted", "msg")


def test_the_qos_offered_matches_what_the_subscriptions_ask_for():
    from rclpy.qos import DurabilityPolicy, LivelinessPolicy, ReliabilityPolicy

    from formation_ros import qos

    none = g.offered_qos([])
    assert (none.reliability, none.durability) == (ReliabilityPolicy.RELIABLE, DurabilityPolicy.VOLATILE)
    stream = g.offered_qos([qos.STATUS, qos.STREAM])  # the simulator's cmd_vel readers ask for a 2 s lease
    assert stream.durability == DurabilityPolicy.TRANSIENT_LOCAL
    assert stream.liveliness == LivelinessPolicy.AUTOMATIC
    assert stream.liveliness_lease_duration.nanoseconds == qos.STREAM.liveliness_lease_duration.nanoseconds
    forced = g.offered_qos([qos.STREAM], reliability="best_effort", durability="volatile")
    assert (forced.reliability, forced.durability) == (ReliabilityPolicy.BEST_EFFORT, DurabilityPolicy.VOLATILE)
