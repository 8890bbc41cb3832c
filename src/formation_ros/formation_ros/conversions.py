"""Every message type the system uses, to and from the core's values, in pairs.

Each ``<thing>_msg`` builds a message from a core value and each ``<thing>_of`` reads one back
(raising :class:`~formation_core.errors.BadMessage` when it is malformed), so a node converts once,
at its boundary, and the round trip is tested (``test_conversions.py``).  The readers only read
attributes, so they work on rclpy messages and on the messages the ``rosbags`` reader yields alike.

| message | core value |
|---|---|
| ``builtin_interfaces/Time`` | seconds (:func:`set_stamp`, :func:`stamp_s`, :func:`grid_step`) |
| ``nav_msgs/Odometry`` | state ``(x, y, psi, v, omega)`` (:func:`odometry_msg`, :func:`state_of`) |
| ``formation_msgs/FormationStates`` | UAV id -> state, of one step (:func:`states_msg`, :func:`states_of`, ...) |
| ``geometry_msgs/TwistStamped`` | command ``(v_c, omega_c)`` (:func:`command_msg`, :func:`command_of`) |
| ``formation_msgs/Adjacency`` | :class:`~formation_core.fdi.monitor.AdjacencyRow` |
| ``formation_msgs/FdiIndexArray`` | :class:`~formation_core.fdi.indices.IndexArray` |
| ``formation_msgs/PodIndices`` | a list of :class:`~formation_core.fdi.indices.IndexArray` (flat; nested in old bags) |
| ``formation_msgs/PodAnswers`` | :class:`PodAnswersValue`: :class:`Command` values, monitors' stamps (flat or nested) |
| ``formation_msgs/FailureReport`` | :class:`~formation_core.fdi.monitor.FailureNotice` |
| ``formation_msgs/FaultEvent`` | :class:`~formation_core.dynamics.Failure` |
| ``formation_msgs/LockstepAck`` | ``(participant, step)`` |
| ``formation_msgs/srv/InjectFailure`` request | :class:`~formation_core.dynamics.Failure` |
| ``rosgraph_msgs/Clock`` | seconds |
| ``diagnostic_msgs/DiagnosticArray`` | :class:`~formation_core.health.Health` |
"""

from __future__ import annotations

import functools
import importlib
import math
from array import array
from typing import Any, NamedTuple, Optional, Sequence

import numpy as np
from builtin_interfaces.msg import Time
from diagnostic_msgs.msg import DiagnosticArray, DiagnosticStatus, KeyValue
from geometry_msgs.msg import TwistStamped
from nav_msgs.msg import Odometry
from rosgraph_msgs.msg import Clock

from formation_core.dynamics import Failure
from formation_core.errors import BadMessage
from formation_core.fdi.agreement import freeze_graph
from formation_core.fdi.indices import IndexArray, IndexEntry
from formation_core.fdi.monitor import AdjacencyRow, FailureNotice
from formation_core.graph import StabilityReport
from formation_core.health import Health
from formation_core.leave import Leave
from formation_core.ranging import NO_RANGES, Ranges
from formation_core.reference import step_index, step_time
from formation_msgs.msg import (
    Adjacency,
    FailureReport,
    FaultEvent,
    FdiIndex,
    FdiIndexArray,
    FormationStates,
    LeaveNotice,
    LockstepAck,
    PodAnswers,
    PodIndices,
)
from formation_ros.names import WORLD_FRAME, body_frame


def message_class(type_name: str, kind: str = "msg"):
    """The rclpy class of ``pkg/msg/Type`` (or ``pkg/Type``): what ``rosidl_runtime_py.get_message`` does;
    ``kind="srv"`` for a service type ``pkg/srv/Type``.

    Raises
    ------
    ValueError : a name not of that form; ImportError / AttributeError : no such type installed
    """
    parts = type_name.split("/")
    if len(parts) == 2:
        parts = [parts[0], kind, parts[1]]
    if len(parts) != 3 or not all(parts) or parts[1] != kind:
        raise ValueError(f"invalid {kind} type '{type_name}' (expected pkg/{kind}/Type)")
    pkg, sub, name = parts
    return getattr(importlib.import_module(f"{pkg}.{sub}"), name)


# -- time ---------------------------------------------------------------------------------------
def stamp_ns(stamp: Any) -> int:
    """Nanoseconds of a ``builtin_interfaces/Time``."""
    return int(stamp.sec) * 1_000_000_000 + int(stamp.nanosec)


def stamp_s(stamp: Any) -> float:
    """Seconds of a ``builtin_interfaces/Time``, exact to the nanosecond [s]."""
    return ns_s(stamp_ns(stamp))


