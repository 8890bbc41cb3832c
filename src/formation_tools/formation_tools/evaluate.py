"""The detector over a grid of single failures: ``scripts/formation evaluate``.

Every (kind, UAV, failure time) of the grid is flown in-process with only that
failure; a case is *correct* when that UAV, and no other, is isolated with a
delay within ``[buffer_s, buffer_s + slack]`` (slack: the kind's
``detect_slack_s`` in :data:`formation_core.dynamics.FAILURES`, else
:data:`SLACK_S`).  Failure-free flights of the whole scenario (``--free N``,
seeds ``seed, seed + 1, ...``: new noise and new gusts each) count the false
alarms, per flight hour.  This is how the README's tables are made and what the
grid tests assert.
"""

from __future__ import annotations

import multiprocessing
from dataclasses import dataclass
from typing import Optional, Sequence

import numpy as np

from formation_core import batch
from formation_core.dynamics import FAILURES, Failure
from formation_core.fdi.isolation import DETECTION_SLACK_S
from formation_core.scenario import SEED_MAX, Scenario

SLACK_S = DETECTION_SLACK_S  #: allowed delay past buffer_s [s], unless the kind says otherwise
TAIL_S = 12.0     #: seconds flown after buffer_s + slack, to catch a late wrong isolation
#: the kinds a grid can fly (process faults fly as stop)
KIND_ROWS = ("stop", "freeze", "drift", "degraded", "sensor_bias")


def slack_s(kind: str) -> float:
    """How long past ``buffer_s`` a detection of ``kind`` is still on time [s]."""
    own = FAILURES[kind].detect_slack_s
    return SLACK_S if own is None else own


#: the README's grid on the paper scenario: the start, middle and end of each turn, and straight flight
PAPER_TIMES = (30.0, 50.0, 52.0, 54.0, 56.0, 58.0, 85.0, 111.0, 114.0, 117.0, 140.0, 171.0, 175.0)
PAPER_TURNS = ((50.0, 7.5), (110.0, 7.5), (170.0, 7.5))  #: (start, length) [s] of the paper's turns


def default_times(sc: Scenario) -> list[float]:
    """The failure times of the grid: the paper's on the paper's turns; on other turns the start, middle
    and end of each turn and the middle of each straight stretch; all with ``buffer_s + SLACK_S`` of
    flight left after them (a later failure could not be scored)."""
    last = sc.duration_s - sc.fdi.buffer_s - SLACK_S
    turns = [(t.start_s, abs(t.angle_rad) / t.rate_rad_s) for t in sc.turns]
    if all(abs(a - b) < 1e-9 for pair in zip(turns, PAPER_TURNS) for a, b in zip(*pair)) and \
            len(turns) == len(PAPER_TURNS):
        return [t for t in PAPER_TIMES if t <= last]
    times, free_from = [], 0.0
    for start, length in sorted(turns):
        times += [(free_from + start) / 2, start, start + length / 2, start + length]
        free_from = start + length
    times.append((free_from + last) / 2)
    return sorted({round(t, 2) for t in times if 0.0 < t <= last})


@dataclass(frozen=True)
class Case:
    uav: Optional[int]   #: None: a failure-free flight
    time_s: float
    isolated: tuple[tuple[int, float], ...]  #: (uav, time_s) of every isolation
    kind: str = "stop"
    flown_s: float = 0.0  #: how long the flight was [s] (false alarms per hour)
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
        ok = t - self.time_s >= buffer_s - 1e-9 and t - self.shown_s <= buffer_s + slack_s(self.kind) + 1e-9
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
        return Case(None, 0.0, tuple((i.failed, i.time_s) for i in rec.isolations), flown_s=sc.duration_s)
    dur = min(sc.duration_s, (t if shown is None else shown) + sc.fdi.buffer_s + slack_s(kind) + TAIL_S)
    rec = batch.run(sc.with_overrides(failures=[Failure(uav, t, kind)], duration_s=max(dur, t)))
    return Case(uav, t, tuple((i.failed, i.time_s) for i in rec.isolations), kind, max(dur, t), shown)


