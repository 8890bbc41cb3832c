"""The ``conformance`` index: does each UAV obey the control law it is known to run? (ROS-free)

Every agent's command of step ``k`` is a function of the broadcast of step ``k`` alone: the
consensus law of Eq. 13 through the linearisation of Eq. 5 and 6, on its own state and on those of
its receive-from set ``N_j`` in the graph in force (docs/design.md, "Information timing").  A
monitor that hears the same broadcast can therefore recompute it.  Flying the vehicle model of
Eq. 1 from the state UAV ``j`` broadcast ``W`` steps ago under the commands recomputed since gives
where ``j`` is now if its vehicle did what its agent asked; the distance of its observed output
point (Eq. 3) from that prediction is ``j``'s residual (a parity check, docs/design.md section 11):

- a healthy UAV obeys: the residual is the noise of the two fixes (``sqrt(2) sigma`` per axis) in
  every manoeuvre, with no threshold schedule, whatever its neighbours do (a UAV a failed one drags
  obeys the law on the failed one's true state, so it is not a suspect);
- a failed vehicle does not: a ``stop`` or a ``degraded`` one departs by about ``(1 - share) v W``
  within the window, a ``drift`` by its bias, a ``freeze`` once the law leaves the frozen command;
- the information is local: ``j``'s residual needs the states of ``j`` and of ``N_j``, so a monitor
  whose index covers ``{i} U N_i`` needs its 2-hop neighbourhood, never the whole formation.

Wind moves every vehicle alike and only kinematically (Eq. 1 with wind: it adds to the ground
velocity and changes no heading, speed or turn rate), so the still-air prediction is off by the
air's displacement over the window, the same for every UAV.  With ``fdi.wind_compensation`` it is
left out: each UAV in view gives it as its displacement over the window minus what its own air
velocity ``v [cos psi, sin psi]`` accounts for (trapezoidal rule), and the component-wise median
over them is subtracted (a failed UAV still obeys Eq. 1, and the median bounds a wrong broadcast).
"In view" is the judged UAVs and their receive-from sets, the same 2-hop neighbourhood.
"""

from __future__ import annotations

import math
from collections import deque
from functools import partial
from typing import Mapping, NamedTuple, Optional, Sequence

import numpy as np

from formation_core.consensus import Gains, agent_command, laws_together
from formation_core.dynamics import VehicleParams, rk4_steps
from formation_core.fdi.thresholds import wrap_angle
from formation_core.graph import ReceiveFrom
from formation_core.linearisation import output_xy
from formation_core.reference import FormationReference, step_time
from formation_core.wind import air_displacement

#: the residual differences two fixes: its noise is sqrt(2) times the position noise per axis
FIX_PAIR = math.sqrt(2.0)

#: real time: a UAV reported flying an agent command of a step older than this (or none) is predicted under the
#: command its law asks at the step before, so its departure shows: a command that old is no longer the law's
#: (the staleness bound of the shared entries, formation_core.fdi.monitor.STALE_AFTER_S) [s]
COMMAND_AGE_S = 0.5


def command_age_steps(dt_s: float) -> int:
    """:data:`COMMAND_AGE_S` in control steps of ``dt_s`` (at least one)."""
    return max(1, int(round(COMMAND_AGE_S / dt_s)))


