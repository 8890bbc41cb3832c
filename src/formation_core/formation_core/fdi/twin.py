"""A monitor's prediction of the healthy formation under the known control law.

The ``residual`` index compares what a monitor observes of each UAV with where
that UAV would be if every UAV were healthy: a nominal copy of the formation
(the same vehicle model, :class:`formation_core.dynamics.World`, and the same
consensus law, :func:`formation_core.consensus.formation_commands`, on the graph in
force), started from the observed states at t = 0 and again after every
reconfiguration.  The turn transients and the recovery of the neighbours a
failed UAV dragged away are predicted, so they do not raise the residual;
a failed UAV departs from its prediction at once (docs/design.md).

With local information (``fdi.local``) a monitor's twin holds only the UAVs it judges, its index set
``{m} U N_m`` (Eq. 26's members), and the UAVs they receive from (``neighbourhood.twin_members``): the
UAVs the members' laws read beyond them, the twin's *boundary*, are taken from the broadcast at every
step, so each member's law reads what the real one reads, and the twin needs no UAV beyond the monitor's
neighbourhood whatever the size of the formation (docs/design.md, "The residual index's twin, local").
A member departs from its prediction when it, or a member it receives from, fails; a failure on the
boundary is followed as observed and raises none of the members' residuals.
"""

from __future__ import annotations

from collections import deque
from typing import Mapping, Optional, Sequence

import numpy as np

from formation_core.consensus import Gains, formation_commands
from formation_core.dynamics import VehicleParams, World
from formation_core.fdi.conformance import PredictionPool, command_age_steps
from formation_core.graph import ReceiveFrom, laplacian
from formation_core.linearisation import output_point
from formation_core.ranging import OffsetPool
from formation_core.reference import FormationReference, step_index, step_time
from formation_core.wind import air_displacement

#: the wind estimate's low-pass time constant [s]: long against the 0.05 s step (position noise,
#: differenced, averages out), short against the gusts' correlation time
WIND_FILTER_S = 2.0


class WindEstimate:
    """The wind a monitor infers from the positioning broadcast (``fdi.wind_estimate``).

    Every UAV's ground displacement over a control period, minus the displacement its air
    velocity ``v [cos psi, sin psi]`` accounts for (trapezoidal rule over the period), is the wind
    times the period (Eq. 1 with wind, docs/design.md "Wind").  The component-wise median over the
    UAVs observed (robust to a UAV whose broadcast is wrong) is low-passed with
    :data:`WIND_FILTER_S`.  It is a function of the broadcast alone, so every monitor that sees the same
    UAVs holds the same estimate (formation-wide, every monitor; with ``fdi.local``, those of one
    neighbourhood).  The twin flies its nominal formation in it, so the turns' saturated commands, which
    the wind changes, are predicted too.
    """

    def __init__(self, dt_s: float):
        self.dt_s = dt_s
        self.value = np.zeros(2)
        self.k = 0
        self._prev: dict[int, np.ndarray] = {}

    def update(self, k: int, states: Mapping[int, np.ndarray]) -> None:
        """Take the broadcast of step ``k`` (once per step; a repeat is ignored)."""
        if k <= self.k and self._prev:
            return
        if self._prev and k == self.k + 1:
            raw = []
            for u, s in states.items():
                p = self._prev.get(u)
                if p is None:
                    continue
                raw.append((s[:2] - p[:2] - air_displacement(p, s, self.dt_s)) / self.dt_s)
            if raw:
                gain = self.dt_s / (WIND_FILTER_S + self.dt_s)
                self.value = self.value + gain * (np.median(np.array(raw), axis=0) - self.value)
        self.k = k
        self._prev = {u: np.array(s, dtype=float) for u, s in states.items()}

    def at(self, k: int) -> np.ndarray:
        """The wind the twin flies in (the :class:`~formation_core.dynamics.World` wind interface)."""
        return self.value

    def copy(self) -> "WindEstimate":
        out = WindEstimate(self.dt_s)
        out.value, out.k, out._prev = self.value.copy(), self.k, dict(self._prev)
        return out


