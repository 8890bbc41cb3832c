"""Communication graph, Laplacian and gain-stability check (paper Sec. 3.1 and Sec. 4).

Convention, stated once for the whole project: rows are receivers.  A
*receive-from* map ``{i: [j, ...]}`` says that UAV ``i`` receives the
information of UAV ``j`` (edge ``j -> i``, ``g_ij = 1`` in Eq. 10).  The
Laplacian is the in-degree Laplacian ``L = D_in - A`` with ``A[i, j] = g_ij``;
every row sums to zero.  UAV ids are the paper's 1-based ids and every function
takes the node order ``ids`` explicitly.

This is the only module that builds Laplacians, ``Gamma`` or spanning-tree
checks; the agents, the monitors and the tools import it.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Collection, Mapping, Sequence

import numpy as np

from formation_core.errors import GraphError

ReceiveFrom = Mapping[int, Sequence[int]]


def validate_receive_from(receive_from: ReceiveFrom, ids: Sequence[int]) -> None:
    """Raise :class:`GraphError` unless ``receive_from`` is a simple digraph on ``ids``."""
    known = set(ids)
    if len(known) != len(ids):
        raise GraphError(f"duplicate UAV ids in {list(ids)}")
    for i, nbrs in receive_from.items():
        if i not in known:
            raise GraphError(f"UAV {i} has a receive-from set but is not one of the UAVs {sorted(known)}")
        for j in nbrs:
            if j not in known:
                raise GraphError(f"UAV {i} receives from unknown UAV {j}; allowed ids: {sorted(known)}")
            if j == i:
                raise GraphError(f"UAV {i} receives from itself; self-loops are not allowed (g_ii = 0, Eq. 10)")
        if len(set(nbrs)) != len(nbrs):
            raise GraphError(f"UAV {i} lists a neighbour twice: {list(nbrs)}")


def adjacency_matrix(receive_from: ReceiveFrom, ids: Sequence[int]) -> np.ndarray:
    """``A[r, c] = g_ij = 1`` when ``ids[r]`` receives from ``ids[c]`` (Eq. 10)."""
    validate_receive_from(receive_from, ids)
    index = {uav: k for k, uav in enumerate(ids)}
    a = np.zeros((len(ids), len(ids)))
    for i, nbrs in receive_from.items():
        for j in nbrs:
            a[index[i], index[j]] = 1.0
    return a


def laplacian(receive_from: ReceiveFrom, ids: Sequence[int]) -> np.ndarray:
    """In-degree Laplacian ``L = D_in - A`` over ``ids`` (Eq. 10, ``l_ii = k_i``)."""
    a = adjacency_matrix(receive_from, ids)
    return np.diag(a.sum(axis=1)) - a


def laplacian_row(uav: int, neighbours: Sequence[int], ids: Sequence[int]) -> np.ndarray:
    """One agent's own row of ``L`` as a dense vector over ``ids`` (an agent applies its row as
    :func:`formation_core.consensus.row_coupling`, the same sum in a fixed order)."""
    return laplacian({uav: list(neighbours)}, ids)[list(ids).index(uav)]


def gamma_matrix(lap: np.ndarray, alpha: float, beta: float, gamma: float) -> np.ndarray:
    """Closed-loop matrix of Eq. 20 for the error stack ``E = [e; e']``.

    With Eq. 13/19 as the definition (alpha damps the velocity error, beta pulls
    the position error; Eq. 21 swaps them, see docs/design.md):
    ``Gamma = [[0, I], [-beta I - L, -alpha I - gamma L]]``.
    """
    lap = np.asarray(lap, dtype=float)
    n = lap.shape[0]
    if lap.shape != (n, n):
        raise GraphError(f"expected a square Laplacian, got shape {lap.shape}")
    eye = np.eye(n)
    return np.block([[np.zeros((n, n)), eye], [-beta * eye - lap, -alpha * eye - gamma * lap]])


@dataclass(frozen=True)
class StabilityReport:
    """Result of the Sec. 4 gain check on one topology."""

    stable: bool
    margin: float  #: max Re eig(Gamma) [1/s]; negative means stable
    spanning_tree: bool
    eigenvalues: tuple[complex, ...] = ()  #: of Gamma; not carried by the Adjacency message


def quadratic_roots(b: complex, c: complex) -> tuple[complex, complex]:
    """The roots of ``s^2 + b s + c`` in the cancellation-free form (``q = -(b + sqrt(b^2 - 4c)) / 2``,
    roots ``q`` and ``c / q``): a double root comes out exact, where the eigenvalues of the companion
    matrix would carry an error of ``sqrt(eps)``, about 1e-8."""
    d = np.sqrt(complex(b * b - 4.0 * c))
    if (np.conj(b) * d).real < 0:
        d = -d
    q = -(b + d) / 2.0
    return (q, c / q) if q != 0 else (0j, 0j)


def stability(receive_from: ReceiveFrom, ids: Sequence[int], alpha: float, beta: float,
              gamma: float) -> StabilityReport:
    """Decide stability of the gains on this topology from the eigenvalues of ``Gamma`` (Sec. 4).

    Directed Laplacians have complex eigenvalues, so the closed form of Eq. 25 is replaced by the
    eigenvalues of ``Gamma`` themselves (paper-notes section 3).  They are computed as the roots of
    the per-eigenvalue quadratics of Eq. 22, ``s^2 + (alpha + gamma mu_k) s + (beta + mu_k)`` for the
    eigenvalues ``mu_k`` of ``L`` (``det(sI - Gamma)`` is their product, since every block of
    ``Gamma`` is a polynomial in ``L``), not by ``eig(Gamma)``: ``Gamma`` has the eigenvalue -1 many
    times over with the default gains, and a solver finds such a repeated eigenvalue only to about
    1e-8, which differs from process to process (docs/design.md).

    Returns
    -------
    The report: ``stable`` when every eigenvalue has a negative real part, ``margin`` the largest
    real part [1/s], whether the graph has a directed spanning tree, and the eigenvalues.  A graph
    without UAVs is no formation: it is never stable, and its margin is NaN (not the ``-inf`` of
    the largest of no eigenvalues).
    """
    ids = tuple(ids)
    key = (ids, tuple((u, tuple(row)) for u, row in receive_from.items()), float(alpha), float(beta), float(gamma))
    report = _STABILITY.get(key)
    if report is None:
        if len(_STABILITY) >= _STABILITY_KEPT:
            _STABILITY.pop(next(iter(_STABILITY)))
        report = _STABILITY[key] = _stability(receive_from, ids, alpha, beta, gamma)
    return report


#: the last reports of :func:`stability`, by graph and gains: every monitor of a process (a pod of 50, ``sim``) checks
#: the same new graph after an isolation, 10 ms each at 100 UAVs, at the step it is decided.  A report is frozen
#: and a function of the key alone (the graph as given, and the gains); a graph refused raises each time.
_STABILITY: dict[tuple, StabilityReport] = {}
_STABILITY_KEPT = 64


def _stability(receive_from: ReceiveFrom, ids: Sequence[int], alpha: float, beta: float,
               gamma: float) -> StabilityReport:
    """:func:`stability`, computed."""
    if not len(ids):
        return StabilityReport(stable=False, margin=float("nan"), spanning_tree=False)
    mus = np.linalg.eigvals(laplacian(receive_from, ids)) if len(ids) else np.zeros(0)
    eig = [r for mu in mus for r in quadratic_roots(alpha + gamma * mu, beta + mu)]
    margin = max((e.real for e in eig), default=float("-inf"))
    return StabilityReport(stable=bool(margin < 0.0), margin=float(margin),
                           spanning_tree=has_spanning_tree(receive_from, ids),
                           eigenvalues=tuple(complex(e) for e in eig))


def has_spanning_tree(receive_from: ReceiveFrom, ids: Sequence[int]) -> bool:
    """True when some UAV's information reaches every other UAV (directed spanning tree).

    Information flows ``j -> i`` when ``i`` receives from ``j``.
    """
    validate_receive_from(receive_from, ids)
    if not ids:
        return False
    sends_to: dict[int, list[int]] = {u: [] for u in ids}
    for i, nbrs in receive_from.items():
        for j in nbrs:
            sends_to[j].append(i)

    def reach(root: int, seen: set) -> None:
        seen.add(root)
        stack = [root]
        while stack:
            for nxt in sends_to[stack.pop()]:
                if nxt not in seen:
                    seen.add(nxt)
                    stack.append(nxt)

    # The root of the last search started from a UAV not yet reached is the only candidate: a UAV that
    # reaches all is reached by no earlier search root (the mother-vertex argument), so O(N + E) in all.
    seen: set = set()
    root = ids[0]
    for u in ids:
        if u not in seen:
            root = u
            reach(u, seen)
    everyone: set = set()
    reach(root, everyone)
    return len(everyone) == len(ids)


def remove_uav(receive_from: ReceiveFrom, failed: int) -> dict[int, list[int]]:
    """The receive-from map after every survivor drops ``failed`` (first step of Eq. 32)."""
    return {i: [j for j in nbrs if j != failed] for i, nbrs in receive_from.items() if i != failed}


def without(receive_from: ReceiveFrom, gone: Collection[int]) -> dict[int, list[int]]:
    """The rows of the UAVs not ``gone``, each sorted and without them (``remove_uav`` for several at once)."""
    return {i: sorted(j for j in nbrs if j not in gone) for i, nbrs in receive_from.items() if i not in gone}


def copy_receive_from(receive_from: ReceiveFrom) -> dict[int, list[int]]:
    """A plain, sorted, mutable copy (``{int: [int, ...]}``)."""
    return {int(i): sorted(int(j) for j in nbrs) for i, nbrs in sorted(receive_from.items())}


def link_states(initial: Mapping[int, Sequence[int]], current: Mapping[int, Sequence[int]]
                ) -> dict[tuple[int, int], str]:
    """``(j, i) -> healthy | renewed | dropped`` for every link ``j -> i`` (``i`` receives from ``j``)."""
    out = {}
    for i, row in initial.items():
        for j in row:
            out[(j, i)] = "healthy" if j in current.get(i, ()) else "dropped"
    for i, row in current.items():
        for j in row:
            out.setdefault((j, i), "renewed")
    return out
