"""A flight recorded in a bag, back into a :class:`~formation_core.batch.RunRecord`.

``scripts/formation fly`` records every topic; this module reads the ground truth, the commands,
the index arrays, the adjacency updates, the failure reports and the fault events back (with the
one bag reader and the message conversions the nodes use), so ``summary.json``, ``states.csv``,
``fdi.csv`` and the figures of a distributed run come from its bag, with the same schema as ``sim``.  A flight
with the pod transport (``fly --transport pod``) is read from its pods' messages, entry by entry, the same way.
"""

from __future__ import annotations

import math
from collections import Counter
from dataclasses import replace
from pathlib import Path
from typing import Iterator

import numpy as np

from formation_core.batch import RunRecord, TopologyChange
from formation_core.dynamics import Failure
from formation_core.errors import BadMessage
from formation_core.fdi.agreement import Decision, freeze_graph, outcome, rank
from formation_core.fdi.indices import IndexArray
from formation_core.fdi.monitor import AdjacencyRow, Isolation
from formation_core.graph import StabilityReport, stability, without
from formation_core.leave import Leave
from formation_core.links import separate_ground_truth
from formation_core.scenario import Scenario
from formation_ros import conversions as cv
from formation_ros import names
from formation_tools.bags.read import BagReader, open_reader
from formation_tools.bags.record import FOREIGN_PREFIX


def _per_uav(messages, ids) -> Iterator[tuple]:
    """The bag's samples, each ``/pods/<pod>/answers`` and ``/pods/<pod>/fdi/index`` (the pod transport,
    formation_ros.podlink) as the ``/uavN/cmd_vel`` and ``/uavN/fdi/index`` samples it carries, in its order (a
    command as its :class:`formation_ros.conversions.Command`, an index array as its
    :class:`~formation_core.fdi.indices.IndexArray`, from the flat forms or the nested ones of older bags); a
    malformed one (arrays of different lengths, counts that do not add up) or an entry of a UAV not
    of the flight as ``(pod topic, type, time, None)``."""
    for topic, mtype, t_ns, msg in messages:
        if names.pod_of_topic(topic) is None:
            yield topic, mtype, t_ns, msg
        elif topic.endswith(names.POD_ANSWERS):
            try:
                answers = cv.pod_answers_of(msg)
            except BadMessage:
                yield topic, mtype, t_ns, None
                continue
            for u, ns, v_c, omega_c in answers.commands:
                yield ((names.cmd_topic(u), mtype, t_ns, cv.Command(u, cv.ns_s(ns), v_c, omega_c)) if u in ids
                       else (topic, mtype, t_ns, None))
        else:
            try:
                arrays = cv.pod_indices_of(msg)
            except BadMessage:
                yield topic, mtype, t_ns, None
                continue
            for arr in arrays:
                u = arr.owner
                yield (names.fdi_index_topic(u), mtype, t_ns, arr) if u in ids else (topic, mtype, t_ns, None)


def from_bag(bag_dir: Path, sc: Scenario, mode: str, wall_time_s: float = 0.0) -> RunRecord:
    """The run recorded in ``bag_dir`` of scenario ``sc`` (its failures replaced by the bag's fault events).
    The bag is opened once: opening it parses every topic's QoS profiles (YAML), 6 s for the 428 topics of a
    100-UAV flight."""
    with open_reader(bag_dir) as reader:
        return _from_reader(reader, sc, mode, wall_time_s)


