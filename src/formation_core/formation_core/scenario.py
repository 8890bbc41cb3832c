"""Scenario files: load, validate, override.

A scenario is a plain YAML file (``scenarios/paper.yaml`` is the paper's and
the default everywhere).  Loading validates every key and rejects a bad file
with a :class:`ConfigError` that names the key, the value and what is
allowed.  The threshold table lives in a second YAML file next to it
(``fdi.thresholds_file``), written by ``scripts/formation calibrate``.
"""

from __future__ import annotations

import math
import re
from dataclasses import dataclass, field, replace
from pathlib import Path
from typing import Any, Mapping, Optional, Sequence

import numpy as np
import yaml

from formation_core.consensus import Gains
from formation_core.dynamics import FAILURE_KINDS, FAILURES, Failure, VehicleParams, initial_states
from formation_core.errors import ConfigError, GraphError
from formation_core.fdi.indices import METHODS
from formation_core.fdi.monitor import FdiConfig
from formation_core.fdi.thresholds import MODELS, VARIABLES, ThresholdTable, load_table
from formation_core.graph import has_spanning_tree, validate_receive_from
from formation_core.leave import Leave
from formation_core.links import MAX_DELAY_STEPS, MAX_LOSS, RADIO_LOSS, LinkModel
from formation_core.ranging import RangingConfig
from formation_core.reference import FormationReference, Turn
from formation_core.validation import fail, integer, mapping, number, uav_id, value
from formation_core.wind import STILL, WindConfig
from formation_core.wind import check as check_wind

DEFAULT_SCENARIO = "paper"

# The rules of the keys a command line can override too: one rule, one message, in both places.
DURATION = dict(check=lambda x: 0 < x <= 36000, allowed="a duration > 0 and at most 36000 s")
NOISE = dict(check=lambda x: 0 <= x <= 10, allowed="a standard deviation from 0 to 10 m")
SEED_MAX = 2**31 - 1  #: the noise seed is an integer from 0 to this (what sim_world's parameter takes)
LOSS = dict(check=lambda x: 0 <= x <= MAX_LOSS, allowed=f"a probability from 0 to {MAX_LOSS}")


def scenarios_dir() -> Path:
    """The ``scenarios/`` folder: ``FORMATION_SCENARIOS``, else ``$FORMATION_ROOT/scenarios``, else found upwards."""
    import os

    env = os.environ.get("FORMATION_SCENARIOS")
    if env:
        return Path(env)
    root = os.environ.get("FORMATION_ROOT")
    if root and (Path(root) / "scenarios").is_dir():
        return Path(root) / "scenarios"
    for base in [Path.cwd(), *Path(__file__).resolve().parents]:
        cand = base / "scenarios"
        if (cand / f"{DEFAULT_SCENARIO}.yaml").is_file():
            return cand
    return Path.cwd() / "scenarios"


def resolve(name_or_path: Optional[str]) -> Path:
    """A scenario path from a path or a bare name (``paper`` -> ``scenarios/paper.yaml``)."""
    if not name_or_path:
        name_or_path = DEFAULT_SCENARIO
    p = Path(name_or_path)
    if p.suffix in (".yaml", ".yml") or p.exists():
        if not p.exists():
            raise ConfigError(f"scenario file {p} does not exist")
        if not p.is_file():
            raise ConfigError(f"scenario {p}: not a file; expected a scenario's .yaml file or a name in scenarios/")
        return p
    cand = scenarios_dir() / f"{name_or_path}.yaml"
    if not cand.is_file():
        known = sorted(q.stem for q in scenarios_dir().glob("*.yaml") if not q.stem.endswith(".thresholds"))
        raise ConfigError(f"no scenario named {name_or_path!r}; known: {known} (or give a path to a .yaml file)")
    return cand