def ns_s(ns: int) -> float:
    """Seconds of a stamp of ``ns`` nanoseconds (a flat message's ``*_ns`` field), exact to the nanosecond [s]."""
    return round(int(ns) / 1e9, 9)


def set_stamp(stamp: Any, t_s: float) -> Any:
    """Write ``t_s`` [s] into ``stamp`` (a ``builtin_interfaces/Time``), rounded to the nanosecond."""
    return set_stamp_ns(stamp, int(round(t_s * 1e9)))


def set_stamp_ns(stamp: Any, ns: int) -> Any:
    """Write ``ns`` nanoseconds into ``stamp`` exactly (wall-clock times do not fit a float's ns)."""
    stamp.sec, stamp.nanosec = divmod(int(ns), 1_000_000_000)
    return stamp


def time_msg(t_s: float) -> Time:
    """A ``builtin_interfaces/Time`` of ``t_s`` [s]."""
    return set_stamp(Time(), t_s)


def grid_step(stamp: Any, dt_s: float) -> int:
    """The control step of a stamp; raises :class:`BadMessage` for a stamp off the grid of ``dt_s`` [s]."""
    return grid_step_s(stamp_s(stamp), dt_s)


@functools.lru_cache(maxsize=4096)
def grid_step_s(t: float, dt_s: float) -> int:
    """The control step of time ``t`` [s]; raises :class:`BadMessage` for a time off the grid of ``dt_s``.

    Kept for the last 4096 times: in a pod every monitor reads each array heard (about 480 a step at 100 UAVs),
    and the check was 2.6 % of a pod's CPU (an exception is not kept: a bad time is checked again)."""
    if not math.isfinite(t):
        raise BadMessage(f"time {t} is not finite")
    k = step_index(t, dt_s)
    if step_time(k, dt_s) != t:
        raise BadMessage(f"stamp {t} is not on the control grid of {dt_s} s")
    return k


def _finite(values: Sequence[float], what: str) -> None:
    if not all(math.isfinite(v) for v in values):
        raise BadMessage(f"non-finite {what} {list(values)}")


# -- odometry <-> state ---------------------------------------------------------------------------
def odometry_msg(uav: int, state: np.ndarray, t_s: float, msg: Optional[Odometry] = None) -> Odometry:
    """``nav_msgs/Odometry`` of UAV ``uav`` in state ``(x, y, psi, v, omega)`` [m, m, rad, m/s, rad/s].

    Pose in ``world`` (ENU); twist in the body frame ``uavN/base_link`` (REP 103):
    ``linear.x = v``, ``angular.z = omega``.
    """
    msg = Odometry() if msg is None else msg
    x, y, psi, v, w = (float(q) for q in state[:5])
    set_stamp(msg.header.stamp, t_s)
    msg.header.frame_id = WORLD_FRAME
    msg.child_frame_id = body_frame(uav)
    msg.pose.pose.position.x, msg.pose.pose.position.y, msg.pose.pose.position.z = x, y, 0.0
    o = msg.pose.pose.orientation
    o.x, o.y, o.z, o.w = 0.0, 0.0, math.sin(psi / 2.0), math.cos(psi / 2.0)
    msg.twist.twist.linear.x = v
    msg.twist.twist.angular.z = w
    return msg


def state_of(msg: Any, uav: Optional[int] = None) -> np.ndarray:
    """``(x, y, psi, v, omega)`` of an odometry message (of UAV ``uav`` when given).

    Raises
    ------
    BadMessage : another UAV's child frame, a frame other than ``world``, a non-finite value
    """
    if uav is not None and msg.child_frame_id != body_frame(uav):
        raise BadMessage(f"child_frame_id {msg.child_frame_id!r}, expected {body_frame(uav)!r}")
    if msg.header.frame_id != WORLD_FRAME:
        raise BadMessage(f"frame_id {msg.header.frame_id!r}, expected {WORLD_FRAME!r}")
    p, o, tw = msg.pose.pose.position, msg.pose.pose.orientation, msg.twist.twist
    state = np.array([p.x, p.y, 2.0 * math.atan2(o.z, o.w), tw.linear.x, tw.angular.z], dtype=float)
    _finite(state.tolist(), "state")
    return state


