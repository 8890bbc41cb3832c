"""A flight recorded in a bag, back into a :class:`~formation_tools.batch.RunRecord`.

``scripts/formation fly`` records every topic; this module reads the ground
truth, the commands, the index arrays, the adjacency updates, the failure
reports and the fault events back, so ``summary.json``, ``states.csv``,
``fdi.csv`` and the figures of a distributed run come from its bag, with the
same schema as ``sim``.
"""

from __future__ import annotations

from dataclasses import replace
from pathlib import Path

import numpy as np

from fdi_monitor.monitor import Isolation
from fdi_monitor.node import entries_of
from formation_tools import bag
from formation_tools.batch import RunRecord, TopologyChange
from formation_tools.scenario import Scenario
from sim_world.dynamics import Failure
from uav_agent.graph import StabilityReport
from uav_agent.reference import step_index
from uav_agent.ros_common import (FAULT_EVENTS, LOCKSTEP_DEAD, adjacency_topic, cmd_topic, command_of, failure_topic,
                                  fdi_index_topic, ground_truth_topic, odom_topic, odometry_state,
                                  stamp_s)


def from_bag(bag_dir: Path, sc: Scenario, mode: str, wall_time_s: float = 0.0) -> RunRecord:
    """The run recorded in ``bag_dir`` of scenario ``sc`` (its failures replaced by the bag's fault events)."""
    ids = sc.ids
    # the true states: /uavN/ground_truth when the flight had noise, else the odometry itself
    truth_topic = ground_truth_topic if sc.noise_sigma_m > 0 else odom_topic
    by_topic = {truth_topic(u): ("truth", u) for u in ids}
    by_topic.update({cmd_topic(u): ("cmd", u) for u in ids})
    by_topic.update({fdi_index_topic(u): ("fdi", u) for u in ids})
    by_topic.update({adjacency_topic(u): ("adj", u) for u in ids})
    by_topic.update({failure_topic(u): ("fail", u) for u in ids})
    by_topic.update({FAULT_EVENTS: ("fault", 0), LOCKSTEP_DEAD: ("dead", 0)})
    truth: dict[int, dict[int, np.ndarray]] = {}
    cmds: dict[tuple[int, int], np.ndarray] = {}
    fdi = []
    adjacency: dict[int, dict[int, tuple]] = {}   # epoch -> uav -> (row, stable, margin, spanning)
    reports: dict[int, dict] = {}                  # epoch -> {failed, time, reporters}
    faults: dict[int, Failure] = {}
    notes = []
    for topic, _type, _t_ns, msg in bag.read_messages(bag_dir, topics=list(by_topic)):
        kind, u = by_topic[topic]
        if kind == "truth":
            k = step_index(stamp_s(msg.header.stamp), sc.dt_s)
            truth.setdefault(k, {})[u] = odometry_state(msg, u)
        elif kind == "cmd":
            cmds[(step_index(stamp_s(msg.header.stamp), sc.dt_s), u)] = command_of(msg)
        elif kind == "fdi":
            t = stamp_s(msg.header.stamp)
            fdi.extend((t, int(msg.epoch), e) for e in entries_of(msg))
        elif kind == "adj":
            adjacency.setdefault(int(msg.epoch), {})[u] = (sorted(int(j) for j in msg.receive_from), bool(msg.stable),
                                                          float(msg.stability_margin), bool(msg.spanning_tree),
                                                          stamp_s(msg.header.stamp))
        elif kind == "fail":
            r = reports.setdefault(int(msg.epoch), {"failed": int(msg.failed_id), "time": stamp_s(msg.isolation_time),
                                                      "reporters": set(), "deciders": set()})
            r["reporters"].update(int(i) for i in msg.reporting_ids)
            r["deciders"].add(u)
            if r["failed"] != int(msg.failed_id):
                notes.append(f"epoch {msg.epoch}: monitor {u} isolated {msg.failed_id}, another {r['failed']}")
        elif kind == "fault":
            faults.setdefault(int(msg.uav_id), Failure(int(msg.uav_id), stamp_s(msg.onset), msg.kind))
        elif kind == "dead":
            notes.append(f"{msg.participant} lost at step {msg.step} (did not answer in time)")
    steps = sorted(k for k, v in truth.items() if len(v) == len(ids))
    if not steps:
        raise ValueError(f"{bag_dir}: no complete ground-truth step of UAVs {list(ids)}")
    states = np.array([[truth[k][u] for u in ids] for k in steps])
    commands = np.array([[cmds.get((k, u), np.full(2, np.nan)) for u in ids] for k in steps])
    times = np.array([round(k * sc.dt_s, 9) for k in steps])
    fdi.sort(key=lambda r: (r[0], r[2].owner))

    def graph(epoch: int) -> tuple[dict[int, list[int]], StabilityReport]:
        rows = adjacency.get(epoch, {})
        failed = {reports[e]["failed"] for e in reports if e <= epoch}
        g = {u: rows[u][0] for u in sorted(rows) if u not in failed}
        any_row = next(iter(rows.values()), ([], True, float("nan"), True, 0.0))
        return g, StabilityReport(stable=any_row[1], margin=any_row[2], spanning_tree=any_row[3], eigenvalues=())

    g0, rep0 = graph(0)
    topology = [TopologyChange(0.0, g0, rep0)]
    isolations = []
    for epoch in sorted(reports):
        r = reports[epoch]
        g, rep = graph(epoch)
        isolations.append(Isolation(failed=r["failed"], time_s=r["time"], epoch=epoch,
                                    reporters=tuple(sorted(r["reporters"])), receive_from=g, report=rep))
        topology.append(TopologyChange(r["time"], g, rep))
    sc = replace(sc, failures=tuple(sorted(faults.values(), key=lambda f: (f.time_s, f.uav))))
    return RunRecord(scenario=sc, mode=mode, times=times, states=states, commands=commands, fdi=fdi,
                     isolations=isolations, topology=topology, wall_time_s=wall_time_s, notes=notes)
