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

    from formation_ros.markers import COLOURS, HEAD_LENGTH_M

    ids = [1, 2, 3, 4, 5, 6]
    pos = np.arange(12.0).reshape(6, 2) * 3.0
    arr = marker_array(Time(sec=90), ids, pos, pos + 1.0, INITIAL, AFTER_1, failed={1, 4}, isolated={1})
    by_ns = {}
    for m in arr.markers:
        by_ns.setdefault(m.ns, []).append(m)
    assert arr.markers[0].action == Marker.DELETEALL
    assert all(m.header.frame_id == "world" for m in arr.markers[1:])
    # one sphere and one slot a UAV, in id order, in one list marker each; a label a UAV
    (uav,), (slot,) = by_ns["uav"], by_ns["slot"]
    assert uav.type == slot.type == Marker.SPHERE_LIST
    assert [(p.x, p.y) for p in uav.points] == [tuple(r) for r in pos.tolist()]
    assert [(p.x, p.y) for p in slot.points] == [tuple(r) for r in (pos + 1.0).tolist()]
    want = ["isolated", "healthy", "healthy", "failed", "healthy", "healthy"]
    assert [(c.r, c.g, c.b, c.a) for c in uav.colors] == [COLOURS[w] for w in want]
    labels = {m.id: m.text for m in by_ns["label"]}
    assert sorted(labels) == ids and "isolated" in labels[1] and "failed" in labels[4] and labels[2] == "UAV 2"
    # an arrow per live link: its shaft (2 points) and head (3), from the sender towards the receiver, whose
    # position is the head's tip; a renewed link green, a link of the initial graph blue
    shafts, heads = sorted(by_ns["link"], key=lambda m: m.id)
    assert (shafts.type, heads.type) == (Marker.LINE_LIST, Marker.TRIANGLE_LIST)
    live = sorted((j, i) for i, row in AFTER_1.items() for j in row)
    assert len(shafts.points) == 2 * len(live) and len(heads.points) == 3 * len(live)
    assert len(shafts.colors) == len(shafts.points) and len(heads.colors) == len(heads.points)
    for n, (j, i) in enumerate(live):
        tail, base, tip = shafts.points[2 * n], shafts.points[2 * n + 1], heads.points[3 * n]
        assert (tail.x, tail.y) == tuple(pos[j - 1]) and (tip.x, tip.y) == tuple(pos[i - 1])
        assert np.hypot(tip.x - base.x, tip.y - base.y) == pytest.approx(HEAD_LENGTH_M)
        renewed = j not in INITIAL[i]
        c = shafts.colors[2 * n]
        assert (c.r, c.g, c.b, c.a) == COLOURS["renewed" if renewed else "link"], (j, i)
    dropped = by_ns["dropped"][0]
    assert len(dropped.points) == 2 * sum(v == "dropped" for v in link_states(INITIAL, AFTER_1).values())
    assert len(arr.markers) == len(ids) + 6  # whatever the number of links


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
        assert len(received.markers) == 6 + 6, k