# -- the positioning broadcast <-> states ----------------------------------------------------------
def states_msg(ids: Sequence[int], states: np.ndarray, t_s: float,
               msg: Optional[FormationStates] = None, ranges: Ranges = NO_RANGES,
               command_stamps: Sequence[float] = ()) -> FormationStates:
    """``formation_msgs/FormationStates`` of the states ``(n, 5)`` of UAVs ``ids`` (in row order) at ``t_s``,
    with the step's radio ``ranges`` and the stamp of the command each flew over the period before
    (``command_stamps`` [s], NaN for none; empty: not reported)."""
    msg = FormationStates() if msg is None else msg
    set_stamp(msg.header.stamp, t_s)
    msg.header.frame_id = WORLD_FRAME
    cols = np.asarray(states, dtype=float).reshape(len(ids), 5).T
    msg.uav_ids = [int(u) for u in ids]
    msg.x_m, msg.y_m, msg.psi_rad, msg.v_m_s, msg.omega_rad_s = (c.tolist() for c in cols)
    msg.range_a_ids, msg.range_b_ids, msg.range_m = list(ranges.a), list(ranges.b), list(ranges.r_m)
    msg.command_stamp_s = [float(c) for c in command_stamps]
    return msg


def command_steps_of(msg: Any, dt_s: float) -> dict[int, int]:
    """UAV id -> the control step of the command it flew over the period that ended at this broadcast's
    step (``command_stamp_s``), for the UAVs that report one (NaN: none); empty when the field is (a bag
    recorded before it existed).

    Raises
    ------
    BadMessage : a length other than that of ``uav_ids``, a stamp that is infinite, off the grid of
        ``dt_s``, or not before the broadcast's own step
    """
    stamps = list(getattr(msg, "command_stamp_s", ()))
    if not stamps:
        return {}
    uavs = list(msg.uav_ids)
    if len(stamps) != len(uavs):
        raise BadMessage(f"{len(uavs)} uav_ids but {len(stamps)} command_stamp_s")
    now = grid_step(msg.header.stamp, dt_s)
    out = {}
    for u, t in zip(uavs, stamps):
        if math.isnan(t):
            continue
        k = step_index(t, dt_s) if math.isfinite(t) else None
        if k is None or step_time(k, dt_s) != t or not 0 <= k < now:
            raise BadMessage(f"command_stamp_s {t!r} of UAV {int(u)}: allowed: NaN or a stamp on the grid of "
                             f"{dt_s} s before the broadcast's {step_time(now, dt_s)} s")
        out[int(u)] = k
    return out


def ranges_of(msg: Any, ids: Optional[Sequence[int]] = None) -> Ranges:
    """The radio ranges of a ``FormationStates`` (none in a bag recorded before they existed).

    Raises
    ------
    BadMessage : arrays of different lengths, an id not among ``ids`` (when given), a pair of one UAV,
        a range that is negative or not finite
    """
    # numpy over the arrays: a 100-UAV broadcast carries about 500 ranges, and every monitor reads them
    a, b = (np.asarray(getattr(msg, f, ()), dtype=np.int64) for f in ("range_a_ids", "range_b_ids"))
    r = np.asarray(getattr(msg, "range_m", ()), dtype=float)
    if not (len(a) == len(b) == len(r)):
        raise BadMessage(f"ranges: {len(a)} range_a_ids, {len(b)} range_b_ids and {len(r)} range_m")
    if ids is not None and len(r):
        unknown = set(np.concatenate([a, b]).tolist()) - set(ids)
        if unknown:
            raise BadMessage(f"ranges between UAVs {sorted(unknown)}; allowed: ids among {list(ids)}")
    if (a == b).any():
        raise BadMessage("a range between a UAV and itself")
    bad = ~(np.isfinite(r) & (r >= 0))
    if bad.any():
        raise BadMessage(f"ranges must be finite and >= 0 [m], got {r[bad].tolist()}")
    return Ranges(a=tuple(a.tolist()), b=tuple(b.tolist()), r_m=tuple(r.tolist()))


def states_of(msg: Any, ids: Optional[Sequence[int]] = None) -> dict[int, np.ndarray]:
    """UAV id -> ``(x, y, psi, v, omega)`` of a ``FormationStates``.

    Raises
    ------
    BadMessage : a frame other than ``world``, arrays of different lengths, a repeated id, an id not
        among ``ids`` (when given), a non-finite value
    """
    if msg.header.frame_id != WORLD_FRAME:
        raise BadMessage(f"frame_id {msg.header.frame_id!r}, expected {WORLD_FRAME!r}")
    uavs = [int(u) for u in msg.uav_ids]
    cols = (msg.x_m, msg.y_m, msg.psi_rad, msg.v_m_s, msg.omega_rad_s)
    if any(len(c) != len(uavs) for c in cols):
        raise BadMessage(f"{len(uavs)} uav_ids but arrays of {[len(c) for c in cols]} values")
    if len(set(uavs)) != len(uavs):
        raise BadMessage(f"repeated uav_ids {uavs}")
    if ids is not None and not set(uavs) <= set(ids):
        raise BadMessage(f"uav_ids {uavs}; allowed: ids among {list(ids)}")
    table = np.array(cols, dtype=float).reshape(5, len(uavs)).T
    if not np.isfinite(table).all():
        raise BadMessage(f"non-finite states of UAV(s) {[u for u, r in zip(uavs, table) if not np.isfinite(r).all()]}")
    return {u: table[r].copy() for r, u in enumerate(uavs)}


