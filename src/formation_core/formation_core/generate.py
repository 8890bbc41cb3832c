"""Scenario generator: slot layouts, receive-from graphs and the gain search (``scripts/formation scenario new``).

ROS-free.  Three steps, each a function the property tests call:

1. :func:`slots`: ``n`` slots of a ``wedge`` (the paper's triangles, filled row by row from the
   front: 1, 2, 3, ... UAVs a row, so 6 UAVs at 14 m are the paper's slots), a ``grid`` (rows of
   ``ceil(sqrt(n))`` from the front) or a ``ring`` (neighbours ``spacing`` apart), ``spacing`` metres
   between neighbours; ``+y`` is the direction of flight at t = 0 (heading north).
2. :func:`receive_from`: a directed graph in the paper's convention (rows are receivers, Eq. 10):
   UAV ``i`` receives from its ``k`` nearest slots (ties by id).  A spanning tree is made sure of
   (Sec. 3.1 asks for one): the tree grown from the front UAV by Prim's rule (each UAV joins
   through the nearest UAV already in it) gives each UAV one *parent*; a UAV whose ``k`` nearest do
   not hold its parent receives from its parent instead of its ``k``-th nearest.  So every row has
   at most ``k`` entries and the front UAV's information reaches every UAV.
3. :func:`find_gains`: the first of :data:`GAIN_CANDIDATES` (or the gains given) that the Sec. 4
   check finds stable, with a margin of at least :data:`MIN_MARGIN`, on the initial graph and on
   every graph a single failure leads to under Eq. 32 (:func:`single_failure_topologies`).  None
   found is a :class:`GenerateError` naming the worst topology.

:func:`scenario_text` writes the scenario file, commented like ``scenarios/paper.yaml``.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from typing import Mapping, Optional, Sequence

import numpy as np

from formation_core.consensus import Gains
from formation_core.dynamics import FAILURE_KINDS, Failure
from formation_core.errors import ConfigError
from formation_core.fdi.reconnect import reachable_topologies
from formation_core.graph import has_spanning_tree, stability
from formation_core.reference import Turn

SHAPES = ("wedge", "grid", "ring")
MAX_UAVS = 255  #: the UAV ids are 1 to 255 (formation_core.validation.uav_id)
#: tried in order; alpha = beta + 1 with gamma = 1 factors Eq. 22 as (s + 1)(s + beta + mu_k): stable on any graph
GAIN_CANDIDATES = (Gains(2.0, 1.0, 1.0), Gains(3.0, 2.0, 1.0), Gains(1.5, 0.5, 1.0), Gains(3.0, 1.0, 2.0))
MIN_MARGIN = 0.05  #: the margin asked of every topology [1/s]: max Re eig(Gamma) <= -MIN_MARGIN
#: a turn whose rate is this (NaN) gets :func:`turn_rate_deg_s` of the formation (``START:ANGLE`` without ``:RATE``)
AUTO_RATE = float("nan")
DEFAULT_TURNS = (Turn(start_s=40.0, angle_rad=math.radians(90.0), rate_rad_s=AUTO_RATE),)
PAPER_RATE_DEG_S = 12.0  #: the paper's turn rate, pi/15 rad/s: the fastest a generated turn takes


def turn_rate_deg_s(slots_m: Mapping[int, Sequence[float]], speed_m_s: float = 2.0, v_max_m_s: float = 5.0) -> float:
    """The turn rate [deg/s] that keeps every slot's speed, ``speed + omega |r|`` (the slots turn about the
    formation centre), under ``speed + 0.9 (v_max - speed)`` (4.7 m/s with the defaults): a wider formation
    turns more slowly, since an outer UAV saturated at the command limit falls behind and loops (at most
    the paper's 12 deg/s, at least 0.5 deg/s; rounded down to 0.5 deg/s)."""
    r_max = max(math.hypot(x, y) for x, y in slots_m.values())
    omega = 0.9 * (v_max_m_s - speed_m_s) / r_max if r_max > 0 else math.inf
    return max(0.5, min(PAPER_RATE_DEG_S, math.floor(2 * math.degrees(omega)) / 2))
DEFAULT_DURATION_S = 120.0
DEFAULT_FAIL_TIME_S = 75.0
RANGE_PER_SPACING = 1.5  #: detect_range_m = this x spacing (the paper: 20 m at 14 m)


class GenerateError(ConfigError):
    """A scenario that cannot be generated (the reason in the message); nothing was written."""


def slots(n: int, shape: str = "wedge", spacing_m: float = 14.0) -> dict[int, tuple[float, float]]:
    """``{id: (x, y)}`` for ids 1..n, id 1 at the front, then row by row, left to right."""
    _check_count(n)
    if shape not in SHAPES:
        raise GenerateError(f"--shape: got {shape!r}; allowed: one of {list(SHAPES)}")
    if not (isinstance(spacing_m, (int, float)) and math.isfinite(spacing_m) and 0.5 <= spacing_m <= 1000):
        raise GenerateError(f"--spacing: got {spacing_m!r}; allowed: a distance from 0.5 to 1000 m")
    pts: list[tuple[float, float]] = []
    if shape == "ring":
        radius = spacing_m / (2.0 * math.sin(math.pi / n))
        for k in range(n):  # clockwise from the front
            a = math.pi / 2 - 2 * math.pi * k / n
            pts.append((radius * math.cos(a), radius * math.sin(a)))
    else:
        rows: list[tuple[int, int]] = []  # (the row's places on the lattice, UAVs in it)
        if shape == "wedge":
            left = n
            while left > 0:
                rows.append((len(rows) + 1, min(len(rows) + 1, left)))
                left -= rows[-1][1]
            dy = spacing_m * math.sqrt(3.0) / 2.0
        else:
            cols = math.ceil(math.sqrt(n))
            rows = [(cols, min(cols, n - r * cols)) for r in range(math.ceil(n / cols))]
            dy = spacing_m
        top = dy * (len(rows) - 1) / 2.0
        for r, (places, count) in enumerate(rows):
            first = (places - count) // 2  # a last row not full takes the middle places of its lattice row
            for c in range(first, first + count):
                pts.append((spacing_m * (c - (places - 1) / 2.0), top - r * dy))
    return {k + 1: (_clean(x), _clean(y)) for k, (x, y) in enumerate(pts)}


def _clean(v: float) -> float:
    """``v`` with the rounding noise of a zero (``cos(pi / 2)``) taken out."""
    return 0.0 if abs(v) < 1e-9 else float(v)


def _check_count(n) -> None:
    if isinstance(n, bool) or not isinstance(n, int) or not 2 <= n <= MAX_UAVS:
        raise GenerateError(f"--uavs: got {n!r}; allowed: an integer from 2 to {MAX_UAVS}")


def spanning_parents(positions: Mapping[int, Sequence[float]]) -> dict[int, int]:
    """Prim's tree from the front UAV (the largest y, then the smallest id): each other UAV's parent,
    the nearest UAV already in the tree when it joins (ties by distance, then id)."""
    ids = sorted(positions)
    p = {u: np.asarray(positions[u], dtype=float) for u in ids}
    root = min(ids, key=lambda u: (-p[u][1], u))
    tree, parent = [root], {}
    best = {u: (float(np.linalg.norm(p[u] - p[root])), root) for u in ids if u != root}
    while best:
        u = min(best, key=lambda v: (best[v][0], v))
        parent[u] = best.pop(u)[1]
        tree.append(u)
        for v in best:
            d = float(np.linalg.norm(p[v] - p[u]))
            if (d, u) < best[v]:
                best[v] = (d, u)
    return parent


def receive_from(positions: Mapping[int, Sequence[float]], k: int) -> dict[int, list[int]]:
    """UAV ``i`` receives from its ``k`` nearest (ties by id), its spanning-tree parent among them."""
    n = len(positions)
    if isinstance(k, bool) or not isinstance(k, int) or not 1 <= k <= n - 1:
        raise GenerateError(f"--neighbours: got {k!r}; allowed: an integer from 1 to {n - 1} (the other UAVs)")
    ids = sorted(positions)
    p = {u: np.asarray(positions[u], dtype=float) for u in ids}
    parent = spanning_parents(positions)
    rows = {}
    for i in ids:
        near = sorted((j for j in ids if j != i), key=lambda j: (round(float(np.linalg.norm(p[j] - p[i])), 9), j))
        row = near[:k]
        if i in parent and parent[i] not in row:
            row[-1] = parent[i]
        rows[i] = sorted(row)
    return rows


def single_failure_topologies(rf: Mapping[int, Sequence[int]], positions: Mapping[int, Sequence[float]],
                              range_m: float) -> list[tuple[tuple[int, ...], dict[int, list[int]]]]:
    """The initial graph and every graph one isolation leads to under Eq. 32 (what ``gains`` lists first)."""
    pos = {u: np.asarray(v, dtype=float) for u, v in positions.items()}
    return reachable_topologies(rf, pos, range_m, depth=1)


@dataclass(frozen=True)
class GainChoice:
    gains: Gains
    worst_margin: float  #: the largest max Re eig(Gamma) over the topologies [1/s]
    worst_topology: tuple[int, ...]  #: the isolation sequence of that topology (() the initial graph)
    topologies: int
    tried: tuple[tuple[Gains, float, tuple[int, ...]], ...] = field(default=())


def worst_margin(gains: Gains, topologies) -> tuple[float, tuple[int, ...]]:
    """(the largest margin of Sec. 4 over ``topologies``, the isolations of that topology)."""
    worst, where = -math.inf, ()
    for seq, rows in topologies:
        rep = stability(rows, sorted(rows), gains.alpha, gains.beta, gains.gamma)
        if rep.margin > worst:
            worst, where = rep.margin, seq
    return worst, where


def find_gains(rf: Mapping[int, Sequence[int]], positions: Mapping[int, Sequence[float]], range_m: float,
               candidates: Sequence[Gains] = GAIN_CANDIDATES) -> GainChoice:
    """The first candidate stable with margin :data:`MIN_MARGIN` on every single-failure topology."""
    tops = single_failure_topologies(rf, positions, range_m)
    tried = []
    for g in candidates:
        m, where = worst_margin(g, tops)
        tried.append((g, m, where))
        if m <= -MIN_MARGIN:
            return GainChoice(g, m, where, len(tops), tuple(tried))
    lines = "; ".join(f"alpha={g.alpha:g} beta={g.beta:g} gamma={g.gamma:g}: margin {m:+.4f} 1/s "
                      f"{'on the initial graph' if not w else 'after isolating ' + ','.join(map(str, w))}"
                      for g, m, w in tried)
    raise GenerateError(f"no gains are stable with a margin of {MIN_MARGIN:g} 1/s (max Re eig(Gamma) <= "
                        f"{-MIN_MARGIN:g}, Sec. 4) on all {len(tops)} single-failure topologies of this graph: "
                        f"{lines}. Try other --gains, more --neighbours or another --shape")


def parse_turn(text: str) -> Turn:
    """``START:ANGLE[:RATE]`` (s, deg positive clockwise, deg/s); without ``RATE`` the rate is
    :data:`AUTO_RATE`, which :func:`generate` replaces by :func:`turn_rate_deg_s` of the formation."""
    parts = text.split(":")
    try:
        if len(parts) not in (2, 3):
            raise ValueError
        start, angle = float(parts[0]), float(parts[1])
        rate = float(parts[2]) if len(parts) == 3 else 1.0
        if not (math.isfinite(start) and start >= 0 and math.isfinite(angle) and angle != 0
                and math.isfinite(rate) and rate > 0):
            raise ValueError
    except ValueError:
        raise GenerateError(f"--turns {text}: got {text!r}; allowed: START:ANGLE[:RATE], a start >= 0 s, a non-zero "
                            "angle in degrees (positive clockwise) and a rate > 0 deg/s (default: the formation's), "
                            "for example 40:90 or 100:-60:10") from None
    return Turn(start_s=start, angle_rad=math.radians(angle),
                rate_rad_s=math.radians(rate) if len(parts) == 3 else AUTO_RATE)


@dataclass(frozen=True)
class Generated:
    """What :func:`generate` made: the file's text and what the command prints."""

    text: str
    slots: dict[int, tuple[float, float]]
    receive_from: dict[int, list[int]]
    choice: GainChoice
    failures: tuple[Failure, ...]
    detect_range_m: float
    root: int


def default_failure(ids: Sequence[int], seed: int, time_s: float = DEFAULT_FAIL_TIME_S) -> Failure:
    """One ``stop`` failure of a UAV drawn from ``seed``."""
    rng = np.random.default_rng(seed)
    return Failure(uav=int(ids[int(rng.integers(len(ids)))]), time_s=time_s, kind="stop")


def generate(name: str, n: int, shape: str = "wedge", neighbours: int = 2, spacing_m: float = 14.0,
             turns: Sequence[Turn] = DEFAULT_TURNS, seed: int = 1, failures: Optional[Sequence[Failure]] = None,
             duration_s: float = DEFAULT_DURATION_S, gains: Optional[Gains] = None,
             command: str = "") -> Generated:
    """A whole scenario: raises :class:`GenerateError` (a ConfigError) naming the option when it cannot."""
    if not name or not all(c.isalnum() or c in "-_" for c in name):
        raise GenerateError(f"NAME: got {name!r}; allowed: letters, digits, '-' and '_'")
    pts = slots(n, shape, spacing_m)
    auto = math.radians(turn_rate_deg_s(pts))
    turns = tuple(Turn(t.start_s, t.angle_rad, auto) if math.isnan(t.rate_rad_s) else t for t in turns)
    rf = receive_from(pts, neighbours)
    assert has_spanning_tree(rf, sorted(rf))
    range_m = _clean(RANGE_PER_SPACING * spacing_m)
    choice = find_gains(rf, pts, range_m, (gains,) if gains is not None else GAIN_CANDIDATES)
    if failures is None:
        failures = (default_failure(sorted(pts), seed, min(DEFAULT_FAIL_TIME_S, 0.6 * duration_s)),)
    for f in failures:
        if f.kind not in FAILURE_KINDS:
            raise GenerateError(f"--fail: kind {f.kind!r}; allowed: one of {list(FAILURE_KINDS)}")
    root = min(pts, key=lambda u: (-pts[u][1], u))
    text = scenario_text(name, pts, rf, choice, turns, failures, seed, duration_s, range_m, shape, neighbours,
                         spacing_m, root, command)
    return Generated(text, pts, rf, choice, tuple(failures), range_m, root)


def scenario_text(name, pts, rf, choice: GainChoice, turns, failures, seed, duration_s, range_m, shape, k,
                  spacing_m, root, command) -> str:
    """The scenario file, commented key by key as ``scenarios/paper.yaml`` is."""
    g = choice.gains
    out = [f"# Generated by {command or 'scripts/formation scenario new ' + name}",
           f"# {len(pts)} UAVs in a {shape}, {spacing_m:g} m between neighbours; each UAV receives from its {k} "
           "nearest",
           f"# slots (the spanning tree from UAV {root}, the front, takes the place of the farthest where needed).",
           "# Units: m, s, deg (angles), m/s.",
           f"name: \"{name}\"",  # quoted: a name such as 1e3, 123 or true is text
           f'description: "Generated: {len(pts)} UAVs, {shape}, {k} neighbours, {len(turns)} turn(s), '
           f'{len(failures)} failure(s)"',
           "uavs:                      # slots r_iF^0 relative to the formation centre [m], +y the direction of flight"]
    out += [f"  - {{id: {u}, slot: [{x!r}, {y!r}]}}" for u, (x, y) in sorted(pts.items())]
    out += ["graph:",
            "  receive_from:            # N_i: UAV i receives from these (edge j -> i, Eq. 10)"]
    out += [f"    {i}: [{', '.join(map(str, row))}]" for i, row in sorted(rf.items())]
    where = "the initial graph" if not choice.worst_topology else \
        "after isolating " + ",".join(map(str, choice.worst_topology))
    out += [f"gains: {{alpha: {g.alpha!r}, beta: {g.beta!r}, gamma: {g.gamma!r}}}   # Eq. 13; Sec. 4: stable on all "
            f"{choice.topologies} single-failure",
            f"                           # topologies, worst margin {choice.worst_margin:.4f} 1/s ({where})",
            "vehicle:",
            "  alpha_v_s: 0.5           # autopilot time constants of Eq. 1 [s]",
            "  alpha_w_s: 0.5",
            "  d_m: 0.5                 # output point offset of Eq. 3 [m]",
            "  v_c_max_m_s: 5.0         # Table 1",
            "  omega_c_max_rad_s: 1.0   # Table 1",
            "timing:",
            "  control_period_s: 0.05   # 20 Hz control with zero-order hold",
            "  physics_substeps: 4      # RK4 steps per control period",
            "formation:",
            "  speed_m_s: 2.0           # v_F^d = 2 R(Theta) [0, 1]",
            "  centre0: [0.0, 0.0]"]
    if turns:
        out.append("  turns:                   # angle positive clockwise")
        out += [f"    - {{start_s: {t.start_s!r}, angle_deg: {_deg(t.angle_rad)!r}, "
                f"rate_deg_s: {_deg(t.rate_rad_s)!r}}}" for t in turns]
    else:
        out.append("  turns: []")
    out += ["initial: {heading_deg: 90.0, speed_m_s: 2.0}   # heading north, flying at formation speed"]
    if failures:
        out.append("failures:")
        out += [f"  - {{uav: {f.uav}, time_s: {f.time_s!r}, kind: {f.kind}}}" for f in failures]
    else:
        out.append("failures: []")
    out += ["fdi:",
            "  enabled: true",
            "  method: conformance      # conformance (default) | residual (a twin) | paper (Eq. 26 to 29)",
            "  buffer_s: 5.0            # T_buffer",
            f"  detect_range_m: {range_m!r}     # R of Eq. 32 ({RANGE_PER_SPACING:g} x the spacing)",
            "  threshold_model: scheduled   # scheduled (default) | paper (Eq. 28/29 with T_min = 0)",
            "  settle_s: 10.0           # the turn phase falls back to 0 over this time after a turn",
            f"  thresholds_file: {name}.thresholds.yaml   # written by `scripts/formation calibrate {name}`",
            "noise:",
            "  position_sigma_m: 0.0    # standard deviation of the noise on every observed position [m]",
            f"  seed: {seed}",
            f"duration_s: {float(duration_s)!r}", ""]
    return "\n".join(out)


def _deg(rad: float) -> float:
    """Degrees that read back to ``rad`` exactly where a short decimal does (10 significant digits first)."""
    d = math.degrees(rad)
    for digits in range(6, 17):
        s = float(f"{d:.{digits}g}")
        if math.radians(s) == rad:
            return s
    return d
