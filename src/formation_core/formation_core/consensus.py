"""The consensus formation law of one agent (paper Eq. 11 to 19).

Everything is in output-point coordinates (paper-notes section 3): the paper's
``r_i, v_i`` are ``r_f, r_f'`` of :mod:`formation_core.linearisation`.  With
``e_i = r_f,i - r_iF - c`` and ``e_i' = r_f,i' - r_iF' - v_F^d`` (Eq. 15, 18),
Eq. 13 reads

    mu_i = r_iF'' + v_F^d' - alpha e_i' - beta e_i
           - sum_j g_ij [(e_i - e_j) + gamma (e_i' - e_j')]

which closes the loop of Eq. 19.  :class:`AgentCore` is what every
``uav_agent`` node and the in-process simulation call, one control period at a
time.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Mapping, Optional, Sequence

import numpy as np

from formation_core.dynamics import VehicleParams
from formation_core.graph import laplacian_row
from formation_core.leave import departure_command
from formation_core.linearisation import linearising_command, output_point
from formation_core.reference import FormationReference, ReferenceSample


@dataclass(frozen=True)
class Gains:
    """The positive gains of Eq. 13: alpha (velocity error), beta (position error), gamma (neighbour velocity)."""

    alpha: float = 2.0
    beta: float = 1.0
    gamma: float = 1.0

    def __post_init__(self) -> None:
        for name in ("alpha", "beta", "gamma"):
            value = getattr(self, name)
            if not (isinstance(value, (int, float)) and math.isfinite(value) and value > 0):
                raise ValueError(f"gains.{name} must be a finite number > 0 (Eq. 13), got {value!r}")


def tracking_error(uav: int, state: np.ndarray, ref: ReferenceSample, d_m: float) -> tuple[np.ndarray, np.ndarray]:
    """``e_i`` and ``e_i'`` of Eq. 18 for ``uav`` in state ``state`` [m, m/s]."""
    r_f, v_f = output_point(state, d_m)
    pos, vel, _ = ref.desired_output(uav)
    return r_f - pos, v_f - vel


def tracking_errors(order: Sequence[int], states: np.ndarray, ref: ReferenceSample,
                    d_m: float) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """``e``, ``e'`` (Eq. 18) and the desired acceleration ``r_iF'' + v_F^d'`` for the UAVs ``order``.

    ``states`` is (m, 5) in ``order``; results are (m, 2).
    """
    rows = np.array([ref.row(u) for u in order])  # an index array: a list indexes 2.6 times slower
    r_f, v_f = output_point(states, d_m)
    e = r_f - (ref.centre + ref.slots[rows])
    ed = v_f - (ref.velocity + ref.slots_d[rows])
    acc = ref.acceleration + ref.slots_dd[rows]
    return e, ed, acc


def consensus_mu(e: np.ndarray, ed: np.ndarray, acc: np.ndarray, lap: np.ndarray, gains: Gains) -> np.ndarray:
    """The virtual input ``mu`` of Eq. 13 for the first ``r`` UAVs of ``e``, given their ``r`` Laplacian rows.

    ``e``, ``ed``, ``acc`` are (m, 2) in one node order; ``lap`` is (r, m) in the same
    columns (an agent passes its own row, the twin of a monitor the whole ``L``).
    ``sum_j g_ij [(e_i - e_j) + gamma (e_i' - e_j')]`` is ``L (e + gamma e')``.
    """
    r = lap.shape[0]
    return acc[:r] - gains.alpha * ed[:r] - gains.beta * e[:r] - lap @ (e + gains.gamma * ed)


def formation_commands(t_s: float, order: Sequence[int], states: np.ndarray, lap: np.ndarray,
                       reference: FormationReference, gains: Gains, vehicle: VehicleParams) -> np.ndarray:
    """``(v_c, omega_c)`` (r, 2) of the first ``r`` UAVs of ``order`` (Eq. 5, 6, 13), saturated."""
    e, ed, acc = tracking_errors(order, states, reference.sample(t_s), vehicle.d_m)
    mu = consensus_mu(e, ed, acc, lap, gains)
    return linearising_command(states[:lap.shape[0]], mu, vehicle)


