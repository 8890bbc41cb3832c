"""Parameters, both directions in one place: scenario -> parameter file -> node configuration.

:func:`parameter_file` writes what a flight's nodes are started with (one section per node,
keyed by its fully qualified name, as ``ros2 run ... --params-file`` reads it); the
``declare_*`` functions are what each node reads back: every parameter declared with a
description and a range, validated, and turned into the core's frozen values.  A missing or
out-of-range parameter raises :class:`~formation_core.errors.ParameterError` naming the
parameter, the value and what is allowed.  The text forms that parameters carry (the graph
``'1:2,3 2:1,4'``, the failures ``'1@85.0:stop'``, the turns ``'50.0 90.0 12.0; ...'``) are
written and parsed here, side by side.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from pathlib import Path
from typing import Any, Optional, Sequence

import yaml
from rcl_interfaces.msg import FloatingPointRange, IntegerRange, ParameterDescriptor
from rclpy.exceptions import InvalidParameterValueException, ParameterUninitializedException
from rclpy.parameter import Parameter

from formation_core.consensus import Gains
from formation_core.dynamics import Failure, VehicleParams
from formation_core.errors import ConfigError, ParameterError
from formation_core.fdi.indices import METHODS
from formation_core.fdi.monitor import FdiConfig
from formation_core.fdi.thresholds import MODELS, load_table
from formation_core.links import MAX_DELAY_STEPS, MAX_LOSS, LinkModel
from formation_core.ranging import RangingConfig
from formation_core.reference import FormationReference, Turn, interned
from formation_core.scenario import Scenario, format_fail_option, parse_fail_option
from formation_core.wind import RULES as WIND_RULES
from formation_core.wind import STILL, WindConfig
from formation_core.wind import check as check_wind
from formation_ros.names import (
    AGENT_NODE,
    MONITOR_NODE,
    SIM_NODE,
    is_pod_name,
    namespace,
    parameter_section,
    uav_of_namespace,
)

#: wall seconds a lockstep participant may stay silent before the simulator gives up on it
LOCKSTEP_TIMEOUT_S = 20.0
MODES = ("lockstep", "realtime")
#: how long sim_world waits for every participant to be ready [s]: this, or this per node process when
#: that is longer (the parameter file written for a flight says which)
START_TIMEOUT_S = 60.0
START_TIMEOUT_PER_NODE_S = 3.0


# -- the text forms ---------------------------------------------------------------------------

def parse_id_list(text: str, name: str, ids: Optional[Sequence[int]] = None) -> list[int]:
    """``'2,3'`` or ``'2 3'`` -> ``[2, 3]`` (empty text -> ``[]``); raises :class:`ParameterError`."""
    try:
        out = [int(x) for x in text.replace(",", " ").split()]
    except ValueError:
        raise ParameterError(f"parameter {name!r}: got {text!r}; allowed: UAV ids separated by commas") from None
    if ids is not None and any(u not in ids for u in out):
        raise ParameterError(f"parameter {name!r}: got {text!r}; allowed: ids among {list(ids)}")
    return out


def format_id_list(ids: Sequence[int]) -> str:
    return ",".join(str(j) for j in ids)


def parse_graph(text: str, name: str, ids: Sequence[int]) -> dict[int, list[int]]:
    """``'1:2,3 2:1,4 ...'`` -> the receive-from map; every UAV of ``ids`` must appear."""
    rows: dict[int, list[int]] = {}
    for part in text.split():
        head, sep, tail = part.partition(":")
        if not sep or not head.isdigit():
            raise ParameterError(f"parameter {name!r}: bad entry {part!r}; allowed: 'i:j,k' for each UAV i")
        rows[int(head)] = parse_id_list(tail, name, ids)
    if sorted(rows) != sorted(ids):
        raise ParameterError(f"parameter {name!r}: got rows for {sorted(rows)}; allowed: one row for each of "
                             f"{list(ids)}")
    return rows


def format_graph(rows) -> str:
    return " ".join(f"{i}:{format_id_list(v)}" for i, v in sorted(rows.items()))


def parse_failures(text: str, ids: Sequence[int]) -> list[Failure]:
    """``'1@85:stop 5@135'`` -> failures; raises :class:`ParameterError` naming the entry."""
    try:
        return [parse_fail_option(part, ids, key="parameter 'failures'") for part in text.split()]
    except ConfigError as exc:
        raise ParameterError(str(exc)) from None


def format_failures(failures: Sequence[Failure]) -> str:
    return " ".join(format_fail_option(f) for f in failures)


def _degrees_text(rad: float) -> str:
    """The shortest decimal degrees that :func:`math.radians` turns back into ``rad`` exactly, so the
    nodes fly the very turns of the scenario (``repr(math.degrees(rad))`` can miss by an ulp).  A
    scenario's turns are given in degrees, so such a value exists; for other radians, the nearest."""
    deg = math.degrees(rad)
    candidates = [round(deg, digits) for digits in range(16)]
    up = down = deg
    for _ in range(8):  # the neighbours of deg, an ulp at a time
        candidates += [up, down]
        up, down = math.nextafter(up, math.inf), math.nextafter(down, -math.inf)
    for c in candidates:
        if math.radians(c) == rad:
            return repr(c)
    return repr(deg)


