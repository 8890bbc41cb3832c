"""The whole system in one process: ``scripts/formation sim``.

It calls the same core the nodes call (:class:`formation_core.consensus.AgentCore`,
:class:`formation_core.fdi.monitor.MonitorCore`, :class:`formation_core.dynamics.World`),
one control period at a time, with the information timing that the
distributed lockstep run has (docs/design.md, "Information timing"):

step k, at ``t_k = k dt``:
1. the simulator broadcasts the odometry of ``t_k`` (noise added at the source);
2. every agent computes its command from the odometry of ``t_k`` of itself and
   of the neighbours in the adjacency it holds at the start of the step;
3. every monitor decides from the entries all monitors shared at step ``k-1``,
   reconnects if it isolated a UAV, computes and shares its entries of step
   ``k``, and publishes its (possibly new) adjacency, which the agents use from
   step ``k+1``;
4. the simulator applies the commands (failures override them) over
   ``[t_k, t_k+1]``.
"""

from __future__ import annotations

import time
from dataclasses import dataclass, field
from typing import Callable, Optional

import numpy as np

from formation_core.consensus import AgentCore
from formation_core.dynamics import World, observe
from formation_core.fdi.indices import IndexEntry
from formation_core.fdi.monitor import Isolation, MonitorCore
from formation_core.fdi.twin import TwinPool
from formation_core.graph import StabilityReport, copy_receive_from, stability
from formation_core.reference import step_time
from formation_core.scenario import Scenario


@dataclass
class TopologyChange:
    """The graph in force from ``time_s`` on, as every monitor sees it."""

    time_s: float
    receive_from: dict[int, list[int]]
    report: StabilityReport


@dataclass
class RunRecord:
    """Everything a run produced; ``formation_tools.results`` turns it into the run folder."""

    scenario: Scenario
    mode: str
    times: np.ndarray                 #: (K,) [s]
    states: np.ndarray                #: (K, n, 5) true states at each step
    commands: np.ndarray              #: (K, n, 2) commands the agents sent at each step
    fdi: list[tuple]                  #: (t, epoch, IndexEntry) rows
    isolations: list[Isolation]
    topology: list[TopologyChange]
    wall_time_s: float = 0.0
    notes: list[str] = field(default_factory=list)
    completed: bool = True            #: every step of the scenario's duration was flown
    interrupted: bool = False         #: stopped by the user (Ctrl-C)
    stop_reason: str = ""             #: why a flight that did not complete stopped
    domain_id: Optional[int] = None   #: the ROS domain a distributed flight flew on
    shutdown: dict = field(default_factory=dict)  #: how a distributed flight's nodes stopped
    integrity: dict = field(default_factory=dict)  #: foreign writers and dropped samples (a distributed flight)
    memory: dict = field(default_factory=dict)     #: each node's resident memory, first and last report
    resources: dict = field(default_factory=dict)  #: CPU seconds, callbacks, step times (a distributed flight)
    noise: dict = field(default_factory=dict)      #: the monitors' noise estimate at the end (noise_report())


def make_agents(sc: Scenario) -> dict[int, AgentCore]:
    """Every UAV's :class:`AgentCore` on the scenario's initial graph."""
    ref = sc.reference()
    return {i: AgentCore(i, sc.receive_from[i], ref, sc.gains, sc.vehicle) for i in sc.ids}


def make_monitors(sc: Scenario) -> dict[int, MonitorCore]:
    """Every UAV's :class:`MonitorCore`, sharing one :class:`TwinPool` (the twins are the same)."""
    ref = sc.reference()
    pool = TwinPool(ref, sc.gains, sc.vehicle, sc.dt_s, sc.substeps)
    return {i: MonitorCore(i, sc.receive_from, ref, sc.fdi, sc.vehicle, sc.gains, sc.dt_s, sc.substeps, pool)
            for i in sc.ids}