@dataclass(frozen=True)
class Scenario:
    """A validated scenario (units in the names: s, m, rad)."""

    name: str
    path: Optional[Path]
    ids: tuple[int, ...]
    slots: Mapping[int, tuple[float, float]]
    receive_from: Mapping[int, tuple[int, ...]]
    gains: Gains
    vehicle: VehicleParams
    dt_s: float
    substeps: int
    speed_m_s: float
    centre0: tuple[float, float]
    turns: tuple[Turn, ...]
    initial_heading_rad: float
    initial_speed_m_s: float
    failures: tuple[Failure, ...]
    fdi: FdiConfig
    noise_sigma_m: float
    seed: int
    duration_s: float
    thresholds_path: Optional[Path] = None
    paper_variables: Mapping[int, str] = field(default_factory=dict)
    #: the scenario's failures that a shortened flight (``--duration``) never reaches
    left_out: tuple[Failure, ...] = ()
    #: delay and loss on the agents' neighbour links (formation_core.links), seeded by ``seed``
    links: LinkModel = field(default_factory=LinkModel)
    #: graceful leaves (formation_core.leave)
    leaves: tuple[Leave, ...] = ()
    wind: WindConfig = STILL
    #: radio ranging between the UAVs (formation_core.ranging), seeded by ``seed``
    ranging: RangingConfig = field(default_factory=RangingConfig)

    @property
    def wind_seed(self) -> int:
        """The wind's seed: ``wind.seed``, else the noise seed (the wind draws from a stream of its own)."""
        return self.seed if self.wind.seed is None else self.wind.seed

    @property
    def ranging_every(self) -> int:
        """Control steps from one round of radio ranges to the next (``ranging.period_s``; 1: every step)."""
        return self.ranging.round_steps(self.dt_s)

    @property
    def n_steps(self) -> int:
        """The control steps of the flight (``duration_s / dt_s``, rounded)."""
        return int(round(self.duration_s / self.dt_s))

    def reference(self) -> FormationReference:
        """The formation reference every agent and monitor knows (slots, turns, speed, centre)."""
        return FormationReference(self.slots, self.turns, self.speed_m_s, self.centre0)

    def slot_positions(self) -> dict[int, np.ndarray]:
        """Every UAV's desired output point at t = 0 [m] (the formation is rigid: distances hold at any time)."""
        ref = self.reference().sample(0.0)
        return {u: ref.centre + ref.slots[k] for k, u in enumerate(self.ids)}

    def initial_states(self) -> np.ndarray:
        """Every output point on its slot at t = 0, one heading and speed (paper-notes section 4)."""
        ref = self.reference().sample(0.0)
        pts = np.array([ref.centre + ref.slots[k] for k in range(len(self.ids))])
        return initial_states(self.ids, pts, self.initial_heading_rad, self.initial_speed_m_s, self.vehicle.d_m)

    def with_overrides(self, *, fdi: Optional[bool] = None, failures: Optional[Sequence[Failure]] = None,
                       duration_s: Optional[float] = None, seed: Optional[int] = None,
                       noise_sigma_m: Optional[float] = None, method: Optional[str] = None,
                       threshold_model: Optional[str] = None, delay_steps: Optional[int] = None,
                       loss: Optional[float] = None, leaves: Optional[Sequence[Leave]] = None,
                       wind: Optional[WindConfig] = None, wind_compensation: Optional[bool] = None) -> "Scenario":
        """The scenario with command-line overrides, each checked by the rule of the key it overrides.

        A ``duration_s`` that ends the flight before some of the scenario's own failures leaves
        them out (listed in :attr:`left_out`); failures given explicitly must fall in the flight.
        """
        sc = self
        if fdi is not None:
            sc = replace(sc, fdi=replace(sc.fdi, enabled=fdi))
        if method is not None or threshold_model is not None:
            if method is not None and method not in METHODS:
                raise ConfigError(f"--method {method!r}: allowed {list(METHODS)}")
            if threshold_model is not None and threshold_model not in MODELS:
                raise ConfigError(f"--threshold-model {threshold_model!r}: allowed {list(MODELS)}")
            fdi = replace(sc.fdi, method=method or sc.fdi.method,
                          thresholds=replace(sc.fdi.thresholds, model=threshold_model or sc.fdi.thresholds.model))
            sc = replace(sc, fdi=fdi)
            if sc.thresholds_path:
                sc = replace(sc, fdi=replace(fdi, thresholds=_load_table(sc, fdi.method)))
        if failures is not None:
            sc = replace(sc, failures=tuple(failures), left_out=())
        if duration_s is not None:
            sc = replace(sc, duration_s=value(duration_s, "--duration (duration_s)", **DURATION))
            if failures is None:
                kept = tuple(f for f in sc.failures if f.time_s <= sc.duration_s)
                sc = replace(sc, failures=kept, left_out=sc.left_out + tuple(f for f in sc.failures if f not in kept))
        if seed is not None:
            sc = replace(sc, seed=integer(seed, "--seed (noise.seed)", 0, SEED_MAX))
            sc = replace(sc, links=replace(sc.links, seed=sc.seed))
        if delay_steps is not None:
            sc = replace(sc, links=replace(sc.links, delay_steps=integer(delay_steps, "--delay (links.delay_steps)",
                                                                         0, MAX_DELAY_STEPS)))
        if loss is not None:
            sc = replace(sc, links=replace(sc.links, loss=value(loss, "--loss (links.loss)", **LOSS)))
        if leaves is not None:
            sc = replace(sc, leaves=tuple(leaves))
        if noise_sigma_m is not None:
            sc = replace(sc, noise_sigma_m=value(noise_sigma_m, "--noise (noise.position_sigma_m)", **NOISE))
        if wind is not None:
            sc = replace(sc, wind=check_wind(replace(wind, seed=sc.wind.seed), "--wind (wind)"))
        if wind_compensation is not None:
            sc = replace(sc, fdi=replace(sc.fdi, wind_compensation=bool(wind_compensation)))
        _check_run(sc)
        return sc