class AgentCore:
    """One UAV's controller: its receive-from row, the reference, the gains.

    Parameters
    ----------
    uav : this agent's 1-based id
    neighbours : initial receive-from set ``N_i``
    reference : the formation reference every agent knows
    gains, vehicle : Eq. 13 gains and the vehicle of Eq. 1
    """

    def __init__(self, uav: int, neighbours: Sequence[int], reference: FormationReference, gains: Gains,
                 vehicle: VehicleParams):
        if uav not in reference.ids:
            raise ValueError(f"agent id {uav} has no slot; slots exist for {list(reference.ids)}")
        self.uav = uav
        self.reference = reference
        self.gains = gains
        self.vehicle = vehicle
        self.neighbours: tuple[int, ...] = ()
        self.epoch = -1
        self.departing = False  #: it left the formation (formation_core.leave) and flies away
        self.set_neighbours(neighbours, epoch=0)

    def leave(self) -> None:
        """From now on fly away (:func:`formation_core.leave.departure_command`), hearing no neighbour."""
        self.departing = True
        self.set_neighbours((), self.epoch)

    def set_neighbours(self, neighbours: Sequence[int], epoch: int) -> bool:
        """Adopt a new receive-from row (an adjacency update); returns True when it changed."""
        new = tuple(sorted(int(j) for j in neighbours))
        for j in new:
            if j == self.uav or j not in self.reference.ids:
                others = [u for u in self.reference.ids if u != self.uav]
                raise ValueError(f"agent {self.uav}: bad neighbour {j}; allowed: {others}")
        changed = new != self.neighbours
        self.neighbours, self.epoch = new, int(epoch)
        if changed or not hasattr(self, "_row"):
            self._row = laplacian_row(self.uav, new, self.needed())[None, :]  # own row of L (Eq. 10)
        return changed

    def needed(self) -> tuple[int, ...]:
        """The UAVs whose state this agent needs: itself and its neighbours."""
        return (self.uav,) + self.neighbours

    def command(self, t_s: float, states: Mapping[int, np.ndarray],
                sample_times: Optional[Mapping[int, float]] = None) -> np.ndarray:
        """``(v_c, omega_c)`` at time ``t_s`` from the states of :meth:`needed` (Eq. 5, 6, 13).

        ``sample_times``: when a neighbour's state is older than ``t_s`` (a delayed or held sample,
        formation_core.links), the time it was sampled at [s].  Its errors ``e_j, e_j'`` (Eq. 18) are
        then taken against the reference of that time: a delayed error, not the old position against
        today's slot (which would pull the UAV back by the distance the formation flew meanwhile)."""
        order = self.needed()
        missing = [u for u in order if u not in states]
        if missing:
            raise KeyError(f"agent {self.uav} has no state for UAV(s) {missing} at t={t_s:.3f} s")
        if self.departing:
            return departure_command(states[self.uav], self.reference.sample(t_s).centre, self.vehicle)
        stack = np.array([states[u] for u in order], dtype=float)
        return agent_command(t_s, order, stack, self._row, self.reference, self.gains, self.vehicle, sample_times)


def agent_command(t_s: float, order: Sequence[int], stack: np.ndarray, row: np.ndarray,
                  reference: FormationReference, gains: Gains, vehicle: VehicleParams,
                  sample_times: Optional[Mapping[int, float]] = None) -> np.ndarray:
    """The command of UAV ``order[0]`` (Eq. 5, 6, 13) from the states ``stack`` of ``order`` (itself, then its
    receive-from set) and its Laplacian ``row`` (1, m): what :meth:`AgentCore.command` computes, and what the
    conformance index recomputes (fdi/conformance.py).  ``sample_times``: as :meth:`AgentCore.command`."""
    old = {u: ts for u, ts in (sample_times or {}).items() if u != order[0] and u in order and ts != t_s}
    if not old:
        return formation_commands(t_s, order, stack, row, reference, gains, vehicle)[0]
    d = vehicle.d_m
    e, ed, acc = tracking_errors(order, stack, reference.sample(t_s), d)
    for r, u in enumerate(order):
        if u in old:
            e_u, ed_u, _ = tracking_errors((u,), stack[r:r + 1], reference.sample(old[u]), d)
            e[r], ed[r] = e_u[0], ed_u[0]
    mu = consensus_mu(e, ed, acc, row, gains)
    return linearising_command(stack[:1], mu, vehicle)[0]
