"""Threshold calibration from failure-free flights: ``scripts/formation calibrate`` (Table 2's analogue).

The scenario's manoeuvres are flown without failures on every topology the
detector can lead to from the initial one: the initial graph, the graph after
each single isolation (Eq. 32), and the graphs of the scenario's own failure
sequence.  For each method (``residual``, ``paper``) and each threshold model
it writes, per UAV:

- ``scheduled``: ``straight_m`` = max(floor, margin x the largest value seen
  outside turns) and the turn envelope ``[[tau_s, threshold_m], ...]`` =
  max(floor, margin x the largest value seen within +-``bin_s`` of each
  manoeuvre time ``tau``);
- ``paper``: Eq. 28/29 as in Table 2: ``t_min = 0``, ``t_max`` = the largest
  value seen, over the heading (or, for the UAVs in ``fdi.paper_variable``,
  the speed) range seen.
"""

from __future__ import annotations

import math
from dataclasses import replace
from typing import Callable, Optional

import numpy as np

from formation_core import batch
from formation_core.fdi.indices import CALIBRATED
from formation_core.fdi.reconnect import after_failures, default_degrees
from formation_core.fdi.thresholds import ScheduledThreshold, ThresholdTable, wrap_angle
from formation_core.graph import copy_receive_from
from formation_core.scenario import Scenario

FLOOR_M = 0.3
MARGIN = 1.5
BIN_S = 0.5


def calibration_topologies(sc: Scenario) -> list[tuple[tuple[int, ...], dict[int, list[int]]]]:
    """(absent UAVs, receive-from map) for every graph calibrated on: initial, single isolations,
    and the scenario's own failure sequence (Eq. 32)."""
    base = copy_receive_from(sc.receive_from)
    k_def = default_degrees(base)
    positions = sc.slot_positions()
    seqs = [[u] for u in sc.ids]
    scenario_seq = [f.uav for f in sorted(sc.failures, key=lambda f: f.time_s)]
    seqs += [scenario_seq[:n] for n in range(2, len(scenario_seq) + 1)]
    return [((), base)] + [(tuple(seq), after_failures(base, seq, k_def, positions, sc.fdi.detect_range_m))
                           for seq in seqs]


def _flight(sc: Scenario, absent: tuple[int, ...], rows: dict[int, list[int]]) -> Scenario:
    rf = {u: tuple(rows.get(u, ())) for u in sc.ids}
    inf = ThresholdTable(model="scheduled", settle_s=sc.fdi.thresholds.settle_s,
                         scheduled={u: ScheduledThreshold(math.inf) for u in sc.ids})
    return replace(sc, receive_from=rf, failures=(), noise_sigma_m=0.0,
                   fdi=replace(sc.fdi, enabled=False, thresholds=inf))


def calibrate(sc: Scenario, progress: Optional[Callable[[str], None]] = None, command: str = "") -> dict:
    """The thresholds file's content (a plain dict, ready for YAML)."""
    settle = sc.fdi.thresholds.settle_s
    ref = sc.reference()
    tops = calibration_topologies(sc)
    # samples[method][uav] -> list of (tau or None, value, heading, speed)
    samples: dict[str, dict[int, list[tuple]]] = {m: {u: [] for u in sc.ids} for m in CALIBRATED}
    for n, (absent, rows) in enumerate(tops):
        for method in CALIBRATED:
            flight = _flight(sc, absent, rows)
            flight = replace(flight, fdi=replace(flight.fdi, method=method))
            if progress:
                progress(f"calibrate: flight {n + 1}/{len(tops)} method {method}, absent {list(absent) or 'none'}")
            rec = batch.run(flight)
            step_of = {float(t): k for k, t in enumerate(rec.times)}
            for t, _epoch, e in rec.fdi:
                if e.owner in absent or any(m in absent for m in e.members):
                    continue
                key = e.members[0] if method == "residual" else e.owner
                k = step_of[t]
                s = rec.states[k, sc.ids.index(key)]
                samples[method][key].append((ref.manoeuvre_time(t, settle), e.normalised_m,
                                             wrap_angle(float(s[2])), float(s[3])))
    out: dict = {"scenario": sc.name, "generated_by": command or f"scripts/formation calibrate {sc.name}",
                 "floor_m": FLOOR_M, "margin": MARGIN, "settle_s": settle}
    for method in CALIBRATED:
        sched, paper = {}, {}
        for u in sc.ids:
            rows_u = samples[method][u]
            straight = [v for tau, v, _, _ in rows_u if tau is None]
            turn = [(tau, v) for tau, v, _, _ in rows_u if tau is not None]
            sched[u] = {"straight_m": _round(max(FLOOR_M, MARGIN * max(straight, default=0.0))),
                        "turn": _envelope(turn)}
            var = sc.paper_variables.get(u, "heading")
            xs = [h if var == "heading" else v for _, _, h, v in rows_u]
            paper[u] = {"variable": var, "t_min": 0.0, "t_max": _round(max(v for _, v, _, _ in rows_u)),
                        "x_min": _round(min(xs)), "x_max": _round(max(xs))}
        out[method] = {"scheduled": sched, "paper": paper}
    return out


def _envelope(turn: list[tuple[float, float]]) -> list[list[float]]:
    if not turn:
        return []
    taus = np.array([t for t, _ in turn])
    vals = np.array([v for _, v in turn])
    grid = np.arange(0.0, taus.max() + BIN_S, BIN_S)
    env = []
    for g in grid:
        near = vals[np.abs(taus - g) <= BIN_S + 1e-9]
        env.append([_round(float(g)), _round(max(FLOOR_M, MARGIN * (near.max() if near.size else 0.0)))])
    return env


def _round(x: float) -> float:
    return float(f"{x:.6g}")


def floor_table(sc: Scenario, command: str = "") -> dict:
    """A thresholds file with the residual method at the floor everywhere: what :func:`calibrate` gives the
    residual index of a noise-free flight (the twin predicts the turns), without flying 2 (N + 1) calibration
    flights: all the conformance index (the default) reads of it is the floor; the speed bench's generated
    scenarios and ``scenario new`` without ``--calibrate`` write it."""
    return {"scenario": sc.name, "generated_by": command or "formation_tools.calibrate.floor_table",
            "floor_m": FLOOR_M, "margin": MARGIN, "settle_s": sc.fdi.thresholds.settle_s,
            "residual": {"scheduled": {u: {"straight_m": FLOOR_M, "turn": []} for u in sc.ids},
                         "paper": {u: {"variable": "heading", "t_min": 0.0, "t_max": FLOOR_M,
                                       "x_min": -math.pi, "x_max": math.pi} for u in sc.ids}}}