def parse_failure(item: Any, key: str, ids: Sequence[int]) -> Failure:
    """One ``{uav, time_s, kind, value}`` entry of a scenario's ``failures``; raises :class:`ConfigError`
    naming ``key`` (``value``: the kind's VALUE of :data:`~formation_core.dynamics.FAILURES`, its
    default when left out)."""
    d = mapping(item, key, ("uav", "time_s", "kind", "value"), ("uav", "time_s"))
    kind = d.get("kind", "stop")
    if kind not in FAILURE_KINDS:
        raise fail(f"{key}.kind", kind, f"one of {list(FAILURE_KINDS)}")
    raw_value = d.get("value")
    if isinstance(raw_value, float) and math.isnan(raw_value):  # a message's NaN means the default; a user's is a slip
        raise fail(f"{key}.value", raw_value, f"for kind {kind!r}: {FAILURES[kind].allowed()}, or VALUE left out for "
                   "the default")
    try:
        v = FAILURES[kind].check(raw_value, f"{key}.value")
    except ValueError as exc:
        raise ConfigError(str(exc)) from None
    return Failure(uav=uav_id(d["uav"], f"{key}.uav", ids),
                   time_s=number(d, "time_s", key, check=lambda x: x >= 0, allowed="a time >= 0 [s]"), kind=kind,
                   value=v)


def kinds_help() -> str:
    """Every failure kind with its VALUE (default, unit, range): the ``--fail`` help, from the one table."""
    return "; ".join(f"{k}" + (f" (VALUE {s.value_means}: {s.allowed()})" if s.takes_value else "")
                     for k, s in FAILURES.items())


def parse_leave(item: Any, key: str, ids: Sequence[int]) -> Leave:
    """One ``{uav, time_s}`` entry of a scenario's ``leave``; raises :class:`ConfigError` naming ``key``."""
    d = mapping(item, key, ("uav", "time_s"), ("uav", "time_s"))
    return Leave(uav=uav_id(d["uav"], f"{key}.uav", ids),
                 time_s=number(d, "time_s", key, check=lambda x: x >= 0, allowed="a time >= 0 [s]"))


def parse_leave_option(text: str, ids: Sequence[int]) -> Leave:
    """``UAV@TIME`` (``--leave 4@30``); raises :class:`ConfigError`."""
    key = f"--leave {text}"
    try:
        uav_s, sep, time_s = text.partition("@")
        if not sep:
            raise ValueError
        return parse_leave({"uav": int(uav_s), "time_s": float(time_s)}, key, ids)
    except ValueError as exc:
        if isinstance(exc, ConfigError):
            raise
        raise ConfigError(f"{key}: got {text!r}; allowed: UAV@TIME, for example 4@30") from None


