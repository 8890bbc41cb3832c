"""Reconnection of the graph after an isolation (paper Eq. 32, Fig. 4).

After UAV ``f`` is isolated every survivor drops ``f`` from its receive-from
set.  ``K_j`` is the number of signals UAV ``j`` then receives and ``K_def,j``
its number at the start of the flight.  Every UAV ``a`` that lost a link looks
at the alive UAVs within the detection range ``R`` that it does not already
hear, keeps those with ``K_j < K_def,j``, takes the smallest ``K_j``, breaks
ties by distance (then by id), and adds that one link.  Every ``K_j`` is
judged on the values right after the loss, before anyone renews, so the result
does not depend on the order in which UAVs decide (paper-notes section 7).
"""

from __future__ import annotations

from typing import Mapping, Optional, Sequence

import numpy as np

from formation_core.graph import ReceiveFrom, remove_uav


def default_degrees(receive_from: ReceiveFrom) -> dict[int, int]:
    """``K_def``: each UAV's number of signals at the start of the flight."""
    return {i: len(nbrs) for i, nbrs in receive_from.items()}


def reconnect_row(uav: int, before: ReceiveFrom, failed: int, k_def: Mapping[int, int],
                  positions: Mapping[int, np.ndarray], range_m: float,
                  after: Optional[Mapping[int, Sequence[int]]] = None) -> list[int]:
    """UAV ``uav``'s receive-from set after ``failed`` is isolated (Eq. 32).

    ``positions`` are the (x, y) positions [m] that ``uav`` observes; ``after`` is
    ``remove_uav(before, failed)`` when the caller has it already (:func:`reconnect`, for every row).
    """
    if uav == failed:
        raise KeyError(uav)
    if failed not in before[uav]:  # this row lost nothing
        return sorted(before[uav])
    if after is None:
        after = remove_uav(before, failed)
    row = list(after[uav])
    k_after = {j: len(nbrs) for j, nbrs in after.items()}
    here = np.asarray(positions[uav], dtype=float)[:2]
    candidates = []
    for j in sorted(after):
        if j == uav or j in row or j not in positions:
            continue
        dist = float(np.linalg.norm(np.asarray(positions[j], dtype=float)[:2] - here))
        if dist <= range_m and k_after[j] < k_def.get(j, 0):
            candidates.append((k_after[j], dist, j))
    if candidates:
        row.append(min(candidates)[2])
    return sorted(row)


def reconnect(before: ReceiveFrom, failed: int, k_def: Mapping[int, int],
              positions: Mapping[int, np.ndarray], range_m: float) -> dict[int, list[int]]:
    """Every survivor's new receive-from set after ``failed`` is isolated (Eq. 32)."""
    after = remove_uav(before, failed)
    return {a: reconnect_row(a, before, failed, k_def, positions, range_m, after)
            for a in sorted(before) if a != failed}


def lost_links(before: ReceiveFrom, failed: int) -> Sequence[int]:
    """The survivors that received from ``failed``."""
    return [a for a in sorted(before) if a != failed and failed in before[a]]


def after_failures(before: ReceiveFrom, sequence: Sequence[int], k_def: Mapping[int, int],
                   positions: Mapping[int, np.ndarray], range_m: float) -> dict[int, list[int]]:
    """The graph after isolating ``sequence`` in order, each by Eq. 32."""
    rows = {i: list(v) for i, v in before.items()}
    for f in sequence:
        rows = reconnect(rows, f, k_def, positions, range_m)
    return rows


def reachable_topologies(before: ReceiveFrom, positions: Mapping[int, np.ndarray], range_m: float,
                         depth: int = 2) -> list[tuple[tuple[int, ...], dict[int, list[int]]]]:
    """Every (isolation sequence, graph) that up to ``depth`` successive isolations lead to (Eq. 32).

    ``positions`` are the UAVs' positions when the isolations happen (the formation is rigid, so
    its slots at t = 0 give the distances of any time).
    """
    k_def = default_degrees(before)
    out: list[tuple[tuple[int, ...], dict[int, list[int]]]] = [((), {i: sorted(v) for i, v in before.items()})]
    frontier = list(out)
    for _ in range(depth):
        nxt = []
        for seq, rows in frontier:
            if len(rows) <= 2:
                continue
            for f in sorted(rows):
                new = (seq + (f,), reconnect(rows, f, k_def, positions, range_m))
                nxt.append(new)
        out.extend(nxt)
        frontier = nxt
    return out