class FormationTwin:
    """Nominal formation, advanced one control period at a time (time passed in)."""

    def __init__(self, reference: FormationReference, gains: Gains, vehicle: VehicleParams, dt_s: float,
                 substeps: int):
        self.reference, self.gains, self.vehicle = reference, gains, vehicle
        self.dt_s, self.substeps = dt_s, substeps
        self.wind: WindEstimate | None = None
        self.t_s, self.k = 0.0, 0
        self.order: tuple[int, ...] = ()      #: the UAVs it predicts
        self.rows: dict[int, tuple[int, ...]] = {}  #: members only: their receive-from rows it flies (rows_of)
        self.unseen: tuple[int, ...] = ()     #: members only: UAVs their rows name that it had no state of
        self.boundary: tuple[int, ...] = ()   #: the UAVs their laws read that it takes from the broadcast
        self._boundary_states = np.zeros((0, 5))
        self.world: World | None = None
        self.lap = np.zeros((0, 0))           #: the predicted UAVs' rows over order + boundary
        self._points_t: float | None = None
        self._points: dict[int, np.ndarray] = {}
        self._velocities: dict[int, np.ndarray] = {}
        #: (step, commands) the twin's law gave its UAVs at its last steps, newest last (the commands a late
        #: agent leaves in force, :meth:`advance_to`), as many as COMMAND_AGE_S
        self._commands: deque = deque(maxlen=command_age_steps(dt_s) + 1)

    def reset(self, t_s: float, states: Mapping[int, np.ndarray], receive_from: ReceiveFrom,
              wind: WindEstimate | None = None, members: Sequence[int] | None = None) -> None:
        """Restart from the observed ``states`` at ``t_s`` on the graph ``receive_from`` (its keys are the UAVs),
        flying in the estimated ``wind`` (``None``: still air, the paper's model).  ``members``: predict only
        those; the UAVs their rows name outside them are taken from the ``states`` of every later step
        (``advance_to``; a neighbour no longer in the graph, or never observed, is left out of the law: the
        UAVs left out so are :attr:`unseen`).  ``None``: the whole formation."""
        if members is None:
            self.order = tuple(sorted(receive_from))
            self.boundary = ()
            self.lap = laplacian(receive_from, self.order)
        else:
            self.order = tuple(sorted(members))
            self.rows = self.rows_of(receive_from)
            rows = {u: [j for j in row if j in self.order or j in states] for u, row in self.rows.items()}
            self.unseen = tuple(sorted({j for row in self.rows.values() for j in row} - set(self.order) - set(states)))
            self.boundary = tuple(sorted({j for row in rows.values() for j in row} - set(self.order)))
            inputs = self.order + self.boundary
            self.lap = laplacian(rows, inputs)[:len(self.order)]
            self._boundary_states = np.array([states[j] for j in self.boundary], dtype=float).reshape(-1, 5)
        self.wind = wind
        self.world = World(self.order, np.array([states[u] for u in self.order]), self.vehicle, wind=wind)
        self.k = step_index(t_s, self.dt_s)
        self.t_s = step_time(self.k, self.dt_s)
        self._points_t = None
        self._commands.clear()

    def rows_of(self, receive_from: ReceiveFrom) -> dict[int, tuple[int, ...]]:
        """The members' rows in ``receive_from``, without the UAVs no longer in it (a row a peer reported may
        still name a UAV removed since); a twin of members flies these, and restarts when they change."""
        return {u: tuple(j for j in receive_from.get(u, ()) if j in receive_from) for u in self.order}

    def advance_to(self, t_s: float, states: Mapping[int, np.ndarray] | None = None,
                   flown: Optional[Mapping[int, int]] = None) -> None:
        """Step the nominal formation forward to ``t_s`` (whole control periods, on the shared step times);
        with a wind estimate, ``states`` (the broadcast of ``t_s``) updates it first.

        ``flown``: UAV -> the step of the agent command it flew over the last period (the broadcast's
        ``command_stamp_s``).  In real time a late command leaves the one before it in force, and a UAV that
        flew its agent's command of step ``m`` over the last period is predicted under the command this twin's
        law gave it at step ``m``, when that is at most ``COMMAND_AGE_S`` old; in lockstep it is always the
        last step's, and nothing changes."""
        assert self.world is not None, "reset() first"
        target = step_index(t_s, self.dt_s)
        if self.wind is not None and states is not None:
            self.wind.update(target, states)
        while self.k < target:
            # the members' laws read the boundary as last observed (Eq. 13 over order + boundary)
            x = np.vstack([self.world.states, self._boundary_states]) if self.boundary else self.world.states
            u = formation_commands(self.t_s, self.order + self.boundary, x, self.lap, self.reference, self.gains,
                                   self.vehicle)
            self._commands.append((self.k, u))
            if flown and self.k == target - 1:
                u = self._as_flown(u, flown)
            self.world.step(self.t_s, u, self.dt_s, self.substeps)
            self.k += 1
            self.t_s = step_time(self.k, self.dt_s)
        if self.boundary and states is not None and target == self.k:
            self._boundary_states = np.array([states[j] if j in states else self._boundary_states[n]
                                              for n, j in enumerate(self.boundary)], dtype=float)

    def _as_flown(self, u: np.ndarray, flown: Mapping[int, int]) -> np.ndarray:
        """The last period's commands ``u`` (of step ``self.k``), each UAV's replaced by the one of the older step
        its agent's command flown was of, where this twin holds it (:meth:`advance_to`)."""
        held = dict(self._commands)
        out = u
        for i, uav in enumerate(self.order):
            m = flown.get(uav)
            if m is None or m == self.k or m not in held:
                continue
            if out is u:
                out = np.array(u, dtype=float)
            out[i] = held[m][i]
        return out

    def output_points(self) -> dict[int, np.ndarray]:
        """Predicted output points ``r_f`` (Eq. 3) of every UAV now, computed once per time."""
        assert self.world is not None, "reset() first"
        if self._points_t != self.t_s:
            pts, vel = output_point(self.world.states, self.vehicle.d_m)
            self._points = {u: pts[k] for k, u in enumerate(self.order)}
            self._velocities = {u: vel[k] for k, u in enumerate(self.order)}
            self._points_t = self.t_s
        return self._points

    def output_velocities(self) -> dict[int, np.ndarray]:
        """Predicted output-point velocities ``r_f'`` (Eq. 4) of every UAV now."""
        self.output_points()
        return self._velocities

    def state(self, uav: int) -> np.ndarray:
        """The predicted state of ``uav`` now."""
        assert self.world is not None, "reset() first"
        return self.world.states[self.order.index(uav)]