# -- commands ----------------------------------------------------------------------------------------
def command_msg(uav: int, command: np.ndarray, t_s: float) -> TwistStamped:
    """``geometry_msgs/TwistStamped`` of ``(v_c, omega_c)`` [m/s, rad/s] in UAV ``uav``'s body frame."""
    msg = TwistStamped()
    set_stamp(msg.header.stamp, t_s)
    msg.header.frame_id = body_frame(uav)
    msg.twist.linear.x, msg.twist.angular.z = float(command[0]), float(command[1])
    return msg


def command_of(msg: Any) -> np.ndarray:
    """``(v_c, omega_c)`` of a ``geometry_msgs/TwistStamped``; raises :class:`BadMessage` when not finite."""
    return command_values(msg.twist.linear.x, msg.twist.angular.z)


def command_values(v_c: float, omega_c: float) -> np.ndarray:
    """The command ``(v_c, omega_c)`` as an array; raises :class:`BadMessage` when not finite."""
    u = np.array([v_c, omega_c], dtype=float)
    _finite(u.tolist(), "command")
    return u


class Command:
    """An agent's command of one step as a value (what its ``TwistStamped`` on ``/uavN/cmd_vel`` says): the UAV,
    the step's time [s] and ``(v_c, omega_c)`` [m/s, rad/s].  The pod transport carries it as it is inside a
    pod and flat in the pod's ``PodAnswers`` (formation_ros.podlink); a pod's agents post theirs unfilled and
    the pod fills them in together before it sends (uav_agent.node.CommandBatch)."""

    __slots__ = ("uav", "t_s", "v_c", "omega_c")

    def __init__(self, uav: int, t_s: float, v_c: float = math.nan, omega_c: float = math.nan):
        self.uav, self.t_s, self.v_c, self.omega_c = int(uav), float(t_s), float(v_c), float(omega_c)

    def fill(self, command: Sequence[float]) -> None:
        """Set ``(v_c, omega_c)``."""
        self.v_c, self.omega_c = float(command[0]), float(command[1])

    def __repr__(self) -> str:
        return f"Command(uav={self.uav}, t_s={self.t_s!r}, v_c={self.v_c!r}, omega_c={self.omega_c!r})"

    def __eq__(self, other: object) -> bool:
        return isinstance(other, Command) and (self.uav, self.t_s, self.v_c, self.omega_c) == (
            other.uav, other.t_s, other.v_c, other.omega_c)

    __hash__ = None  # mutable (fill)


def command_of_value(value: Command) -> np.ndarray:
    """``(v_c, omega_c)`` of a :class:`Command`; raises :class:`BadMessage` when not finite (as :func:`command_of`)."""
    return command_values(value.v_c, value.omega_c)


def command_msg_of(value: Command) -> TwistStamped:
    """The ``geometry_msgs/TwistStamped`` of a :class:`Command` (:func:`command_msg`)."""
    return command_msg(value.uav, (value.v_c, value.omega_c), value.t_s)


def command_value_of(msg: Any, uav: int) -> Command:
    """UAV ``uav``'s :class:`Command` of a ``TwistStamped`` (its stamp and its two components, unchecked: a
    pod's own node's message; the simulator checks every command it takes)."""
    return Command(uav, stamp_s(msg.header.stamp), msg.twist.linear.x, msg.twist.angular.z)


class PodAnswersValue(NamedTuple):
    """What a ``PodAnswers`` says: ``commands`` as ``(uav, stamp [ns], v_c, omega_c)`` and ``monitors`` as
    ``(uav, stamp [ns])`` of the index arrays sent, each in the message's order."""

    commands: list[tuple[int, int, float, float]]
    monitors: list[tuple[int, int]]


