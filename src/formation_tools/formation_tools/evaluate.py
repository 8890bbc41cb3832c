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

import contextlib
import math
import os
import pickle
import shutil
import signal
import tempfile
import time
import traceback
from dataclasses import dataclass
from typing import Callable, Optional, Sequence

import numpy as np

from formation_core import batch
from formation_core.dynamics import FAILURES, Failure
from formation_core.errors import ConfigError
from formation_core.fdi.isolation import DETECTION_SLACK_S
from formation_core.reference import step_time
from formation_core.scenario import SEED_MAX, Scenario

SLACK_S = DETECTION_SLACK_S  #: allowed delay past buffer_s [s], unless the kind says otherwise
TAIL_S = 12.0     #: seconds flown after buffer_s + slack, to catch a late wrong isolation
#: the kinds a grid can fly (process faults fly as stop)
KIND_ROWS = ("stop", "freeze", "drift", "degraded", "sensor_bias", "radio_loss")


def earliest_s(sc: Scenario, kind: str) -> Optional[float]:
    """The earliest on-time delay of ``kind`` when it is not ``buffer_s``: a radio loss is isolated on the
    deadline of its stream, ``fdi.silence_s`` after its last sample (the step before the onset), not on a
    persistence timer."""
    return round(sc.fdi.silence_s - sc.dt_s, 9) if kind == "radio_loss" else None


def slack_s(kind: str) -> float:
    """How long past ``buffer_s`` a detection of ``kind`` is still on time [s]."""
    own = FAILURES[kind].detect_slack_s
    return SLACK_S if own is None else own


#: the README's grid on the paper scenario: the start, middle and end of each turn, and straight flight
PAPER_TIMES = (30.0, 50.0, 52.0, 54.0, 56.0, 58.0, 85.0, 111.0, 114.0, 117.0, 140.0, 171.0, 175.0)
PAPER_TURNS = ((50.0, 7.5), (110.0, 7.5), (170.0, 7.5))  #: (start, length) [s] of the paper's turns


def latest_time(sc: Scenario) -> float:
    """The latest failure time a grid can score: ``buffer_s + SLACK_S`` of flight must be left after it [s]."""
    return sc.duration_s - sc.fdi.buffer_s - SLACK_S


def check_times(sc: Scenario, times: Sequence[float]) -> None:
    """Refuse a failure time the grid cannot fly or score, naming it and the range allowed (ConfigError)."""
    last = latest_time(sc)
    for t in times:
        if not (math.isfinite(t) and 0.0 <= t <= last):
            raise ConfigError(f"--times: got {t:g}; allowed: failure times from 0 to {last:g} s (the flight's "
                              f"{sc.duration_s:g} s less fdi.buffer_s = {sc.fdi.buffer_s:g} s and {SLACK_S:g} s "
                              f"to score a detection)")


def default_times(sc: Scenario) -> list[float]:
    """The failure times of the grid: the paper's on the paper's turns; on other turns the start, middle
    and end of each turn and the middle of each straight stretch; all with ``buffer_s + SLACK_S`` of
    flight left after them (a later failure could not be scored)."""
    last = latest_time(sc)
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
    earliest_s: Optional[float] = None  #: the earliest delay that is on time; None: buffer_s (see earliest_s())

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
        earliest = buffer_s if self.earliest_s is None else self.earliest_s
        ok = t - self.time_s >= earliest - 1e-9 and t - self.shown_s <= buffer_s + slack_s(self.kind) + 1e-9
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
    """One case flown from the start (what :func:`grid` computes from a shared prefix, bit for bit)."""
    sc, uav, t, kind, shown = args
    if uav is None:
        rec = batch.run(sc.with_overrides(failures=[]))
        return Case(None, 0.0, tuple((i.failed, i.time_s) for i in rec.isolations), flown_s=sc.duration_s)
    dur = _duration(sc, t, kind, shown)
    rec = batch.run(sc.with_overrides(failures=[Failure(uav, t, kind)], duration_s=dur))
    return Case(uav, t, tuple((i.failed, i.time_s) for i in rec.isolations), kind, dur, shown, earliest_s(sc, kind))


