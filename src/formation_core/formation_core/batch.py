"""The whole system in one process: ``scripts/formation sim``.

It calls the same core the nodes call (:class:`formation_core.consensus.AgentCore`,
:class:`formation_core.fdi.monitor.MonitorCore`, :class:`formation_core.dynamics.World`),
one control period at a time, with the information timing that the
distributed lockstep run has (docs/design.md, "Information timing"):

step k, at ``t_k = k dt``:
1. the simulator broadcasts the odometry of ``t_k`` (noise added at the source);
2. every agent computes its command from the odometry of ``t_k`` of itself and
   of the neighbours in the adjacency it holds at the start of the step;
3. every monitor decides from the entries the monitors it hears shared at step
   ``k-1`` (all of them unless ``fdi.local``), reconnects if it isolated a UAV, computes and shares its entries of step
   ``k``, and publishes its (possibly new) adjacency, which the agents use from
   step ``k+1``;
4. the simulator applies the commands (failures override them) over
   ``[t_k, t_k+1]``, in the wind of step ``k`` (:mod:`formation_core.wind`).

Communication faults (formation_core.links): an agent's neighbour states of step ``k`` are the
samples its :class:`~formation_core.links.LinkReceiver` picks (delay, loss, hold); a UAV whose radio
is lost is absent from the broadcast from its onset step, its agent and monitor no longer run, and
the others hold its last state.  A leave (formation_core.leave) is announced in the leaving
monitor's entries of step ``L`` and removes the UAV at ``L + 1``.
"""

from __future__ import annotations

import time
from dataclasses import dataclass, field, replace
from typing import Callable, Optional

import numpy as np

from formation_core.consensus import AgentCore, commands_together
from formation_core.dynamics import World, observe
from formation_core.fdi.monitor import Isolation, MonitorCore
from formation_core.fdi.twin import TwinPool
from formation_core.graph import StabilityReport, copy_receive_from, stability, without
from formation_core.health import Health
from formation_core.leave import Leave
from formation_core.links import RADIO_LOSS, LinkReceiver
from formation_core.plausibility import Plausibility, screen_step
from formation_core.ranging import NO_RANGES, Ranger, ranging_round
from formation_core.reference import step_time
from formation_core.scenario import Scenario
from formation_core.wind import field as wind_field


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
    leaves: list[Leave] = field(default_factory=list)  #: announced leaves (the step each was announced at)
    links: dict = field(default_factory=dict)  #: receiving agent -> its link counts (formation_core.links)
    noise: dict = field(default_factory=dict)      #: the monitors' noise estimate at the end (noise_report())


def make_agents(sc: Scenario) -> dict[int, AgentCore]:
    """Every UAV's :class:`AgentCore` on the scenario's initial graph."""
    ref = sc.reference()
    return {i: AgentCore(i, sc.receive_from[i], ref, sc.gains, sc.vehicle) for i in sc.ids}


def make_monitors(sc: Scenario) -> dict[int, MonitorCore]:
    """Every UAV's :class:`MonitorCore`, sharing one :class:`TwinPool` (the twins are the same)."""
    ref = sc.reference()
    pool = TwinPool(ref, sc.gains, sc.vehicle, sc.dt_s, sc.substeps)  # its OffsetPool too
    monitors = {i: MonitorCore(i, sc.receive_from, ref, sc.fdi, sc.vehicle, sc.gains, sc.dt_s, sc.substeps, pool,
                               delay_steps=sc.links.delay_steps, ranging_every=sc.ranging_every) for i in sc.ids}
    for lv in sc.leaves:
        monitors[lv.uav].leave_s = lv.time_s
    return monitors