def pod_answers_msg(pod: str, commands: Sequence[Command], arrays: Sequence[IndexArray],
                    msg: Optional[PodAnswers] = None) -> PodAnswers:
    """A pod's answers of one wake-up, flat (into ``msg`` when given): its agents' ``commands`` and the monitors
    of its index ``arrays`` with their stamps; ``header.stamp`` is the newest of them all."""
    msg = PodAnswers() if msg is None else msg
    msg.pod = pod
    msg.uav_ids = array("B", [c.uav for c in commands])
    stamps = [int(round(c.t_s * 1e9)) for c in commands]
    msg.command_stamps_ns = array("q", stamps)
    msg.v_c = array("d", [c.v_c for c in commands])
    msg.omega_c = array("d", [c.omega_c for c in commands])
    msg.monitor_ids = array("B", [a.owner for a in arrays])
    monitor_stamps = [int(round(a.time_s * 1e9)) for a in arrays]
    msg.monitor_stamps_ns = array("q", monitor_stamps)
    set_stamp_ns(msg.header.stamp, max(stamps + monitor_stamps, default=0))
    return msg


def pod_answers_of(msg: Any) -> PodAnswersValue:
    """The commands and monitors' stamps of a ``PodAnswers``: the flat form, or the nested one of older bags
    (``TwistStamped[] commands``, ``Time[] monitor_stamps``).  Fields of different lengths make the whole message
    a :class:`BadMessage`; each command is checked by whoever takes it (a non-finite one, a stamp off the grid)."""
    uavs = [int(u) for u in msg.uav_ids]
    monitors = [int(u) for u in msg.monitor_ids]
    nested = hasattr(msg, "commands")  # the form of a bag recorded before the flat one
    per_command = ("commands",) if nested else ("command_stamps_ns", "v_c", "omega_c")
    per_monitor = "monitor_stamps" if nested else "monitor_stamps_ns"
    for field, n, what in [*((f, len(uavs), "uav_ids") for f in per_command), (per_monitor, len(monitors),
                                                                                "monitor_ids")]:
        if len(getattr(msg, field)) != n:
            raise BadMessage(f"{field} has {len(getattr(msg, field))} values for {n} {what}")
    if nested:
        commands = [(u, stamp_ns(c.header.stamp), float(c.twist.linear.x), float(c.twist.angular.z))
                    for u, c in zip(uavs, msg.commands)]
        stamps = [stamp_ns(t) for t in msg.monitor_stamps]
    else:
        commands = [(u, int(ns), float(v), float(w))
                    for u, ns, v, w in zip(uavs, msg.command_stamps_ns, msg.v_c, msg.omega_c)]
        stamps = [int(ns) for ns in msg.monitor_stamps_ns]
    return PodAnswersValue(commands=commands, monitors=list(zip(monitors, stamps)))


# -- adjacency ---------------------------------------------------------------------------------------
def adjacency_msg(row: AdjacencyRow) -> Adjacency:
    """The latched ``formation_msgs/Adjacency`` of a monitor's :class:`AdjacencyRow`."""
    msg = Adjacency()
    set_stamp(msg.header.stamp, row.time_s)
    msg.header.frame_id = WORLD_FRAME
    msg.uav_id, msg.receive_from, msg.epoch = row.uav, list(row.receive_from), row.epoch
    msg.failed_ids = list(row.failed)
    msg.stable, msg.stability_margin = row.report.stable, row.report.margin
    msg.spanning_tree = row.report.spanning_tree
    return msg


def adjacency_of(msg: Any, ids: Optional[Sequence[int]] = None) -> AdjacencyRow:
    """The :class:`AdjacencyRow` of an ``Adjacency``; with ``ids``, every id must be one of them
    and the row must not contain the UAV itself (else :class:`BadMessage`)."""
    row = AdjacencyRow(uav=int(msg.uav_id), receive_from=tuple(int(j) for j in msg.receive_from),
                       epoch=int(msg.epoch), failed=tuple(int(f) for f in msg.failed_ids),
                       report=StabilityReport(stable=bool(msg.stable), margin=float(msg.stability_margin),
                                              spanning_tree=bool(msg.spanning_tree)),
                       time_s=stamp_s(msg.header.stamp))
    if ids is not None:
        bad = [j for j in (row.uav, *row.receive_from, *row.failed) if j not in ids]
        if bad or row.uav in row.receive_from:
            raise BadMessage(f"adjacency of UAV {row.uav}: row {list(row.receive_from)}, failed "
                             f"{list(row.failed)}; allowed: ids among {list(ids)}, not the UAV itself")
    return row