def _duration(sc: Scenario, t: float, kind: str, shown: Optional[float]) -> float:
    """How long a case is flown: until ``TAIL_S`` past the latest detection still on time."""
    return max(min(sc.duration_s, (t if shown is None else shown) + sc.fdi.buffer_s + slack_s(kind) + TAIL_S), t)


def first_step(sc: Scenario, t_s: float) -> int:
    """The first step a failure at ``t_s`` acts on (``World.failed_at``: onset at or before the step's time)."""
    k = max(0, int(math.floor(t_s / sc.dt_s)) - 1)
    while step_time(k, sc.dt_s) < t_s:
        k += 1
    return k


def grid(sc: Scenario, times: Sequence[float], uavs: Optional[Sequence[int]] = None, workers: int = 2,
         failure_free: bool = True, kinds: Sequence[str] = ("stop",), free_flights: int = 1,
         progress: Optional[Callable[[int, int], None]] = None) -> list[Case]:
    """Fly every single failure of ``kinds`` x ``uavs`` x ``times`` (each kind at its default VALUE),
    and ``free_flights`` failure-free flights (seeds ``sc.seed + i``) when ``failure_free``.  A ``freeze``
    is judged from when it shows (:func:`manifest_time`, from one noise-free flight without detection).

    The cases share their flight up to their onset: one failure-free flight is flown, and at the first
    step of each failure time a child process is forked from it (at most ``workers`` at once) that
    injects the failure and flies on to the case's end, as :func:`_fly` would from the start (a test
    holds them equal).  The parent flight is the first failure-free flight.  ``progress(done, total)``
    is called as cases finish.  A time outside ``[0, latest_time]`` is refused (:func:`check_times`)."""
    check_times(sc, times)
    shown: dict[tuple[int, float], Optional[float]] = {}
    if "freeze" in kinds:
        free = batch.run(sc.with_overrides(failures=[], noise_sigma_m=0.0, fdi=False))
        shown = {(u, float(t)): manifest_time(sc, free, u, float(t)) for t in times for u in (uavs or sc.ids)}
    jobs: list[tuple] = [(sc, u, float(t), kind, shown.get((u, float(t))) if kind == "freeze" else None)
                         for kind in kinds for t in times for u in (uavs or sc.ids)]
    frees = [(sc.with_overrides(seed=(sc.seed + i) % (SEED_MAX + 1)), None, 0.0, "stop", None)
             for i in range(free_flights)] if failure_free else []
    if workers <= 1 or not hasattr(os, "fork"):
        out = []
        for j in jobs + frees:
            out.append(_fly(j))
            if progress is not None:
                progress(len(out), len(jobs) + len(frees))
        return out
    return _Tree(sc, jobs, frees, workers, progress).fly()


