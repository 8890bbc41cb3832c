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


def virtual_input(e: np.ndarray, ed: np.ndarray, acc: np.ndarray, coupled: np.ndarray, gains: Gains) -> np.ndarray:
    """``mu`` of Eq. 13 for UAVs with errors ``e``, ``e'``, desired accelerations ``acc`` and neighbour terms
    ``coupled`` = their rows of ``L (e + gamma e')``, all (r, 2): ``sum_j g_ij [(e_i - e_j) + gamma (e_i' - e_j')]``."""
    return acc - gains.alpha * ed - gains.beta * e - coupled


def consensus_mu(e: np.ndarray, ed: np.ndarray, acc: np.ndarray, lap: np.ndarray, gains: Gains) -> np.ndarray:
    """The virtual input ``mu`` of Eq. 13 for the first ``r`` UAVs of ``e``, given their ``r`` Laplacian rows
    as a matrix (the twin of a monitor passes the whole ``L``; an agent's own row is :func:`row_coupling`).

    ``e``, ``ed``, ``acc`` are (m, 2) in one node order; ``lap`` is (r, m) in the same columns.
    """
    r = lap.shape[0]
    return virtual_input(e[:r], ed[:r], acc[:r], lap @ (e + gains.gamma * ed), gains)


def row_coupling(z: np.ndarray, sizes: Sequence[int]) -> np.ndarray:
    """The agents' own rows of ``L z`` (Eq. 10, 13), (n, 2), for agents whose rows of ``z`` follow one another,
    each its own first and then its receive-from set, ``sizes[i]`` rows in all.

    The in-degree row of agent ``i`` in that order is ``[k_i, -1, ..., -1]``, so its term is
    ``k_i z_i - z_(1) - z_(2) - ...``, subtracted in that order, for every agent alike: how many agents are
    computed together changes no number (the monitors recompute their neighbours' laws in one call,
    fdi/conformance.py, and must get what each agent computes alone).  A BLAS product of one row does not
    promise that: OpenBLAS sums a row of four or more in another order."""
    if len(sizes) == 1:  # one agent (its own command): the same operations on rows, without the index arrays
        out = float(sizes[0] - 1) * z[:1]
        for q in range(1, sizes[0]):
            out = out - z[q:q + 1]
        return out
    sizes = np.asarray(sizes, dtype=np.intp)
    starts = np.cumsum(sizes) - sizes
    degrees = sizes - 1
    out = degrees[:, None] * z[starts]
    width = int(degrees.max()) if len(degrees) else 0
    if width:
        padded = np.concatenate([z, np.zeros((1, 2))])  # the row past the end: nothing to subtract
        for q in range(1, width + 1):
            out = out - padded[np.where(degrees >= q, starts + q, len(z))]
    return out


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
        self.neighbours, self.epoch = new, int(epoch)  # its own row of L (Eq. 10): row_coupling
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
        law = self.law(t_s, states, sample_times)
        if law is not None:
            return law_commands(t_s, [law[0]], law[1], self.reference, self.gains, self.vehicle)[0]
        if self.departing:
            return departure_command(states[self.uav], self.reference.sample(t_s).centre, self.vehicle)
        stack = np.array([states[u] for u in self.needed()], dtype=float)
        return agent_command(t_s, self.needed(), stack, self.reference, self.gains, self.vehicle, sample_times)

    def law(self, t_s: float, states: Mapping[int, np.ndarray],
            sample_times: Optional[Mapping[int, float]] = None) -> Optional[tuple[tuple[int, ...], np.ndarray]]:
        """What :meth:`command` computes Eq. 13 on, ``(order, stack)`` (itself, then its receive-from set, and their
        states), when that is the plain law on samples of ``t_s`` (:func:`law_commands` computes many at once);
        None when it departs or a neighbour's sample is older.  Raises KeyError for a state it lacks."""
        order = self.needed()
        missing = [u for u in order if u not in states]
        if missing:
            raise KeyError(f"agent {self.uav} has no state for UAV(s) {missing} at t={t_s:.3f} s")
        if self.departing or any(ts != t_s for u, ts in (sample_times or {}).items() if u != self.uav and u in order):
            return None
        return order, np.array([states[u] for u in order], dtype=float)


