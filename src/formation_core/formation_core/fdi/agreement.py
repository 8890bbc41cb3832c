"""One isolation history for every monitor, in real time (ROS-free).

In lockstep every monitor decides from the same shared entries of the same step, so every monitor
takes the same decisions (docs/design.md, information timing).  In real time each decides on the
latest entries it holds, and two monitors can decide differently at the same epoch (one isolates
UAV 6 while another isolates UAV 1).  Every monitor announces its decisions (a
``formation_msgs/FailureReport`` carries the history it extends and the whole new graph), offers
its own and every peer's to its :class:`Agreement`, and follows the history that settles:

- a decision extends a history: it applies only where its ``history`` (the isolated ids before it)
  is the one held;
- of two decisions on the same history at the same epoch the smaller :func:`rank` wins: one taken
  on fresh data before one taken with peers' entries stale or missing, then the earlier, then the
  lower failed id, then the smaller graph.  The loser and every decision built on it are dropped
  and the winner (with its graph, not one recomputed from other positions) is taken instead.

Every monitor hears every announcement (reliable, transient local), and :meth:`Agreement.settle`
gives the same history for the same set of decisions in any order, so the monitors end on one
graph.  The recorded flight is settled by the same rule (``formation_tools.flight_record``).
"""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Iterable, Mapping, Optional, Sequence

Graph = tuple[tuple[int, tuple[int, ...]], ...]  # ((uav, its receive-from row), ...), sorted


def freeze_graph(receive_from: Mapping[int, Sequence[int]]) -> Graph:
    """A receive-from mapping as a hashable, ordered value."""
    return tuple((int(u), tuple(sorted(int(j) for j in row))) for u, row in sorted(receive_from.items()))


@dataclass(frozen=True)
class Decision:
    """One monitor's isolation of ``failed``, on the history ``before`` (ids isolated before it)."""

    failed: int
    time_s: float
    before: tuple[int, ...]
    graph: Graph                               #: every survivor's receive-from row after it (Eq. 32)
    reporters: tuple[int, ...] = ()            #: owners of the indices that convicted it
    stale: tuple[int, ...] = field(default=())  #: peers whose entries were stale or missing
    left: bool = False                         #: a graceful leave of ``failed``, not an isolation

    @property
    def epoch(self) -> int:
        """The epoch it opens (1 for the first isolation)."""
        return len(self.before) + 1

    @property
    def history(self) -> tuple[int, ...]:
        return self.before + (self.failed,)


def rank(d: Decision) -> tuple:
    """The order of two decisions at one epoch on one history: the smaller wins."""
    return (bool(d.stale), round(d.time_s, 9), d.failed, d.graph)


def outcome(d: Decision) -> tuple:
    """What a decision changes: the history it extends, the UAV it isolates and the graph after it."""
    return (d.before, d.failed, d.graph)


class Agreement:
    """The history a monitor follows: its own decisions and the peers' it heard, settled."""

    def __init__(self) -> None:
        self.heard: set[Decision] = set()
        self.history: list[Decision] = []

    @property
    def isolated(self) -> list[int]:
        return [d.failed for d in self.history]

    def offer(self, decisions: Iterable[Decision]) -> Optional[int]:
        """Take ``decisions`` in; returns the first epoch whose graph changed (None: none did; the same
        isolation and graph decided a little earlier by a peer is no change)."""
        new = set(decisions) - self.heard
        if not new:
            return None
        self.heard |= new
        before = [outcome(d) for d in self.history]
        self.history = settle(self.heard)
        after = [outcome(d) for d in self.history]
        for e, (old, now) in enumerate(zip(before, after), start=1):
            if old != now:
                return e
        return None if len(before) == len(after) else min(len(before), len(after)) + 1


def settle(decisions: Iterable[Decision]) -> list[Decision]:
    """The history the rule of the module docstring gives for ``decisions``, in whatever order heard."""
    by_before: dict[tuple[int, ...], list[Decision]] = {}
    for d in decisions:
        by_before.setdefault(d.before, []).append(d)
    history: list[Decision] = []
    ids: tuple[int, ...] = ()
    while ids in by_before:
        best = min(by_before[ids], key=rank)
        history.append(best)
        ids = best.history
    return history
