"""What one monitor needs to hear: the local information of the conformance and residual indices (ROS-free).

The conformance index (fdi/conformance.py) judges each UAV ``j`` against its own control law, and the
residual index (fdi/twin.py) against a prediction of the UAVs monitor ``m`` judges, so monitor
``m`` computes entries about the UAVs it *judges*, ``J_m = {m} U N_m`` (Eq. 26's members), and every entry
about ``j`` comes from ``j``'s own monitor and the monitors of the UAVs that receive from it,
``E_j = {j} U O_j`` with ``O_j = {i : j in N_i}``.  A monitor that decides only about the UAVs it judges
(docs/design.md, "Local information") therefore needs the entries of the monitors ``E_j`` for every ``j``
it judges now or may judge after an Eq. 32 reconnection (any UAV within the detection range ``R``), the
receive-from rows of the UAVs within ``R`` (Eq. 32's ``K_j``; each monitor shares its own row), and the
states of those UAVs, of the UAVs their laws read (``N_j``) and of every UAV within ``2 R``: the radio
ranges' least squares (formation_core.ranging) needs every range of a UAV it judges and of the UAVs
around it, or a biased fix is shared out among UAVs left with too few ranges and blames a neighbour
(on the paper grid, 3 of the 78 ``sensor_bias`` cases with the ranges of the monitors' range alone).

The subscriptions of a node are made once, so the sets are fixed at the start of the flight from the
initial graph and the slots (the formation is rigid: the distances of the slots are those of the flight):
the monitors within ``R`` and the observers of each UAV within ``R``.  None of this grows with the number
of UAVs: it is set by the range, the slot spacing and the graph's degree.  What it leaves out: an observer
that a later Eq. 32 link brings to a UAV the monitor judges, when that observer is further than ``R``
from the monitor.  Its entry about that UAV is then not in the monitor's decision; every observer
computes the same conformance vector from the same broadcast, and the new observer's timer is the
youngest, so the monitor decides no later than it would with that entry (docs/design.md).  The states it
keeps grow with such links (``MonitorCore._widen_sees``): every UAV the rows of the UAVs it judges, or its twin
predicts, name.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Mapping, Sequence

from formation_core.graph import ReceiveFrom

#: the residual index's local twin (fdi/twin.py) predicts the UAVs a monitor judges and, this many hops
#: further, the UAVs they receive from; the ring beyond is read from the broadcast.  With 0 (the judged UAVs
#: alone) the broadcast's noise reached the judged UAVs' predictions through one law only, and on the paper
#: grid at 0.1 m noise one stop of 78 was isolated at +7.2 s (docs/design.md, "Local information")
TWIN_HOPS = 1


def twin_members(uav: int, receive_from: ReceiveFrom, hops: int = TWIN_HOPS) -> tuple[int, ...]:
    """The UAVs monitor ``uav``'s local twin predicts: its index set ``{uav} U N_uav`` and ``hops`` rings of
    the UAVs they receive from (those of ``receive_from``)."""
    return tuple(sorted(_widened({uav, *receive_from.get(uav, ())}, receive_from, hops)))


def _widened(members: set[int], receive_from: ReceiveFrom, hops: int) -> set[int]:
    """``members`` and ``hops`` rings of the UAVs they receive from (those of ``receive_from``)."""
    for _ in range(hops):
        members = members | {j for i in members for j in receive_from.get(i, ()) if j in receive_from}
    return members


@dataclass(frozen=True)
class Neighbourhood:
    """Monitor ``uav``'s local information (module docstring)."""

    uav: int
    hears: tuple[int, ...]  #: the other monitors whose index arrays it needs (its subscriptions)
    sees: tuple[int, ...]   #: the UAVs whose broadcast states it needs, itself included


def observers(receive_from: ReceiveFrom) -> dict[int, tuple[int, ...]]:
    """``O_j``: for every UAV the UAVs that receive from it."""
    out: dict[int, set[int]] = {u: set() for u in receive_from}
    for i, row in receive_from.items():
        for j in row:
            out.setdefault(j, set()).add(i)
    return {j: tuple(sorted(v)) for j, v in sorted(out.items())}


def within(uav: int, slots: Mapping[int, Sequence[float]], range_m: float) -> list[int]:
    """The other UAVs whose slots are within ``range_m`` of ``uav``'s."""
    x0, y0 = float(slots[uav][0]), float(slots[uav][1])
    return [u for u in sorted(slots)
            if u != uav and math.hypot(float(slots[u][0]) - x0, float(slots[u][1]) - y0) <= range_m + 1e-9]


def neighbourhood(uav: int, receive_from: ReceiveFrom, slots: Mapping[int, Sequence[float]],
                  range_m: float, twin_hops: int = 0) -> Neighbourhood:
    """Monitor ``uav``'s neighbourhood on the initial graph ``receive_from`` with slots ``slots`` and the
    detection range ``range_m`` (module docstring); with ``twin_hops`` (the residual index) it sees too what
    the local twin of every UAV it may judge reads (:func:`twin_members` and the UAVs they receive from)."""
    obs = observers(receive_from)
    near = within(uav, slots, range_m)
    judged = {uav, *receive_from.get(uav, ()), *near}
    hears = set(near)
    for j in judged:
        hears.add(j)
        hears.update(obs.get(j, ()))
    twin = _widened(judged, receive_from, twin_hops)  # the residual's twin: its members' rows from their monitors
    hears |= twin
    hears = (hears & set(receive_from)) - {uav}
    # the radio ranges' least squares (formation_core.ranging) over every UAV within range of one it judges:
    # over fewer, a biased fix is shared out among the UAVs left with too few ranges and blames a neighbour
    sees = {uav, *hears, *within(uav, slots, 2.0 * range_m)}
    for j in twin:
        sees.update(receive_from.get(j, ()))
    return Neighbourhood(uav=uav, hears=tuple(sorted(hears)), sees=tuple(sorted(sees & set(receive_from))))
