"""What a node counts about itself: messages processed, dropped (and why), and a few live values.

A node reports its :class:`Health` on ``/diagnostics`` (the conversion is
``formation_ros.conversions.diagnostics``); the counters themselves are plain
Python, so the inboxes and the lockstep barrier can count into them without ROS.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Callable, Iterable


@dataclass
class Health:
    """Counters of one node: what it processed and what it dropped, and why."""

    name: str
    counters: dict[str, int] = field(default_factory=dict)
    values: dict[str, str] = field(default_factory=dict)
    last_error: str = ""
    warning: str = ""  #: a condition the node wants seen (``/diagnostics`` level WARN), '' when none
    _last_k: int = -1  # the step at the last note_progress()

    def count(self, key: str, n: int = 1) -> None:
        """Add ``n`` to the counter ``key``."""
        self.counters[key] = self.counters.get(key, 0) + n

    def drop(self, reason: str, detail: str) -> None:
        """A message dropped: counted under ``dropped_<reason>``, the last one kept for the report."""
        self.count(f"dropped_{reason}")
        self.last_error = detail

    def dropped(self) -> int:
        """All messages dropped so far, whatever the reason."""
        return sum(v for k, v in self.counters.items() if k.startswith("dropped_"))

    def note_progress(self, k: int, waiting_for: Callable[[], Iterable[str]]) -> None:
        """Lockstep, once per health period: when step ``k`` has not moved since the last call,
        ``waiting_for()`` (the inputs it lacks) goes into the ``waiting_for`` value, else ''."""
        self.values["waiting_for"] = ",".join(waiting_for()) if k > 0 and k == self._last_k else ""
        self._last_k = k

    def summary(self) -> str:
        """One line: 'ok', or how many messages were dropped and the last reason."""
        parts = [self.warning] if self.warning else []
        if self.dropped():
            parts.append(f"dropped {self.dropped()} messages; last: {self.last_error}")
        return "; ".join(parts) or "ok"

    def items(self) -> list[tuple[str, str]]:
        """Every counter and value as sorted ``(key, text)`` pairs."""
        return sorted((k, str(v)) for k, v in {**self.counters, **self.values}.items())