def run(sc: Scenario, progress: Optional[Callable[[float, float], None]] = None,
        at_step: Optional[Callable[[int, World], bool]] = None) -> RunRecord:
    """Fly ``sc`` in-process; ``progress(t_s, duration_s)`` is called now and then.

    ``at_step(k, world)`` is called at the top of every step ``k``, before anything of that step is
    computed; a failure it injects (``world.inject``) from step ``k`` on is flown exactly as the same
    failure in ``sc.failures`` (nothing before its first step depends on it), which is how
    ``formation_tools.evaluate`` forks its cases from one flight.  When it returns True the flight
    ends there: the record holds steps ``0 .. k - 1`` and ``completed`` is False."""
    wall0 = time.perf_counter()
    ids = sc.ids
    # a process fault (crash, hang) is the stop it becomes: its UAV gets no more commands (README, "Failure kinds")
    world = World(ids, sc.initial_states(), sc.vehicle, [f.modelled() for f in sc.failures],
                  wind=wind_field(sc.wind, sc.wind_seed, sc.dt_s))
    agents = make_agents(sc)
    monitors = make_monitors(sc)
    rng = np.random.default_rng(sc.seed) if sc.noise_sigma_m > 0 else None
    ranger = Ranger(ids, sc.fdi.detect_range_m, sc.ranging, sc.seed) if sc.ranging.enabled else None
    ranging_every = sc.ranging_every
    n_steps = sc.n_steps
    times = np.array([step_time(k, sc.dt_s) for k in range(n_steps + 1)])
    states = np.zeros((n_steps + 1, len(ids), 5))
    commands = np.zeros((n_steps + 1, len(ids), 2))
    rows = copy_receive_from(sc.receive_from)
    record = RunRecord(scenario=sc, mode="batch", times=times, states=states, commands=commands, fdi=[],
                       isolations=[], topology=[TopologyChange(0.0, rows, stability(rows, ids, sc.gains.alpha,
                                                                                   sc.gains.beta, sc.gains.gamma))])
    shared: dict[int, tuple] = {}  # owner -> (epoch, entries, row, removed) of the last step (MonitorStep)
    leaves_recorded: set[int] = set()
    local = sc.fdi.decides_locally
    leaving: list[int] = []
    links = {u: LinkReceiver(u, sc.links) for u in ids}
    silent_from: dict[int, int] = {}  # UAV -> the first step its radio is lost
    history: list[dict[int, np.ndarray]] = []  # every step's broadcast states (the links pick from them)
    bounds = Plausibility(sc.vehicle, agents[ids[0]].reference, sc.dt_s)
    screened = Health("sim")  # the implausible samples the agents held (the monitors hold the same ones)
    agent_good: dict[int, np.ndarray] = {}
    monitor_good: dict[int, dict[int, np.ndarray]] = {u: {} for u in ids}
    every = max(1, n_steps // 20)
    for k in range(n_steps + 1):
        if at_step is not None and at_step(k, world):
            record.times, record.states, record.commands = times[:k], states[:k], commands[:k]
            record.completed, record.stop_reason = False, f"ended at step {k} by at_step"
            break
        t = float(times[k])
        states[k] = world.states
        for f in world.failed_at(t):
            if f.kind == RADIO_LOSS:
                silent_from.setdefault(f.uav, k)
        obs = observe(world.states, rng, sc.noise_sigma_m, world.fix_offsets(t))
        ranges = None
        if ranger is not None:  # a round of ranges, or none this step (ranging.period_s: the monitors hold the last)
            ranges = ranger.measure(world.states, tuple(silent_from)) if ranging_round(k, ranging_every) else NO_RANGES
        broadcast = {u: obs[r] for r, u in enumerate(ids)}
        failing = bounds.failing(k, broadcast)  # none in a healthy flight (formation_core.plausibility)
        unneeded = set(ids).difference(*(agents[u].needed() for u in ids)) if failing else ()
        history.append(screen_step(bounds, k, broadcast, agent_good, out=unneeded, failing=failing,
                                   health=screened))
        obs_map = {u: x for u, x in history[-1].items() if u not in silent_from}
        if not sc.links.active and not silent_from:  # every sample is the step's own: the laws in one call
            commands[k] = commands_together([agents[u] for u in ids], t, obs_map)
        for r, u in (() if not sc.links.active and not silent_from else enumerate(ids)):
            if u in silent_from:
                commands[k, r] = np.nan  # its agent hears nothing, not even its own position: it sends nothing
                continue
            needed = agents[u].needed()
            picks = links[u].steps(k, needed, silent_from)
            links[u].count(k, needed, silent_from)
            commands[k, r] = agents[u].command(t, {j: history[m][j] for j, m in picks.items()},
                                               {j: float(times[m]) for j, m in picks.items()})
        new_shared = {}
        decisions = {}
        announced = []
        left_now = False  # a leave removed at this step
        for u in ids:
            if u in silent_from:
                continue
            seen = obs_map
            if failing:  # each monitor holds what it does not believe, as its node does
                seen = screen_step(bounds, k, {j: broadcast[j] for j in obs_map}, monitor_good[u],
                                   out=monitors[u].removed, failing=failing)
            else:
                monitor_good[u].update(obs_map)
            step = monitors[u].step(t, seen, shared, leaving=leaving, ranges=ranges)
            new_shared[u] = (step.epoch, step.entries, step.row, step.removed)
            record.fdi.extend((t, step.epoch, e) for e in step.entries)
            if step.isolation is not None:
                decisions[u] = step.isolation
            if step.leaving:
                announced.append(u)
            if step.announces:
                record.leaves.append(Leave(u, t))
            new_leaves = set(step.left) - leaves_recorded  # by the first monitor that removed them (fdi.local:
            if new_leaves:                                  # the others hear of it at a later step)
                leaves_recorded |= new_leaves
                left_now = True
                if not local:
                    _record_leave(record, monitors[u], t)
        graph = None
        if local and (decisions or left_now):
            # no monitor holds the whole graph: it is every UAV's own row (what its agent flies from k + 1)
            gone = {i.failed for i in record.isolations} | {i.failed for i in decisions.values()} | leaves_recorded
            # (a judge that decides a step later, or hears of it, still has the UAV in its row for a step: left out)
            rows = without({u: monitors[u].neighbours for u in ids}, gone)
            graph = (rows, stability(rows, sorted(rows), sc.gains.alpha, sc.gains.beta, sc.gains.gamma))
            if left_now:
                record.topology.append(TopologyChange(t, *graph))
        if decisions:
            _record_decisions(record, decisions, t, graph)
        for u in ids:
            if u in silent_from:
                continue
            if u in announced and not agents[u].departing:
                agents[u].leave()  # its monitor announced at k: it flies away from k + 1 on
            elif not agents[u].departing:
                agents[u].set_neighbours(monitors[u].neighbours, monitors[u].epoch)
        shared, leaving = new_shared, announced
        if k < n_steps:
            world.step(t, commands[k], sc.dt_s, sc.substeps)
        if progress is not None and k % every == 0:
            progress(t, sc.duration_s)
    if screened.dropped():
        record.integrity["implausible"] = dict(screened.counters)
        record.notes.append(f"{screened.dropped()} implausible states held at the UAV's last good one "
                            f"(formation_core.plausibility); last: {screened.last_error}")
    record.noise = noise_report(monitors.values())
    record.notes.extend(monitor_notes(monitors.values()))
    record.wall_time_s = time.perf_counter() - wall0
    if sc.links.active:
        record.links = {u: links[u].counts.as_dict() for u in ids}
    return record


def _record_leave(record: RunRecord, monitor: MonitorCore, t: float) -> None:
    """The graph after a leave (no isolation: the summary counts no alarm)."""
    rows = copy_receive_from(monitor.rows)
    record.topology.append(TopologyChange(t, rows, monitor.stability()))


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


def _record_decisions(record: RunRecord, decisions: dict[int, Isolation], t: float,
                      graph: Optional[tuple] = None) -> None:
    """Keep one isolation per UAV isolated; every monitor that decided it must agree on it.  With
    ``fdi.local`` only the monitors that judge a UAV decide about it, so two UAVs far apart can be
    isolated at one step, each by its own judges, and a monitor that had another UAV to isolate first
    decides about one a step later: a UAV isolated already is not recorded again.  Each is recorded as
    the lowest-numbered monitor that isolated it decided it; with ``graph`` (``fdi.local``: every UAV's own row
    after the step, and its stability report) in place of that monitor's view of the graph."""
    done = {iso.failed for iso in record.isolations}
    by_failed: dict[int, dict[int, Isolation]] = {}
    for u, iso in sorted(decisions.items()):
        if iso.failed not in done:
            by_failed.setdefault(iso.failed, {})[u] = iso
    for _failed, mine in sorted(by_failed.items(), key=lambda kv: min(kv[1])):
        first = mine[min(mine)]
        for u, iso in mine.items():  # fdi.local: each monitor's view of the graph beyond its neighbourhood may lag
            if graph is None and iso.receive_from != first.receive_from:
                record.notes.append(f"t={t:.2f} s: monitor {u} decided {iso.failed} -> {iso.receive_from}, "
                                    f"monitor {min(mine)} decided {first.failed} -> {first.receive_from}")
        if graph is not None:
            first = replace(first, receive_from=graph[0], report=graph[1])
        record.isolations.append(first)
        record.topology.append(TopologyChange(t, first.receive_from, first.report))