def _from_reader(reader: BagReader, sc: Scenario, mode: str, wall_time_s: float) -> RunRecord:
    """:func:`from_bag` of a bag open in ``reader``."""
    ids = sc.ids
    # the true states: /uavN/ground_truth when the flight had noise or a radio loss, else the odometry itself
    truth_topic = (names.ground_truth_topic if separate_ground_truth(sc.noise_sigma_m, [f.kind for f in sc.failures])
                   else names.odom_topic)
    by_topic = {truth_topic(u): ("truth", u) for u in ids}
    by_topic.update({names.cmd_topic(u): ("cmd", u) for u in ids})
    by_topic.update({names.fdi_index_topic(u): ("fdi", u) for u in ids})
    by_topic.update({names.adjacency_topic(u): ("adj", u) for u in ids})
    by_topic.update({names.failure_topic(u): ("fail", u) for u in ids})
    by_topic.update({names.FAULT_EVENTS: ("fault", 0), names.LOCKSTEP_DEAD: ("dead", 0),
                     names.DIAGNOSTICS: ("diag", 0), names.LEAVE_NOTICES: ("leave", 0)})
    # every one-writer stream's foreign samples, whatever the run folder reads of the stream itself
    streams = [t for t in [*by_topic, *map(names.odom_topic, ids), *map(names.ground_truth_topic, ids), names.STATES,
                           names.CLOCK] if names.stream_writer(t) is not None]
    by_topic.update({FOREIGN_PREFIX + t: ("foreign", 0) for t in streams})
    health: dict[str, dict[str, str]] = {}  # node -> its last /diagnostics values
    memory: dict[str, list[float]] = {}     # node -> its first and last resident memory reported [MB]
    cpu_by_pid: dict[int, list[float]] = {}  # node process -> its CPU time at its first and last report [s]
    foreign_samples: Counter = Counter()    # topic -> another writer's samples the recorder set apart
    truth: dict[int, dict[int, np.ndarray]] = {}
    cmds: dict[tuple[int, int], np.ndarray] = {}
    fdi = []
    adjacency: dict[int, dict[int, AdjacencyRow]] = {}  # epoch -> uav -> row
    own_rows: dict[int, list[AdjacencyRow]] = {}        # uav -> every row its monitor published, in order
    notices: dict[Decision, list[int]] = {}             # every announced decision -> the monitors that took it
    faults: dict[int, Failure] = {}
    leaves: dict[int, Leave] = {}
    notes = []
    dropped: Counter = Counter()  # topic -> samples not taken: malformed, or a second one of a step
    # the pod transport's messages (fly --transport pod), by pod
    pod_topics = [c.topic for c in reader.connections if names.pod_of_topic(c.topic) is not None]
    recorded = {c.topic for c in reader.connections}
    if truth_topic is names.odom_topic and names.STATES in recorded \
            and not any(names.odom_topic(u) in recorded for u in ids):
        # a flight with the pod transport records no odometry (fly.ODOMETRY_REGEX): the broadcast carries its values
        for u in ids:
            del by_topic[names.odom_topic(u)]
        by_topic[names.STATES] = ("states", 0)
    for topic, _type, _t_ns, msg in _per_uav(reader.messages(topics=list(by_topic) + pod_topics), ids):
        if msg is None:  # a malformed pod message, or an entry of a UAV not of the flight
            dropped[topic] += 1
            continue
        kind, u = by_topic[topic]
        if kind == "states":
            try:
                k = cv.grid_step(msg.header.stamp, sc.dt_s)
                states = cv.states_of(msg, ids)
            except BadMessage:
                dropped[topic] += 1
                continue
            if k in truth:  # a second broadcast of the step: the first is the simulator's
                dropped[topic] += 1
            else:
                truth[k] = states
        elif kind in ("truth", "cmd"):
            # the recorded samples are what the nodes received, foreign or malformed ones included:
            # a step's first well-formed sample is the simulator's (or the agent's), the rest are counted
            try:
                if isinstance(msg, cv.Command):  # from a pod's answers (_per_uav)
                    k, value = cv.grid_step_s(msg.t_s, sc.dt_s), cv.command_of_value(msg)
                else:
                    k = cv.grid_step(msg.header.stamp, sc.dt_s)
                    value = cv.state_of(msg, u) if kind == "truth" else cv.command_of(msg)
            except BadMessage:
                dropped[topic] += 1
                continue
            held = truth.setdefault(k, {}) if kind == "truth" else cmds
            key = u if kind == "truth" else (k, u)
            if key in held:
                dropped[topic] += 1
            else:
                held[key] = value
        elif kind == "fdi":
            try:
                arr = msg if isinstance(msg, IndexArray) else cv.index_array_of(msg)
            except BadMessage:
                dropped[topic] += 1
                continue
            fdi.extend((arr.time_s, arr.epoch, e) for e in arr.entries)
        elif kind == "adj":
            row = cv.adjacency_of(msg)
            adjacency.setdefault(row.epoch, {})[u] = row
            own_rows.setdefault(u, []).append(row)
        elif kind == "fail":
            try:
                n = cv.failure_report_of(msg)
            except BadMessage:
                dropped[topic] += 1
                continue
            notices.setdefault(n.decision, []).append(u)
        elif kind == "fault":
            f = cv.fault_event_of(msg)
            faults.setdefault(f.uav, f)
        elif kind == "leave":
            lv = cv.leave_notice_of(msg)
            leaves.setdefault(lv.uav, lv)
        elif kind == "dead":
            participant, step = cv.ack_of(msg)
            notes.append(f"{participant} lost at step {step} (did not answer in time)")
        elif kind == "diag":
            values = cv.diagnostic_values(msg)
            health.update(values)
            for node, v in values.items():
                cpu = _float(v.get("cpu_s"))
                if cpu is not None and v.get("pid", "").isdigit():
                    c = cpu_by_pid.setdefault(int(v["pid"]), [cpu, cpu])
                    c[1] = max(c[1], cpu)
                rss = _float(v.get("rss_mb"))
                if rss is not None:
                    m = memory.setdefault(node, [rss, rss, rss])
                    m[1], m[2] = rss, max(m[2], rss)
        elif kind == "foreign":
            foreign_samples[topic[len(FOREIGN_PREFIX):]] += 1
    notes += [f"{topic}: {n} recorded samples not taken (malformed, off the grid, or a second one of a step)"
              for topic, n in sorted(dropped.items())]
    steps = sorted(k for k, v in truth.items() if len(v) == len(ids))
    if not steps:
        raise ValueError(f"{reader.path}: no complete ground-truth step of UAVs {list(ids)}")
    states = np.array([[truth[k][u] for u in ids] for k in steps])
    commands = np.array([[cmds.get((k, u), np.full(2, np.nan)) for u in ids] for k in steps])
    times = np.array([round(k * sc.dt_s, 9) for k in steps])
    fdi.sort(key=lambda r: (r[0], r[2].owner))

    # every monitor's decisions, settled by the rule the monitors follow (formation_core.fdi.agreement),
    # the leaves (no failure report: their graph is the monitors' adjacency of the epoch) in between
    local = sc.fdi.decides_locally  # the nodes' rule
    if local:
        history = _local_history(notices, leaves, sc.dt_s)  # as formation_core.batch records it
    else:
        history = _with_leaves(notices, leaves, adjacency, sc.dt_s)
    agreed = {outcome(h) for h in history}
    for d, by in sorted(notices.items(), key=lambda kv: (kv[0].epoch, kv[0].time_s)):
        if not local and outcome(d) not in agreed:  # not the same isolation and graph decided a little later
            notes.append(f"epoch {d.epoch}: monitor(s) {by} isolated {d.failed} at {d.time_s:.2f} s and then "
                         f"followed the agreed history {[h.failed for h in history]}")
    g = sc.gains

    def report(rows) -> StabilityReport:
        return stability(rows, sorted(rows), g.alpha, g.beta, g.gamma)

    g0 = {u: sorted(row.receive_from) for u, row in sorted(adjacency.get(0, {}).items())} or \
        {u: sorted(r) for u, r in sc.receive_from.items()}
    topology = [TopologyChange(0.0, g0, report(g0))]
    isolations = []
    for epoch, d in enumerate(history, start=1):
        rows = {u: list(row) for u, row in d.graph}
        if local:  # no monitor holds the whole graph: every UAV's own row after that step, as the run records it
            rows = rows_after(history, epoch, own_rows, realtime=mode != "lockstep")
        if d.left:
            topology.append(TopologyChange(d.time_s, rows, report(rows)))
            continue
        reporters = sorted({r for other in notices if (other.before, other.failed) == (d.before, d.failed)
                            for r in other.reporters})
        rep = report(rows)
        isolations.append(Isolation(failed=d.failed, time_s=d.time_s, epoch=epoch, reporters=tuple(reporters),
                                    receive_from=rows, report=rep, before=d.before, stale=d.stale))
        topology.append(TopologyChange(d.time_s, rows, rep))
    sc = replace(sc, failures=tuple(sorted(faults.values(), key=lambda f: (f.time_s, f.uav))))
    links = {}
    if sc.links.active:
        for u in ids:
            v = health.get(f"{names.namespace(u).strip('/')}/{names.AGENT_NODE}", {})
            links[u] = {key: int(v.get(f"link_{key}", "0")) for key in ("lost", "delivered", "silent")}
    return RunRecord(scenario=sc, mode=mode, times=times, states=states, commands=commands, fdi=fdi,
                     leaves=sorted(leaves.values(), key=lambda lv: (lv.time_s, lv.uav)), links=links,
                     isolations=isolations, topology=topology, wall_time_s=wall_time_s, notes=notes,
                     integrity=integrity(health, foreign_samples), memory=memory_growth(memory),
                     resources={"callbacks": sum(int(v.get("callbacks", "0")) for v in health.values()
                                                 if v.get("callbacks", "").isdigit()),
                                # the node processes' CPU between their first and last health reports
                                # (start-up imports before the first one left out; the recorder is not in it)
                                "node_cpu_s": round(sum(b - a for a, b in cpu_by_pid.values()), 3),
                                **_step_times(health.get(names.SIM_NODE, {}))})