class _Tree:
    """The cases of a grid forked from one failure-free flight (see :func:`grid`)."""

    def __init__(self, sc: Scenario, jobs: list[tuple], frees: list[tuple], workers: int,
                 progress: Optional[Callable[[int, int], None]]):
        self.sc, self.jobs, self.frees, self.workers, self.progress = sc, jobs, frees, workers, progress
        self.starts: dict[int, list[int]] = {}
        for i, (_, _, t, _, _) in enumerate(jobs):
            self.starts.setdefault(first_step(sc, t), []).append(i)
        self.results: dict[int, Case] = {}
        self.running: dict[int, int] = {}  # pid -> index (jobs, then frees)
        self.me: Optional[int] = None       # in a child: the index of its case
        self.end_step = 0
        self.total = len(jobs) + len(frees)

    def fly(self) -> list[Case]:
        self.tmp = tempfile.mkdtemp(prefix="formation-evaluate-")
        try:
            try:
                rec = batch.run(self.sc.with_overrides(failures=[]), at_step=self._at_step)
            except BaseException:
                if self.me is not None:  # a child never returns into the caller's stack
                    try:
                        self._write(self.me, ("error", traceback.format_exc()))
                    finally:
                        os._exit(1)
                raise
            if self.me is not None:
                code = 1
                try:  # whatever happens, a child ends here
                    sc, uav, t, kind, shown = self.jobs[self.me]
                    case = Case(uav, t, tuple((i.failed, i.time_s) for i in rec.isolations), kind,
                                _duration(sc, t, kind, shown), shown, earliest_s(sc, kind))
                    self._write(self.me, ("ok", case))
                    code = 0
                finally:
                    os._exit(code)
            if self.frees:
                self.results[len(self.jobs)] = Case(None, 0.0, tuple((i.failed, i.time_s) for i in rec.isolations),
                                                    flown_s=self.sc.duration_s)
                self._done()
            for i in range(1, len(self.frees)):
                self._spawn(len(self.jobs) + i)
            while self.running:
                self._reap()
            return [self.results[i] for i in range(self.total)]
        finally:
            if self.me is None:
                for pid in self.running:
                    with contextlib.suppress(ProcessLookupError):
                        os.kill(pid, signal.SIGTERM)
                for pid in list(self.running):
                    with contextlib.suppress(ChildProcessError):
                        os.waitpid(pid, 0)
                shutil.rmtree(self.tmp, ignore_errors=True)

    def _at_step(self, k: int, world) -> bool:
        if self.me is not None:
            return k > self.end_step
        for i in self.starts.get(k, ()):
            self._wait_for_slot()
            pid = os.fork()
            if pid == 0:  # the child: this case's failure from this step on, to its end
                self.me, self.running = i, {}
                _, uav, t, kind, shown = self.jobs[i]
                world.inject(Failure(uav, t, kind).modelled())
                self.end_step = int(round(_duration(self.sc, t, kind, shown) / self.sc.dt_s))
                return False
            self.running[pid] = i
        if not self.frees and k > max(self.starts, default=-1):
            return True
        return False

    def _spawn(self, i: int) -> None:
        """A failure-free flight of its own seed, in a child."""
        self._wait_for_slot()
        pid = os.fork()
        if pid == 0:
            self.me, self.running, code = i, {}, 1
            try:
                self._write(i, ("ok", _fly(self.frees[i - len(self.jobs)])))
                code = 0
            except BaseException:
                with contextlib.suppress(BaseException):
                    self._write(i, ("error", traceback.format_exc()))
            finally:
                os._exit(code)
        self.running[pid] = i

    def _write(self, i: int, what: tuple) -> None:
        path = os.path.join(self.tmp, f"{i}.pickle")
        with open(path + ".part", "wb") as f:
            pickle.dump(what, f)
        os.replace(path + ".part", path)

    def _wait_for_slot(self) -> None:
        while len(self.running) >= self.workers:
            self._reap()

    def _reap(self) -> None:
        """Wait for one child to end and take its case (a child that failed fails the grid, naming it)."""
        while True:
            for pid, i in list(self.running.items()):
                done, status = os.waitpid(pid, os.WNOHANG)
                if done:
                    del self.running[pid]
                    path = os.path.join(self.tmp, f"{i}.pickle")
                    job = self.jobs[i] if i < len(self.jobs) else self.frees[i - len(self.jobs)]
                    what = f"UAV {job[1]} {job[3]} at {job[2]:g} s" if job[1] is not None else \
                        f"the failure-free flight of seed {job[0].seed}"
                    if not os.path.exists(path):
                        raise RuntimeError(f"evaluate: the flight of {what} ended without a result "
                                           f"(exit status {status})")
                    with open(path, "rb") as f:
                        kind, value = pickle.load(f)
                    if kind != "ok":
                        raise RuntimeError(f"evaluate: the flight of {what} failed:\n{value}")
                    self.results[i] = value
                    self._done()
                    return
            time.sleep(0.01)

    def _done(self) -> None:
        if self.progress is not None:
            self.progress(len(self.results), self.total)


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
        low = next((c.earliest_s for c in singles if c.earliest_s is not None), buffer_s)
        out.append(f"| {name} | [{low:g}, {buffer_s + slack_s(kind):g}] | {len(singles)} | {counts['correct']} "
                   f"| {counts['late']} | {counts['wrong UAV']} | {counts['missed']} | {mean} | {mx} | - |")
    free = [c for c in cases if c.uav is None]
    if free:
        out.append(f"| failure-free, {sum(c.flown_s for c in free) / len(free):g} s each | | | | | | | | "
                   f"| {false_alarms(free)} |")
    return "\n".join(out)