def grid(sc: Scenario, times: Sequence[float], uavs: Optional[Sequence[int]] = None, workers: int = 2,
         failure_free: bool = True, kinds: Sequence[str] = ("stop",), free_flights: int = 1) -> list[Case]:
    """Fly every single failure of ``kinds`` x ``uavs`` x ``times`` (each kind at its default VALUE),
    and ``free_flights`` failure-free flights (seeds ``sc.seed + i``) when ``failure_free``.  A ``freeze``
    is judged from when it shows (:func:`manifest_time`, from one noise-free flight without detection)."""
    shown: dict[tuple[int, float], Optional[float]] = {}
    if "freeze" in kinds:
        free = batch.run(sc.with_overrides(failures=[], noise_sigma_m=0.0, fdi=False))
        shown = {(u, float(t)): manifest_time(sc, free, u, float(t)) for t in times for u in (uavs or sc.ids)}
    jobs: list[tuple] = [(sc, u, float(t), kind, shown.get((u, float(t))) if kind == "freeze" else None)
                         for kind in kinds for t in times for u in (uavs or sc.ids)]
    if failure_free:
        jobs += [(sc.with_overrides(seed=(sc.seed + i) % (SEED_MAX + 1)), None, 0.0, "stop", None)
                 for i in range(free_flights)]
    if workers <= 1:
        return [_fly(j) for j in jobs]
    with multiprocessing.get_context("fork").Pool(workers) as pool:
        return pool.map(_fly, jobs, chunksize=1)


def _counts(cases: list[Case], buffer_s: float) -> tuple[dict[str, int], str, str]:
    counts = {k: sum(c.outcome(buffer_s) == k for c in cases) for k in ("correct", "late", "wrong UAV", "missed")}
    delays = [c.delay_s for c in cases if c.delay_s is not None]
    mean = f"{sum(delays) / len(delays):.2f}" if delays else "-"
    mx = f"{max(delays):.2f}" if delays else "-"
    return counts, mean, mx


def false_alarms(free: list[Case]) -> str:
    """``k in N flights (x per flight hour)`` of the failure-free flights."""
    alarms = sum(len(c.isolated) for c in free)
    hours = sum(c.flown_s for c in free) / 3600.0
    return f"{alarms} in {len(free)} flights ({alarms / hours:.2f} per flight hour)" if free and hours else "-"


def table(rows: dict[str, list[Case]], buffer_s: float) -> str:
    """A Markdown table: one row per configuration (the ``stop`` grid of the method comparison)."""
    out = ["| configuration | single failures | correct | late | wrong UAV | missed | mean delay [s] | max delay [s] "
           "| false alarms (failure-free) |",
           "|---|---|---|---|---|---|---|---|---|"]
    for name, cases in rows.items():
        singles = [c for c in cases if c.uav is not None]
        free = [c for c in cases if c.uav is None]
        counts, mean, mx = _counts(singles, buffer_s)
        alarms = sum(len(c.isolated) for c in free)
        out.append(f"| {name} | {len(singles)} | {counts['correct']} | {counts['late']} | {counts['wrong UAV']} "
                   f"| {counts['missed']} | {mean} | {mx} | {alarms if free else '-'} |")
    return "\n".join(out)


def kind_table(cases: list[Case], buffer_s: float) -> str:
    """A Markdown table of one condition: one row per failure kind (at its default VALUE), then the
    failure-free flights' false alarms per flight hour."""
    out = ["| kind (VALUE) | on time within [s] | single failures | correct | late | wrong UAV | missed "
           "| mean delay [s] | max delay [s] | false alarms |",
           "|---|---|---|---|---|---|---|---|---|---|"]
    kinds = list(dict.fromkeys(c.kind for c in cases if c.uav is not None))
    for kind in kinds:
        singles = [c for c in cases if c.uav is not None and c.kind == kind]
        spec = FAILURES[kind]
        counts, mean, mx = _counts(singles, buffer_s)
        name = kind if not spec.takes_value else f"{kind} ({spec.default:g} {spec.unit})"
        out.append(f"| {name} | [{buffer_s:g}, {buffer_s + slack_s(kind):g}] | {len(singles)} | {counts['correct']} "
                   f"| {counts['late']} | {counts['wrong UAV']} | {counts['missed']} | {mean} | {mx} | - |")
    free = [c for c in cases if c.uav is None]
    if free:
        out.append(f"| failure-free, {sum(c.flown_s for c in free) / len(free):g} s each | | | | | | | | "
                   f"| {false_alarms(free)} |")
    return "\n".join(out)