def parse_fail_option(text: str, ids: Sequence[int], key: Optional[str] = None) -> Failure:
    """``UAV@TIME[:KIND[:VALUE]]`` (``--fail 3@62.5:stop``, ``--fail 2@60:drift:0.05``, and each entry of
    ``sim_world``'s ``failures`` parameter); raises :class:`ConfigError` naming ``key`` (default ``--fail TEXT``)."""
    key = key or f"--fail {text}"
    try:
        head, _, rest = text.partition(":")
        kind, _, val = rest.partition(":")
        uav_s, _, time_s = head.partition("@")
        item = {"uav": int(uav_s), "time_s": float(time_s), "kind": kind or "stop"}
        if val:
            item["value"] = float(val)
        return parse_failure(item, key, ids)
    except ValueError as exc:
        if isinstance(exc, ConfigError):
            raise
        raise ConfigError(f"{key}: got {text!r}; allowed: UAV@TIME[:KIND[:VALUE]], for example 1@85:stop or "
                          f"2@60:drift:0.02; kinds: {list(FAILURE_KINDS)}") from None


def format_fail_option(failure: Failure) -> str:
    """The ``UAV@TIME:KIND[:VALUE]`` text :func:`parse_fail_option` reads back (numbers exact: ``repr``)."""
    text = f"{failure.uav}@{failure.time_s!r}:{failure.kind}"
    return text if failure.value is None else f"{text}:{failure.value!r}"


def parse_wind(raw: Any, key: str = "wind") -> WindConfig:
    """The ``wind`` key: ``{speed_m_s, direction_deg, gust_sigma_m_s, gust_tau_s, seed}`` (all optional; still air
    when left out)."""
    w = mapping(raw or {}, key, ("speed_m_s", "direction_deg", "gust_sigma_m_s", "gust_tau_s", "seed"))
    seed = w.get("seed")
    cfg = WindConfig(**{k: w.get(k, getattr(STILL, k)) for k in ("speed_m_s", "direction_deg", "gust_sigma_m_s",
                                                                    "gust_tau_s")},
                     seed=None if seed is None else integer(seed, f"{key}.seed", 0, SEED_MAX))
    return check_wind(cfg, key)


def parse_ranging(raw: Any, key: str = "ranging") -> RangingConfig:
    """The ``ranging`` key: ``{enabled, sigma_m, period_s}`` (all optional; on, with 0.1 m of noise, every control
    step, when left out)."""
    r = mapping(raw or {}, key, ("enabled", "sigma_m", "period_s"))
    try:
        return RangingConfig(**r)
    except ValueError as exc:
        raise ConfigError(str(exc)) from None


class ScenarioLoader(yaml.SafeLoader):
    """PyYAML's safe loader with two of a careless hand's slips caught: a key given twice in one mapping is an
    error naming it and both lines (PyYAML keeps the last one without a word), and a number written with an
    exponent but no point or no exponent sign (``1e-3``, ``1.0e300``) is a number, as YAML 1.2 reads it (YAML 1.1,
    which PyYAML follows, reads it as a string)."""

    def construct_mapping(self, node, deep=False):
        if isinstance(node, yaml.MappingNode):
            seen: dict = {}
            for key_node, _value in node.value:
                if key_node.tag in ("tag:yaml.org,2002:merge", "tag:yaml.org,2002:value"):
                    continue  # `<<: *defaults`: its keys may be given again here, which is what it is for
                key, line = self.construct_object(key_node, deep=True), key_node.start_mark.line + 1
                try:
                    if key in seen:
                        raise yaml.constructor.ConstructorError(
                            None, None, f"the key {key!r} is given twice in one mapping (lines {seen[key]} and "
                            f"{line}); give it once", key_node.start_mark)
                    seen[key] = line
                except TypeError:  # an unhashable key: PyYAML's own error says so
                    break
        return super().construct_mapping(node, deep=deep)