def commands_together(agents: Sequence[AgentCore], t_s: float, states: Mapping[int, np.ndarray]) -> np.ndarray:
    """``agent.command(t_s, states)`` of every one of ``agents``, (n, 2): the laws of those of one formation (the
    first one's reference, gains and vehicle) in one call of :func:`law_commands`, the same to the bit (the
    in-process run's agents, all on the step's own samples)."""
    out = np.empty((len(agents), 2))
    rows, laws = [], []
    first = agents[0] if agents else None
    for r, agent in enumerate(agents):
        law = agent.law(t_s, states)
        if law is None or (agent.reference, agent.gains, agent.vehicle) != (first.reference, first.gains,
                                                                            first.vehicle):
            out[r] = agent.command(t_s, states)
        else:
            rows.append(r)
            laws.append(law)
    if laws:
        out[rows] = laws_together([(t_s, order, stack) for order, stack in laws], first.reference, first.gains,
                                  first.vehicle)
    return out


def laws_together(laws: Sequence[tuple], reference: FormationReference,
                  gains: Gains, vehicle: VehicleParams) -> np.ndarray:
    """The commands (n, 2) of ``laws``, each ``(t_s, order, states)`` as :func:`law_commands` takes one agent's,
    or ``(t_s, order, states, sampled_s)`` for one whose neighbours' states are samples of ``sampled_s``: one
    call of it per time (the agents of ``sim``, of a pod, and a monitor's recomputed ones)."""
    out = np.empty((len(laws), 2))
    at: dict[tuple, list[int]] = {}
    for i, law in enumerate(laws):
        at.setdefault((law[0], law[3] if len(law) > 3 else None), []).append(i)
    for (t_s, sampled_s), rows in at.items():
        out[rows] = law_commands(t_s, [laws[i][1] for i in rows], np.concatenate([laws[i][2] for i in rows]),
                                 reference, gains, vehicle, sampled_s)
    return out


def agent_command(t_s: float, order: Sequence[int], stack: np.ndarray, reference: FormationReference, gains: Gains,
                  vehicle: VehicleParams, sample_times: Optional[Mapping[int, float]] = None) -> np.ndarray:
    """The command of UAV ``order[0]`` (Eq. 5, 6, 13) from the states ``stack`` of ``order`` (itself, then its
    receive-from set): what :meth:`AgentCore.command` computes, and what the conformance index recomputes
    (fdi/conformance.py, :func:`law_commands` for many at once).  ``sample_times``: as :meth:`AgentCore.command`."""
    old = {u: ts for u, ts in (sample_times or {}).items() if u != order[0] and u in order and ts != t_s}
    if not old:
        return law_commands(t_s, [order], stack, reference, gains, vehicle)[0]
    d = vehicle.d_m
    e, ed, acc = tracking_errors(order, stack, reference.sample(t_s), d)
    for r, u in enumerate(order):
        if u in old:
            e_u, ed_u, _ = tracking_errors((u,), stack[r:r + 1], reference.sample(old[u]), d)
            e[r], ed[r] = e_u[0], ed_u[0]
    mu = virtual_input(e[:1], ed[:1], acc[:1], row_coupling(e + gains.gamma * ed, [len(order)]), gains)
    return linearising_command(stack[:1], mu, vehicle)[0]


def law_commands(t_s: float, orders: Sequence[Sequence[int]], stacks: np.ndarray, reference: FormationReference,
                 gains: Gains, vehicle: VehicleParams, sampled_s: Optional[float] = None) -> np.ndarray:
    """The commands (n, 2) of the agents ``orders[i][0]`` at ``t_s`` (Eq. 5, 6, 13), saturated, each computed on
    its own states: ``stacks`` holds, one order after another, the states of each ``orders[i]`` (the agent,
    then its receive-from set).  Every operation is row by row (:func:`row_coupling`), so an agent's command is
    the same to the bit whether computed alone (:func:`agent_command`) or with others.  ``sampled_s``: every
    neighbour's state is its sample of that time (``links.delay_steps``), its errors taken against the
    reference of then, as :func:`agent_command` with every neighbour's sample time ``sampled_s``."""
    sizes = [len(o) for o in orders]
    if len(orders) == 1:
        flat, starts = orders[0], slice(0, 1)
    else:
        flat, starts = [u for o in orders for u in o], np.cumsum(sizes) - sizes
    e, ed, acc = tracking_errors(flat, stacks, reference.sample(t_s), vehicle.d_m)
    if sampled_s is not None and sampled_s != t_s:
        own = np.zeros(len(flat), dtype=bool)
        own[starts] = True
        if not own.all():
            nb = np.flatnonzero(~own)
            e_then, ed_then, _ = tracking_errors([flat[i] for i in nb], stacks[nb], reference.sample(sampled_s),
                                                 vehicle.d_m)
            e[nb], ed[nb] = e_then, ed_then
    mu = virtual_input(e[starts], ed[starts], acc[starts], row_coupling(e + gains.gamma * ed, sizes), gains)
    return linearising_command(stacks[starts], mu, vehicle)