class Conformance:
    """One monitor's predictions of the UAVs it judges, each flown from its fix ``W`` steps ago.

    Parameters
    ----------
    reference, gains, vehicle : the shared reference, the gains of Eq. 13 and the vehicle of Eq. 1
    dt_s, substeps : the control period and the physics substeps, as the simulator integrates
    window_s : ``W`` in seconds (``fdi.window_s``)
    wind : leave the air's displacement out (``fdi.wind_compensation``)
    pool : a :class:`PredictionPool` shared by the monitors of one process (optional)
    """

    def __init__(self, reference: FormationReference, gains: Gains, vehicle: VehicleParams, dt_s: float,
                 substeps: int, window_s: float, smooth_s: float = 0.0, wind: bool = False,
                 pool: Optional["PredictionPool"] = None, delay_steps: int = 0):
        self.pool = pool or PredictionPool()
        #: the agents' neighbour information is this many steps old (links.delay_steps, a known latency):
        #: their commands are recomputed on the broadcast of then (a lost sample, random, is not known)
        self.delay = int(delay_steps)
        #: real time: the oldest command a UAV may be reported flying that is still its law's, in steps
        self.max_age = command_age_steps(dt_s)
        #: (step, states) of the last D + 1 steps, and as many more as a command flown may be old
        self._history: deque = deque(maxlen=self.delay + 1 + self.max_age)
        #: UAV -> (row, seen, fix) of the prediction asked for it last step (to ask again under the command flown)
        self._asks: dict[int, tuple] = {}
        #: the residual is the mean of the last ``smooth`` vectors: the noise of independent fixes averages
        #: down by ``sqrt(smooth)``, a failure's departure (slow against a period) does not
        self.smooth = max(1, int(round(smooth_s / dt_s)))
        self._recent: dict[int, _Recent] = {}
        self.reference, self.gains, self.vehicle = reference, gains, vehicle
        self.dt_s, self.substeps = dt_s, substeps
        self.window = max(1, int(round(window_s / dt_s)))
        self.wind = wind
        #: UAV -> (a, 5) predictions started at the last ``a`` steps, oldest first (ages a .. 1)
        self._tracks: dict[int, np.ndarray] = {}
        self._keys: dict[int, tuple] = {}  #: UAV -> the key of its predictions asked of the pool last step
        self._valid: dict[int, deque] = {}  #: UAV -> per prediction, oldest first: started on a fix seen
        self._held: Mapping[int, np.ndarray] = {}  #: the last broadcast seen
        self._k: Optional[int] = None
        #: UAV -> the last ``W + 1`` (step, fix, accumulated air displacement) of every UAV in view
        self._fixes: dict[int, deque] = {}
        #: UAV -> (track, command) of what it asked of the pool last step, to fly alone should the pool have
        #: dropped it (real time: this monitor came back later than the pool keeps a step)
        self._mine: dict[int, tuple] = {}

    def step(self, k: int, t_s: float, states: Mapping[int, np.ndarray], rows: ReceiveFrom,
             judged: Sequence[int], flown: Optional[Mapping[int, int]] = None) -> dict[int, np.ndarray]:
        """Take the broadcast ``states`` of step ``k``: return each judged UAV's residual vector now (observed
        minus predicted output point, [m]; a UAV judged for less than ``W`` steps has none yet: a shorter
        window would show a failure smaller and exonerate it), then start its prediction
        from this fix and fly every prediction one period under the command its agent computes now on
        ``rows`` (the graph the agents use at this step).  :meth:`smoothed` gives their means.

        Real time: steps this monitor did not see (it was late, and takes the newest broadcast) are flown
        on the commands recomputed from the states interpolated between the broadcasts around them, and a
        prediction started in one is never judged.  A gap of a whole window or more starts every
        prediction again.  ``flown``: UAV -> the step of the agent command it flew over the last period (the
        broadcast's ``command_stamp_s``): in real time a late command leaves the one before it in force, and
        each prediction is flown under the command its agent computed at that step, recomputed from this
        monitor's broadcast of then (:meth:`_fly_as_flown`); in lockstep it is always ``k - 1``."""
        if self._k is not None and k > self._k + 1:
            if k - self._k >= self.window:
                self._keys = {}
            else:
                last = self._k
                for m in range(last + 1, k):
                    between = interpolate(self._held, states, (m - last) / (k - last))
                    self._advance(m, step_time(m, self.dt_s), between, rows, list(self._keys), seen=False)
        elif self._k is not None and k != self._k + 1:
            self._keys = {}
            self._history.clear()
        self._held = states
        if flown and self._keys:
            self._fly_as_flown(k, flown)
        return self._advance(k, t_s, states, rows, judged)

    def _fly_as_flown(self, k: int, flown: Mapping[int, int]) -> None:
        """Ask again, under the command flown, each prediction of the last period whose UAV flew an older
        command of its agent than that of the last step (real time: its agent's command came late), when that
        command is at most ``COMMAND_AGE_S`` old and this monitor holds the broadcast it was computed on.  A
        UAV that flew none of its agent's, or one older, keeps the prediction under what its law asked."""
        last = k - 1
        for j, key in list(self._keys.items()):
            m = flown.get(j)
            ask = self._asks.get(j)
            if m is None or m == last or not 0 < last - m <= self.max_age or ask is None:
                continue
            row, seen, fix = ask
            at_m = next((st for s, st in self._history if s == m), None)
            if at_m is None or j not in at_m or any(u not in at_m for u in row):
                continue
            m_then, then = self._then(m, at_m)
            needed = self._inputs(j, row, at_m, then)
            again = (key[0], last, self.window, row, seen, m_then, needed.tobytes(), m)
            self._keys[j] = again
            times = {u: step_time(m_then, self.dt_s) for u in row} if m_then != m else None
            mine = self._mine[j] = (partial(restarted, self._tracks.get(j), fix, self.window),
                                    Law(step_time(m, self.dt_s), (j, *row), needed, times))
            if not self.pool.has(again):
                self.pool.ask(last, again, *mine, continues=self._tracks.get(j))

    def _then(self, m: int, at_m: Mapping[int, np.ndarray]) -> tuple[int, Mapping[int, np.ndarray]]:
        """The step of the neighbours' states an agent commands on at step ``m`` (``links.delay_steps`` older;
        at the start, the first step, as the agents: links.LinkModel.source_step without its losses) and the
        broadcast of that step (``at_m``, the broadcast of ``m``, when this monitor does not hold it)."""
        target = max(m - self.delay, 0)
        return next(((s, st) for s, st in self._history if s >= target), (m, at_m))

    @staticmethod
    def _inputs(j: int, row: tuple, at_m: Mapping[int, np.ndarray], then: Mapping[int, np.ndarray]) -> np.ndarray:
        """The states ``j``'s agent commands on: its own of the step (``at_m``), its neighbours' of ``then``."""
        return np.array([at_m[j], *(then.get(u, at_m[u]) for u in row)], dtype=float)

    def _advance(self, k: int, t_s: float, states: Mapping[int, np.ndarray], rows: ReceiveFrom,
                 judged: Sequence[int], seen: bool = True) -> dict[int, np.ndarray]:
        """One step; not ``seen``: a step between two broadcasts, on interpolated states, judging nothing."""
        self._k = k
        self._tracks = {j: self.pool.get(key, self, self._mine[j]) for j, key in self._keys.items()}
        judged = [j for j in judged if j in states and all(n in states for n in rows.get(j, ()))]
        out: dict[int, np.ndarray] = {}
        if seen:
            # the UAVs a residual needs, and no other (2-hop information): the air's displacement is theirs too
            air = None
            if self.wind:
                view = sorted({*judged, *(n for j in judged for n in rows.get(j, ()))})
                self._take_fixes(k, {u: states[u] for u in view})
                air = self._air(k)
            d = self.vehicle.d_m
            for j in judged:
                track = self._tracks.get(j)
                if track is not None and len(track) == self.window and self._valid[j][0]:
                    (ox, oy), (px, py) = output_xy(states[j], d), output_xy(track[0], d)
                    vec = np.array((ox - px, oy - py))  # output_point's, to the bit
                    if air is not None:
                        vec = vec - air(k - len(track))
                    out[j] = vec
            for j in list(self._recent):
                if j not in out:
                    del self._recent[j]
            for j, vec in out.items():
                ring = self._recent.get(j)
                if ring is None:
                    ring = self._recent[j] = _Recent(self.smooth)
                ring.add(k, float(vec[0]), float(vec[1]))
        # the next predictions are a function of the last ones and of this broadcast: a pool shares them,
        # and flies all it was asked for at once when the next step first needs them
        keys, valid, asks, mine = {}, {}, {}, {}
        self._history.append((k, states))
        m, then = self._then(k, states)
        for j in judged:
            row = tuple(sorted(rows.get(j, ())))
            needed = self._inputs(j, row, states, then)
            flags = self._valid.get(j) if j in self._tracks else None
            if flags is None:
                flags = deque(maxlen=self.window)  # the last W flags, appended in place (no copy a step)
            flags.append(seen)
            valid[j] = flags
            asks[j] = (row, seen, states[j])
            previous = self._tracks.get(j)
            key = keys[j] = (id(previous), k, self.window, row, seen, m, needed.tobytes())
            times = {u: step_time(m, self.dt_s) for u in row} if m != k else None
            # made when the pool flies them, which a node does once its answer is out (settle): the laws of
            # a step all in one call (law_commands)
            mine[j] = (partial(restarted, previous, states[j], self.window), Law(t_s, (j, *row), needed, times))
            if not self.pool.has(key):
                self.pool.ask(k, key, *mine[j], continues=previous)
        self._keys, self._valid, self._asks, self._mine = keys, valid, asks, mine
        return out

    def smoothed(self, j: int) -> tuple[tuple[float, float], int]:
        """The mean of ``j``'s last residual vectors (up to ``smooth``) and how many were averaged."""
        ring = self._recent[j]
        n = len(ring.xs)
        return (sum(ring.xs) / n, sum(ring.ys) / n), n  # summed in order, as the vectors' components

    def settle(self) -> None:
        """Fly the predictions asked of the pool this step, if no monitor of the pool has (the next step flies
        them otherwise): a node calls it once its answer is out (formation_core.fdi.monitor.MonitorCore.settle)."""
        self.pool.fly_asked(self)

    def commands(self, laws: Sequence["Law"]) -> np.ndarray:
        """The commands (n, 2) of ``laws``, as their agents compute them (Eq. 5, 6, 13, saturated as the vehicle
        applies them): those without delayed samples in one call of
        :func:`formation_core.consensus.law_commands` per time, the others one by one
        (:func:`formation_core.consensus.agent_command`); the same numbers either way."""
        out = np.empty((len(laws), 2))
        together, batched = [], []
        for i, law in enumerate(laws):
            if law.sample_times is None:
                together.append(i)
                batched.append(law[:3])
                continue
            # links.delay_steps: every neighbour sampled at one older time, as the agents (the usual case), goes
            # with the others of that time (law_commands' sampled_s); any other mix is computed alone
            times = {law.sample_times.get(u) for u in law.order[1:]}
            if len(times) == 1 and None not in times:
                together.append(i)
                batched.append((*law[:3], times.pop()))
            else:
                out[i] = agent_command(law.t_s, law.order, law.states, self.reference, self.gains, self.vehicle,
                                       law.sample_times)
        if together:
            out[together] = laws_together(batched, self.reference, self.gains, self.vehicle)
        return out

    def fly(self, tracks: Sequence[np.ndarray], commands: Sequence[np.ndarray]) -> list[np.ndarray]:
        """Every one of ``tracks`` one period on under its ``command``, held over the period (Eq. 1, the
        simulator's substeps; row by row, so how many are flown together changes no number)."""
        sizes = [len(x) for x in tracks]
        x = np.concatenate(tracks)
        u = np.repeat(np.array(commands), sizes, axis=0)
        x = rk4_steps(x, u, self.dt_s / self.substeps, self.substeps, self.vehicle)
        ends = np.cumsum(sizes)
        return [x[e - n:e] for n, e in zip(sizes, ends)]

    def _take_fixes(self, k: int, states: Mapping[int, np.ndarray]) -> None:
        """Each UAV's fix of step ``k`` and its air-velocity displacement accumulated since its first one
        (trapezoidal rule, over a step not seen too)."""
        for u, s in states.items():
            s = np.asarray(s, dtype=float)
            ring = self._fixes.setdefault(u, deque(maxlen=self.window + 1))
            if ring and not 0 < k - ring[-1][0] < self.window:
                ring.clear()
            acc = np.zeros(2)
            if ring:
                m, p, a = ring[-1]
                acc = a + air_displacement(p, s, (k - m) * self.dt_s)
            ring.append((k, s, acc))

    def _air(self, k: int):
        """The air's displacement since step ``start``, as a function of ``start`` (the median over the UAVs
        in view of fix displacement minus air-velocity displacement), each ``start``'s made once: every
        prediction judged at a step is a window old, so its monitor makes one median a step, not one a UAV."""
        rings = [r for r in self._fixes.values() if r and r[-1][0] == k]
        made: dict[int, np.ndarray] = {}

        def since(start: int) -> np.ndarray:
            got = made.get(start)
            if got is None:
                pairs = [(r[-1], then) for r in rings for then in r if then[0] == start]
                if pairs:  # each component as (p_k - p_start) - (a_k - a_start), one UAV a row
                    p = np.array([(now[1][0], now[1][1], then[1][0], then[1][1]) for now, then in pairs])
                    a = np.array([(*now[2], *then[2]) for now, then in pairs])
                    got = np.median((p[:, :2] - p[:, 2:]) - (a[:, :2] - a[:, 2:]), axis=0)
                else:
                    got = np.zeros(2)
                made[start] = got
            return got
        return since