ScenarioLoader.add_implicit_resolver(
    "tag:yaml.org,2002:float",
    re.compile(r"^[-+]?(?:[0-9][0-9_]*(?:\.[0-9_]*)?|\.[0-9][0-9_]*)[eE][-+]?[0-9]+$"),
    list("-+0123456789."))


def parse_yaml(text: str):
    """``text`` parsed as a scenario file is (:class:`ScenarioLoader`)."""
    return yaml.load(text, Loader=ScenarioLoader)


def load(name_or_path: Optional[str] = None, *, require_thresholds: bool = True) -> Scenario:
    """Load and validate a scenario file (a name in ``scenarios/`` or a path)."""
    path = resolve(name_or_path)
    try:
        raw = parse_yaml(path.read_text(encoding="utf-8"))
    except yaml.YAMLError as exc:
        raise ConfigError(f"{path}: not valid YAML: {exc}") from None
    except UnicodeDecodeError as exc:
        raise ConfigError(f"{path}: not a UTF-8 text file ({exc.reason} at byte {exc.start}); a scenario is "
                          "YAML in UTF-8") from None
    return from_dict(raw, path=path, require_thresholds=require_thresholds)


TOP_KEYS = ("name", "description", "uavs", "graph", "gains", "vehicle", "timing", "formation", "initial",
            "failures", "fdi", "noise", "wind", "duration_s", "links", "leave", "ranging")