def rows_after(history: list[Decision], epoch: int, own_rows: dict[int, list[AdjacencyRow]],
               realtime: bool) -> dict[int, list[int]]:
    """The graph after decision ``epoch`` (1-based) of a local ``history``, from every UAV's own rows.

    In lockstep, the rows at the decision's step, as ``sim`` records them.  In real time a judge may
    rewire its row a step or two after the first judge: the rows held until just before the next
    *later* decision (or to the end), so two decisions of one step get the same rows."""
    d = history[epoch - 1]
    until = d.time_s
    if realtime:
        until = next((h.time_s for h in history[epoch:] if h.time_s > d.time_s + 1e-9), math.inf) - 1e-6
    return _own_rows(own_rows, until, {h.failed for h in history if h.time_s <= until + 1e-9})


def _own_rows(own_rows: dict[int, list[AdjacencyRow]], t_s: float, gone: set[int]) -> dict[int, list[int]]:
    """Every UAV's receive-from row as its monitor had it at ``t_s`` (its last adjacency at or before),
    those ``gone`` left out, as rows and in rows (as formation_core.batch records it)."""
    latest = {}
    for u, rows in sorted(own_rows.items()):
        held = [r for r in rows if round(r.time_s, 9) <= round(t_s, 9) + 1e-9]
        if held:
            latest[u] = held[-1].receive_from
    return without(latest, gone)