class Law(NamedTuple):
    """A command to recompute: agent ``order[0]``'s at ``t_s`` on ``states`` (of ``order``: itself, then its
    receive-from set), its neighbours' sampled at ``sample_times`` when delayed (None: at ``t_s``)."""

    t_s: float
    order: tuple[int, ...]
    states: np.ndarray
    sample_times: Optional[Mapping[int, float]] = None


def restarted(track: Optional[np.ndarray], fix: np.ndarray, window: int) -> np.ndarray:
    """The predictions ``track`` (None: none yet), the oldest dropped once ``window`` old, and a new one from
    ``fix``."""
    start = np.asarray(fix, dtype=float)[None, :]
    if track is None:
        return start
    keep = track[-(window - 1):] if window > 1 else track[:0]
    return np.concatenate([keep, start])


def interpolate(a: Mapping[int, np.ndarray], b: Mapping[int, np.ndarray], w: float) -> dict[int, np.ndarray]:
    """The states ``w`` of the way from ``a`` to ``b`` (the heading the short way round), UAVs in both."""
    out = {}
    for u in a.keys() & b.keys():
        x, y = np.asarray(a[u], dtype=float), np.asarray(b[u], dtype=float)
        d = y - x
        d[2] = wrap_angle(float(d[2]))
        out[u] = x + w * d
    return out