def format_turns(turns: Sequence[Turn]) -> str:
    return "; ".join(f"{t.start_s!r} {_degrees_text(t.angle_rad)} {_degrees_text(t.rate_rad_s)}" for t in turns)


def parse_turns(text: str) -> list[Turn]:
    """``'50 90 12; 110 90 12'`` (start [s], angle [deg, positive clockwise], rate [deg/s]) -> turns."""
    try:
        nums = [float(x) for part in text.split(";") if part.strip() for x in part.split()]
    except ValueError:
        nums = [math.nan]
    if len(nums) % 3 or not all(math.isfinite(x) for x in nums):
        raise ParameterError(f"parameter 'turns': got {text!r}; allowed: 'start_s angle_deg rate_deg_s' "
                             "triples separated by ';'")
    return [Turn(nums[k], math.radians(nums[k + 1]), math.radians(nums[k + 2])) for k in range(0, len(nums), 3)]


# -- scenario -> parameter file --------------------------------------------------------------------
def parameter_file(sc: Scenario, mode: str, thresholds_file: Path,
                   lockstep_timeout_s: float = LOCKSTEP_TIMEOUT_S, pods: Sequence[str] = ()) -> dict:
    """The ROS parameter file of a flight of ``sc``: one section per node (fully qualified name); ``pods``: the
    pods of the pod transport, whose messages the simulator reads (formation_ros.podlink)."""
    ref = sc.reference()
    v = sc.vehicle
    common = {
        "use_sim_time": True,
        "uav_ids": list(sc.ids),
        "slots_m": [float(x) for xy in ref.slots0 for x in xy],
        "turns": format_turns(sc.turns),
        "formation_speed_m_s": float(sc.speed_m_s),
        "centre0_m": [float(c) for c in sc.centre0],
        "gains": {"alpha": sc.gains.alpha, "beta": sc.gains.beta, "gamma": sc.gains.gamma},
        "vehicle": {"alpha_v_s": v.alpha_v_s, "alpha_w_s": v.alpha_w_s, "d_m": v.d_m,
                    "v_c_max_m_s": v.v_c_max_m_s, "omega_c_max_rad_s": v.omega_c_max_rad_s},
        "control_period_s": float(sc.dt_s),
        "physics_substeps": int(sc.substeps),
        "mode": mode,
        "lockstep_timeout_s": float(lockstep_timeout_s),
    }
    ranging_period_s = float(sc.ranging_every * sc.dt_s)  # the simulator's and every monitor's
    out = {parameter_section(SIM_NODE): {"ros__parameters": {
        **common,
        "initial_states": [float(x) for x in sc.initial_states().ravel()],
        "failures": format_failures(sc.failures),
        "noise": {"position_sigma_m": float(sc.noise_sigma_m), "seed": int(sc.seed)},
        "wind": {"speed_m_s": float(sc.wind.speed_m_s), "direction_deg": float(sc.wind.direction_deg),
                 "gust_sigma_m_s": float(sc.wind.gust_sigma_m_s), "gust_tau_s": float(sc.wind.gust_tau_s),
                 "seed": int(sc.wind_seed)},
        "ranging": {"enabled": sc.ranging.enabled, "sigma_m": float(sc.ranging.sigma_m),
                    "range_m": float(sc.fdi.detect_range_m), "period_s": ranging_period_s},
        "duration_s": float(sc.duration_s),
        "wait_for_recorder": True,  # /clock and /formation/markers are volatile: the bag must have them all
        # 51 node processes (25 UAVs) took more than 60 s to start on 2 shared cores (2026-12-15)
        "start_timeout_s": max(START_TIMEOUT_S, START_TIMEOUT_PER_NODE_S * (1 + 2 * len(sc.ids))),
        "pods": " ".join(pods),
    }}}
    for u in sc.ids:
        out[parameter_section(f"{namespace(u)}/{AGENT_NODE}")] = {"ros__parameters": {
            **common, "uav_id": u, "receive_from": format_id_list(sc.receive_from[u]),
            "links": {"delay_steps": int(sc.links.delay_steps), "loss": float(sc.links.loss),
                      "seed": int(sc.links.seed)}}}
        leave = [lv.time_s for lv in sc.leaves if lv.uav == u]
        out[parameter_section(f"{namespace(u)}/{MONITOR_NODE}")] = {"ros__parameters": {
            **common, "uav_id": u, "graph": format_graph(sc.receive_from),
            "fdi": {"enabled": sc.fdi.enabled, "method": sc.fdi.method, "buffer_s": sc.fdi.buffer_s,
                    "detect_range_m": sc.fdi.detect_range_m, "threshold_model": sc.fdi.thresholds.model,
                    "settle_s": sc.fdi.thresholds.settle_s, "thresholds_file": str(thresholds_file),
                    "silence_s": float(sc.fdi.silence_s),
                    "wind_compensation": sc.fdi.wind_compensation,
                    "horizon_s": sc.fdi.horizon_s, "adaptive_floor": sc.fdi.adaptive_floor,
                    "min_survivors": sc.fdi.min_survivors,
                    "ranging_threshold_m": float(sc.fdi.ranging_threshold_m),
                    "window_s": float(sc.fdi.window_s), "smooth_s": float(sc.fdi.smooth_s),
                    "bridge_s": float(sc.fdi.bridge_s), "local": bool(sc.fdi.local)},
            # the agents' known latency: the conformance index recomputes their commands on the broadcast of then
            "links": {"delay_steps": int(sc.links.delay_steps)},
            "ranging": {"period_s": ranging_period_s},
            "leave_s": float(leave[0]) if leave else -1.0}}
    return out