def run(sc: Scenario, progress: Optional[Callable[[float, float], None]] = None) -> RunRecord:
    """Fly ``sc`` in-process; ``progress(t_s, duration_s)`` is called now and then."""
    wall0 = time.perf_counter()
    ids = sc.ids
    world = World(ids, sc.initial_states(), sc.vehicle, sc.failures)
    agents = make_agents(sc)
    monitors = make_monitors(sc)
    rng = np.random.default_rng(sc.seed) if sc.noise_sigma_m > 0 else None
    n_steps = sc.n_steps
    times = np.array([step_time(k, sc.dt_s) for k in range(n_steps + 1)])
    states = np.zeros((n_steps + 1, len(ids), 5))
    commands = np.zeros((n_steps + 1, len(ids), 2))
    rows = copy_receive_from(sc.receive_from)
    record = RunRecord(scenario=sc, mode="batch", times=times, states=states, commands=commands, fdi=[],
                       isolations=[], topology=[TopologyChange(0.0, rows, stability(rows, ids, sc.gains.alpha,
                                                                                   sc.gains.beta, sc.gains.gamma))])
    shared: dict[int, tuple[int, tuple[IndexEntry, ...]]] = {}
    every = max(1, n_steps // 20)
    for k in range(n_steps + 1):
        t = float(times[k])
        states[k] = world.states
        obs = observe(world.states, rng, sc.noise_sigma_m)
        obs_map = {u: obs[r] for r, u in enumerate(ids)}
        for r, u in enumerate(ids):
            commands[k, r] = agents[u].command(t, obs_map)
        new_shared = {}
        decisions = {}
        for u in ids:
            step = monitors[u].step(t, obs_map, shared)
            new_shared[u] = (step.epoch, step.entries)
            record.fdi.extend((t, step.epoch, e) for e in step.entries)
            if step.isolation is not None:
                decisions[u] = step.isolation
        if decisions:
            _record_decisions(record, decisions, t)
        for u in ids:
            agents[u].set_neighbours(monitors[u].neighbours, monitors[u].epoch)
        shared = new_shared
        if k < n_steps:
            world.step(t, commands[k], sc.dt_s, sc.substeps)
        if progress is not None and k % every == 0:
            progress(t, sc.duration_s)
    record.noise = noise_report(monitors.values())
    record.notes.extend(monitor_notes(monitors.values()))
    record.wall_time_s = time.perf_counter() - wall0
    return record


def noise_report(monitors) -> dict:
    """What the monitors measured of the position noise (the summary's ``noise``)."""
    live = [m for m in monitors if m.noise.sigma_m is not None]
    if not live:
        return {}
    worst = max(live, key=lambda m: m.noise.sigma_m)
    return {"calibrated_sigma_m": worst.noise.calibrated_sigma_m, "estimated_sigma_m": worst.noise.sigma_m,
            "floor_m": float(worst.noise_values()["noise_floor_m"]), "exceeded": worst.noise.exceeded}


def monitor_notes(monitors) -> list[str]:
    """The warnings of the monitors at the end of a run: the noise of the one that measured the most, and
    every isolation refused (one of each text)."""
    monitors = list(monitors)
    live = [m for m in monitors if m.noise.sigma_m is not None]
    out = [t for t in [max(live, key=lambda m: m.noise.sigma_m).noise_warning()] if t] if live else []
    for m in monitors:
        text = m.refused_text() and f"isolation refused: {m.refused_text()}"
        if text and text not in out:
            out.append(text)
    return out


def _record_decisions(record: RunRecord, decisions: dict[int, Isolation], t: float) -> None:
    """Keep one isolation per decision; every monitor that decided must agree on it."""
    first = decisions[min(decisions)]
    for u, iso in decisions.items():
        if iso.failed != first.failed or iso.receive_from != first.receive_from:
            record.notes.append(f"t={t:.2f} s: monitor {u} decided {iso.failed} -> {iso.receive_from}, "
                                f"monitor {min(decisions)} decided {first.failed} -> {first.receive_from}")
    record.isolations.append(first)
    record.topology.append(TopologyChange(t, first.receive_from, first.report))