class TwinPool:
    """Twins shared by monitors that run in one process (the in-process simulation).

    Monitors that reset on the same time, graph and observed states would build
    identical twins; the pool builds each once.  A node keeps a pool of its own,
    so the numbers are the same either way.
    """

    def __init__(self, reference: FormationReference, gains: Gains, vehicle: VehicleParams, dt_s: float,
                 substeps: int, keep: int = 4):
        self._args = (reference, gains, vehicle, dt_s, substeps)
        self._twins: dict[tuple, FormationTwin] = {}
        self._keep = keep
        #: the ``conformance`` method's predictions, shared likewise (formation_core.fdi.conformance)
        self.predictions = PredictionPool()
        #: the ranging systems of the monitors, solved together (formation_core.ranging)
        self.offsets = OffsetPool()

    def signature(self) -> tuple:
        """Equal for two pools that build the same twins (same reference, gains, vehicle and timing)."""
        reference, gains, vehicle, dt_s, substeps = self._args
        return (reference.signature(), gains, vehicle, dt_s, substeps)

    def _make(self, t_s: float, states: Mapping[int, np.ndarray], receive_from: ReceiveFrom,
              wind: WindEstimate | None, members: Sequence[int] | None) -> FormationTwin:
        twin = FormationTwin(*self._args)
        if wind is not None:
            wind = wind.copy()
            wind.update(step_index(t_s, self._args[3]), states)
        twin.reset(t_s, states, receive_from, wind, members)
        return twin

    def get(self, t_s: float, states: Mapping[int, np.ndarray], receive_from: ReceiveFrom,
            wind: WindEstimate | None = None, members: Sequence[int] | None = None) -> FormationTwin:
        """A twin reset at ``t_s`` from ``states`` on ``receive_from`` (built on first request), flying in
        a copy of the estimate ``wind`` (the one the monitor's previous twin held; a new one when ``None``
        and ``estimate_wind``); of ``members`` only, when given (:meth:`FormationTwin.reset`), and then made
        for the one monitor that asks, not shared."""
        if members is not None:  # each monitor its own: its boundary and its wind come from what it sees
            return self._make(t_s, states, receive_from, wind, members)
        order = tuple(sorted(receive_from))
        key = (t_s, tuple((u, tuple(receive_from[u])) for u in order),
               np.array([states[u] for u in order], dtype=float).tobytes())
        twin = self._twins.get(key)
        if twin is None:
            twin = self._make(t_s, states, receive_from, wind, None)
            self._twins[key] = twin
            while len(self._twins) > self._keep:
                self._twins.pop(next(iter(self._twins)))
        return twin