def _local_history(notices: dict, leaves: dict, dt_s: float) -> list[Decision]:
    """``fdi.local``: only a UAV's judges decide about it (formation_core.fdi.monitor), so two UAVs far
    apart can be isolated at one step on the same history, and a judge decides about one a step later
    than another: each UAV once, as the lowest-numbered monitor that first isolated it decided it, in
    the order of the steps; the leaves in between, removed one step after their announcement.  Their
    graphs are left empty: the caller takes the graph after each from every UAV's own row."""
    first: dict[int, tuple] = {}
    for d, by in notices.items():
        key = (round(d.time_s, 9), min(by))
        if d.failed not in first or key < first[d.failed][0]:
            first[d.failed] = (key, d)
    events: list[tuple] = [(key, 0, d) for key, d in first.values()]
    events += [((round(lv.time_s + dt_s, 9), 0), -1, lv) for lv in sorted(leaves.values(), key=lambda lv: lv.uav)]
    events.sort(key=lambda e: e[:2])  # a leave before an isolation of the same step
    history: list[Decision] = []
    for _key, kind, item in events:
        ids = tuple(h.failed for h in history)
        if kind == -1:  # a leave
            history.append(Decision(failed=item.uav, time_s=round(item.time_s + dt_s, 9), before=ids, graph=(),
                                    left=True))
        elif item.failed not in ids:
            history.append(item)
    return history


