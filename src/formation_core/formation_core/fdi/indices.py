"""Failure-detection indices (paper Eq. 26, 27, 30, 31) and the per-UAV residual.

Two index methods share one shape, an :class:`IndexEntry` with an owner (the
monitor that computed it), a set of members, a value, a threshold and a flag:

- ``paper`` (faithful to Eq. 26 to 29): monitor ``i`` computes one index over
  the members ``{i} U N_i`` of its current receive-from set,
  ``Index_i = |P(actual) - D_i|`` with ``P`` the distance sum around the
  members' output points and ``D_i`` the same sum over their desired slots,
  compared as ``Index_i / N`` (Eq. 27).  After a reconfiguration the members
  follow from the new ``N_i``, which gives Eq. 30 and Eq. 31.
- ``residual`` (the default): monitor ``i`` computes, for every member ``j`` of
  ``{i} U N_i``, the distance between ``j``'s observed output point and its
  prediction under the known control law (:mod:`formation_core.fdi.twin`), an entry
  with the single member ``j``.  It sees the failed UAV itself instead of the
  shape, so neither a dragged neighbour nor a turn masks it (docs/design.md).
- ``conformance``: the same single-member entries, each the distance between ``j``'s observed
  output point and where its vehicle would be had it done what its agent's law asked over the last
  ``fdi.window_s`` (:mod:`formation_core.fdi.conformance`): a parity check that needs only the
  2-hop neighbourhood and no threshold schedule.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Mapping, NamedTuple, Sequence

import numpy as np

from formation_core.graph import ReceiveFrom
from formation_core.linearisation import output_point

METHODS = ("paper", "residual", "conformance")
#: the methods whose thresholds ``scripts/formation calibrate`` writes (``conformance`` needs none: its
#: residual is the noise of two fixes in every manoeuvre, formation_core.fdi.conformance)
CALIBRATED = ("paper", "residual")


class IndexEntry(NamedTuple):
    """One index as shared between monitors (one ``formation_msgs/FdiIndex``).  A named tuple, not a frozen
    dataclass: a pod of 50 monitors makes about 500 a step (its own and its peer pod's), and a frozen
    dataclass costs about four times as much to make."""

    owner: int
    members: tuple[int, ...]
    value_m: float
    normalised_m: float
    threshold_m: float
    over: bool
    seconds_over_s: float


@dataclass(frozen=True)
class IndexArray:
    """Everything one monitor shares at one step (one ``formation_msgs/FdiIndexArray``)."""

    owner: int
    epoch: int                       #: the topology epoch the entries were computed on
    method: str                      #: one of :data:`METHODS`
    time_s: float                    #: the step's time [s]
    entries: tuple[IndexEntry, ...]
    leaving: bool = False            #: the monitor's UAV announces its leave (formation_core.leave)
    #: fdi.local: the owner's receive-from row after the step and the UAVs its monitor removed, (id, left) in order
    receive_from: tuple[int, ...] = ()
    removed: tuple[tuple[int, bool], ...] = ()


def index_members(uav: int, receive_from: ReceiveFrom) -> tuple[int, ...]:
    """Members of UAV ``uav``'s index: ``{i} U N_i`` (Eq. 26, 30, 31)."""
    return tuple(sorted({uav, *receive_from.get(uav, ())}))


def index_sets(receive_from: ReceiveFrom) -> dict[int, tuple[int, ...]]:
    """Every UAV's index members under ``receive_from``."""
    return {i: index_members(i, receive_from) for i in sorted(receive_from)}


def perimeter(points: np.ndarray) -> float:
    """Distance sum around ``points`` (Eq. 26).

    Three members give ``d_ab + d_bc + d_ca``; two give ``d_ab`` (Eq. 31); one
    gives 0.  More than three close the polygon in id order.
    """
    points = np.asarray(points, dtype=float).reshape(-1, 2)
    if len(points) < 2:
        return 0.0
    if len(points) == 2:
        return float(np.linalg.norm(points[0] - points[1]))
    return float(np.sum(np.linalg.norm(points - np.roll(points, -1, axis=0), axis=1)))


def paper_index(members: Sequence[int], states: Mapping[int, np.ndarray], slots0: Mapping[int, np.ndarray],
                d_m: float) -> float:
    """``|P(actual) - D_i|`` of Eq. 26 over the members' output points [m]."""
    actual = np.array([output_point(states[m], d_m)[0] for m in members])
    desired = np.array([slots0[m] for m in members])
    return abs(perimeter(actual) - perimeter(desired))


def residual(observed: np.ndarray, predicted_point: np.ndarray, d_m: float,
             predicted_velocity: np.ndarray | None = None, horizon_s: float = 0.0) -> float:
    """Distance between one UAV's observed output point and its predicted one [m], plus ``horizon_s``
    times the distance between their velocities (Eq. 4): how far apart the two would be ``horizon_s``
    from now at most, had they kept their velocities."""
    r_f, v_f = output_point(observed, d_m)
    out = math.hypot(r_f[0] - predicted_point[0], r_f[1] - predicted_point[1])
    if horizon_s > 0 and predicted_velocity is not None:
        out += horizon_s * math.hypot(v_f[0] - predicted_velocity[0], v_f[1] - predicted_velocity[1])
    return out