class _NoAliases(yaml.SafeDumper):
    """rcl's parameter-file parser refuses YAML aliases: write every section out in full."""

    def ignore_aliases(self, data) -> bool:
        return True


def write_parameter_file(path: Path, params: dict, header: str = "") -> Path:
    """Write ``params`` as a ROS parameter file (no YAML aliases, which rcl refuses)."""
    text = yaml.dump(params, Dumper=_NoAliases, sort_keys=False, width=120)
    path.write_text((f"# {header}\n" if header else "") + text)
    return path


def read_parameter_file(path: Path) -> dict:
    """A parameter file as written by :func:`write_parameter_file` (``{section: {'ros__parameters': ...}}``)."""
    return yaml.safe_load(Path(path).read_text())


def monitor_sections(params: dict) -> dict[int, dict]:
    """UAV id -> the ``ros__parameters`` of its monitor, from a flight's parameter file."""
    return {uav_of_namespace(k.rsplit("/", 1)[0]): v["ros__parameters"]
            for k, v in params.items() if k.endswith("/" + MONITOR_NODE)}


# -- parameter file -> node configuration -------------------------------------------------------------
def declare(node: Any, name: str, default: Any, description: str, *, lo: Optional[float] = None,
            hi: Optional[float] = None, choices: Sequence[str] = ()) -> Any:
    """Declare ``name`` with a descriptor (description, range) and return its validated value.

    ``default`` is a value, or an ``rclpy.Parameter.Type`` for a required parameter.  A missing
    or out-of-range value raises :class:`ParameterError` naming the parameter, the value and the
    allowed range; arrays are checked element by element.
    """
    kind = default if isinstance(default, Parameter.Type) else Parameter.Type.from_parameter_value(default)
    # not read_only: a change is refused, or let through, by the node's set-parameters callback, which says why
    # (formation_ros.node.FormationNode.allow_runtime_change); rclpy's read-only refusal would not
    desc = ParameterDescriptor(description=description + (f"; one of {list(choices)}" if choices else ""))
    if lo is not None and hi is not None:
        if kind == Parameter.Type.INTEGER:
            desc.integer_range = [IntegerRange(from_value=int(lo), to_value=int(hi), step=1)]
        elif kind == Parameter.Type.DOUBLE:
            desc.floating_point_range = [FloatingPointRange(from_value=float(lo), to_value=float(hi), step=0.0)]
    try:
        node.declare_parameter(name, default, desc)
        value = node.get_parameter(name).value
    except InvalidParameterValueException as exc:
        raise ParameterError(f"parameter {name!r}: {exc}") from None
    except ParameterUninitializedException:
        raise ParameterError(f"parameter {name!r} is required ({description}); give it in the parameter "
                             f"file or with -p {name}:=VALUE") from None
    if choices and value not in choices:
        raise ParameterError(f"parameter {name!r}: got {value!r}; allowed: {list(choices)}")
    if kind in (Parameter.Type.INTEGER_ARRAY, Parameter.Type.DOUBLE_ARRAY):
        value = list(value)
        if lo is not None and hi is not None and any(not (lo <= v <= hi) for v in value):
            raise ParameterError(f"parameter {name!r}: got {value}; allowed: every value in [{lo}, {hi}]")
    return value