def from_dict(raw: Any, *, path: Optional[Path] = None, require_thresholds: bool = True) -> Scenario:
    """Validate a scenario already parsed from YAML."""
    top = mapping(raw, "scenario", TOP_KEYS, ("uavs", "graph"))
    name = top.get("name", path.stem if path else "scenario")
    # the name goes into run folders' names (runs/<stamp>-<name>-...): a path in it would write elsewhere
    if not isinstance(name, str) or not name or not all(c.isalnum() or c in "-_." for c in name):
        given = "" if "name" in top else " (no name key: the file's name)"
        raise fail("name", name, f"letters, digits, '-', '_' and '.', as it names the run folders{given}")

    uavs = top["uavs"]
    if not isinstance(uavs, list) or len(uavs) < 2:
        raise fail("uavs", uavs, "a list of at least two {id, slot: [x, y]} entries")
    ids, slots = [], {}
    for k, item in enumerate(uavs):
        d = mapping(item, f"uavs[{k}]", ("id", "slot"), ("id", "slot"))
        uid = uav_id(d["id"], f"uavs[{k}].id")
        if uid in slots:
            raise fail(f"uavs[{k}].id", uid, "ids that are unique")
        slot = d["slot"]
        if (not isinstance(slot, list) or len(slot) != 2
                or not all(isinstance(v, (int, float)) and not isinstance(v, bool) and math.isfinite(v) for v in slot)):
            raise fail(f"uavs[{k}].slot", slot, "[x, y] in metres, two finite numbers")
        same = [u for u, xy in slots.items() if xy == (float(slot[0]), float(slot[1]))]
        if same:  # two UAVs steered to one point: the triangles of the index sets have a side of 0 m there
            raise fail(f"uavs[{k}].slot", slot, f"a slot of its own (UAV {same[0]} has this one)")
        ids.append(uid)
        slots[uid] = (float(slot[0]), float(slot[1]))
    ids_t = tuple(sorted(ids))

    graph = mapping(top["graph"], "graph", ("receive_from",), ("receive_from",))
    rf_raw = graph["receive_from"]
    if not isinstance(rf_raw, Mapping):
        raise fail("graph.receive_from", rf_raw, "a mapping UAV id -> list of UAV ids it receives from")
    rf: dict[int, tuple[int, ...]] = {}
    for i, nbrs in rf_raw.items():
        ii = uav_id(i, f"graph.receive_from key {i!r}", ids_t)
        if not isinstance(nbrs, list):
            raise fail(f"graph.receive_from.{i}", nbrs, "a list of UAV ids")
        rf[ii] = tuple(uav_id(j, f"graph.receive_from.{i}", ids_t) for j in nbrs)
    if set(rf) != set(ids_t):
        raise fail("graph.receive_from", sorted(rf),
                   f"one entry for each UAV {list(ids_t)}; missing {sorted(set(ids_t) - set(rf))}")
    try:
        validate_receive_from(rf, ids_t)
    except GraphError as exc:
        raise ConfigError(f"graph.receive_from: {exc}") from None
    if not has_spanning_tree(rf, ids_t):
        raise fail("graph.receive_from", {k: list(v) for k, v in rf.items()},
                    "a graph with a directed spanning tree (some UAV's information must reach all)")

    g = mapping(top.get("gains", {}), "gains", ("alpha", "beta", "gamma"))
    pos = dict(check=lambda x: x > 0, allowed="a finite number > 0")
    gains = Gains(alpha=number(g, "alpha", "gains", 2.0, **pos), beta=number(g, "beta", "gains", 1.0, **pos),
                  gamma=number(g, "gamma", "gains", 1.0, **pos))

    v = mapping(top.get("vehicle", {}), "vehicle",
                ("alpha_v_s", "alpha_w_s", "d_m", "v_c_max_m_s", "omega_c_max_rad_s"))
    vehicle = VehicleParams(alpha_v_s=number(v, "alpha_v_s", "vehicle", 0.5, **pos),
                            alpha_w_s=number(v, "alpha_w_s", "vehicle", 0.5, **pos),
                            d_m=number(v, "d_m", "vehicle", 0.5, **pos),
                            v_c_max_m_s=number(v, "v_c_max_m_s", "vehicle", 5.0, **pos),
                            omega_c_max_rad_s=number(v, "omega_c_max_rad_s", "vehicle", 1.0, **pos))

    tm = mapping(top.get("timing", {}), "timing", ("control_period_s", "physics_substeps"))
    dt = number(tm, "control_period_s", "timing", 0.05, check=lambda x: 0.001 <= x <= 1.0,
                 allowed="a period from 0.001 to 1.0 s")
    sub = tm.get("physics_substeps", 4)
    if isinstance(sub, bool) or not isinstance(sub, int) or not 1 <= sub <= 100:
        raise fail("timing.physics_substeps", sub, "an integer from 1 to 100")

    fm = mapping(top.get("formation", {}), "formation", ("speed_m_s", "centre0", "turns"))
    # above the command limit the UAVs could never reach their slots (the formation would leave them behind)
    speed = number(fm, "speed_m_s", "formation", 2.0, check=lambda x: 0 <= x <= vehicle.v_c_max_m_s,
                   allowed=f"a speed from 0 to the command limit vehicle.v_c_max_m_s = {vehicle.v_c_max_m_s:g} [m/s]")
    centre0 = fm.get("centre0", [0.0, 0.0])
    if (not isinstance(centre0, list) or len(centre0) != 2
            or not all(isinstance(c, (int, float)) and not isinstance(c, bool) and math.isfinite(c) for c in centre0)):
        raise fail("formation.centre0", centre0, "[x, y] in metres, finite numbers")
    turns = []
    for k, item in enumerate(fm.get("turns", []) or []):
        key = f"formation.turns[{k}]"
        d = mapping(item, key, ("start_s", "angle_deg", "rate_deg_s"), ("start_s", "angle_deg", "rate_deg_s"))
        turns.append(Turn(start_s=number(d, "start_s", key, check=lambda x: x >= 0, allowed="a time >= 0 [s]"),
                          angle_rad=math.radians(number(d, "angle_deg", key, check=lambda x: x != 0,
                                                         allowed="a non-zero angle [deg], positive = clockwise")),
                          rate_rad_s=math.radians(number(d, "rate_deg_s", key, **pos))))
    try:
        FormationReference(slots, turns, speed, centre0)
    except ValueError as exc:
        raise ConfigError(f"formation.turns: {exc}") from None

    ini = mapping(top.get("initial", {}), "initial", ("heading_deg", "speed_m_s"))
    heading = math.radians(number(ini, "heading_deg", "initial", 90.0))
    ini_speed = number(ini, "speed_m_s", "initial", speed, check=lambda x: abs(x) <= vehicle.v_c_max_m_s,
                        allowed=f"a speed within the command limit +-{vehicle.v_c_max_m_s} m/s")

    fl = top.get("failures", []) or []
    if not isinstance(fl, list):
        raise fail("failures", fl, "a list of {uav, time_s, kind, value}")
    failures = tuple(parse_failure(item, f"failures[{k}]", ids_t) for k, item in enumerate(fl))

    nz = mapping(top.get("noise", {}), "noise", ("position_sigma_m", "seed"))
    sigma = number(nz, "position_sigma_m", "noise", 0.0, **NOISE)
    seed = integer(nz.get("seed", 1), "noise.seed", 0, SEED_MAX)

    duration = number(top, "duration_s", "scenario", 220.0, **DURATION)

    lk = mapping(top.get("links", {}) or {}, "links", ("delay_steps", "loss"))
    links = LinkModel(delay_steps=integer(lk.get("delay_steps", 0), "links.delay_steps", 0, MAX_DELAY_STEPS),
                      loss=number(lk, "loss", "links", 0.0, **LOSS), seed=seed)
    lv = top.get("leave", []) or []
    if not isinstance(lv, list):
        raise fail("leave", lv, "a list of {uav, time_s}")
    leaves = tuple(parse_leave(item, f"leave[{k}]", ids_t) for k, item in enumerate(lv))

    fd = mapping(top.get("fdi", {}), "fdi", ("enabled", "method", "buffer_s", "detect_range_m", "threshold_model",
                                               "settle_s", "thresholds_file", "paper_variable", "silence_s",
                                               "wind_compensation", "horizon_s", "adaptive_floor", "min_survivors",
                                               "ranging_threshold_m", "window_s", "smooth_s", "bridge_s", "local"))
    adaptive = fd.get("adaptive_floor", True)
    if not isinstance(adaptive, bool):
        raise fail("fdi.adaptive_floor", adaptive, "true or false")
    min_surv = integer(fd.get("min_survivors", 3), "fdi.min_survivors", 1, len(ids_t))
    enabled = fd.get("enabled", True)
    if not isinstance(enabled, bool):
        raise fail("fdi.enabled", enabled, "true or false")
    method = fd.get("method", "conformance")
    if method not in METHODS:
        raise fail("fdi.method", method, f"one of {list(METHODS)}")
    model = fd.get("threshold_model", "scheduled")
    if model not in MODELS:
        raise fail("fdi.threshold_model", model, f"one of {list(MODELS)}")
    local = fd.get("local", True)
    if not isinstance(local, bool):
        raise fail("fdi.local", local, "true or false")
    compensate = fd.get("wind_compensation", False)
    if not isinstance(compensate, bool):
        raise fail("fdi.wind_compensation", compensate, "true or false")
    paper_var: dict[int, str] = {}
    for i, var in (fd.get("paper_variable", {}) or {}).items():
        if var not in VARIABLES:
            raise fail(f"fdi.paper_variable.{i}", var, f"one of {list(VARIABLES)}")
        paper_var[uav_id(i, f"fdi.paper_variable key {i!r}", ids_t)] = var
    thr_file = fd.get("thresholds_file")
    thr_path = None
    if thr_file is not None:
        if not isinstance(thr_file, str):
            raise fail("fdi.thresholds_file", thr_file, "a file name, relative to the scenario's folder")
        thr_path = (path.parent if path else Path.cwd()) / thr_file
    sc = Scenario(
        name=name, path=path, ids=ids_t, slots=slots, receive_from=rf, gains=gains, vehicle=vehicle, dt_s=dt,
        substeps=sub, speed_m_s=speed, centre0=(float(centre0[0]), float(centre0[1])), turns=tuple(turns),
        initial_heading_rad=heading, initial_speed_m_s=ini_speed, failures=failures,
        fdi=FdiConfig(enabled=enabled, method=method,
                      buffer_s=number(fd, "buffer_s", "fdi", 5.0, **pos),
                      detect_range_m=number(fd, "detect_range_m", "fdi", 20.0, **pos),
                      horizon_s=number(fd, "horizon_s", "fdi", 0.0, check=lambda x: 0 <= x <= 60,
                                       allowed="a time in [0, 60] [s]"),
                      adaptive_floor=adaptive, min_survivors=min_surv,
                      thresholds=ThresholdTable(model=model, settle_s=number(fd, "settle_s", "fdi", 10.0,
                                                                              check=lambda x: x >= 0,
                                                                              allowed="a time >= 0 [s]")),
                      silence_s=number(fd, "silence_s", "fdi", 1.0, **pos), wind_compensation=compensate,
                      ranging_threshold_m=number(fd, "ranging_threshold_m", "fdi", 1.0, **pos),
                      window_s=number(fd, "window_s", "fdi", 2.0, check=lambda x: 0 < x <= 60,
                                      allowed="a time in (0, 60] [s]"),
                      smooth_s=number(fd, "smooth_s", "fdi", 0.5, check=lambda x: 0 <= x <= 60,
                                      allowed="a time in [0, 60] [s]"),
                      bridge_s=number(fd, "bridge_s", "fdi", 0.15,
                                      check=lambda x: 0 <= x < number(fd, "buffer_s", "fdi", 5.0, **pos),
                                      allowed="a time in [0, fdi.buffer_s) [s]"), local=local),
        links=links, leaves=leaves, noise_sigma_m=sigma, seed=seed, duration_s=duration, thresholds_path=thr_path,
        paper_variables=paper_var, wind=parse_wind(top.get("wind")), ranging=parse_ranging(top.get("ranging")))
    if require_thresholds:
        if thr_path is None:
            raise ConfigError(f"fdi.thresholds_file: missing; run `scripts/formation calibrate {path or name}` "
                                "to write the threshold table and name it here")
        sc = replace(sc, fdi=replace(sc.fdi, thresholds=_load_table(sc, method)))
    _check_run(sc)
    return sc


