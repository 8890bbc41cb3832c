"""The detector over a grid of single failures: ``scripts/formation evaluate``.

Every (UAV, failure time) pair of the grid is flown in-process with only that
failure; a case is *correct* when that UAV, and no other, is isolated with a
delay within ``[buffer_s, buffer_s + 2]``.  A failure-free flight of the whole
scenario counts the false alarms.  This is how the README's method table is
made and what the grid tests assert.
"""

from __future__ import annotations

import multiprocessing
from dataclasses import dataclass
from typing import Optional, Sequence

import numpy as np

from formation_core import batch
from formation_core.dynamics import Failure
from formation_core.fdi.isolation import DETECTION_SLACK_S
from formation_core.scenario import Scenario

SLACK_S = DETECTION_SLACK_S  #: allowed delay past buffer_s [s]
TAIL_S = 12.0     #: seconds flown after buffer_s + SLACK_S, to catch a late wrong isolation


@dataclass(frozen=True)
class Case:
    uav: Optional[int]   #: None: the failure-free flight
    time_s: float
    isolated: tuple[tuple[int, float], ...]  #: (uav, time_s) of every isolation
    manifest_s: Optional[float] = None  #: when the failure first shows (freeze: manifest_time()); None: the onset

    @property
    def delay_s(self) -> Optional[float]:
        """Isolation delay of the failed UAV from the onset, None when it was not isolated."""
        return next((t - self.time_s for u, t in self.isolated if u == self.uav), None)

    @property
    def shown_s(self) -> float:
        """When the failure became observable: the onset, or a freeze's :func:`manifest_time`."""
        return self.time_s if self.manifest_s is None else self.manifest_s

    def outcome(self, buffer_s: float) -> str:
        """correct: that UAV alone, at least ``buffer_s`` after the onset and at most ``buffer_s + SLACK_S``
        after the failure showed."""
        if self.uav is None:
            return "correct" if not self.isolated else "false alarm"
        wrong = [u for u, _ in self.isolated if u != self.uav]
        if wrong:
            return "wrong UAV"
        if self.delay_s is None:
            return "missed"
        t = self.time_s + self.delay_s
        ok = t - self.time_s >= buffer_s - 1e-9 and t - self.shown_s <= buffer_s + SLACK_S + 1e-9
        return "correct" if ok else "late"


#: a frozen command shows once the command the healthy UAV would apply differs from it by more than
#: this fraction of the Table 1 limits (0.05 m/s, 0.01 rad/s with the paper's vehicle)
MANIFEST_FRACTION = 0.01


def manifest_time(sc: Scenario, free: "batch.RunRecord", uav: int, onset_s: float) -> Optional[float]:
    """When a ``freeze`` of ``uav`` at ``onset_s`` first shows: the first step from the onset on at which the
    failure-free flight's (saturated) command of that UAV leaves the one frozen at the onset by more than
    :data:`MANIFEST_FRACTION` of the limits.  Before it the frozen UAV flies exactly as a healthy one
    (straight flight, the steady part of a turn), and no monitor can tell them apart.  None: never."""
    from formation_core.dynamics import saturate

    k0 = int(round(onset_s / sc.dt_s))
    r = sc.ids.index(uav)
    cmds = saturate(free.commands[:, r], sc.vehicle)
    frozen = cmds[max(k0 - 1, 0)]
    tol = MANIFEST_FRACTION * np.array([sc.vehicle.v_c_max_m_s, sc.vehicle.omega_c_max_rad_s])
    for k in range(k0, len(cmds) - 1):
        if np.any(np.abs(cmds[k] - frozen) > tol):
            return float(free.times[k])
    return None


def _fly(args: tuple) -> Case:
    sc, uav, t, kind, shown = args
    if uav is None:
        rec = batch.run(sc.with_overrides(failures=[]))
        return Case(None, 0.0, tuple((i.failed, i.time_s) for i in rec.isolations))
    dur = min(sc.duration_s, (t if shown is None else shown) + sc.fdi.buffer_s + SLACK_S + TAIL_S)
    rec = batch.run(sc.with_overrides(failures=[Failure(uav, t, kind)], duration_s=max(dur, t)))
    return Case(uav, t, tuple((i.failed, i.time_s) for i in rec.isolations), shown)


def grid(sc: Scenario, times: Sequence[float], uavs: Optional[Sequence[int]] = None, workers: int = 2,
         failure_free: bool = True, kind: str = "stop") -> list[Case]:
    """Fly every single failure of ``kind`` of ``uavs`` x ``times`` (and the failure-free flight)."""
    shown: dict[tuple[int, float], Optional[float]] = {}
    if kind == "freeze":
        free = batch.run(sc.with_overrides(failures=[], noise_sigma_m=0.0, fdi=False))
        shown = {(u, float(t)): manifest_time(sc, free, u, float(t)) for t in times for u in (uavs or sc.ids)}
    jobs: list[tuple] = [(sc, u, float(t), kind, shown.get((u, float(t)))) for t in times for u in (uavs or sc.ids)]
    if failure_free:
        jobs.append((sc, None, 0.0, kind, None))
    if workers <= 1:
        return [_fly(j) for j in jobs]
    with multiprocessing.get_context("fork").Pool(workers) as pool:
        return pool.map(_fly, jobs, chunksize=1)


def table(rows: dict[str, list[Case]], buffer_s: float) -> str:
    """A Markdown table: one row per configuration."""
    out = ["| configuration | single failures | correct | late | wrong UAV | missed | mean delay [s] | max delay [s] "
           "| false alarms (failure-free) |",
           "|---|---|---|---|---|---|---|---|---|"]
    for name, cases in rows.items():
        singles = [c for c in cases if c.uav is not None]
        free = [c for c in cases if c.uav is None]
        counts = {k: sum(c.outcome(buffer_s) == k for c in singles) for k in ("correct", "late", "wrong UAV", "missed")}
        delays = [c.delay_s for c in singles if c.delay_s is not None]
        alarms = sum(len(c.isolated) for c in free)
        mean = f"{sum(delays) / len(delays):.2f}" if delays else "-"
        mx = f"{max(delays):.2f}" if delays else "-"
        out.append(f"| {name} | {len(singles)} | {counts['correct']} | {counts['late']} | {counts['wrong UAV']} "
                   f"| {counts['missed']} | {mean} | {mx} | {alarms if free else '-'} |")
    return "\n".join(out)