@dataclass(frozen=True)
class FormationParams:
    """The parameters every node of a flight shares (what :func:`parameter_file` writes from the scenario)."""

    ids: tuple[int, ...]
    reference: FormationReference
    gains: Gains
    vehicle: VehicleParams
    dt_s: float          #: control period [s]
    substeps: int        #: RK4 substeps per control period
    mode: str            #: "lockstep" or "realtime"
    timeout_s: float     #: lockstep: wall time to wait for a live peer before giving up on it [s]


def declare_formation(node: Any) -> FormationParams:
    """Declare and validate the shared parameters; raises :class:`ParameterError`."""
    ids = declare(node, "uav_ids", Parameter.Type.INTEGER_ARRAY, "the UAV ids of the formation", lo=1, hi=255)
    if len(ids) < 1 or len(set(ids)) != len(ids):
        raise ParameterError(f"parameter 'uav_ids': got {ids}; allowed: distinct ids from 1 to 255")
    slots = declare(node, "slots_m", Parameter.Type.DOUBLE_ARRAY,
                    "formation slots r_iF^0 [m], x and y of each UAV in uav_ids order", lo=-1e6, hi=1e6)
    if len(slots) != 2 * len(ids):
        raise ParameterError(f"parameter 'slots_m': got {len(slots)} numbers; allowed: 2 per UAV = {2 * len(ids)}")
    turns = parse_turns(declare(node, "turns", "", "formation turns, 'start_s angle_deg rate_deg_s' for each "
                                "turn, separated by ';' (angle positive clockwise), e.g. '50 90 12; 110 90 12'"))
    speed = declare(node, "formation_speed_m_s", 2.0, "formation speed V of v_F^d [m/s]", lo=0.0, hi=100.0)
    centre0 = declare(node, "centre0_m", [0.0, 0.0], "formation centre at t = 0 [m]", lo=-1e6, hi=1e6)
    pos = dict(lo=1e-6, hi=1e3)
    gains = Gains(alpha=declare(node, "gains.alpha", 2.0, "Eq. 13 gain on the velocity error", **pos),
                  beta=declare(node, "gains.beta", 1.0, "Eq. 13 gain on the position error", **pos),
                  gamma=declare(node, "gains.gamma", 1.0, "Eq. 13 gain on the neighbours' velocity error", **pos))
    vehicle = VehicleParams(
        alpha_v_s=declare(node, "vehicle.alpha_v_s", 0.5, "speed autopilot time constant of Eq. 1 [s]", **pos),
        alpha_w_s=declare(node, "vehicle.alpha_w_s", 0.5, "heading-rate autopilot time constant [s]", **pos),
        d_m=declare(node, "vehicle.d_m", 0.5, "output point offset d of Eq. 3 [m]", **pos),
        v_c_max_m_s=declare(node, "vehicle.v_c_max_m_s", 5.0, "|v_c| limit, Table 1 [m/s]", **pos),
        omega_c_max_rad_s=declare(node, "vehicle.omega_c_max_rad_s", 1.0, "|omega_c| limit, Table 1 [rad/s]", **pos))
    dt = declare(node, "control_period_s", 0.05, "control period [s]", lo=0.001, hi=1.0)
    substeps = declare(node, "physics_substeps", 4, "RK4 substeps per control period", lo=1, hi=100)
    mode = declare(node, "mode", "lockstep", "timing: lockstep (deterministic) or realtime (wall clock)",
                   choices=MODES)
    timeout = declare(node, "lockstep_timeout_s", LOCKSTEP_TIMEOUT_S,
                      "lockstep: wall time to wait for a live peer's answer before declaring it lost "
                      "(a peer whose process is gone is declared lost sooner, by liveliness) [s]", lo=0.05, hi=600.0)
    try:
        reference = interned(FormationReference({u: (slots[2 * k], slots[2 * k + 1]) for k, u in enumerate(ids)},
                                                turns, speed, centre0))  # one per process: a pod's nodes share it
    except ValueError as exc:
        raise ParameterError(f"parameter 'turns': {exc}") from None
    return FormationParams(ids=tuple(int(i) for i in ids), reference=reference, gains=gains, vehicle=vehicle,
                           dt_s=float(dt), substeps=int(substeps), mode=mode, timeout_s=float(timeout))