# -- indices -------------------------------------------------------------------------------------------
def index_array_msg(arr: IndexArray) -> FdiIndexArray:
    """One monitor's :class:`IndexArray` of one step as ``formation_msgs/FdiIndexArray``."""
    msg = FdiIndexArray()
    set_stamp(msg.header.stamp, arr.time_s)
    msg.header.frame_id = WORLD_FRAME
    msg.owner_id, msg.epoch, msg.method = arr.owner, arr.epoch, arr.method
    msg.leaving = bool(arr.leaving)
    msg.receive_from = [int(u) for u in arr.receive_from]
    msg.removed_ids = [int(u) for u, _left in arr.removed]
    msg.removed_left = [bool(left) for _u, left in arr.removed]
    out = []
    for e in arr.entries:
        m = FdiIndex()
        m.header = msg.header
        m.owner_id, m.member_ids = e.owner, list(e.members)
        m.value_m, m.normalised_m, m.threshold_m = e.value_m, e.normalised_m, e.threshold_m
        m.over_threshold, m.seconds_over_s = bool(e.over), e.seconds_over_s
        out.append(m)
    msg.indices = out
    return msg


def index_array_of(msg: Any) -> IndexArray:
    """The :class:`IndexArray` of an ``FdiIndexArray``; raises :class:`BadMessage` on a non-finite value."""
    entries = []
    for m in msg.indices:
        vals = (m.value_m, m.normalised_m, m.threshold_m, m.seconds_over_s)
        _finite(vals, "index values")
        entries.append(IndexEntry(owner=int(m.owner_id), members=tuple(int(u) for u in m.member_ids),
                                  value_m=float(m.value_m), normalised_m=float(m.normalised_m),
                                  threshold_m=float(m.threshold_m), over=bool(m.over_threshold),
                                  seconds_over_s=float(m.seconds_over_s)))
    # a bag recorded before these fields existed has none of them (its schema is read from the bag)
    row, ids, left = (getattr(msg, f, ()) for f in ("receive_from", "removed_ids", "removed_left"))
    if len(ids) != len(left):
        raise BadMessage(f"removed_ids has {len(ids)} ids but removed_left {len(left)} flags")
    return IndexArray(owner=int(msg.owner_id), epoch=int(msg.epoch), method=str(msg.method),
                      time_s=stamp_s(msg.header.stamp), entries=tuple(entries), leaving=bool(msg.leaving),
                      receive_from=tuple(int(u) for u in row),
                      removed=tuple((int(u), bool(f)) for u, f in zip(ids, left)))


def pod_indices_msg(pod: str, arrays: Sequence[IndexArray], msg: Optional[PodIndices] = None) -> PodIndices:
    """A pod's index arrays of one wake-up as one flat ``formation_msgs/PodIndices`` (into ``msg`` when given):
    each field one array over the arrays or over all their entries, so that the message costs a few dozen
    fields to build and read whatever the number of entries.  ``header.stamp`` is the newest array's time."""
    msg = PodIndices() if msg is None else msg
    msg.pod = pod
    entries = [e for a in arrays for e in a.entries]
    msg.owner_ids = array("B", [a.owner for a in arrays])
    stamps = [int(round(a.time_s * 1e9)) for a in arrays]
    msg.stamps_ns = array("q", stamps)
    set_stamp_ns(msg.header.stamp, max(stamps, default=0))
    msg.epochs = array("I", [a.epoch for a in arrays])
    msg.methods = [a.method for a in arrays]
    msg.leaving = [bool(a.leaving) for a in arrays]
    msg.index_counts = array("H", [len(a.entries) for a in arrays])
    msg.receive_from_counts = array("H", [len(a.receive_from) for a in arrays])
    msg.removed_counts = array("H", [len(a.removed) for a in arrays])
    msg.receive_from = array("B", [u for a in arrays for u in a.receive_from])
    msg.removed_ids = array("B", [u for a in arrays for u, _left in a.removed])
    msg.removed_left = [bool(left) for a in arrays for _u, left in a.removed]
    msg.entry_owner_ids = array("B", [e.owner for e in entries])
    msg.member_counts = array("B", [len(e.members) for e in entries])
    msg.member_ids = array("B", [u for e in entries for u in e.members])
    msg.value_m = array("d", [e.value_m for e in entries])
    msg.normalised_m = array("d", [e.normalised_m for e in entries])
    msg.threshold_m = array("d", [e.threshold_m for e in entries])
    msg.over_threshold = [bool(e.over) for e in entries]
    msg.seconds_over_s = array("d", [e.seconds_over_s for e in entries])
    return msg


def _runs(counts: Sequence[int], values: Sequence, what: str) -> list:
    """``values`` cut into consecutive runs of ``counts``; their total must be ``len(values)``."""
    if sum(counts) != len(values):
        raise BadMessage(f"{what}: the counts add up to {sum(counts)} but there are {len(values)} values")
    out, at = [], 0
    for n in counts:
        out.append(values[at:at + n])
        at += n
    return out


