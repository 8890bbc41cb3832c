"""The lockstep protocol, ROS-free: step inboxes, each participant's step rule, and the barrier.

In lockstep (docs/design.md, "Information timing") every node computes control step ``k`` only
when all its inputs of that step are in, and the simulator integrates only when every live
participant has answered step ``k``.  This module is the one place that knows who owes what:

- :class:`StepInbox`: inputs by ``(source, step)``, each source's latest, and the sources lost;
- :class:`AgentSteps`: an agent's rule (the odometry of step ``k`` of itself and its neighbours,
  the epoch its monitor held at ``k - 1`` and, for a new epoch, its adjacency row);
- :class:`MonitorSteps`: a monitor's rule (the odometry of step ``k`` of every UAV it observes,
  the index arrays of step ``k - 1`` of every live monitor);
- :class:`Barrier`: the simulator's (and the replay's) side: who still owes step ``k``, and when a
  silent participant is declared lost (its writer's liveliness lapsed for :data:`GONE_GRACE_S`, or
  no answer within a timeout).

Nodes feed them converted messages and publish what they return; time is passed in through an
injected clock, so every rule is unit-tested without ROS or DDS.
"""

from __future__ import annotations

import time
from typing import Callable, Collection, Generic, Hashable, Iterator, Mapping, Optional, Sequence, TypeVar

from formation_core.health import Health
from formation_core.links import LinkModel, LinkReceiver
from formation_core.plausibility import Screen

#: how long a participant's writer must stay not alive before it is declared lost [s] (wall clock)
GONE_GRACE_S = 3.0
#: a step that waits longer than this is reported once, with the participants it waits for [s]
SLOW_STEP_S = 1.0

T = TypeVar("T")

KEPT, OLD, DUPLICATE = "kept", "old", "duplicate"
_ABSENT = object()  #: no input of that source and step (an input may be any value, None too)


class StepInbox(Generic[T]):
    """Inputs by source and control step, and each source's latest (for real-time mode).

    Parameters
    ----------
    health : where old and duplicate inputs are counted (optional)
    label : the counter prefix: ``<label>_history`` for inputs older than the step the node is
        at (a replay of a transient-local history), ``<label>_duplicate`` for a second input of
        one source and step (the first one is kept)
    """

    def __init__(self, health: Optional[Health] = None, label: str = "input"):
        self.health, self.label = health, label
        self.by_step: dict[tuple[Hashable, int], T] = {}
        self.latest: dict[Hashable, tuple[int, T]] = {}
        self.lost: set[Hashable] = set()
        #: step -> how many inputs ``by_step`` holds of it (:meth:`step` answers "not yet" from it at once)
        self._kept: dict[int, int] = {}

    def add(self, source: Hashable, k: int, value: T, next_step: int = 0) -> str:
        """Keep ``value`` of ``source`` at step ``k``.

        Returns
        -------
        ``"kept"``, ``"old"`` (``k < next_step``: not kept by step, but still the source's
        latest when it is its newest) or ``"duplicate"`` (ignored: the first is kept).
        """
        if source not in self.latest or self.latest[source][0] < k:
            # real time holds the newest input whatever step the node is at (zero-order hold: "the
            # latest you have"), a late one included
            self.latest[source] = (k, value)
        if k < next_step:
            self._count("history")
            return OLD
        if (source, k) in self.by_step:
            self._count("duplicate")
            return DUPLICATE
        self.by_step[(source, k)] = value
        self._kept[k] = self._kept.get(k, 0) + 1
        return KEPT

    def add_step(self, k: int, values: Mapping[Hashable, T], next_step: int = 0) -> bool:
        """:meth:`add` of every ``source -> value`` of ``values`` at step ``k``, in their order; True when any was
        kept (the same outcome and counts as one :meth:`add` each: a broadcast's states at once)."""
        latest, by_step = self.latest, self.by_step
        kept = 0
        for source, value in values.items():
            if source not in latest or latest[source][0] < k:
                latest[source] = (k, value)
            if k < next_step:
                self._count("history")
            elif (source, k) in by_step:
                self._count("duplicate")
            else:
                by_step[(source, k)] = value
                kept += 1
        if kept:
            self._kept[k] = self._kept.get(k, 0) + kept
        return kept > 0

    def get(self, source: Hashable, k: int, default: Optional[T] = None) -> Optional[T]:
        """The input of ``source`` at step ``k``, or ``default``."""
        return self.by_step.get((source, k), default)

    def missing(self, sources: Sequence[Hashable], k: int) -> list:
        """The sources among ``sources``, lost ones aside, whose input of step ``k`` has not arrived."""
        return [s for s in sources if s not in self.lost and (s, k) not in self.by_step]

    def step(self, sources: Sequence[Hashable], k: int) -> Optional[dict]:
        """The inputs of step ``k`` of every source not lost (``sources`` distinct), or None while one is missing.
        A pod's monitors ask at every delivery, about 4 times a step each, mostly before the step is complete: when
        fewer inputs of step ``k`` are kept than there are sources not lost, one is missing, and the answer comes
        without a look at any; otherwise one pass, ended at the first missing."""
        by_step, lost = self.by_step, self.lost
        if self._kept.get(k, 0) < len(sources) - len(lost):
            return None
        out = {}
        for s in sources:
            if s not in lost:
                value = by_step.get((s, k), _ABSENT)
                if value is _ABSENT:
                    return None
                out[s] = value
        return out

    def prune(self, next_step: int) -> None:
        """Forget the steps before ``next_step``."""
        for key in [key for key in self.by_step if key[1] < next_step]:
            del self.by_step[key]
        for m in [m for m in self._kept if m < next_step]:
            del self._kept[m]

    def prune_sources(self, floors: dict, default: int) -> None:
        """Forget each source's steps before its floor (``default`` for a source without one)."""
        kept = self._kept
        for key in [key for key in self.by_step if key[1] < floors.get(key[0], default)]:
            del self.by_step[key]
            m = key[1]
            if kept[m] == 1:
                del kept[m]
            else:
                kept[m] -= 1

    def _count(self, what: str) -> None:
        if self.health is not None:
            self.health.count(f"{self.label}_{what}")