def declare_uav_id(node: Any, ids: Sequence[int], what: str) -> int:
    """The node's ``uav_id``: one of ``ids``, and the id of the node's namespace ``/uavN`` (its own
    topics are relative, so the two must agree)."""
    uav = declare(node, "uav_id", Parameter.Type.INTEGER, what, lo=1, hi=255)
    if uav not in ids:
        raise ParameterError(f"parameter 'uav_id': got {uav}; allowed: one of uav_ids {list(ids)}")
    ns = node.get_namespace()
    if ns != namespace(uav):
        raise ParameterError(f"parameter 'uav_id': got {uav}, but the node runs in namespace {ns!r}; start it "
                             f"with -r __ns:={namespace(uav)}")
    return uav


@dataclass(frozen=True)
class AgentParams:
    formation: FormationParams
    uav: int
    receive_from: tuple[int, ...]  #: the initial receive-from set N_i
    links: LinkModel = LinkModel()  #: delay and loss on its neighbour links


def declare_agent(node: Any) -> AgentParams:
    """Declare and validate an agent's parameters; raises :class:`ParameterError`."""
    p = declare_formation(node)
    uav = declare_uav_id(node, p.ids, "this agent's UAV id")
    row = parse_id_list(declare(node, "receive_from", Parameter.Type.STRING,
                                "initial receive-from set N_i, ids separated by commas"), "receive_from",
                        [u for u in p.ids if u != uav])
    links = LinkModel(
        delay_steps=declare(node, "links.delay_steps", 0, "neighbour information this many control steps old",
                            lo=0, hi=MAX_DELAY_STEPS),
        loss=declare(node, "links.loss", 0.0, "probability that a neighbour's sample is lost (the last one is "
                     "held)", lo=0.0, hi=MAX_LOSS),
        seed=declare(node, "links.seed", 1, "seed of the losses (the scenario's seed)", lo=0, hi=2**31 - 1))
    return AgentParams(formation=p, uav=uav, receive_from=tuple(row), links=links)


@dataclass(frozen=True)
class MonitorParams:
    formation: FormationParams
    uav: int
    graph: dict              #: the initial receive-from sets of all UAVs
    fdi: FdiConfig
    leave_s: Optional[float] = None  #: when its UAV leaves the formation (None: it stays)
    delay_steps: int = 0             #: the agents' neighbour information is this many steps old (links)
    ranging_every: int = 1           #: control steps from one round of radio ranges to the next (ranging.period_s)


def declare_ranging_every(node: Any, dt_s: float) -> int:
    """``ranging.period_s``: how often a round of radio ranges is measured, as control steps from one to the next
    (formation_core.ranging.RangingConfig.round_steps); raises :class:`ParameterError`."""
    period = declare(node, "ranging.period_s", float(dt_s), "how often a round of radio ranges is measured [s]: "
                     "a whole number of control periods", lo=1e-6, hi=60.0)
    try:
        return RangingConfig(period_s=period).round_steps(dt_s, "parameter 'ranging.period_s'")
    except ValueError as exc:
        raise ParameterError(str(exc)) from None


