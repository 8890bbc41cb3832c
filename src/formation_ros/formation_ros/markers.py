"""``/formation/markers``: a live picture of the formation for RViz or Foxglove (frame ``world``).

- ``uav``: a sphere per UAV, green while healthy, red once it has failed (ground truth), grey once
  the monitors have isolated it;
- ``slot``: a flat disc at each UAV's desired output point ``c(t) + r_iF(t)``;
- ``link``: an arrow per communication link ``j -> i`` of the graph the monitors hold now, blue
  for a link of the initial graph, green for a link renewed by Eq. 32;
- ``dropped``: a thin red line for every link of the initial graph that is gone;
- ``label``: the UAV's id above its sphere.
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


class MarkerPainter:
    """Paints the picture of each instant into Marker messages it keeps between pictures.

    Building a ``visualization_msgs/Marker`` in rclpy constructs a dozen nested Python messages
    (1 ms each here); the simulator paints 30 or more every 0.1 s of a flight, on its critical path.
    The painter makes each marker once and then sets only what changes (stamp, pose, colour, text,
    points).  Every picture is still complete: it opens with a ``DELETEALL``, then every marker.
    """

    def __init__(self) -> None:
        self._markers: dict[tuple[str, int], Marker] = {}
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
        m.header.stamp = stamp
        m.color = self._colours[colour]
        return m

    def paint(self, stamp, ids: Sequence[int], positions: np.ndarray, slots: np.ndarray,
              initial: Mapping[int, Sequence[int]], current: Mapping[int, Sequence[int]],
              failed: set[int], isolated: set[int]) -> MarkerArray:
        """The ``visualization_msgs/MarkerArray`` of one instant (positions and slots (n, 2) [m], in
        ``ids`` order).  The array and its markers are the painter's: publish it before the next paint."""
        self._reset.header.stamp = stamp
        markers = [self._reset]
        row = {u: k for k, u in enumerate(ids)}
        for u in ids:
            x, y = (float(v) for v in positions[row[u]])
            state = "isolated" if u in isolated else "failed" if u in failed else "healthy"
            m = self._marker(stamp, "uav", u, Marker.SPHERE, state)
            m.pose.position.x, m.pose.position.y = x, y
            m.scale.x = m.scale.y = m.scale.z = 1.5
            markers.append(m)
            s = self._marker(stamp, "slot", u, Marker.CYLINDER, "slot")
            s.pose.position.x, s.pose.position.y = (float(v) for v in slots[row[u]])
            s.scale.x = s.scale.y = 2.0
            s.scale.z = 0.05
            markers.append(s)
            t = self._marker(stamp, "label", u, Marker.TEXT_VIEW_FACING, "label")
            t.pose.position.x, t.pose.position.y, t.pose.position.z = x, y, 1.8
            t.scale.z = 1.2
            t.text = f"UAV {u}" + (" (isolated)" if u in isolated else " (failed)" if u in failed else "")
            markers.append(t)
        dropped = self._marker(stamp, "dropped", 0, Marker.LINE_LIST, "dropped")
        dropped.scale.x = 0.15
        dropped_points = []
        n = 0
        for (j, i), state in sorted(link_states(initial, current).items()):
            a, b = positions[row[j]], positions[row[i]]
            ends = [Point(x=float(a[0]), y=float(a[1])), Point(x=float(b[0]), y=float(b[1]))]
            if state == "dropped":
                dropped_points += ends
                continue
            m = self._marker(stamp, "link", n, Marker.ARROW, "link" if state == "healthy" else "renewed")
            m.points = ends
            m.scale.x, m.scale.y, m.scale.z = 0.25, 0.6, 0.8
            markers.append(m)
            n += 1
        dropped.points = dropped_points
        markers.append(dropped)
        return MarkerArray(markers=markers)


def marker_array(stamp, ids: Sequence[int], positions: np.ndarray, slots: np.ndarray,
                 initial: Mapping[int, Sequence[int]], current: Mapping[int, Sequence[int]],
                 failed: set[int], isolated: set[int]) -> MarkerArray:
    """The ``visualization_msgs/MarkerArray`` of one instant, painted afresh (see :class:`MarkerPainter`)."""
    return MarkerPainter().paint(stamp, ids, positions, slots, initial, current, failed, isolated)
