"""The live picture: link states and the MarkerArray built from them."""

import numpy as np
import pytest

from formation_core.graph import link_states
from formation_ros.markers import marker_array

pytestmark = pytest.mark.unit
INITIAL = {1: [2, 3], 2: [1, 4], 3: [1, 6], 4: [2, 5], 5: [4, 6], 6: [3, 5]}
AFTER_1 = {2: [3, 4], 3: [2, 6], 4: [2, 5], 5: [4, 6], 6: [3, 5]}  # Eq. 30


def test_links_are_healthy_dropped_or_renewed():
    s = link_states(INITIAL, AFTER_1)
    assert s[(4, 2)] == "healthy" and s[(1, 2)] == "dropped" and s[(3, 2)] == "renewed" and s[(2, 3)] == "renewed"
    assert s[(2, 1)] == "dropped"  # UAV 1 is gone: what it received is dropped too
    assert sum(v == "renewed" for v in s.values()) == 2


def test_the_marker_array_shows_every_uav_slot_and_link():
    from builtin_interfaces.msg import Time
    from visualization_msgs.msg import Marker

    ids = [1, 2, 3, 4, 5, 6]
    pos = np.arange(12.0).reshape(6, 2)
    arr = marker_array(Time(sec=90), ids, pos, pos + 1.0, INITIAL, AFTER_1, failed={1}, isolated={1})
    by_ns = {}
    for m in arr.markers:
        by_ns.setdefault(m.ns, []).append(m)
    assert arr.markers[0].action == Marker.DELETEALL
    assert len(by_ns["uav"]) == len(by_ns["slot"]) == len(by_ns["label"]) == 6
    assert all(m.header.frame_id == "world" for m in arr.markers[1:])
    iso = next(m for m in by_ns["uav"] if m.id == 1)
    assert iso.color.r == pytest.approx(0.5) and "isolated" in next(m for m in by_ns["label"] if m.id == 1).text
    assert len(by_ns["link"]) == sum(len(v) for v in AFTER_1.values())  # one arrow per live link
    dropped = by_ns["dropped"][0]
    assert len(dropped.points) == 2 * sum(v == "dropped" for v in link_states(INITIAL, AFTER_1).values())


def test_a_painter_that_keeps_its_markers_paints_what_a_fresh_one_paints():
    """The simulator's painter reuses its Marker messages: each picture, as a subscriber receives it,
    must equal one painted afresh, whatever it painted before (links that came and went, a UAV
    isolated).  Compared after a CDR round trip (colours are float32; the bytes differ in padding)."""
    from builtin_interfaces.msg import Time
    from rclpy.serialization import deserialize_message, serialize_message
    from visualization_msgs.msg import MarkerArray

    from formation_ros.markers import MarkerPainter

    ids = [1, 2, 3, 4, 5, 6]
    rng = np.random.default_rng(3)
    painter = MarkerPainter()
    pictures = [(INITIAL, set(), set()), (AFTER_1, {1}, set()), (AFTER_1, {1}, {1}), (INITIAL, set(), set())]
    for k, (current, failed, isolated) in enumerate(pictures * 2):
        pos, slots = rng.normal(size=(6, 2)), rng.normal(size=(6, 2))
        args = (Time(sec=k, nanosec=50 * k), ids, pos, slots, INITIAL, current, failed, isolated)
        received = deserialize_message(serialize_message(painter.paint(*args)), MarkerArray)
        assert received == deserialize_message(serialize_message(marker_array(*args)), MarkerArray), k
        assert len(received.markers) == 1 + 3 * 6 + 1 + sum(len(v) for v in current.values()), k