class AgentSteps:
    """Agent ``uav``'s lockstep rule over its inputs.

    Step ``k`` is due when the odometry of step ``k`` of every UAV the agent needs is in and, for
    ``k > 0``, the agent knows the epoch its monitor held at the end of step ``k - 1`` (the
    monitor's index array of ``k - 1``) and, when that epoch is newer than its own, the adjacency
    row of that epoch (which it then adopts: the in-process run's timing).  A lost monitor is no
    longer waited for: the agent keeps its current graph.

    Parameters
    ----------
    uav : the agent's UAV (its monitor's inputs are named by it)
    needed : the UAVs whose odometry the agent needs now (changes when a row is adopted)
    epoch : the agent's current epoch
    adopt : ``adopt(epoch, row)`` makes the agent use ``row`` from now on
    health : counters of the node
    screen : the check of every state received (formation_core.plausibility), against the node's step:
        the larger of the step it is at and ``clock_step()`` (real time: the step of its clock, which
        goes on while a starved node falls behind)
    """

    def __init__(self, uav: int, needed: Callable[[], Sequence[int]], epoch: Callable[[], int],
                 adopt: Callable[[int, Sequence[int]], None], health: Optional[Health] = None,
                 link: Optional[LinkReceiver] = None, sources: Optional[Callable[[], Sequence[int]]] = None,
                 leave: Optional[Callable[[], None]] = None, screen: Optional[Screen] = None,
                 clock_step: Callable[[], int] = lambda: 0):
        self.uav, self.needed, self.epoch, self.adopt = uav, needed, epoch, adopt
        self.screen, self.clock_step = screen, clock_step
        self.k = 0
        self.odometry: StepInbox = StepInbox(health, "odom")
        self.monitor_epochs: dict[int, int] = {}  # step -> the epoch of the monitor's index array
        self.monitor_leaving: set[int] = set()    # steps whose index array of the monitor announced the leave
        self.rows: dict[int, list[int]] = {}      # epoch -> receive-from row
        self.monitor_lost = False
        # communication faults (formation_core.links): which sample of each neighbour step k uses,
        # the UAVs known silent (radio lost) and from which step, each source's oldest step still needed
        self.link = link or LinkReceiver(uav, LinkModel())
        self.sources = sources or needed
        self.leave, self.departing = leave, False
        self.silent_from: dict[int, int] = {}
        self.floor: dict[int, int] = {}
        self.picks: dict[int, int] = {}

    def add_silence(self, uav: int, k: int) -> None:
        """UAV ``uav`` sends nothing from step ``k`` on (its radio is lost: the simulator's notice)."""
        self.silent_from[uav] = min(k, self.silent_from.get(uav, k))

    def add_odometry(self, uav: int, k: int, state, failing: Optional[dict] = None) -> bool:
        """Keep UAV ``uav``'s state of step ``k``; False when it is history (older than any step a
        link still needs), a duplicate, or stamped in the future (``screen``: formation_core.plausibility;
        one out of range is kept as the UAV's last good state; the distance to the slot is checked for the
        UAVs the agent needs now only; ``failing``: the screen's verdict on the whole broadcast, when known)."""
        if self.screen is not None:
            state = self.screen.take(uav, k, state, max(self.k, self.clock_step()), far=uav in self.needed(),
                                     failing=failing)
            if state is None:
                return False
        return self.odometry.add(uav, k, state, self.floor.get(uav, self.k)) == KEPT

    def add_monitor_epoch(self, k: int, epoch: int, leaving: bool = False) -> None:
        """The topology epoch of the monitor's index array of step ``k``, and whether it announced
        this UAV's leave (formation_core.leave)."""
        if k >= self.k - 1:
            self.monitor_epochs[k] = epoch
            if leaving and not self.departing:
                self.monitor_leaving.add(k)

    def _floors(self, k: int) -> dict[int, int]:
        """Each source's oldest step a link may still need from step ``k`` on: its pick at ``k`` were it
        silent right after its newest sample received (a silence notice can come after that sample)."""
        out = {}
        for src in self.sources():
            if src == self.uav:
                out[src] = k
                continue
            newest = self.odometry.latest.get(src, (k - 1,))[0]
            until = min(self.silent_from.get(src, newest + 1), newest + 1)
            out[src] = self.link.model.source_step(src, self.uav, k, until)
        return out

    def _silent(self, uav: int, k: int) -> bool:
        return uav in self.silent_from and self.silent_from[uav] <= k

    def add_row(self, epoch: int, row: Sequence[int]) -> None:
        """The receive-from row of ``epoch`` (the monitor's latched adjacency)."""
        self.rows[epoch] = list(row)

    def due(self) -> Iterator[tuple[int, dict]]:
        """Every step whose inputs are complete, in order: ``(k, states)``; the step counts as
        done when the caller takes the next one (or the iteration ends)."""
        while True:
            k = self.k
            if self._silent(self.uav, k):
                return  # its radio is lost: no positioning fix, no neighbour; its autopilot holds
            if k > 0 and not self.monitor_lost and not self.departing:
                epoch = self.monitor_epochs.get(k - 1)
                if epoch is None:
                    return
                if k - 1 in self.monitor_leaving:
                    self.departing = True
                    if self.leave is not None:
                        self.leave()
                elif epoch > self.epoch():
                    if epoch not in self.rows:
                        return
                    self.adopt(epoch, self.rows[epoch])
            needed = self.needed()
            picks = self.link.steps(k, needed, self.silent_from)
            self.picks = picks  # the step of each sample step k uses (its age: formation_core.links)
            states = {}
            for u, m in picks.items():
                value = self.odometry.get(u, m)
                if value is None:
                    return
                states[u] = value
            yield k, states
            self.link.count(k, needed, self.silent_from)
            self.k = k + 1
            self.floor = self._floors(self.k)
            self.odometry.prune_sources(self.floor, self.k)
            self.monitor_epochs.pop(k - 1, None)

    def missing(self) -> list[int]:
        """Real time: the UAVs needed of which no sample has arrived yet (:meth:`realtime_snapshot` waits for them)."""
        latest = self.odometry.latest
        return [u for u in self.needed() if u not in latest]

    def realtime_snapshot(self, keep_steps: int) -> Optional[tuple[int, dict]]:
        """Real time without link faults: ``(k, states)`` for the newest step ``k`` whose odometry of every UAV
        needed has arrived, so that the command is the law on one broadcast and a monitor recomputes it from the
        broadcast of its stamp (fdi/conformance.py); a UAV known silent (radio lost) at its last state.  None
        while a UAV needed has no sample, or when that step is not newer than the last command's (the rest of a
        newer step is on its way: the simulator holds the last command).  When no step of the last
        ``keep_steps`` is complete (a UAV needed sends no more), the newest state of each, at the newest step
        (zero-order hold).  Each UAV's samples of the last ``keep_steps`` are kept, a late one included."""
        if self.missing():
            return None
        needed = self.needed()
        latest = self.odometry.latest
        newest = max(latest[u][0] for u in needed)
        by_step = self.odometry.by_step
        floor = newest - keep_steps + 1
        self.floor = {u: floor for u in needed}
        self.odometry.prune_sources(self.floor, floor)

        def complete(m: int) -> bool:
            return all((u, m) in by_step or self._silent(u, m) for u in needed)

        k = next((m for m in range(newest, floor - 1, -1) if complete(m)), None)
        if k is None:
            k, states = newest, {u: latest[u][1] for u in needed}
        else:
            states = {u: by_step[(u, k)] if (u, k) in by_step else latest[u][1] for u in needed}
        if k < self.k:
            return None
        self.k = k + 1
        return k, states

    def realtime_links(self) -> Optional[tuple[int, dict, dict]]:
        """Real time with delay or loss on (formation_core.links): ``(k, states, sample_times)`` for the step
        of the newest odometry of the UAVs needed, each neighbour's state the sample its link gives at ``k``
        (``D`` steps old, the last one delivered before a lost one), or, when that sample has not arrived
        (it is late), the newest one held before it (zero-order hold, as real time does); None while a UAV
        needed has no sample, or when no newer odometry came since the last command.  The step's deliveries
        are counted, and what no link can need any more is forgotten."""
        needed = self.needed()
        latest = self.odometry.latest
        if any(u not in latest for u in needed):
            return None
        k = max(latest[u][0] for u in needed)
        if k < self.k:
            return None
        picks = self.link.steps(k, needed, self.silent_from)
        states, times = {}, {}
        for u, m in picks.items():
            value = self.odometry.get(u, m)
            if value is None:  # late: the newest sample held before it, else the newest of all
                older = [s for (src, s) in self.odometry.by_step if src == u and s <= m]
                m = max(older) if older else latest[u][0]
                value = self.odometry.get(u, m) if older else latest[u][1]
            states[u], times[u] = value, m
        self.link.count(k, needed, self.silent_from)
        self.k = k + 1
        self.floor = self._floors(self.k)
        self.odometry.prune_sources({u: min(f, latest[u][0]) for u, f in self.floor.items() if u in latest},
                                    self.k)
        return k, states, times

    def waiting_for(self) -> list[tuple[str, int]]:
        """The inputs step ``k`` lacks, as ``(kind, uav)``: kinds ``odom``, ``fdi_index``, ``adjacency``."""
        k = self.k
        picks = self.link.steps(k, self.needed(), self.silent_from)
        out = [("odom", u) for u, m in picks.items() if self.odometry.get(u, m) is None]
        if k > 0 and not self.monitor_lost and not self.departing:
            epoch = self.monitor_epochs.get(k - 1)
            if epoch is None:
                out.append(("fdi_index", self.uav))
            elif epoch > self.epoch() and epoch not in self.rows:
                out.append(("adjacency", self.uav))
        return out


