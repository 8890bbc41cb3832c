"""Communication delay, message loss and radio silence on the agents' neighbour links (ROS-free).

The paper assumes every neighbour's information arrives at once; its future work is delay and
loss.  :class:`LinkModel` is the one rule both the in-process run (``formation_core.batch``) and the
agent nodes call, so a lockstep flight still equals ``sim`` (docs/design.md, "Communication
faults"):

- **delay** ``D`` control steps: at its step ``k`` agent ``dst`` receives from neighbour ``src`` the
  sample ``src`` sent at step ``k - D``;
- **loss** ``P``: each delivery (``src``, ``dst``, step ``m``) is dropped with probability ``P``, drawn
  from a hash of ``(seed, src, dst, m)``: per link, independent of the topology, of the order the
  receiver asks in, and of every other random stream (the position noise draws from
  ``numpy.random.default_rng(seed)``);
- **hold**: the receiver uses the last sample delivered (zero-order hold) and counts the loss;
  the sample of step 0 (the start-up exchange) is always delivered, so there is always one;
- **radio silence** (the ``radio_loss`` failure): a source silent from step ``s`` delivers nothing
  from ``s`` on, and the receiver holds its sample of ``s - 1`` (or older, if that one was lost).

The model covers the agents' neighbour odometry only.  The positioning broadcast the monitors
observe and the index arrays they share are not delayed or dropped: every monitor must decide on the
same data to reach the same decision without a vote (docs/design.md, "Monitors hear every UAV's
broadcast"); only a silent UAV disappears from them.
"""

from __future__ import annotations

import hashlib
import math
import struct
from dataclasses import dataclass, field
from typing import Mapping, Optional, Sequence

#: the largest delay a scenario may ask for [steps] (a reader keeps samples this far back; the writers'
#: history is 100 deep: docs/design.md, "Streams are transient local")
MAX_DELAY_STEPS = 50
#: the largest loss probability (P = 1 would never deliver a sample after step 0)
MAX_LOSS = 0.9
_KEY = b"formation-links"


@dataclass(frozen=True)
class LinkModel:
    """Delay ``delay_steps`` [control steps] and loss probability ``loss`` on every neighbour link,
    the losses seeded by ``seed`` (the scenario's seed)."""

    delay_steps: int = 0
    loss: float = 0.0
    seed: int = 1

    def __post_init__(self) -> None:
        if isinstance(self.delay_steps, bool) or not isinstance(self.delay_steps, int) \
                or not 0 <= self.delay_steps <= MAX_DELAY_STEPS:
            raise ValueError(f"links.delay_steps must be an integer from 0 to {MAX_DELAY_STEPS}, "
                             f"got {self.delay_steps!r}")
        if not (isinstance(self.loss, (int, float)) and math.isfinite(self.loss) and 0 <= self.loss <= MAX_LOSS):
            raise ValueError(f"links.loss must be a probability from 0 to {MAX_LOSS}, got {self.loss!r}")

    @property
    def active(self) -> bool:
        """Delay or loss is on (else every neighbour sample of step ``k`` is used at step ``k``)."""
        return self.delay_steps > 0 or self.loss > 0

    def lost(self, src: int, dst: int, m: int) -> bool:
        """Is the delivery of ``src``'s sample of step ``m`` to ``dst`` dropped?  (Step 0 never is.)"""
        if self.loss <= 0 or m <= 0:
            return False
        return uniform(self.seed, src, dst, m) < self.loss

    def source_step(self, src: int, dst: int, k: int, silent_from: Optional[int] = None) -> int:
        """The step of the sample of ``src`` that ``dst`` holds at its step ``k``: the newest step
        ``m <= k - D`` (and before ``silent_from``) whose delivery was not lost, at least 0."""
        m = k - self.delay_steps
        if silent_from is not None:
            m = min(m, silent_from - 1)
        while m > 0 and self.lost(src, dst, m):
            m -= 1
        return max(m, 0)


def uniform(seed: int, src: int, dst: int, m: int) -> float:
    """A number in [0, 1) that depends on ``(seed, src, dst, m)`` only (a keyed hash)."""
    digest = hashlib.blake2b(struct.pack("<4q", seed, src, dst, m), digest_size=8, key=_KEY).digest()
    return int.from_bytes(digest, "little") / 2.0 ** 64


@dataclass
class LinkCounts:
    """What one receiver counted: deliveries lost and taken on its current links, and steps it held a
    silent source's last sample."""

    lost: int = 0
    delivered: int = 0
    silent: int = 0
    by_source: dict[int, int] = field(default_factory=dict)  #: source -> deliveries lost

    def as_dict(self) -> dict:
        """What the summary and ``/diagnostics`` give: ``lost``, ``delivered``, ``silent``."""
        return {"lost": self.lost, "delivered": self.delivered, "silent": self.silent}


class LinkReceiver:
    """Agent ``dst``'s side of its neighbour links: which sample of each neighbour its step ``k`` uses,
    and the counts (what its ``/diagnostics`` reports: ``link_lost``, ``link_delivered``, ``link_silent``)."""

    def __init__(self, dst: int, model: LinkModel):
        self.dst, self.model = dst, model
        self.counts = LinkCounts()

    def steps(self, k: int, sources: Sequence[int], silent_from: Mapping[int, int]) -> dict[int, int]:
        """Source -> the step of its sample used at step ``k`` (own UAV: ``k``); nothing counted."""
        return {src: k if src == self.dst else self.model.source_step(src, self.dst, k, silent_from.get(src))
                for src in sources}

    def count(self, k: int, sources: Sequence[int], silent_from: Mapping[int, int]) -> None:
        """Count step ``k``'s deliveries on the links from ``sources`` (the neighbours used at ``k``)."""
        m = k - self.model.delay_steps
        if m <= 0:
            return
        for src in sources:
            if src == self.dst:
                continue
            s = silent_from.get(src)
            if s is not None and m >= s:
                self.counts.silent += 1
            elif self.model.lost(src, self.dst, m):
                self.counts.lost += 1
                self.counts.by_source[src] = self.counts.by_source.get(src, 0) + 1
            else:
                self.counts.delivered += 1


def separate_ground_truth(noise_sigma_m: float, failure_kinds: Sequence[str]) -> bool:
    """Does the simulator publish ``/uavN/ground_truth`` apart from the odometry?  With noise or a
    ``sensor_bias`` (the odometry is not the truth) and with a ``radio_loss`` (a silent UAV's odometry
    stops; the flight record still needs its true states)."""
    return noise_sigma_m > 0 or RADIO_LOSS in failure_kinds or SENSOR_BIAS in failure_kinds


#: the failure kind of a UAV whose radio is lost (formation_core.dynamics.FAILURE_KINDS)
RADIO_LOSS = "radio_loss"
#: the failure kind of a UAV whose position fix is offset (formation_core.dynamics.SENSOR_BIAS)
SENSOR_BIAS = "sensor_bias"