class _Recent:
    """A UAV's last residual vectors (up to ``n``) of consecutive steps, their components in two rings (a
    mean sums each ring as it is, oldest first, with no tuple made a step)."""

    __slots__ = ("k", "xs", "ys")

    def __init__(self, n: int) -> None:
        self.k: Optional[int] = None
        self.xs: deque = deque(maxlen=n)
        self.ys: deque = deque(maxlen=n)

    def add(self, k: int, x: float, y: float) -> None:
        """The vector of step ``k``; a gap (a step without one) starts the rings again."""
        if self.k is not None and self.k != k - 1:
            self.xs.clear()
            self.ys.clear()
        self.k = k
        self.xs.append(x)
        self.ys.append(y)


class PredictionPool:
    """Predictions shared by the monitors of one process (the in-process simulation, a pod).

    Two monitors that judge the same UAV from the same predictions and the same broadcast fly the same
    next predictions; the pool flies them once, and all that the monitors of a step asked for in one
    vectorised call when the next step first needs one.  A prediction is keyed by the one it continues
    (held here as long as the key, so its ``id`` is unique), the step, the window, the UAV's receive-from
    row and the exact states its command is computed from.  A node keeps a pool of its own: the numbers
    are the same either way.

    ``keep_steps``: how many steps before the one asked for the pool keeps.  In lockstep every monitor of a
    process is at the same step, and one is enough; in real time each is at its own (the newest broadcast it
    has), and a monitor that comes back for its predictions after the pool dropped them flies its own
    (:meth:`get`): the same numbers, flown once more.
    """

    def __init__(self, keep_steps: int = 1) -> None:
        self.keep_steps = keep_steps
        self.tracks: dict[tuple, np.ndarray] = {}
        self._asked: dict[tuple, tuple[np.ndarray, np.ndarray]] = {}
        self._steps: dict[int, list[tuple]] = {}
        self._continued: dict[tuple, Optional[np.ndarray]] = {}  #: key -> the predictions its id names
        self._pruned_at: Optional[int] = None
        self.flown_alone = 0  #: predictions a caller flew alone, the pool having dropped them (:meth:`get`)

    def has(self, key: tuple) -> bool:
        return key in self.tracks or key in self._asked

    def ask(self, k: int, key: tuple, track, command, continues: Optional[np.ndarray] = None) -> None:
        """Fly ``track`` one period under ``command`` (at step ``k``) before it is next asked for: each may be a
        function of nothing that gives it, and ``command`` a :class:`Law` to recompute (all of a step's in one
        call), all made when the pool flies (after the lockstep answer, in a node).  ``continues``: the
        predictions whose ``id`` the key holds, kept alive with it (no later array can take that id and match a
        key it has no part in, which a real-time monitor asking late for an older step could otherwise do)."""
        self._asked[key] = (track, command)
        self._continued[key] = continues
        self._steps.setdefault(k, []).append(key)
        if k != self._pruned_at:  # once a step: the steps more than keep_steps before it go
            self._pruned_at = k
            for old in [s for s in self._steps if s < k - self.keep_steps]:
                for gone in self._steps.pop(old):
                    self.tracks.pop(gone, None)
                    self._asked.pop(gone, None)
                    self._continued.pop(gone, None)

    def get(self, key: tuple, flyer: Conformance, mine: Optional[tuple] = None) -> np.ndarray:
        """The predictions of ``key``, flown (with everything else asked) by ``flyer`` if not yet; ``mine``: the
        ``(track, command)`` the caller asked under ``key``, flown alone if the pool no longer holds it."""
        if key not in self.tracks:
            if key not in self._asked and mine is not None:  # dropped: the caller is more than keep_steps behind
                self.flown_alone += 1
                return _fly_all([mine], flyer)[0]
            self.fly_asked(flyer)
        return self.tracks[key]

    def fly_asked(self, flyer: Conformance) -> None:
        """Fly everything asked and not yet flown, in one call of ``flyer.fly``."""
        if not self._asked:
            return
        self.tracks.update(zip(self._asked, _fly_all(list(self._asked.values()), flyer)))
        self._asked.clear()


def _fly_all(asked: Sequence[tuple], flyer: Conformance) -> list[np.ndarray]:
    """Each ``(track, command)`` of ``asked`` (:meth:`PredictionPool.ask`'s) flown one period by ``flyer``: the
    :class:`Law` commands recomputed in one call, then every track in one ``fly``."""
    laws = [(i, command) for i, (_, command) in enumerate(asked) if isinstance(command, Law)]
    commands = [None if isinstance(command, Law) else _made(command) for _, command in asked]
    if laws:
        for (i, _), u in zip(laws, flyer.commands([law for _, law in laws])):
            commands[i] = u
    return flyer.fly([_made(track) for track, _ in asked], commands)


def _made(value):
    """``value``, or what it gives when it is a function (PredictionPool.ask)."""
    return value() if callable(value) else value