def pod_indices_of(msg: Any) -> list[IndexArray]:
    """The index arrays of a ``PodIndices``, in order: the flat form, or the nested one of older bags
    (``FdiIndexArray[] arrays``).  Arrays of different lengths, counts that do not add up or a non-finite value
    make the whole message a :class:`BadMessage`."""
    if hasattr(msg, "arrays"):  # the nested form (a bag recorded before the flat one)
        return [index_array_of(a) for a in msg.arrays]
    owners = [int(u) for u in msg.owner_ids]
    n = len(owners)
    per_array = {f: getattr(msg, f) for f in ("stamps_ns", "epochs", "methods", "leaving", "index_counts",
                                               "receive_from_counts", "removed_counts")}
    for field, values in per_array.items():
        if len(values) != n:
            raise BadMessage(f"{field} has {len(values)} values for {n} arrays")
    member_counts = [int(c) for c in msg.member_counts]
    n_entries = len(member_counts)
    per_entry = {f: getattr(msg, f) for f in ("entry_owner_ids", "value_m", "normalised_m", "threshold_m",
                                               "over_threshold", "seconds_over_s")}
    for field, values in per_entry.items():
        if len(values) != n_entries:
            raise BadMessage(f"{field} has {len(values)} values for {n_entries} entries")
    floats = [per_entry[f] for f in ("value_m", "normalised_m", "threshold_m", "seconds_over_s")]
    if n_entries and not np.isfinite(np.asarray(floats, dtype=float)).all():
        raise BadMessage("non-finite index values")
    if len(msg.removed_ids) != len(msg.removed_left):
        raise BadMessage(f"removed_ids has {len(msg.removed_ids)} ids but removed_left {len(msg.removed_left)} flags")
    members = _runs(member_counts, [int(u) for u in msg.member_ids], "member_ids")
    entries = [IndexEntry(owner=int(o), members=tuple(m), value_m=float(v), normalised_m=float(nm),
                          threshold_m=float(th), over=bool(ov), seconds_over_s=float(so))
               for o, m, v, nm, th, ov, so in zip(per_entry["entry_owner_ids"], members, *floats[:3],
                                                  per_entry["over_threshold"], floats[3])]
    by_array = _runs([int(c) for c in per_array["index_counts"]], entries, "index_counts")
    rows = _runs([int(c) for c in per_array["receive_from_counts"]], [int(u) for u in msg.receive_from],
                 "receive_from_counts")
    removed = _runs([int(c) for c in per_array["removed_counts"]],
                    [(int(u), bool(f)) for u, f in zip(msg.removed_ids, msg.removed_left)], "removed_counts")
    return [IndexArray(owner=owner, epoch=int(epoch), method=str(method), time_s=ns_s(ns),
                       entries=tuple(ents), leaving=bool(leave), receive_from=tuple(row), removed=tuple(rem))
            for owner, ns, epoch, method, leave, ents, row, rem
            in zip(owners, per_array["stamps_ns"], per_array["epochs"], per_array["methods"], per_array["leaving"],
                   by_array, rows, removed)]


# -- failure reports and fault events ----------------------------------------------------------------
def failure_report_msg(notice: FailureNotice) -> FailureReport:
    """``formation_msgs/FailureReport`` of an isolation."""
    msg = FailureReport()
    set_stamp(msg.header.stamp, notice.time_s)
    msg.header.frame_id = WORLD_FRAME
    msg.failed_id, msg.reporting_ids, msg.epoch = notice.failed, list(notice.reporters), notice.epoch
    set_stamp(msg.isolation_time, notice.time_s)
    msg.failed_before, msg.stale_ids = list(notice.before), list(notice.stale)
    msg.survivors = [u for u, _row in notice.receive_from]
    msg.edge_to = [u for u, row in notice.receive_from for _j in row]
    msg.edge_from = [j for _u, row in notice.receive_from for j in row]
    return msg


def failure_report_of(msg: Any) -> FailureNotice:
    """The notice of a ``FailureReport``; a graph whose edges do not pair up, or name a UAV that is not
    a survivor, is a :class:`BadMessage`."""
    survivors = [int(u) for u in msg.survivors]
    to, frm = [int(u) for u in msg.edge_to], [int(j) for j in msg.edge_from]
    if len(to) != len(frm) or not set(to) | set(frm) <= set(survivors):
        raise BadMessage(f"failure report of UAV {msg.failed_id}: a graph of {len(to)}/{len(frm)} edge ends "
                         f"not all among the survivors {survivors}")
    rows = {u: [] for u in survivors}
    for u, j in zip(to, frm):
        rows[u].append(j)
    return FailureNotice(failed=int(msg.failed_id), time_s=stamp_s(msg.isolation_time), epoch=int(msg.epoch),
                         reporters=tuple(sorted(int(i) for i in msg.reporting_ids)),
                         before=tuple(int(i) for i in msg.failed_before), receive_from=freeze_graph(rows),
                         stale=tuple(int(i) for i in msg.stale_ids))