class MonitorSteps:
    """A monitor's lockstep rule: step ``k`` needs the odometry of step ``k`` of every observed UAV
    and, for ``k > 0``, the shared index arrays of step ``k - 1`` of every monitor not lost (its own
    included: it keeps what it shared).

    Parameters
    ----------
    observed : the UAVs whose odometry the monitor needs
    monitors : every monitor whose shared indices it needs
    health : counters of the node
    screen, clock_step : as the agent's; ``out()``: the UAVs out of the formation (isolated or gone),
        whose distance to their slot is not checked
    """

    def __init__(self, observed: Sequence[int], monitors: Sequence[int], health: Optional[Health] = None,
                 own: Optional[int] = None, screen: Optional[Screen] = None,
                 out: Callable[[], Collection[int]] = tuple, clock_step: Callable[[], int] = lambda: 0):
        self.observed, self.monitors, self.own = tuple(observed), tuple(monitors), own
        self.screen, self.out, self.clock_step = screen, out, clock_step
        self.k = 0
        self.odometry: StepInbox = StepInbox(health, "odom")
        self.shared: StepInbox = StepInbox(health, "index")
        self.silent_from: dict[int, int] = {}  # UAV -> the first step it was absent from the broadcast

    def mark_absent(self, uav: int, k: int) -> None:
        """UAV ``uav`` is absent from the broadcast of step ``k`` (its radio is lost: it stays silent)."""
        self.silent_from[uav] = min(k, self.silent_from.get(uav, k))

    def silent(self, uav: int, k: int) -> bool:
        """Is ``uav`` silent at step ``k`` (absent from the broadcast of step ``k`` or before)?"""
        return uav in self.silent_from and self.silent_from[uav] <= k

    def _present(self, k: int) -> Sequence[int]:
        if not self.silent_from:  # the common case, several times a step for every monitor of a pod
            return self.observed
        return [u for u in self.observed if not self.silent(u, k)]

    def _sharing(self, k: int) -> Sequence[int]:
        if not self.silent_from:
            return self.monitors
        return [u for u in self.monitors if not self.silent(u, k)]

    def add_odometry(self, uav: int, k: int, state, failing: Optional[dict] = None) -> bool:
        """Keep UAV ``uav``'s state of step ``k``; False when it is history, a duplicate or stamped in the
        future (``screen``, as the agent's; the distance to the slot is not checked for the UAVs ``out()``
        of the formation: isolated or gone; ``failing`` as the agent's)."""
        if self.screen is not None:
            state = self.screen.take(uav, k, state, max(self.k, self.clock_step()), far=uav not in self.out(),
                                     failing=failing)
            if state is None:
                return False
        return self.odometry.add(uav, k, state, self.k) == KEPT

    def add_broadcast(self, k: int, states: Mapping[int, object], failing: Optional[dict] = None) -> bool:
        """Every observed UAV's state of step ``k`` from one positioning broadcast (UAV -> state): each observed
        UAV absent from it is marked absent (:meth:`mark_absent`), each present one taken as by
        :meth:`add_odometry`; True when any was kept.  When the screen's verdict on the whole broadcast
        (``failing``) names no UAV, the stamp is checked once for all, the same outcome as one by one."""
        observed = self.observed
        present = {u: states[u] for u in observed if u in states}
        if len(present) < len(observed):
            for u in observed:
                if u not in present:
                    self.mark_absent(u, k)
        screen = self.screen
        if screen is not None:
            if failing is None or failing or k > max(self.k, self.clock_step()) + screen.bounds.ahead_steps:
                return any([self.add_odometry(u, k, state, failing) for u, state in present.items()])
            screen.good.update(present)
        return self.odometry.add_step(k, present, self.k)

    def add_shared(self, owner: int, k: int, value) -> bool:
        """Keep ``owner``'s shared indices of step ``k`` (older than ``k - 1`` is history)."""
        return self.shared.add(owner, k, value, self.k - 1) == KEPT

    def lose(self, owner: int) -> bool:
        """Stop waiting for ``owner``'s indices; False when it was lost already."""
        if owner in self.shared.lost:
            return False
        self.shared.lost.add(owner)
        return True

    def due(self) -> Iterator[tuple[int, dict, dict]]:
        """Every step whose inputs are complete, in order: ``(k, states, shared)`` (``shared``:
        owner -> the value of step ``k - 1``, empty at ``k = 0``)."""
        while True:
            k = self.k
            if self.own is not None and self.silent(self.own, k):
                return  # its own radio is lost: it hears nothing and shares nothing
            shared = {}
            if k > 0:  # first: the peers' indices come after the broadcast, so it is what a step waits for
                shared = self.shared.step(self._sharing(k - 1), k - 1)
                if shared is None:
                    return
            states = self.odometry.step(self._present(k), k)
            if states is None:
                return
            yield k, states, shared
            self.k = k + 1
            self.odometry.prune(self.k)
            self.shared.prune(self.k - 1)

    def latest_shared(self, k: int, stale_steps: int) -> tuple[dict, tuple]:
        """Real time at step ``k``: every live monitor's latest shared value, those more than
        ``stale_steps`` behind step ``k - 1`` left out; and the owners left out (stale or missing)."""
        fresh, stale = {}, []
        for owner in self.monitors:
            if owner in self.shared.lost:
                continue
            got = self.shared.latest.get(owner)
            if got is None or got[0] < k - 1 - stale_steps:
                stale.append(owner)
            else:
                fresh[owner] = got[1]
        return fresh, tuple(stale)

    def waiting_for(self) -> list[tuple[str, int]]:
        """The inputs step ``k`` lacks, as ``(kind, uav)``: kinds ``odom`` and ``fdi_index``."""
        k = self.k
        out = [("odom", u) for u in self.odometry.missing(self._present(k), k)]
        if k > 0:
            out += [("fdi_index", u) for u in self.shared.missing(self._sharing(k - 1), k - 1)]
        return out