def _check_run(sc: Scenario) -> None:
    for k, f in enumerate(sc.failures):
        if f.time_s > sc.duration_s:
            raise ConfigError(f"failures[{k}].time_s: got {f.time_s!r}; allowed: a time within the flight, "
                              f"0 to duration_s = {sc.duration_s} s")
    if len({f.uav for f in sc.failures}) != len(sc.failures):
        raise ConfigError(f"failures: a UAV fails at most once, got {[f.uav for f in sc.failures]}")
    if len(sc.failures) >= len(sc.ids):
        raise ConfigError(f"failures: {len(sc.failures)} failures for {len(sc.ids)} UAVs; at least one must survive")
    for k, f in enumerate(sc.failures):
        if f.kind == RADIO_LOSS and f.time_s < sc.dt_s:
            raise ConfigError(f"failures[{k}].time_s: got {f.time_s!r} for a {RADIO_LOSS}; allowed: a time from one "
                              f"control period ({sc.dt_s} s) on (the others need one sample of it to hold)")
    for k, lv in enumerate(sc.leaves):
        if lv.time_s > sc.duration_s:
            raise ConfigError(f"leave[{k}].time_s: got {lv.time_s!r}; allowed: a time within the flight, "
                              f"0 to duration_s = {sc.duration_s} s")
        if lv.uav in {f.uav for f in sc.failures}:
            raise ConfigError(f"leave[{k}].uav: got {lv.uav}; allowed: a UAV that does not also fail")
    if len({lv.uav for lv in sc.leaves}) != len(sc.leaves):
        raise ConfigError(f"leave: a UAV leaves at most once, got {[lv.uav for lv in sc.leaves]}")
    if len(sc.failures) + len(sc.leaves) >= len(sc.ids) - 1:
        if sc.leaves:
            raise ConfigError(f"leave: {len(sc.leaves)} leaves and {len(sc.failures)} failures for {len(sc.ids)} "
                              "UAVs; at least two must stay in the formation")
    if sc.duration_s / sc.dt_s > 10_000_000:
        raise ConfigError("duration_s / control_period_s: more than 1e7 steps")
    try:
        sc.ranging.round_steps(sc.dt_s)
    except ValueError as exc:
        raise ConfigError(str(exc)) from None


def _load_table(sc: Scenario, method: str) -> ThresholdTable:
    assert sc.thresholds_path is not None
    return load_table(sc.thresholds_path, method, sc.fdi.thresholds.model, sc.ids, sc.fdi.thresholds.settle_s,
                      sc.path or sc.name)
