"""``/formation/markers``: a live picture of the formation for RViz or Foxglove (frame ``world``).

- ``uav``: one ``SPHERE_LIST``, a sphere per UAV in id order, green while healthy, red once it has
  failed (ground truth), grey once the monitors have isolated it (``colors``, one per point);
- ``slot``: one ``SPHERE_LIST`` of flat discs, one at each UAV's desired output point ``c(t) + r_iF(t)``;
- ``link``: an arrow per communication link ``j -> i`` of the graph the monitors hold now, blue
  for a link of the initial graph, green for a link renewed by Eq. 32: their shafts as one ``LINE_LIST``
  (id 0) and their heads as one ``TRIANGLE_LIST`` (id 1), coloured per vertex;
- ``dropped``: a thin red line for every link of the initial graph that is gone (one ``LINE_LIST``);
- ``label``: the UAV's id above its sphere (a ``TEXT_VIEW_FACING`` per UAV, id the UAV's).

A picture is ``N + 6`` markers whatever the number of links.  It was a marker per UAV, slot and link
(``3 N + 1 + N K``): at 100 UAVs about 500, whose conversion in ``publish`` was 28 % of the simulator's CPU
under cProfile, on the lockstep's critical path (docs/design.md, "Speed: the levers").
"""

from __future__ import annotations

from typing import Mapping, Sequence

import numpy as np
from geometry_msgs.msg import Point
from std_msgs.msg import ColorRGBA
from visualization_msgs.msg import Marker, MarkerArray

from formation_core.graph import link_states
from formation_ros.names import WORLD_FRAME

COLOURS = {"healthy": (0.1, 0.7, 0.2, 1.0), "failed": (0.85, 0.1, 0.1, 1.0), "isolated": (0.5, 0.5, 0.5, 1.0),
           "slot": (0.2, 0.4, 0.9, 0.35), "link": (0.2, 0.4, 0.9, 0.9), "renewed": (0.1, 0.75, 0.25, 0.9),
           "dropped": (0.85, 0.1, 0.1, 0.6), "label": (1.0, 1.0, 1.0, 1.0)}

UAV_DIAMETER_M = 1.5       #: a UAV's sphere
SLOT_DIAMETER_M = 2.0      #: a slot's disc (0.05 m thick)
SHAFT_WIDTH_M = 0.25       #: a link's shaft
HEAD_WIDTH_M = 0.6         #: a link's arrowhead, across
HEAD_LENGTH_M = 0.8        #: and along the link (shorter when the link is)