def declare_monitor(node: Any) -> MonitorParams:
    """Declare and validate a monitor's parameters (the threshold table read and checked);
    raises :class:`ParameterError`."""
    p = declare_formation(node)
    uav = declare_uav_id(node, p.ids, "the monitored UAV's id")
    rows = parse_graph(declare(node, "graph", Parameter.Type.STRING,
                               "the initial receive-from sets of all UAVs, 'i:j,k' separated by spaces"),
                       "graph", p.ids)
    enabled = declare(node, "fdi.enabled", True, "isolate failed UAVs (false: only compute the indices)")
    method = declare(node, "fdi.method", "conformance", "index method", choices=METHODS)
    model = declare(node, "fdi.threshold_model", "scheduled", "threshold model", choices=MODELS)
    settle = declare(node, "fdi.settle_s", 10.0, "manoeuvre settle time after a turn [s]", lo=0.0, hi=1e4)
    path = declare(node, "fdi.thresholds_file", Parameter.Type.STRING,
                   "threshold table written by scripts/formation calibrate (YAML)")
    try:
        table = load_table(path, method, model, p.ids, settle)
    except ConfigError as exc:
        raise ParameterError(f"parameter 'fdi.thresholds_file': {exc}") from None
    fdi = FdiConfig(enabled=enabled, method=method,
                    buffer_s=declare(node, "fdi.buffer_s", 5.0, "T_buffer [s]", lo=1e-3, hi=1e4),
                    detect_range_m=declare(node, "fdi.detect_range_m", 20.0, "detection range R of Eq. 32 [m]",
                                           lo=1e-3, hi=1e6),
                    horizon_s=declare(node, "fdi.horizon_s", 0.0, "the residual's velocity horizon [s]", lo=0.0,
                                      hi=60.0),
                    adaptive_floor=declare(node, "fdi.adaptive_floor", True,
                                           "the threshold floor follows the measured position noise"),
                    min_survivors=declare(node, "fdi.min_survivors", 3,
                                          "an isolation must leave at least this many UAVs", lo=1, hi=1000),
                    thresholds=table,
                    silence_s=declare(node, "fdi.silence_s", 1.0, "a UAV absent from the positioning broadcast "
                                      "this long is isolated as silent [s]", lo=1e-3, hi=1e4),
                    wind_compensation=declare(node, "fdi.wind_compensation", False, "residual method: predict in "
                                              "the wind estimated from the broadcast and leave the formation's "
                                              "common displacement out of every residual"),
                    ranging_threshold_m=declare(node, "fdi.ranging_threshold_m", 1.0, "a UAV whose fix the radio "
                                                "ranges put this far off for buffer_s is isolated [m]",
                                                lo=1e-3, hi=1e4),
                    window_s=declare(node, "fdi.window_s", 2.0, "conformance method: how far back each UAV's "
                                     "prediction starts [s]", lo=1e-3, hi=60.0),
                    smooth_s=declare(node, "fdi.smooth_s", 0.5, "conformance method: the residual is the mean "
                                     "over this long [s]", lo=0.0, hi=60.0),
                    bridge_s=declare(node, "fdi.bridge_s", 0.15, "conformance method: a dip under the threshold "
                                     "this short does not restart the T_buffer timer [s]", lo=0.0, hi=60.0),
                    local=declare(node, "fdi.local", True, "conformance and residual methods: decide only about the "
                                  "UAVs this monitor judges, on the entries of its neighbourhood; the residual's twin "
                                  "predicts only those (docs/design.md)"))
    leave = declare(node, "leave_s", -1.0, "when this monitor's UAV leaves the formation [s] (< 0: never)",
                    lo=-1.0, hi=36000.0)
    delay = declare(node, "links.delay_steps", 0, "the agents' neighbour information is this many control steps "
                    "old (the conformance index recomputes their commands on it)", lo=0, hi=MAX_DELAY_STEPS)
    return MonitorParams(formation=p, uav=uav, graph=rows, fdi=fdi, leave_s=leave if leave >= 0 else None,
                         delay_steps=delay, ranging_every=declare_ranging_every(node, p.dt_s))


@dataclass(frozen=True)
class SimParams:
    formation: FormationParams
    initial_states: tuple[float, ...]  #: (x, y, psi, v, omega) of each UAV in uav_ids order
    failures: tuple[Failure, ...]
    noise_sigma_m: float
    seed: int
    duration_s: float
    wind: WindConfig                   #: with its seed resolved (wind.seed)
    ranging: RangingConfig
    range_m: float                     #: the radio range of the ranging (the scenario's fdi.detect_range_m)
    agents: tuple[int, ...]            #: UAVs whose agent takes part (is waited for in lockstep)
    monitors: tuple[int, ...]          #: UAVs whose monitor takes part
    wait_for_recorder: bool
    start_timeout_s: float
    markers_period_s: float
    pods: tuple[str, ...] = ()          #: the pod transport's pods (formation_ros.podlink); () per-UAV topics
    ranging_every: int = 1              #: control steps from one round of radio ranges to the next


