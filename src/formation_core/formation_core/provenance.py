"""Which writer a stream's samples come from, when the middleware does not say (ROS-free).

Every stream of a UAV has one writer by design: ``/uavN/odom`` the simulator, ``/uavN/cmd_vel``
agent ``N``, ``/uavN/fdi/index`` and ``/uavN/adjacency`` monitor ``N``.  A second publisher on
such a topic (a spoofer, a stray ``topic pub``, a second flight on the domain) must not be taken
as truth.  rclpy hands a subscription callback the sample's ``publication_sequence_number`` (the
writer's own counter, 1, 2, 3, ...) but not the writer's GUID, so :class:`WriterFilter` follows
the one writer it accepted first by its counter: a sample is that writer's when its number is the
next one.  While the topic has one publisher, a jump forward is a gap (samples the reader never
took) and is accepted; while it has several, only the exact next number is, and the rest are
foreign.  A sample whose number does not move forward is a replay (a new subscription's
transient-local history) when there is one writer, foreign when there are several.

What it does not do: a writer that copies the accepted writer's counter and sends the next
number first can take over; only DDS Security (not in the PyPI wheels) authenticates writers.
"""

from __future__ import annotations

from typing import Callable, Optional

#: verdicts of :meth:`WriterFilter.admit`
ACCEPTED = "accepted"
FOREIGN = "foreign"
REPLAYED = "replayed"


class WriterFilter:
    """The accepted writer of one subscription, followed by its sequence numbers."""

    __slots__ = ("last", "accepted", "foreign", "replayed", "gaps")

    def __init__(self) -> None:
        self.last: Optional[int] = None  #: the accepted writer's last sequence number
        self.accepted = 0
        self.foreign = 0
        self.replayed = 0
        self.gaps = 0

    def admit(self, seq: Optional[int], writers: Callable[[], int]) -> str:
        """The verdict on a sample numbered ``seq``; ``writers()`` is the topic's publisher count
        now (asked only when the number is not the next one).  ``seq`` None (a middleware that
        does not number samples) is always accepted."""
        if seq is None or self.last is None or seq == self.last + 1:
            return self._accept(seq)
        several = writers() > 1
        if seq > self.last + 1 and not several:
            self.gaps += 1
            return self._accept(seq)
        if several:
            self.foreign += 1
            return FOREIGN
        self.replayed += 1
        return REPLAYED

    def _accept(self, seq: Optional[int]) -> str:
        if seq is not None:
            self.last = seq
        self.accepted += 1
        return ACCEPTED