def fault_event_msg(failure: Failure, t_s: float) -> FaultEvent:
    """``formation_msgs/FaultEvent`` (ground truth) of ``failure``, announced at ``t_s`` [s]."""
    msg = FaultEvent(uav_id=failure.uav, kind=failure.kind,
                     value=math.nan if failure.value is None else float(failure.value))
    set_stamp(msg.header.stamp, t_s)
    set_stamp(msg.onset, failure.time_s)
    return msg


def fault_event_of(msg: Any) -> Failure:
    """The failure of a ``FaultEvent``; ValueError for an unknown kind or a value out of its range."""
    return Failure(int(msg.uav_id), stamp_s(msg.onset), str(msg.kind), float(msg.value))


def inject_request(failure: Failure, request: Any) -> Any:
    """Fill an ``InjectFailure`` request (``time_s`` 0: at once)."""
    request.uav_id, request.kind, request.time_s = failure.uav, failure.kind, float(failure.time_s)
    request.value = math.nan if failure.value is None else float(failure.value)
    return request


def failure_of_request(request: Any, now_s: float) -> Failure:
    """The failure an ``InjectFailure`` request asks for: at ``time_s``, or now if that is 0 or
    past, with ``value`` (NaN or 0: the kind's default); raises ValueError for an unknown kind, a value out
    of the kind's range, or a time that is not a finite number."""
    if not math.isfinite(request.time_s):
        raise ValueError(f"time_s {request.time_s}; allowed: a finite time [s], 0 for now")
    t = max(float(request.time_s), now_s) if request.time_s > 0 else now_s
    value = float(request.value)
    return Failure(int(request.uav_id), t, str(request.kind), None if value == 0.0 else value)


# -- lockstep, clock, diagnostics -------------------------------------------------------------------
def leave_notice_msg(uav: int, t_s: float) -> LeaveNotice:
    """``formation_msgs/LeaveNotice``: UAV ``uav`` leaves the formation at ``t_s``."""
    msg = LeaveNotice()
    set_stamp(msg.header.stamp, t_s)
    msg.header.frame_id = WORLD_FRAME
    msg.uav_id = int(uav)
    return msg


def leave_notice_of(msg: Any) -> Leave:
    """The :class:`~formation_core.leave.Leave` of a ``LeaveNotice``."""
    return Leave(uav=int(msg.uav_id), time_s=stamp_s(msg.header.stamp))


def ack_msg(participant: str, step: int) -> LockstepAck:
    return LockstepAck(participant=participant, step=int(step))


def ack_of(msg: Any) -> tuple[str, int]:
    return str(msg.participant), int(msg.step)


def clock_msg(t_s: float) -> Clock:
    msg = Clock()
    set_stamp(msg.clock, t_s)
    return msg


def clock_msg_ns(t_ns: int) -> Clock:
    msg = Clock()
    set_stamp_ns(msg.clock, t_ns)
    return msg


def clock_s(msg: Any) -> float:
    return stamp_s(msg.clock)


def diagnostics_msg(health: Health, stamp: Any, held: Optional[dict] = None) -> DiagnosticArray:
    """A node's :class:`Health` as one ``diagnostic_msgs/DiagnosticStatus`` (WARN once it dropped messages
    or while it has a warning).  ``held``: a dict the caller keeps between its reports, in which the message and
    its ``KeyValue``s are kept and filled again (a pod's 100 nodes report every second, and making 1,500
    ``KeyValue``s was most of it); the caller must have published the last one first."""
    if held is None:
        held = {}
    arr = held.get("arr")
    if arr is None:
        arr = held["arr"] = DiagnosticArray()
        arr.status = [DiagnosticStatus()]
    pairs = held.setdefault("pairs", {})
    arr.header.stamp = stamp
    st = arr.status[0]
    st.name = st.hardware_id = health.name
    st.level = DiagnosticStatus.WARN if health.dropped() or health.warning else DiagnosticStatus.OK
    st.message = health.summary()
    values = []
    for k, v in health.items():
        kv = pairs.get(k)
        if kv is None:
            kv = pairs[k] = KeyValue(key=k, value=v)
        elif kv.value != v:
            kv.value = v
        values.append(kv)
    st.values = values
    return arr


def diagnostic_values(msg: Any) -> dict[str, dict[str, str]]:
    """``{status name: {key: value}}`` of a ``DiagnosticArray``."""
    return {s.name: {kv.key: kv.value for kv in s.values} for s in msg.status}