def declare_wind(node: Any) -> WindConfig:
    """The simulator's ``wind.*`` parameters (formation_core.wind: one rule per key, as in a scenario file)."""
    values = {name: declare(node, f"wind.{name}", getattr(STILL, name), f"wind: {allowed}")
              for name, (_ok, allowed) in WIND_RULES.items()}
    seed = declare(node, "wind.seed", 1, "the wind's seed (a random stream apart from the noise's)", lo=0, hi=2**31 - 1)
    try:
        return check_wind(WindConfig(**values, seed=seed), "parameter 'wind'")
    except ConfigError as exc:
        raise ParameterError(str(exc)) from None


def declare_sim(node: Any) -> SimParams:
    """Declare and validate the simulator's parameters; raises :class:`ParameterError`."""
    p = declare_formation(node)
    ids = p.ids
    init = declare(node, "initial_states", Parameter.Type.DOUBLE_ARRAY,
                   "initial (x, y, psi, v, omega) of each UAV in uav_ids order [m, m, rad, m/s, rad/s]")
    if len(init) != 5 * len(ids):
        raise ParameterError(f"parameter 'initial_states': got {len(init)} numbers; allowed: 5 per UAV = "
                             f"{5 * len(ids)}")
    failures = parse_failures(declare(node, "failures", "", "scheduled failures, 'UAV@TIME[:KIND[:VALUE]]' separated "
                                      "by spaces, e.g. '1@85:stop 5@135:stop'"), ids)
    return SimParams(
        formation=p, initial_states=tuple(init), failures=tuple(failures),
        noise_sigma_m=declare(node, "noise.position_sigma_m", 0.0, "noise on every broadcast position [m]",
                              lo=0.0, hi=10.0),
        seed=declare(node, "noise.seed", 1, "noise seed", lo=0, hi=2**31 - 1),
        duration_s=declare(node, "duration_s", 220.0, "flight duration [s]", lo=0.001, hi=36000.0),
        wind=declare_wind(node),
        ranging=RangingConfig(enabled=declare(node, "ranging.enabled", True, "measure the distances between the "
                                              "UAVs within range_m (radio ranging)"),
                              sigma_m=declare(node, "ranging.sigma_m", 0.1, "noise of one range [m]", lo=0.0,
                                              hi=10.0)),
        range_m=declare(node, "ranging.range_m", 20.0, "the radio range of the ranging [m]", lo=1e-3, hi=1e6),
        agents=tuple(parse_id_list(declare(node, "agents", format_id_list(ids),
                                           "UAVs whose agent takes part (is waited for in lockstep)"), "agents", ids)),
        monitors=tuple(parse_id_list(declare(node, "monitors", format_id_list(ids),
                                             "UAVs whose monitor takes part"), "monitors", ids)),
        wait_for_recorder=declare(node, "wait_for_recorder", False,
                                  "wait, before the first step, until a recorder subscribes to every topic"),
        start_timeout_s=declare(node, "start_timeout_s", START_TIMEOUT_S,
                                "wall time to wait for every participant to be ready [s]", lo=0.1, hi=3600.0),
        markers_period_s=declare(node, "markers_period_s", 0.2, "sim-time period of /formation/markers [s]",
                                 lo=0.0, hi=3600.0),
        pods=parse_pods(declare(node, "pods", "", "the pod transport: the pods whose /pods/<pod>/answers "
                                "answer the steps, separated by spaces (e.g. 'pod1 pod2'); "
                                "empty: every /uavN/cmd_vel and /uavN/fdi/index")),
        ranging_every=declare_ranging_every(node, p.dt_s))


def parse_pods(text: str) -> tuple[str, ...]:
    """The pods of parameter ``pods``: ROS names separated by spaces, none twice; raises :class:`ParameterError`."""
    pods = tuple(text.split())
    bad = [p for p in pods if not is_pod_name(p)]
    if bad or len(set(pods)) != len(pods):
        raise ParameterError(f"parameter 'pods': got {text!r}; allowed: ROS names (a letter, then letters, digits "
                             f"or _) separated by spaces, none twice, e.g. 'pod1 pod2'")
    return pods