class MarkerPainter:
    """Paints the picture of each instant into Marker messages it keeps between pictures.

    Building a ``visualization_msgs/Marker`` in rclpy constructs a dozen nested Python messages, and
    ``publish`` converts each field of each one: the painter makes each marker and each point once and
    then sets only what changes (stamp, coordinates, colours, text), and draws every UAV, slot and link
    in a few list markers.  Every picture is still complete: it opens with a ``DELETEALL``, then every
    marker.
    """

    def __init__(self) -> None:
        self._markers: dict[tuple[str, int], Marker] = {}
        self._points: dict[tuple[str, int], list[Point]] = {}
        self._colours = {name: ColorRGBA(r=c[0], g=c[1], b=c[2], a=c[3]) for name, c in COLOURS.items()}
        self._reset = Marker()  # links come and go: start each picture from a clean slate
        self._reset.header.frame_id, self._reset.action = WORLD_FRAME, Marker.DELETEALL

    def _marker(self, stamp, ns: str, mid: int, mtype: int, colour: str) -> Marker:
        m = self._markers.get((ns, mid))
        if m is None:
            m = self._markers[(ns, mid)] = Marker()
            m.header.frame_id = WORLD_FRAME
            m.ns, m.id, m.type, m.action = ns, mid, mtype, Marker.ADD
            m.pose.orientation.w = 1.0
            m.scale.x = m.scale.y = m.scale.z = 1.0
        m.header.stamp = stamp
        m.color = self._colours[colour]
        return m

    def _list(self, m: Marker, xy: np.ndarray, z: float = 0.0) -> None:
        """``m.points``: one point per row of ``xy`` (x, y) at height ``z``, the painter's kept points reused."""
        kept = self._points.setdefault((m.ns, m.id), [])
        while len(kept) < len(xy):
            kept.append(Point())
        for pt, (x, y) in zip(kept, xy.tolist()):
            pt.x, pt.y, pt.z = x, y, z
        m.points = kept[:len(xy)]

    def paint(self, stamp, ids: Sequence[int], positions: np.ndarray, slots: np.ndarray,
              initial: Mapping[int, Sequence[int]], current: Mapping[int, Sequence[int]],
              failed: set[int], isolated: set[int]) -> MarkerArray:
        """The ``visualization_msgs/MarkerArray`` of one instant (positions and slots (n, 2) [m], in
        ``ids`` order).  The array and its markers are the painter's: publish it before the next paint."""
        self._reset.header.stamp = stamp
        positions = np.asarray(positions, dtype=float)[:, :2]
        states = ["isolated" if u in isolated else "failed" if u in failed else "healthy" for u in ids]
        uav = self._marker(stamp, "uav", 0, Marker.SPHERE_LIST, "healthy")
        uav.scale.x = uav.scale.y = uav.scale.z = UAV_DIAMETER_M
        self._list(uav, positions)
        uav.colors = [self._colours[st] for st in states]
        slot = self._marker(stamp, "slot", 0, Marker.SPHERE_LIST, "slot")
        slot.scale.x = slot.scale.y = SLOT_DIAMETER_M
        slot.scale.z = 0.05
        self._list(slot, np.asarray(slots, dtype=float)[:, :2])
        markers = [self._reset, uav, slot]
        for (x, y), u, st in zip(positions.tolist(), ids, states):
            t = self._marker(stamp, "label", u, Marker.TEXT_VIEW_FACING, "label")
            t.pose.position.x, t.pose.position.y, t.pose.position.z = x, y, 1.8
            t.scale.z = 1.2
            t.text = f"UAV {u}" + ("" if st == "healthy" else f" ({st})")
            markers.append(t)
        row = {u: k for k, u in enumerate(ids)}
        links = sorted(link_states(initial, current).items())
        live = [(row[j], row[i], "link" if st == "healthy" else "renewed") for (j, i), st in links if st != "dropped"]
        gone = [(row[j], row[i]) for (j, i), st in links if st == "dropped"]
        shafts = self._marker(stamp, "link", 0, Marker.LINE_LIST, "link")
        shafts.scale.x = SHAFT_WIDTH_M
        heads = self._marker(stamp, "link", 1, Marker.TRIANGLE_LIST, "link")
        tail = positions[[a for a, _b, _c in live]].reshape(-1, 2)
        tip = positions[[b for _a, b, _c in live]].reshape(-1, 2)
        along = tip - tail
        length = np.hypot(along[:, 0], along[:, 1])
        with np.errstate(divide="ignore", invalid="ignore"):
            unit = np.where(length[:, None] > 0, along / length[:, None], 0.0)
        base = tip - unit * np.minimum(HEAD_LENGTH_M, length)[:, None]  # the head ends at the receiver
        across = np.stack([-unit[:, 1], unit[:, 0]], axis=1) * (HEAD_WIDTH_M / 2)
        self._list(shafts, np.stack([tail, base], axis=1).reshape(-1, 2))
        self._list(heads, np.stack([tip, base + across, base - across], axis=1).reshape(-1, 2))
        colours = [self._colours[c] for _a, _b, c in live]
        shafts.colors = [c for c in colours for _ in range(2)]
        heads.colors = [c for c in colours for _ in range(3)]
        dropped = self._marker(stamp, "dropped", 0, Marker.LINE_LIST, "dropped")
        dropped.scale.x = 0.15
        self._list(dropped, positions[[k for pair in gone for k in pair]].reshape(-1, 2))
        markers += [shafts, heads, dropped]
        return MarkerArray(markers=markers)


def marker_array(stamp, ids: Sequence[int], positions: np.ndarray, slots: np.ndarray,
                 initial: Mapping[int, Sequence[int]], current: Mapping[int, Sequence[int]],
                 failed: set[int], isolated: set[int]) -> MarkerArray:
    """The ``visualization_msgs/MarkerArray`` of one instant, painted afresh (see :class:`MarkerPainter`)."""
    return MarkerPainter().paint(stamp, ids, positions, slots, initial, current, failed, isolated)