def _with_leaves(notices: dict, leaves: dict, adjacency: dict, dt_s: float) -> list[Decision]:
    """The settled history of the isolations announced and the leaves: a leave announced at ``t``
    is removed at ``t + dt`` (formation_core.leave), its graph the monitors' rows of its epoch."""
    by_before: dict[tuple, list[Decision]] = {}
    for d in notices:
        by_before.setdefault(d.before, []).append(d)
    pending = sorted(leaves.values(), key=lambda lv: (lv.time_s, lv.uav))
    history: list[Decision] = []
    ids: tuple = ()
    while True:
        best = min(by_before[ids], key=rank) if ids in by_before else None
        lv = pending[0] if pending else None
        if lv is not None and (best is None or round(lv.time_s + dt_s, 9) < round(best.time_s, 9) + 1e-9):
            pending.pop(0)
            rows = {u: list(r.receive_from) for u, r in adjacency.get(len(history) + 1, {}).items()
                    if u != lv.uav and u not in ids}
            best = Decision(failed=lv.uav, time_s=round(lv.time_s + dt_s, 9), before=ids, graph=freeze_graph(rows),
                            left=True)
        if best is None:
            return history
        history.append(best)
        ids = best.history


def _step_times(sim: dict[str, str]) -> dict:
    """The simulator's lockstep step-time statistics from its last health report."""
    out = {k: _float(sim.get(k)) for k in ("step_ms_median", "step_ms_p95")}
    if sim.get("steps_measured", "").isdigit():
        out["steps_measured"] = int(sim["steps_measured"])
    return {k: v for k, v in out.items() if v is not None}


def _float(text) -> "float | None":
    try:
        x = float(text)
    except (TypeError, ValueError):
        return None
    return x if np.isfinite(x) else None


def memory_growth(memory: dict[str, list[float]]) -> dict:
    """Each node's resident memory (its process's) at its first and last health report and at its
    largest, and the largest growth [MB]."""
    if not memory:
        return {}
    growth = {n: m[1] - m[0] for n, m in memory.items()}
    worst = max(growth, key=growth.get)
    return {"max_growth_mb": round(growth[worst], 1), "max_growth_node": worst,
            "peak_mb": round(max(m[2] for m in memory.values()), 1),
            "rss_mb": {n: [round(m[0], 1), round(m[1], 1)] for n, m in sorted(memory.items())}}


def integrity(health: dict[str, dict[str, str]], foreign_samples: Counter) -> dict:
    """What the nodes said of foreign writers and dropped samples in their last health reports, and
    how many samples of another writer the recorder set apart (``/_foreign<topic>`` in the bag)."""
    writers: dict[str, set[str]] = {}
    dropped: dict[str, dict[str, int]] = {}
    for node, values in sorted(health.items()):
        for item in filter(None, values.get("foreign_writers", "").split(";")):
            topic, _, who = item.partition("<-")
            writers.setdefault(topic, set()).update(who.split(","))
        counts = {k[len("dropped_"):]: int(v) for k, v in values.items() if k.startswith("dropped_") and v.isdigit()}
        if counts:
            dropped[node] = counts
    return {"foreign_writers": {t: sorted(w) for t, w in sorted(writers.items())},
            "foreign_samples_recorded": dict(sorted(foreign_samples.items())),
            "dropped_by_nodes": dropped}
