"""One UAV's failure detection and isolation monitor, ROS-free (paper Sec. 5).

:class:`MonitorCore` is what every ``fdi_monitor`` node and the in-process
simulation call once per control period.  Information timing (docs/design.md):
at step ``k`` a monitor first decides from the entries the monitors shared at
step ``k - 1``, reconnects the graph if it isolated a UAV (Eq. 32), then
computes its own entries of step ``k`` from the odometry of step ``k`` on the
topology now in force, and shares them.  With the conformance index (the
default, ``fdi.local``) it reads only its neighbourhood's entries and decides
only about the UAVs it judges (itself and its receive-from set): every monitor
that judges a UAV holds every entry about it, so they all decide alike.  The
rest of the graph it hears: each monitor shares its own row and the UAVs it
has removed with its entries (fdi/neighbourhood.py).  Otherwise every monitor
decides about every UAV from the entries of all.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from typing import Mapping, NamedTuple, Optional, Sequence

import numpy as np

from formation_core.consensus import Gains
from formation_core.dynamics import VehicleParams
from formation_core.fdi.agreement import Agreement, Decision, freeze_graph
from formation_core.fdi.conformance import FIX_PAIR, Conformance
from formation_core.fdi.indices import METHODS, IndexEntry, index_members, index_sets, paper_index, residual
from formation_core.fdi.isolation import Persistence, isolate
from formation_core.fdi.neighbourhood import TWIN_HOPS, neighbourhood, twin_members
from formation_core.fdi.noise import FLOOR_SIGMAS, NoiseEstimate
from formation_core.fdi.reconnect import default_degrees, reconnect, reconnect_row
from formation_core.fdi.thresholds import ThresholdTable
from formation_core.fdi.twin import FormationTwin, TwinPool, WindEstimate
from formation_core.graph import ReceiveFrom, StabilityReport, copy_receive_from, remove_uav, stability
from formation_core.linearisation import output_point, output_xy
from formation_core.ranging import OffsetPool, Ranges, ranging_round, solver
from formation_core.reference import FormationReference, step_index

#: real time: a peer's shared entries older than this (behind the step before the one decided) are
#: left out of a decision, and the decision says it was taken without them [s]
STALE_AFTER_S = 0.5

#: no ranging evidence: no UAV ranged (MonitorCore._ranging)
_NO_EVIDENCE: tuple = ((), np.zeros(0), None)

#: a suspect is carried over an isolation only when its residual is over this fraction of the sum of those
#: of the suspects it receives from; a dragged UAV's residual is at most 0.366 of the failed one's when the failed
#: one is isolated (every single stop of the paper grid, measured; docs/design.md section 3)
DRAG_RATIO = 0.5


@dataclass(frozen=True)
class FdiConfig:
    """FDI settings of a scenario (the ``fdi`` section)."""

    enabled: bool = True
    method: str = "conformance"
    buffer_s: float = 5.0        #: T_buffer [s]
    detect_range_m: float = 20.0  #: detection range R of Eq. 32 [m]
    horizon_s: float = 0.0       #: the residual's velocity horizon [s], off by default (docs/design.md section 8)
    adaptive_floor: bool = True  #: the floor follows the noise the monitor measures (fdi/noise.py)
    min_survivors: int = 3       #: an isolation must leave at least this many UAVs (survivable())
    #: the measured noise may only raise the floor (real time, where late inputs make errors it does not see;
    #: always so with wind_compensation, where gusts do)
    floor_never_under_calibration: bool = False
    carry_suspects: bool = True  #: suspects apart from the isolated UAV keep prediction and timer (section 3)
    thresholds: ThresholdTable = field(default_factory=lambda: ThresholdTable(model="scheduled"))
    #: a UAV absent from the positioning broadcast this long is isolated as silent (radio loss) [s]
    silence_s: float = 1.0
    #: residual method, for flights in wind (docs/design.md, "Wind"): the twin flies in the wind the
    #: monitor estimates from the broadcast (fdi/twin.py, WindEstimate), and every residual leaves out
    #: the formation's common displacement from the prediction (the median over the UAVs in the graph),
    #: what the estimate's error does to all alike.  Off: the paper's still-air prediction, exactly.
    wind_compensation: bool = False
    #: a UAV whose fix the radio ranges put further than this off its broadcast position for ``buffer_s``
    #: is isolated (formation_core.ranging; a ``sensor_bias``) [m]
    ranging_threshold_m: float = 1.0
    #: conformance method: each UAV's prediction starts from its fix this long ago (fdi/conformance.py) [s]
    window_s: float = 2.0
    #: conformance method: the residual is the mean of each UAV's vectors over this long (fdi/conformance.py) [s]
    smooth_s: float = 0.5
    #: conformance method: a dip under the threshold this short does not restart the T_buffer timer [s]
    bridge_s: float = 0.15
    #: conformance and residual methods: each monitor decides on what its neighbourhood shares, only about the
    #: UAVs it judges, and hears the rest (fdi/neighbourhood.py; docs/design.md, "Local information"); the
    #: residual's twin predicts only those it judges (fdi/twin.py).  Off: every monitor decides about every
    #: UAV from every monitor's entries.  The paper's index is formation-wide.
    local: bool = True

    @property
    def decides_locally(self) -> bool:
        """``local`` in force: the conformance and residual indices (the paper's mixes its members)."""
        return self.local and self.method in ("conformance", "residual")

    def __post_init__(self) -> None:
        if not self.silence_s > 0:
            raise ValueError(f"fdi.silence_s must be > 0, got {self.silence_s!r}")
        if self.method not in METHODS:
            raise ValueError(f"fdi.method must be one of {list(METHODS)}, got {self.method!r}")
        if not self.buffer_s > 0:
            raise ValueError(f"fdi.buffer_s must be > 0, got {self.buffer_s!r}")
        if not (self.horizon_s >= 0 and self.horizon_s < float("inf")):
            raise ValueError(f"fdi.horizon_s must be a finite number >= 0, got {self.horizon_s!r}")
        if isinstance(self.min_survivors, bool) or not isinstance(self.min_survivors, int) or self.min_survivors < 1:
            raise ValueError(f"fdi.min_survivors must be an integer >= 1, got {self.min_survivors!r}")
        if not self.detect_range_m > 0:
            raise ValueError(f"fdi.detect_range_m must be > 0, got {self.detect_range_m!r}")
        if not 0 < self.window_s <= 60:
            raise ValueError(f"fdi.window_s must be in (0, 60] s, got {self.window_s!r}")
        if not 0 <= self.smooth_s <= 60:
            raise ValueError(f"fdi.smooth_s must be in [0, 60] s, got {self.smooth_s!r}")
        if not 0 <= self.bridge_s < self.buffer_s:
            raise ValueError(f"fdi.bridge_s must be in [0, buffer_s = {self.buffer_s!r}) s, got {self.bridge_s!r}")


class _Group(NamedTuple):
    """One index of this step before its threshold: whose (``key``, the UAV its schedule is of), its members,
    its value, and for the conformance index the square root of how many vectors it averages (else None)."""

    key: int
    members: tuple[int, ...]
    value: float
    sqrt_n: Optional[float] = None


@dataclass(frozen=True)
class Isolation:
    """A decision: ``failed`` isolated at ``time_s`` and the graph that follows."""

    failed: int
    time_s: float
    epoch: int
    reporters: tuple[int, ...]          #: owners of the indices that convicted it
    receive_from: dict[int, list[int]]  #: the whole new graph (Eq. 32)
    report: StabilityReport             #: Sec. 4 check of the gains on the new graph
    before: tuple[int, ...] = ()        #: the UAVs isolated before it, in order
    stale: tuple[int, ...] = ()         #: real time: peers whose entries were stale or missing
    #: "indices" (Sec. 5's rule), "silence" (absent past fdi.silence_s) or "ranging" (its fix off the radio
    #: ranges past fdi.ranging_threshold_m: formation_core.ranging)
    cause: str = "indices"

    @property
    def notice(self) -> "FailureNotice":
        """What the monitor announces of this decision."""
        return FailureNotice(failed=self.failed, time_s=self.time_s, epoch=self.epoch, reporters=self.reporters,
                             before=self.before, receive_from=freeze_graph(self.receive_from), stale=self.stale)


@dataclass(frozen=True)
class FailureNotice:
    """An isolation as announced (one ``formation_msgs/FailureReport``)."""

    failed: int
    time_s: float                #: when it was isolated [s]
    epoch: int                   #: the topology epoch it opened
    reporters: tuple[int, ...]   #: owners of the indices that convicted it
    before: tuple[int, ...] = ()                      #: the UAVs isolated before it, in order
    receive_from: tuple = ()                          #: the whole graph after it (agreement.Graph)
    stale: tuple[int, ...] = ()                       #: peers whose entries were stale or missing

    @property
    def decision(self) -> Decision:
        """This notice as a decision to settle (formation_core.fdi.agreement)."""
        return Decision(failed=self.failed, time_s=self.time_s, before=self.before, graph=self.receive_from,
                        reporters=self.reporters, stale=self.stale)


@dataclass(frozen=True)
class AdjacencyRow:
    """What monitor ``uav`` tells its agent of the graph (one latched ``formation_msgs/Adjacency``)."""

    uav: int
    receive_from: tuple[int, ...]  #: the agent's receive-from row N_i
    epoch: int                     #: topology epoch: 0 initially, +1 per isolation
    failed: tuple[int, ...]        #: the UAVs isolated so far, in order
    report: StabilityReport        #: Sec. 4 check of the gains on the whole graph
    time_s: float                  #: when this graph was decided [s]


@dataclass(frozen=True)
class MonitorStep:
    """What a monitor produces in one control period."""

    entries: tuple[IndexEntry, ...]
    epoch: int
    isolation: Optional[Isolation]
    leaving: bool = False            #: this monitor's UAV has announced its leave (from that step on)
    announces: bool = False          #: ... at this very step (its LeaveNotice is sent now)
    left: tuple[int, ...] = ()       #: the UAVs removed at this step after announcing their leave
    #: local information (``fdi.local``): this monitor's own receive-from row after the step, the UAVs it has
    #: removed as (id, left) pairs in order, and those it removed at this step on hearing of them
    row: tuple[int, ...] = ()
    removed: tuple[tuple[int, bool], ...] = ()
    heard: tuple[int, ...] = ()


class MonitorCore:
    """Monitor of UAV ``uav``: its view of the graph, its timers and thresholds.

    Parameters
    ----------
    uav : the monitored UAV's id (the monitor runs beside agent ``uav``)
    receive_from : the initial graph (every monitor starts from the same one)
    reference : the shared formation reference
    config : FDI settings
    vehicle, gains : the vehicle of Eq. 1 and the gains of Eq. 13 (for the prediction and the
        stability re-check after a change)
    dt_s, substeps : control period [s] and physics substeps, as the simulator uses them
    twins : a :class:`TwinPool` to share with other monitors of the same process (optional)
    offsets : a :class:`formation_core.ranging.OffsetPool` to share likewise (optional; default: the one of
        ``twins``, whose monitors' ranging systems are then solved together)
    ranging_every : control steps from one round of radio ranges to the next (``ranging.period_s``): between
        two, the evidence of the last round holds, its timers with it
    """

    def __init__(self, uav: int, receive_from: ReceiveFrom, reference: FormationReference, config: FdiConfig,
                 vehicle: VehicleParams, gains: Gains, dt_s: float, substeps: int,
                 twins: Optional[TwinPool] = None, offsets: Optional[OffsetPool] = None, delay_steps: int = 0,
                 ranging_every: int = 1):
        self.uav = uav
        solver()  # imported now, not at the first step (formation_core.ranging.solver)
        self.rows0 = copy_receive_from(receive_from)
        self.rows = copy_receive_from(receive_from)
        self.k_def = default_degrees(self.rows)
        self.reference = reference
        self.config = config
        self.d_m = vehicle.d_m
        self.gains = gains
        self.twins = twins or TwinPool(reference, gains, vehicle, dt_s, substeps)
        self.offsets = offsets or self.twins.offsets
        self.dt_s = dt_s
        self.twin: Optional[FormationTwin] = None
        self._restart_twin = False
        self.slots0 = {u: reference.slots0[k] for k, u in enumerate(reference.ids)}
        self.epoch = 0
        self.isolated: list[int] = []   #: isolated as failed, in order
        self.left: list[int] = []       #: removed after a graceful leave, in order
        self.removed: list[int] = []    #: both, in order (the history)
        self.persistence = Persistence()  #: the indices' timers, by their members
        self._ranging_timers = Persistence()  #: the ranging evidence's, by UAV
        self.agreement = Agreement()
        self.dt_s = dt_s
        self.held: dict[int, np.ndarray] = {}  #: every UAV's last state seen in the broadcast (zero-order hold)
        self.seen_k: dict[int, int] = {}       #: the step it was last seen at
        self.leave_s: Optional[float] = None   #: when this monitor's UAV leaves (formation_core.leave)
        self.announced = False
        self.noise = NoiseEstimate(config.thresholds.floor_m / FLOOR_SIGMAS)
        self.refused: dict[int, tuple[float, str]] = {}  #: UAV -> (first time, why) of an isolation refused
        self._carry: dict[int, float] = {}  #: suspects carried over the last isolation -> since when over [s]
        #: the ranging evidence of the last step (formation_core.ranging): the UAVs ranged, their fix offsets [m]
        #: (an array) and how long each has been over (None: none is, the common case); :attr:`ranging` as a dict
        self._ranging: tuple = _NO_EVIDENCE
        self.ranging_every = int(ranging_every)
        self._ranging_due: Optional[tuple] = None  #: the inputs of the last step's, until settle_ranging()
        #: conformance method: each judged UAV's obedience to its law (fdi/conformance.py) and this step's vectors
        self.conformance = (Conformance(reference, gains, vehicle, dt_s, substeps, config.window_s,
                                        config.smooth_s, wind=config.wind_compensation, pool=self.twins.predictions,
                                        delay_steps=delay_steps)
                            if config.method == "conformance" else None)
        self._vectors: dict[int, np.ndarray] = {}
        #: fdi.local: the monitors it hears and the UAVs it sees (fdi/neighbourhood.py); None: all of them
        self.local = config.decides_locally
        area = (neighbourhood(uav, self.rows0, self.slots0, config.detect_range_m,
                              TWIN_HOPS if config.method == "residual" else 0) if self.local else None)
        self.hears: tuple[int, ...] = area.hears if area else tuple(u for u in sorted(self.rows0) if u != uav)
        self.sees: tuple[int, ...] = area.sees if area else tuple(sorted(self.rows0))
        self._heard_set = frozenset((*self.hears, uav))
        self._seen_set = frozenset(self.sees)

    @property
    def neighbours(self) -> list[int]:
        """This UAV's current receive-from set (what its ``/uavN/adjacency`` says)."""
        return list(self.rows.get(self.uav, ()))

    def adjacency(self, t_s: float, report: Optional[StabilityReport] = None) -> AdjacencyRow:
        """The row this monitor's agent receives from now, with the graph's stability ``report``
        (computed when not given)."""
        return AdjacencyRow(uav=self.uav, receive_from=tuple(self.neighbours), epoch=self.epoch,
                            failed=tuple(self.isolated), report=report or self.stability(), time_s=t_s)

    def index_sets(self) -> dict[int, tuple[int, ...]]:
        """Owner -> the members of its index on the current graph (Eq. 26, 30, 31: ``{i} U N_i``)."""
        return index_sets(self.rows)

    def stability(self) -> StabilityReport:
        """The Sec. 4 check of the gains on the graph this monitor holds now."""
        rows = self.rows
        if self.local:  # a reported row may still name a UAV removed since
            rows = {u: [j for j in row if j in self.rows] for u, row in self.rows.items()}
        return stability(rows, sorted(rows), self.gains.alpha, self.gains.beta, self.gains.gamma)

    def decide(self, now_s: float, shared: Mapping[int, tuple[int, Sequence[IndexEntry]]],
               states: Mapping[int, np.ndarray], stale: Sequence[int] = ()) -> Optional[Isolation]:
        """Isolate from the entries all monitors shared (owner -> (epoch, entries)) and reconnect;
        ``stale``: the peers left out of ``shared`` as stale or missing (real time)."""
        self.settle_ranging()
        if not self.config.enabled:
            return None
        cause = "indices"
        live: list[IndexEntry] = []
        judged = self._judged()  # the rows do not change before the decision
        silent = self.silent(now_s, judged)
        if silent:
            failed, reporters, cause = silent[0], (), "silence"
        else:
            live = self._live(shared)
            convicting = live if judged is None else [e for e in live if e.members[0] in judged]
            failed = isolate(convicting, self.config.buffer_s, self.removed)
            if failed is not None:
                reporters = tuple(sorted({e.owner for e in convicting if failed in e.members and e.over}))
            else:
                failed, reporters, cause = self._ranging_suspect(judged), (), "ranging"
                if failed is None:
                    return None
        rows = self._reconnected(failed, states)
        why = survivable(rows, self.config.min_survivors)
        if why:
            self.refused.setdefault(failed, (now_s, why))
            return None
        carry = self._carried(live, failed, now_s) if live else {}
        decision = self._remove(failed, now_s, states, reporters=reporters, stale=tuple(sorted(stale)), rows=rows)
        self._carry = carry
        self._seed(carry)
        return Isolation(failed=failed, time_s=now_s, epoch=self.epoch, reporters=reporters,
                         receive_from=copy_receive_from(self.rows), report=self.stability(),
                         before=decision.before, stale=decision.stale, cause=cause)

    def _live(self, shared: Mapping[int, tuple]) -> list[IndexEntry]:
        """The shared entries of the epoch in force, of the monitors still in the graph (``fdi.local``: of
        every monitor heard, whatever its epoch: the epochs count what each has heard of)."""
        if self.local:
            return [e for owner, value in sorted(shared.items()) if owner in self._heard_set
                    and owner not in self.removed for e in value[1]]
        return [e for owner, value in sorted(shared.items())
                if value[0] == self.epoch and owner not in self.removed for e in value[1]]

    def _judged(self) -> Optional[set[int]]:
        """``fdi.local``: the UAVs this monitor decides about, those it judges (itself and its receive-from
        set); None: every UAV."""
        return set(index_members(self.uav, self.rows)) if self.local else None

    def _ranging_suspect(self, judged: Optional[set[int]] = None) -> Optional[int]:
        """The UAV whose fix the ranges have put over ``fdi.ranging_threshold_m`` off for ``T_buffer``, the
        furthest off of several; None when there is none.  Every monitor computes it from the same
        broadcast, so all reach it at the same step without sharing it; with ``fdi.local`` each solves the
        ranges of its own neighbourhood and decides only about the UAVs it judges, so two judges can reach it
        a step or two apart, and the later one hears of it from the first.  ``judged``: :meth:`_judged`, when
        known."""
        ids, offsets, secs = self._ranging
        if secs is None:  # no timer runs: none is due (T_buffer > 0)
            return None
        judged = self._judged() if judged is None and self.local else judged
        due = [(offset, u) for u, offset, s in zip(ids, offsets.tolist(), secs)
               if s >= self.config.buffer_s - 1e-9 and u not in self.removed and (judged is None or u in judged)]
        return max(due)[1] if due else None

    @property
    def ranging(self) -> dict[int, tuple[float, float]]:
        """The ranging evidence of the last step: UAV -> (fix offset [m], seconds over)."""
        ids, offsets, secs = self._ranging
        return dict(zip(ids, zip(offsets.tolist(), secs if secs is not None else [0.0] * len(ids))))

    def update_ranging(self, now_s: float, states: Mapping[int, np.ndarray], ranges: Optional[Ranges]) -> None:
        """This step's ranging evidence: each UAV's fix offset estimated from ``ranges`` against the broadcast
        ``states``, over the UAVs of the graph (formation_core.ranging), and how long it has been over.

        Only its inputs are taken now; the solve waits for :meth:`settle_ranging`.  The evidence of step ``k``
        counts first in the decision of step ``k + 1``, so a node solves it after its answer of step ``k`` is
        out, while the simulator integrates the next step (fdi_monitor), instead of ahead of the answer.
        Whatever needs it settles it first (the next step, :meth:`decide`, :meth:`hear`), in the order it had
        before, so the numbers do not change."""
        self.settle_ranging()
        if ranges is None or not self.config.enabled or self.uav in self.removed:
            self._ranging = _NO_EVIDENCE
            return
        if not ranging_round(step_index(now_s, self.dt_s), self.ranging_every):
            return  # no round of ranges at this step (ranging.period_s): the last round's evidence holds
        if not len(ranges):
            self._ranging = _NO_EVIDENCE
            return
        # asked now, solved at the first take of any monitor sharing the pool: all of a step's at once
        # the UAVs of the graph in the broadcast, in id order (fdi.local: the broadcast is of those it sees)
        members = sorted(u for u in states if u in self.rows and u not in self.removed)
        self._ranging_due = (now_s, self.offsets.ask(ranges, states, members))

    def settle(self) -> None:
        """The work of the last step that its answer (its entries and decision) did not need: the ranging
        evidence (:meth:`settle_ranging`) and, with the conformance index, the next predictions of the pool
        (fdi/conformance.py).  A node calls it once its answer is out; otherwise the next step does it, with
        the same numbers."""
        self.settle_ranging()
        if self.conformance is not None:
            self.conformance.settle()

    def settle_ranging(self) -> None:
        """Solve the ranging evidence :meth:`update_ranging` took the inputs of, if it has not been."""
        due, self._ranging_due = self._ranging_due, None
        if due is None:
            return
        now_s, ask = due
        ids, offsets = self.offsets.take_arrays(ask)
        over = offsets >= self.config.ranging_threshold_m
        timers = self._ranging_timers
        if not timers.running and not over.any():  # the common case: nothing to time, every timer at 0
            self._ranging = (ids, offsets, None)
            return
        self._ranging = (ids, offsets, timers.update_many(ids, over.tolist(), now_s))

    def silent(self, now_s: float, judged: Optional[set[int]] = None) -> list[int]:
        """The UAVs of the graph absent from the broadcast for ``fdi.silence_s`` or more (a deadline on
        each UAV's stream, counted in control steps), lowest id first; ``fdi.local``: of those it judges
        (``judged``: :meth:`_judged`, when known)."""
        k = step_index(now_s, self.dt_s)
        limit = max(1, round(self.config.silence_s / self.dt_s))
        judged = self._judged() if judged is None and self.local else judged
        seen_k = self.seen_k
        return [u for u in sorted(self.rows if judged is None else judged) if u in self.rows and u not in self.removed
                and u in seen_k and k - seen_k[u] >= limit]

    def _reconnected(self, uav: int, states: Mapping[int, np.ndarray]) -> ReceiveFrom:
        """The graph without ``uav``, rewired by Eq. 32 on the positions of the UAVs still in it."""
        positions = {u: np.asarray(s[:2]) for u, s in states.items() if u not in self.removed}
        if not self.local:
            return reconnect(self.rows, uav, self.k_def, positions, self.config.detect_range_m)
        # local: the rows of the UAVs it sees rewired as they will rewire them (their own rows come with their
        # next entries); the others only lose the link
        after = remove_uav(self.rows, uav)
        return {a: (reconnect_row(a, self.rows, uav, self.k_def, positions, self.config.detect_range_m, after)
                    if a in positions else sorted(after[a])) for a in sorted(self.rows) if a != uav}

    def _remove(self, uav: int, now_s: float, states: Mapping[int, np.ndarray], reporters: tuple = (),
                stale: tuple = (), left: bool = False, rows: Optional[ReceiveFrom] = None) -> Decision:
        """Take ``uav`` out of the graph (Eq. 32 rewires it; ``rows``: already rewired) as one decision
        of the history."""
        if rows is None:
            rows = self._reconnected(uav, states)
        decision = Decision(failed=uav, time_s=now_s, before=tuple(self.removed), graph=freeze_graph(rows),
                            reporters=reporters, stale=stale, left=left)
        self.agreement.offer([decision])  # always taken: it extends the history held
        self._follow()
        return decision

    def _carried(self, live: Sequence[IndexEntry], failed: int, now_s: float) -> dict[int, float]:
        """The suspects whose evidence survives the isolation of ``failed`` (docs/design.md section 3):
        every live entry of UAV ``j`` over its threshold, and its residual over :data:`DRAG_RATIO` times the
        sum of those of the UAVs ``j`` receives from that are over too, ``failed`` included (a UAV a failed
        one drags departs from its prediction about a third as fast as the one dragging it).  Their
        prediction and their timers go on across the new graph; every other timer restarts.
        Residual method only (a ``paper`` index mixes its members), and in still air only: DRAG_RATIO was
        measured there, and with ``wind_compensation`` the residuals carry the wind's error too."""
        if self.config.method == "conformance" and self.config.carry_suspects:
            # a UAV that obeys its law is never a suspect, dragged or not: every other one over keeps its timer
            return {j: since for j, (_value, since) in self._over(live, now_s).items() if j != failed}
        if self.config.method != "residual" or not self.config.carry_suspects or self.config.wind_compensation:
            return {}
        over = self._over(live, now_s)
        out = {}
        for j, (value, since) in over.items():
            upstream = [over[n][0] for n in self.rows.get(j, ()) if n in over]
            if j != failed and value > DRAG_RATIO * sum(upstream):
                out[j] = since
        return out

    def _seed(self, carry: Mapping[int, float]) -> None:
        """Continue the timer of every carried suspect still in the graph from when it went over."""
        for j, since in carry.items():
            if j not in self.removed:
                self.persistence.seed((j,), since)

    def _over(self, live: Sequence[IndexEntry], now_s: float) -> dict[int, tuple[float, float]]:
        """UAV -> (its smallest value, since when over) for every UAV all of whose live entries are over."""
        over: dict[int, tuple[float, float]] = {}
        for j in sorted({e.members[0] for e in live} - set(self.removed)):
            mine = [e for e in live if e.members == (j,)]
            if all(e.over for e in mine):
                over[j] = (min(e.normalised_m for e in mine), (now_s - self.dt_s) - min(e.seconds_over_s for e in mine))
        return over

    def _floor(self) -> float:
        """The floor of the thresholds now (fdi/noise.py)."""
        table = self.config.thresholds
        if not self.config.adaptive_floor:
            return table.floor_m
        floor = self.noise.floor_m(table.floor_m)
        # in wind the gusts move the UAVs off the prediction slowly, which the second differences do not
        # see: the measured noise may only raise the floor there (docs/design.md section 9)
        only_raise = self.config.floor_never_under_calibration or self.config.wind_compensation
        return max(floor, table.floor_m) if only_raise else floor

    def noise_values(self) -> dict[str, str]:
        """The noise estimate as health values (``/diagnostics``)."""
        sigma = self.noise.sigma_m
        floor = self._floor()
        return {"noise_sigma_m": "" if sigma is None else f"{sigma:.4f}",
                "noise_calibrated_sigma_m": f"{self.noise.calibrated_sigma_m:.4f}", "noise_floor_m": f"{floor:.4f}"}

    def noise_warning(self) -> str:
        """'' or the warning that the noise observed exceeds what the thresholds were calibrated for."""
        if not self.noise.exceeded:
            return ""
        return (f"position noise {self.noise.sigma_m:.3f} m exceeds the calibrated "
                f"{self.noise.calibrated_sigma_m:.3f} m"
                + ("; the floor follows it" if self.config.adaptive_floor else ""))

    def refused_text(self) -> str:
        """The isolations refused, as one line."""
        return "; ".join(f"UAV {u} at {t:.2f} s: {why}" for u, (t, why) in sorted(self.refused.items()))

    def hear(self, notices: Sequence[FailureNotice]) -> bool:
        """Real time: the peers' announced isolations (formation_core.fdi.agreement); True when the
        history this monitor follows changed (its graph, timers and prediction then restart)."""
        self.settle_ranging()
        if self.agreement.offer(n.decision for n in notices) is None:
            return False
        self._follow()
        self._carry = {}
        self._restart_twin = True
        return True

    def _follow(self) -> None:
        """Take the settled history: its ids, its last graph, its epoch; every timer restarts."""
        history = self.agreement.history
        self.isolated = [d.failed for d in history if not d.left]
        self.left = [d.failed for d in history if d.left]
        self.removed = [d.failed for d in history]
        self.rows = {u: list(row) for u, row in history[-1].graph} if history else copy_receive_from(self.rows0)
        self.epoch = len(history)
        # Evidence that is not the graph's keeps its timer over a change of it (two failures whose evidence
        # shares no index set: each within T_buffer + 2 s): a fix the ranges put off stays off whatever was
        # removed, and so does a UAV that disobeys its law (the conformance index: its law after the change
        # is recomputed on the new graph, and an isolation, a leave, or one heard of in real time changes no
        # UAV's obedience; with the strict rule a failure before a leave was isolated at +9.1 s)
        conformance = self.config.method == "conformance"
        self.persistence.reset(keep=lambda key: conformance and isinstance(key, tuple) and len(key) == 1
                               and key[0] not in self.removed)
        self._ranging_timers.reset(keep=lambda u: u not in self.removed)
        self._ranging = _NO_EVIDENCE

    def entries(self, now_s: float, states: Mapping[int, np.ndarray]) -> tuple[IndexEntry, ...]:
        """This monitor's indices at ``now_s`` on the topology in force."""
        if self.uav in self.removed:
            return ()
        members = index_members(self.uav, self.rows)
        table = self.config.thresholds
        tau = self.reference.manoeuvre_time(now_s, table.settle_s)
        out = []
        judged = members if self.conformance is not None or self.local else sorted(self.rows)  # local: its own
        d_m = self.d_m
        observed = {u: output_xy(states[u], d_m) for u in judged}
        if self.config.method == "paper":
            groups = [_Group(self.uav, members, paper_index(members, states, self.slots0, self.d_m))]
            self.noise.update(step_index(now_s, self.dt_s), observed)
        elif self.config.method == "conformance":
            vectors = self._vectors
            # the noise of one fix, from the fixes themselves (as the paper method), from the first step on, so
            # the floor follows it before any window is full (fdi/conformance.py)
            self.noise.update(step_index(now_s, self.dt_s), observed)
            groups = []
            for j in members:
                if j in vectors:
                    mean, n = self.conformance.smoothed(j)
                    groups.append(_Group(j, (j,), math.hypot(mean[0], mean[1]), math.sqrt(n)))
        else:
            twin = self.twin
            assert twin is not None, "step() resets the twin before the first entries"
            points, vels = twin.output_points(), twin.output_velocities()
            if self.config.wind_compensation:
                points = common_mode_points(points, states, self.d_m)
            self.noise.update(step_index(now_s, self.dt_s), {u: np.subtract(observed[u], points[u]) for u in observed
                                                             if u in points})
            h = self.config.horizon_s
            # fdi.local: a UAV an Eq. 32 link made a member this step is predicted from the next (its restart)
            groups = [_Group(j, (j,), residual(states[j], points[j], self.d_m, vels[j], h)) for j in members
                      if j in points]
        floor = self._floor()
        for key, mem, value, sqrt_n in groups:
            normalised = value / len(mem)  # Eq. 27
            state = states[key]
            if sqrt_n is not None:  # conformance: no schedule, the noise of two fixes averaged over ``n`` steps
                thr = FIX_PAIR * floor / sqrt_n
            else:
                thr = table.with_floor(table.threshold(key, tau, float(state[2]), float(state[3])), floor)
            over = normalised >= thr
            secs = self.persistence.update(mem, over, now_s, self.config.bridge_s if sqrt_n is not None else 0.0)
            out.append(IndexEntry(owner=self.uav, members=mem, value_m=value, normalised_m=normalised,
                                  threshold_m=thr, over=over, seconds_over_s=secs))
        return tuple(out)

    def step(self, now_s: float, states: Mapping[int, np.ndarray],
             shared: Mapping[int, tuple[int, Sequence[IndexEntry]]], stale: Sequence[int] = (),
             leaving: Sequence[int] = (), ranges: Optional[Ranges] = None,
             flown: Optional[Mapping[int, int]] = None) -> MonitorStep:
        """One control period: remove the UAVs whose monitors announced a leave at the last period
        (``leaving``), else decide from last period's shared entries; then compute this period's.

        ``states`` are the UAVs in this period's broadcast; a UAV absent from it (a silent one) is
        held at its last state seen, and isolated once absent for ``fdi.silence_s``.  ``shared``: owner ->
        (epoch, entries[, row, removed]) of the last period (the last two with ``fdi.local``: the owner's own
        receive-from row and the UAVs it has removed, :class:`MonitorStep`).  With ``fdi.local`` only the
        states of the UAVs it sees and the arrays of the monitors it hears count (given more, it leaves the
        rest out, so the in-process run, which hands every monitor everything, computes what a node does).
        ``flown``: UAV -> the step of the agent command it flew over the last period, as the broadcast reports it
        (real time, where a late command leaves the one before it in force: fdi/conformance.py, and the residual
        index's twin, fdi/twin.py); None or a UAV left out: the step before, as in lockstep."""
        self.settle_ranging()  # the last step's evidence, if its node has not solved it since (update_ranging)
        k = step_index(now_s, self.dt_s)
        heard: tuple[int, ...] = ()
        if self.local:
            if not self._seen_set.issuperset(states):  # the same mapping when it holds no more (OffsetPool)
                states = {u: x for u, x in states.items() if u in self._seen_set}
            shared = {o: v for o, v in shared.items() if o in self._heard_set}
            leaving = [u for u in leaving if u in self._heard_set]
            heard = self._hear(now_s, shared, states)
        self.held.update(states)
        self.seen_k.update(dict.fromkeys(states, k))
        if len(states) < len(self.held):
            states = dict(self.held)
        agents_rows = self.rows  # the graph the agents command on at this step (they adopt a new one at k + 1)
        left = tuple(u for u in sorted(set(leaving)) if u not in self.removed)
        # the conformance index: a leave changes no UAV's obedience to its law, so every suspect over its
        # threshold keeps its timer over it, in a monitor that newly judges it too (as over an isolation)
        carry = (self._carried(self._live(shared), left[0], now_s)
                 if left and self.config.enabled and self.config.method == "conformance" else {})
        for u in left:
            self._remove(u, now_s, states, left=True)
        self._seed(carry)
        isolation = None if left else self.decide(now_s, shared, states, stale)
        if self.config.method == "residual":
            # The agents adopt a new graph one step after the decision (docs/design.md, information
            # timing), so the prediction restarts on it one step later too, from that step's odometry.
            if self.twin is None or self._restart_twin:
                wind = None
                if self.config.wind_compensation:
                    wind = self.twin.wind if self.twin is not None else WindEstimate(self.dt_s)
                start = dict(states)
                if self._carry and self.twin is not None:
                    self.twin.advance_to(now_s, states, flown)
                    start.update({j: self.twin.state(j).copy() for j in self._carry
                                  if j in self.rows and j in self.twin.order})
                self._carry = {}
                # fdi.local: the UAVs it judges and those they receive from; beyond, the broadcast (fdi/twin.py)
                members = twin_members(self.uav, self.rows) if self.local else None
                self.twin = self.twins.get(now_s, start, self.rows, wind, members)
                self._restart_twin = False
                self.noise.restart()
            else:
                self.twin.advance_to(now_s, states, flown)
            # fdi.local: a removal heard from a peer changes the graph as one of its own does, and so does a
            # member's row that its own monitor rewired later (in real time a judge may decide a step or two after
            # another): the twin restarts on the rows in force at the next step
            rewired = bool(self.twin.rows) and self.twin.rows_of(self.rows) != self.twin.rows
            self._restart_twin = isolation is not None or bool(left) or bool(heard) or rewired
        elif self.conformance is not None:
            self._carry = {}
            judged = () if self.uav in self.removed else index_members(self.uav, self.rows)
            self._vectors = self.conformance.step(k, now_s, states, agents_rows, judged, flown)
        announces = (self.leave_s is not None and not self.announced and now_s >= self.leave_s
                     and self.uav not in self.removed)
        self.announced = self.announced or announces
        # the flag stays on in every later index array: a real-time peer that missed one still sees it
        entries = self.entries(now_s, states)
        self.update_ranging(now_s, states, ranges)
        if self.local:
            self._widen_sees()
        return MonitorStep(entries=entries, epoch=self.epoch, isolation=isolation,
                           leaving=self.announced, announces=announces, left=left,
                           row=tuple(self.neighbours) if self.local else (),
                           removed=self.removals() if self.local else (), heard=heard)

    def _widen_sees(self) -> None:
        """``fdi.local``: see from the next step on every UAV the rows of the UAVs it judges (with the residual
        index, of its twin's members) name.  An Eq. 32 link joins a UAV to one within ``R`` of it, which can be
        further from this monitor than the initial neighbourhood reaches (2 R): a judged UAV's new neighbour
        unseen, its law could not be recomputed and it went unjudged, and a twin left it out of its member's
        law (docs/design.md, "Local information").  It only grows."""
        members = twin_members(self.uav, self.rows) if self.config.method == "residual" else \
            index_members(self.uav, self.rows)
        need = {n for j in members for n in self.rows.get(j, ())}
        if not need <= self._seen_set:
            self._seen_set = self._seen_set | need
            self.sees = tuple(sorted(self._seen_set))

    def removals(self) -> tuple[tuple[int, bool], ...]:
        """The UAVs this monitor has removed, in order, each with whether it left (else it was isolated)."""
        return tuple((d.failed, d.left) for d in self.agreement.history)

    def _hear(self, now_s: float, shared: Mapping[int, tuple], states: Mapping[int, np.ndarray]) -> tuple[int, ...]:
        """``fdi.local``: take the rows the monitors heard share as theirs, then remove every UAV one of them
        has removed that this one has not (Eq. 32 rewires its own row if it received from it): in owner
        order, each owner's in its order.  Returns those removed."""
        heard = [(uav, bool(left)) for owner, value in sorted(shared.items()) if owner != self.uav and len(value) >= 4
                 for uav, left in value[3] if uav not in self.removed and uav in self.rows]
        for owner, value in sorted(shared.items()):
            if owner != self.uav and len(value) > 3 and owner in self.rows and owner not in self.removed:
                self.rows[owner] = list(value[2])
        out: list[int] = []
        for uav, left in heard:
            if uav not in self.removed and uav in self.rows:
                # the residual index: no suspect is carried over an isolation heard of (docs/design.md, "The residual
                # index's twin, local": carried here, a UAV the failed one dragged was isolated after it)
                self._remove(uav, now_s, states, left=left)
                out.append(uav)
        return tuple(out)


def common_mode_points(points: Mapping[int, np.ndarray], states: Mapping[int, np.ndarray],
                       d_m: float) -> dict[int, np.ndarray]:
    """The predicted output points moved by the formation's common displacement from them: the
    component-wise median over every UAV of the prediction of (observed - predicted).  A uniform
    wind displaces every UAV of the formation alike; a failure displaces one (and drags its
    neighbours less), which the median leaves out (docs/design.md, "Wind")."""
    order = [u for u in points if u in states]
    offset = np.median(np.array([output_point(states[u], d_m)[0] - points[u] for u in order]), axis=0)
    return {u: p + offset for u, p in points.items()}


def survivable(rows: ReceiveFrom, min_survivors: int) -> str:
    """'' when the graph ``rows`` left by an isolation is still a formation, at least ``min_survivors``
    UAVs; else why not.  A spanning tree is not required: 6 of the 30 graphs two failures of the paper
    scenario lead to have none (``scripts/formation gains``), and refusing the second isolation would
    keep a failed UAV in the graph; ``beta`` keeps those graphs stable (docs/design.md section 9)."""
    if len(rows) < min_survivors:
        return f"it would leave {len(rows)} UAVs, fewer than fdi.min_survivors = {min_survivors}"
    return ""
