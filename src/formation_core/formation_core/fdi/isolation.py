"""Persistence over ``T_buffer`` and isolation from the shared index flags (paper Sec. 5).

An index counts only once it has stayed over its threshold for ``T_buffer``
(5 s in the paper).  A UAV ``j`` is isolated when

1. every live index that contains ``j`` has been over its threshold for at
   least ``T_buffer``, and
2. ``j`` is the only member common to those indices that no index under its
   threshold exonerates (the "orthogonal combination" of Eq. 26).

When several UAVs qualify at the same decision, the one whose indices are the
furthest over their thresholds (the largest smallest ratio
``normalised / threshold``) is isolated, the lower id on a tie; the rest wait,
since every timer restarts on the new topology ("the detection logic with the
present connectivity starts to operate directly").
"""

from __future__ import annotations

from typing import Callable, Hashable, Iterable, Optional, Sequence

from formation_core.fdi.indices import IndexEntry

_EPS = 1e-9


#: a detection is on time within ``[T_buffer, T_buffer + DETECTION_SLACK_S]`` of the onset [s]: the
#: criterion of ``scripts/formation evaluate``, and how long a run must go on after an onset before
#: an undetected failure counts as missed
DETECTION_SLACK_S = 2.0

class Persistence:
    """How long each index has been continuously over its threshold (time passed in, never read).

    With a ``bridge_s`` (the conformance index's ``fdi.bridge_s``), a dip under the threshold no longer
    than that does not restart the timer: a residual vector that reverses its direction passes through
    zero for a step or two while the failure goes on (README, "The conformance index")."""

    def __init__(self) -> None:
        self._since: dict[Hashable, float] = {}
        self._last: dict[Hashable, float] = {}

    def update(self, key: Hashable, over: bool, now_s: float, bridge_s: float = 0.0) -> float:
        """Record the flag of ``key`` at ``now_s``; returns the seconds it has been over (0 when under, but
        within ``bridge_s`` of its last step over, when the timer runs on)."""
        if over:
            self._last[key] = now_s
            return now_s - self._since.setdefault(key, now_s)
        start = self._since.get(key)
        if start is None:  # under, and no timer runs (the common case: a monitor updates 30 or more a step)
            return 0.0
        if now_s - self._last[key] <= bridge_s + _EPS:
            return now_s - start
        del self._since[key], self._last[key]  # kept together (update, seed, reset)
        return 0.0

    def update_many(self, keys: Sequence[Hashable], overs: Sequence[bool], now_s: float) -> list[float]:
        """:meth:`update` of each of ``keys`` with its flag (no bridge): the same, without a call for a key under
        its threshold with no timer running (a monitor's ranging flags, about 30 a step, nearly all so)."""
        since = self._since
        return [self.update(key, over, now_s) if over or key in since else 0.0 for key, over in zip(keys, overs)]

    @property
    def running(self) -> bool:
        """Does any timer run (a key over, or within its bridge)?"""
        return bool(self._since)

    def reset(self, keep: Optional[Callable[[Hashable], bool]] = None) -> None:
        """Forget every timer (after a topology change), but those whose key ``keep`` says to keep."""
        for key in [k for k in self._since if keep is None or not keep(k)]:
            del self._since[key]
            self._last.pop(key, None)

    def seed(self, key: Hashable, since_s: float) -> None:
        """Continue the timer of ``key`` from ``since_s`` (a suspect carried over a topology change)."""
        self._since[key] = self._last[key] = since_s


def isolate(entries: Sequence[IndexEntry], buffer_s: float, excluded: Iterable[int] = ()) -> Optional[int]:
    """Decide from the shared ``entries`` of one step (rule in the module docstring).

    Parameters
    ----------
    entries : every live monitor's entries of the step, on the current epoch
    buffer_s : T_buffer [s]: how long every index containing the UAV must have been over
    excluded : UAVs isolated already

    Returns
    -------
    The id of the UAV to isolate now, or None.  Of several candidates, the one furthest over its
    thresholds (the largest smallest ``normalised / threshold``); the others wait.
    """
    excluded = set(excluded)
    exonerated: set[int] = set()
    by_member: dict[int, list[IndexEntry]] = {}  # each UAV's entries, in the order given (O(entries), not O(N entries))
    for e in entries:
        if not e.over:
            exonerated.update(e.members)
        for m in e.members:
            by_member.setdefault(m, []).append(e)
    best: Optional[tuple[float, int]] = None
    for j in sorted(set(by_member) - excluded):
        containing = by_member[j]
        if not all(e.over and e.seconds_over_s >= buffer_s - _EPS for e in containing):
            continue
        common = set(containing[0].members).intersection(*(e.members for e in containing[1:])) - exonerated
        if common != {j}:
            continue
        score = min(e.normalised_m / max(e.threshold_m, _EPS) for e in containing)
        if best is None or score > best[0]:
            best = (score, j)
    return None if best is None else best[1]