class Barrier:
    """Who still owes step ``k``, and when a participant is given up.

    A participant is declared lost (and no longer waited for) when its process is gone (the
    liveliness of its answer's writer lapsed, :meth:`writer_gone`, and did not come back within
    ``grace_s``: DDS asserts liveliness from its own thread, and a starved process that misses a
    lease comes back) or, as a backstop for a live but hung process, when it has not answered a
    step within ``timeout_s`` of the step's start.

    Parameters
    ----------
    participants : the names waited for
    timeout_s : wall time a live participant may stay silent on one step [s]
    grace_s : how long a lapse of liveliness must last [s]
    clock : monotonic seconds (injected; ``time.monotonic`` by default)
    health : where late, duplicate and unknown answers are counted (``answer_history``,
        ``answer_duplicate``, ``answer_unknown``)
    """

    def __init__(self, participants: Sequence[str], timeout_s: float, grace_s: float = GONE_GRACE_S,
                 clock: Callable[[], float] = time.monotonic, health: Optional[Health] = None):
        self.participants = tuple(participants)
        self.timeout_s, self.grace_s, self.clock, self.health = timeout_s, grace_s, clock, health
        self.answers = StepInbox(health, "answer")
        self.excused: set[str] = set()  # participants not waited for: their UAV's radio is lost
        self.gone: dict[str, float] = {}  # participant -> since when its writer is not alive
        self.k = 0
        self.started = clock()
        self._slow_reported = False

    @property
    def lost(self) -> set[str]:
        """The participants given up so far."""
        return self.answers.lost

    def answer(self, name: str, k: int) -> bool:
        """``name`` answered step ``k``; False for an unknown name, a late or a duplicate answer."""
        if name not in self.participants:
            if self.health is not None:
                self.health.count("answer_unknown")
            return False
        return self.answers.add(name, k, True, self.k) == KEPT

    def begin(self, k: int) -> None:
        """Start waiting for step ``k`` (its timeout runs from now); forget the answers before it."""
        self.k, self.started, self._slow_reported = k, self.clock(), False
        self.answers.prune(k)

    def owing(self, k: Optional[int] = None) -> list[str]:
        """The participants not lost or excused that have not answered step ``k`` (default: the current one)."""
        return [p for p in self.answers.missing(self.participants, self.k if k is None else k)
                if p not in self.excused]

    def excuse(self, name: str) -> None:
        """Wait no more for ``name``: its UAV's radio is lost (it hears no input, so it cannot answer),
        a fact of the simulation, known at the step it starts, not a participant that went silent."""
        self.excused.add(name)

    def writer_gone(self, name: str) -> None:
        """The liveliness of ``name``'s writer lapsed (or its last writer went away)."""
        self.gone.setdefault(name, self.clock())

    def writer_alive(self, name: str) -> None:
        """``name``'s writer is alive again: the lapse is forgotten."""
        self.gone.pop(name, None)

    def lose(self, name: str) -> bool:
        """Give ``name`` up; False when it was lost already."""
        if name in self.lost:
            return False
        self.lost.add(name)
        return True

    def poll(self) -> list[tuple[str, str]]:
        """Declare lost, and return as ``(name, why)``, every participant owing the current step
        whose writer has been gone for ``grace_s``, or which has been silent past ``timeout_s``."""
        now = self.clock()
        out = []
        for name in self.owing():
            since = self.gone.get(name)
            if since is not None and now - since > self.grace_s:
                why = f"is gone (the liveliness of its writer lapsed {now - since:.1f} s ago) at step {self.k}"
            elif now - self.started > self.timeout_s:
                why = f"did not answer step {self.k} within {self.timeout_s:g} s"
            else:
                continue
            self.lose(name)
            out.append((name, why))
        return out

    def slow(self, after_s: float = SLOW_STEP_S) -> Optional[list[str]]:
        """Once per step, after ``after_s``: the participants the step still waits for; else None."""
        if self._slow_reported or self.clock() - self.started <= after_s:
            return None
        owing = self.owing()
        if not owing:
            return None
        self._slow_reported = True
        return owing

