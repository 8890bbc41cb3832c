"""What every node of the formation shares: topic names, QoS, message conversion, parameters, health.

This is the one conversion module between ROS messages and the core's numpy
arrays (odometry <-> state, stamps <-> seconds), and the one place that names
the topics and their QoS, so the simulator, the agents, the monitors and the
tools cannot disagree.  It works on rclpy messages and on the messages the
``rosbags`` reader yields alike (it only reads attributes).
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from typing import Any, Sequence

import numpy as np

# -- topics (REP 103 frames: world is ENU; each UAV's body frame is uavN/base_link) -------------
WORLD_FRAME = "world"
CLOCK = "/clock"
FAULT_EVENTS = "/sim/fault_events"
INJECT_FAILURE = "/sim/inject_failure"
LOCKSTEP_READY = "/lockstep/ready"
LOCKSTEP_DEAD = "/lockstep/dead"
MARKERS = "/formation/markers"
DIAGNOSTICS = "/diagnostics"


def ns(uav: int) -> str:
    return f"/uav{uav}"


def odom_topic(uav: int) -> str:
    return f"{ns(uav)}/odom"


def ground_truth_topic(uav: int) -> str:
    return f"{ns(uav)}/ground_truth"


def cmd_topic(uav: int) -> str:
    return f"{ns(uav)}/cmd_vel"


def adjacency_topic(uav: int) -> str:
    return f"{ns(uav)}/adjacency"


def fdi_index_topic(uav: int) -> str:
    return f"{ns(uav)}/fdi/index"


def failure_topic(uav: int) -> str:
    return f"{ns(uav)}/fdi/failure"


def body_frame(uav: int) -> str:
    return f"uav{uav}/base_link"


def agent_name(uav: int) -> str:
    return f"uav{uav}/uav_agent"


def monitor_name(uav: int) -> str:
    return f"uav{uav}/fdi_monitor"


# -- QoS --------------------------------------------------------------------------------------
LIVELINESS_LEASE_S = 2.0  #: the stream writers' liveliness lease (asserted by DDS, not by Python)
STREAM_DEPTH = 100  #: the stream writers' history (5 s of a 20 Hz stream)


def qos(kind: str):
    """The QoS of each kind of topic.

    - ``stream`` (odometry, commands, indices): reliable, keep last :data:`STREAM_DEPTH`, transient
      local, so a subscription made at a reconfiguration still receives the current step's sample;
      liveliness automatic with a lease of :data:`LIVELINESS_LEASE_S`, so a reader learns within
      that lease that a writer's process is gone (the DDS participant asserts it from its own
      thread, so a busy Python node normally stays alive).  The history is kept short because a new reader
      is sent all of it at once (docs/design.md, "Streams are transient local");
    - ``resubscribe`` (the odometry an agent subscribes to): ``stream`` with keep last 10 on the
      reader, so a new subscription takes the current step's sample, not one Python callback per
      sample of the writer's history;
    - ``latched`` (adjacency): reliable, transient local, keep last 1;
    - ``events`` (ready, dead, fault events, failure reports): reliable, transient local, keep last
      100, so a reader keeps the one-off messages of every publisher, not only the last;
    - ``clock``: best effort, keep last 1, as rclpy's time source subscribes.
    """
    from rclpy.duration import Duration
    from rclpy.qos import DurabilityPolicy, HistoryPolicy, LivelinessPolicy, QoSProfile, ReliabilityPolicy

    if kind in ("stream", "resubscribe"):
        return QoSProfile(depth=STREAM_DEPTH if kind == "stream" else 10, history=HistoryPolicy.KEEP_LAST,
                          reliability=ReliabilityPolicy.RELIABLE, durability=DurabilityPolicy.TRANSIENT_LOCAL,
                          liveliness=LivelinessPolicy.AUTOMATIC,
                          liveliness_lease_duration=Duration(seconds=LIVELINESS_LEASE_S))
    if kind == "latched":
        return QoSProfile(depth=1, history=HistoryPolicy.KEEP_LAST, reliability=ReliabilityPolicy.RELIABLE,
                          durability=DurabilityPolicy.TRANSIENT_LOCAL)
    if kind == "events":
        return QoSProfile(depth=100, history=HistoryPolicy.KEEP_LAST, reliability=ReliabilityPolicy.RELIABLE,
                          durability=DurabilityPolicy.TRANSIENT_LOCAL)
    if kind == "clock":
        return QoSProfile(depth=1, history=HistoryPolicy.KEEP_LAST, reliability=ReliabilityPolicy.BEST_EFFORT,
                          durability=DurabilityPolicy.VOLATILE)
    raise ValueError(f"unknown QoS kind {kind!r}")


# -- time ---------------------------------------------------------------------------------------
def stamp_ns(stamp: Any) -> int:
    return int(stamp.sec) * 1_000_000_000 + int(stamp.nanosec)


def stamp_s(stamp: Any) -> float:
    """Seconds of a ``builtin_interfaces/Time``, exact to the nanosecond."""
    return round(stamp_ns(stamp) / 1e9, 9)


def set_stamp(stamp: Any, t_s: float) -> Any:
    ns_ = int(round(t_s * 1e9))
    stamp.sec, stamp.nanosec = ns_ // 1_000_000_000, ns_ % 1_000_000_000
    return stamp


def grid_step(stamp: Any, dt_s: float) -> int:
    """The control step of a message stamp; raises :class:`BadMessage` for a stamp off the grid."""
    from uav_agent.reference import step_index, step_time

    t = stamp_s(stamp)
    k = step_index(t, dt_s)
    if step_time(k, dt_s) != t:
        raise BadMessage(f"stamp {t} is not on the control grid of {dt_s} s")
    return k


# -- odometry <-> state --------------------------------------------------------------------------
class BadMessage(ValueError):
    """A message that must be dropped and counted: NaN, wrong id or frame, stale stamp."""


def fill_odometry(msg: Any, uav: int, state: np.ndarray, t_s: float) -> Any:
    """``nav_msgs/Odometry`` of UAV ``uav`` in state ``(x, y, psi, v, omega)``, world frame.

    Pose in ``world``; twist in the body frame ``uavN/base_link`` (REP 103): ``linear.x = v``,
    ``angular.z = omega``.
    """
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


def odometry_state(msg: Any, uav: int | None = None) -> np.ndarray:
    """``(x, y, psi, v, omega)`` of an odometry message; raises :class:`BadMessage` when malformed."""
    if uav is not None and msg.child_frame_id != body_frame(uav):
        raise BadMessage(f"child_frame_id {msg.child_frame_id!r}, expected {body_frame(uav)!r}")
    if msg.header.frame_id != WORLD_FRAME:
        raise BadMessage(f"frame_id {msg.header.frame_id!r}, expected {WORLD_FRAME!r}")
    p, o, tw = msg.pose.pose.position, msg.pose.pose.orientation, msg.twist.twist
    psi = 2.0 * math.atan2(o.z, o.w)
    state = np.array([p.x, p.y, psi, tw.linear.x, tw.angular.z], dtype=float)
    if not np.all(np.isfinite(state)):
        raise BadMessage(f"non-finite state {state.tolist()}")
    return state


def parse_id_list(text: str, name: str, ids: Sequence[int] | None = None) -> list[int]:
    """``'2,3'`` or ``'2 3'`` -> ``[2, 3]`` (empty text -> ``[]``); raises :class:`ParameterError`."""
    try:
        out = [int(x) for x in text.replace(",", " ").split()]
    except ValueError:
        raise ParameterError(f"parameter {name!r}: got {text!r}; allowed: UAV ids separated by commas") from None
    if ids is not None and any(u not in ids for u in out):
        raise ParameterError(f"parameter {name!r}: got {text!r}; allowed: ids among {list(ids)}")
    return out


def parse_graph(text: str, name: str, ids: Sequence[int]) -> dict[int, list[int]]:
    """``'1:2,3 2:1,4 ...'`` -> the receive-from map; every UAV of ``ids`` must appear."""
    rows: dict[int, list[int]] = {}
    for part in text.split():
        head, sep, tail = part.partition(":")
        if not sep or not head.isdigit():
            raise ParameterError(f"parameter {name!r}: bad entry {part!r}; allowed: 'i:j,k' for each UAV i")
        rows[int(head)] = parse_id_list(tail, name, ids)
    if sorted(rows) != sorted(ids):
        raise ParameterError(f"parameter {name!r}: got rows for {sorted(rows)}; allowed: one row for each of {list(ids)}")
    return rows


def format_graph(rows) -> str:
    return " ".join(f"{i}:{','.join(str(j) for j in v)}" for i, v in sorted(rows.items()))


def uav_of_frame(frame: str) -> int:
    """The id in ``uavN/base_link``; raises :class:`BadMessage` otherwise."""
    head = frame.split("/", 1)[0]
    if not head.startswith("uav") or not head[3:].isdigit():
        raise BadMessage(f"frame {frame!r} is not uavN/base_link")
    return int(head[3:])


class OdometryInbox:
    """The odometry a node received: by UAV and control step (lockstep), and each UAV's latest (real time).

    Malformed messages are dropped and counted on the node's :class:`Health`; samples older than
    the step the node is at (a replay of a transient-local history) are counted and ignored.
    """

    def __init__(self, dt_s: float, health: "Health"):
        self.dt_s, self.health = dt_s, health
        self.by_step: dict[tuple[int, int], np.ndarray] = {}
        self.latest: dict[int, tuple[int, np.ndarray]] = {}

    def add(self, uav: int, msg: Any, next_step: int) -> bool:
        """Keep ``msg`` of ``/uav<uav>/odom``; False when it was dropped or is older than ``next_step``."""
        try:
            state = odometry_state(msg, uav)
            k = grid_step(msg.header.stamp, self.dt_s)
        except BadMessage as exc:
            self.health.drop("odom", f"/uav{uav}/odom: {exc}")
            return False
        if k < next_step:
            self.health.count("odom_history")
            return False
        self.by_step[(uav, k)] = state
        if uav not in self.latest or self.latest[uav][0] <= k:
            self.latest[uav] = (k, state)
        return True

    def step(self, uavs: Sequence[int], k: int) -> dict[int, np.ndarray] | None:
        """The states of ``uavs`` at step ``k``, or None while one is missing."""
        states = {u: self.by_step.get((u, k)) for u in uavs}
        return None if any(s is None for s in states.values()) else states

    def missing(self, uavs: Sequence[int], k: int) -> list[int]:
        """The UAVs among ``uavs`` whose odometry of step ``k`` has not arrived."""
        return [u for u in uavs if (u, k) not in self.by_step]

    def prune(self, next_step: int) -> None:
        """Forget the steps before ``next_step``."""
        for key in [key for key in self.by_step if key[1] < next_step]:
            del self.by_step[key]


def command_of(msg: Any) -> np.ndarray:
    """``(v_c, omega_c)`` of a ``geometry_msgs/TwistStamped``; raises :class:`BadMessage` when not finite."""
    u = np.array([msg.twist.linear.x, msg.twist.angular.z], dtype=float)
    if not np.all(np.isfinite(u)):
        raise BadMessage(f"non-finite command {u.tolist()}")
    return u


# -- health ---------------------------------------------------------------------------------------
@dataclass
class Health:
    """Counters a node reports on ``/diagnostics``: what it processed and what it dropped, and why."""

    name: str
    counters: dict[str, int] = field(default_factory=dict)
    values: dict[str, str] = field(default_factory=dict)
    last_error: str = ""
    _last_k: int = -1  # the step at the last note_progress()

    def note_progress(self, k: int, waiting_for) -> None:
        """Lockstep, once per health period: when step ``k`` has not moved since the last call,
        ``waiting_for()`` (the inputs it lacks) goes into the ``waiting_for`` value, else ''."""
        self.values["waiting_for"] = ",".join(waiting_for()) if k > 0 and k == self._last_k else ""
        self._last_k = k

    def count(self, key: str, n: int = 1) -> None:
        self.counters[key] = self.counters.get(key, 0) + n

    def drop(self, reason: str, detail: str) -> None:
        """A message dropped: counted under ``dropped_<reason>``, the last one kept for the report."""
        self.count(f"dropped_{reason}")
        self.last_error = detail

    def dropped(self) -> int:
        return sum(v for k, v in self.counters.items() if k.startswith("dropped_"))

    def to_msg(self, now_msg: Any) -> Any:
        from diagnostic_msgs.msg import DiagnosticArray, DiagnosticStatus, KeyValue

        arr = DiagnosticArray()
        arr.header.stamp = now_msg
        st = DiagnosticStatus()
        st.name = self.name
        st.hardware_id = self.name
        st.level = DiagnosticStatus.WARN if self.dropped() else DiagnosticStatus.OK
        st.message = f"dropped {self.dropped()} messages; last: {self.last_error}" if self.dropped() else "ok"
        st.values = [KeyValue(key=k, value=str(v)) for k, v in sorted({**self.counters, **self.values}.items())]
        arr.status = [st]
        return arr


# -- parameters ----------------------------------------------------------------------------------
class ParameterError(ValueError):
    """A missing or out-of-range parameter: the node stops at start-up with this message."""


def declare(node: Any, name: str, default: Any, description: str, *, lo: float | None = None,
            hi: float | None = None, choices: Sequence[str] = ()) -> Any:
    """Declare ``name`` with a descriptor (description, range) and return its validated value.

    ``default`` is a value, or an ``rclpy.Parameter.Type`` for a required parameter.  A missing
    or out-of-range value raises :class:`ParameterError` naming the parameter, the value and the
    allowed range; arrays are checked element by element.
    """
    from rcl_interfaces.msg import FloatingPointRange, IntegerRange, ParameterDescriptor
    from rclpy.exceptions import InvalidParameterValueException, ParameterUninitializedException
    from rclpy.parameter import Parameter

    kind = default if isinstance(default, Parameter.Type) else Parameter.Type.from_parameter_value(default)
    desc = ParameterDescriptor(description=description + (f"; one of {list(choices)}" if choices else ""),
                               read_only=True)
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
    """The parameters every node of a flight shares (what the launcher writes from the scenario)."""

    ids: tuple[int, ...]
    reference: Any       #: FormationReference
    gains: Any           #: Gains
    vehicle: Any         #: VehicleParams
    dt_s: float
    substeps: int
    mode: str            #: "lockstep" or "realtime"
    timeout_s: float     #: lockstep: wall time to wait for a peer before giving up on it


def declare_formation(node: Any) -> FormationParams:
    """Declare and validate the shared parameters; raises :class:`ParameterError`."""
    from rclpy.parameter import Parameter

    from uav_agent.consensus import Gains
    from uav_agent.linearisation import VehicleParams
    from uav_agent.reference import FormationReference, Turn

    ids = declare(node, "uav_ids", Parameter.Type.INTEGER_ARRAY, "the UAV ids of the formation", lo=1, hi=255)
    if len(ids) < 1 or len(set(ids)) != len(ids):
        raise ParameterError(f"parameter 'uav_ids': got {ids}; allowed: distinct ids from 1 to 255")
    slots = declare(node, "slots_m", Parameter.Type.DOUBLE_ARRAY,
                    "formation slots r_iF^0 [m], x and y of each UAV in uav_ids order", lo=-1e6, hi=1e6)
    if len(slots) != 2 * len(ids):
        raise ParameterError(f"parameter 'slots_m': got {len(slots)} numbers; allowed: 2 per UAV = {2 * len(ids)}")
    turns_text = declare(node, "turns", "", "formation turns, 'start_s angle_deg rate_deg_s' for each turn, "
                         "separated by ';' (angle positive clockwise), e.g. '50 90 12; 110 90 12'")
    try:
        turns = [float(x) for part in turns_text.split(";") if part.strip() for x in part.split()]
    except ValueError:
        turns = [math.nan]
    if len(turns) % 3 or not all(math.isfinite(x) for x in turns):
        raise ParameterError(f"parameter 'turns': got {turns_text!r}; allowed: 'start_s angle_deg rate_deg_s' "
                             "triples separated by ';'")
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
                   choices=("lockstep", "realtime"))
    timeout = declare(node, "lockstep_timeout_s", 20.0,
                      "lockstep: wall time to wait for a live peer's answer before declaring it lost "
                      "(a peer whose process is gone is declared lost at once) [s]", lo=0.05, hi=600.0)
    try:
        reference = FormationReference({u: (slots[2 * k], slots[2 * k + 1]) for k, u in enumerate(ids)},
                                       [Turn(turns[k], math.radians(turns[k + 1]), math.radians(turns[k + 2]))
                                        for k in range(0, len(turns), 3)], speed, centre0)
    except ValueError as exc:
        raise ParameterError(f"parameter 'turns': {exc}") from None
    return FormationParams(ids=tuple(int(i) for i in ids), reference=reference, gains=gains, vehicle=vehicle,
                           dt_s=float(dt), substeps=int(substeps), mode=mode, timeout_s=float(timeout))


def make_executor():
    """The executor the nodes spin in: the single-threaded one, or rclpy's experimental events
    executor with ``FORMATION_EXECUTOR=events``.  Under ``rclpy.spin`` the events executor never
    fires steady-clock timers (it blocks with no timeout), so the nodes stay silent; with a
    ``spin_once(timeout_sec=...)`` loop it runs, but a lockstep step was only about 10 % faster
    (40 against 45 ms), so it is not the default."""
    import os

    if os.environ.get("FORMATION_EXECUTOR", "single") == "single":
        from rclpy.executors import SingleThreadedExecutor

        return SingleThreadedExecutor()
    from rclpy.experimental import EventsExecutor

    return EventsExecutor()


def run_node(make_node, args=None) -> int:
    """The house-style ``main``: init, build, spin, shut down; a bad parameter exits 2 with its message."""
    import signal
    import sys

    import faulthandler

    import rclpy
    from rclpy.executors import ExternalShutdownException

    # SIGUSR1 prints every thread's Python stack to the log: the launcher sends it to a node that
    # ignored SIGINT and SIGTERM, just before SIGKILL, so a hang says where it hung.
    faulthandler.register(signal.SIGUSR1, all_threads=True)
    rclpy.init(args=args)
    node = None
    try:
        node = make_node()
        node.run()
        return 0
    except ParameterError as exc:
        print(f"error: {exc}", file=sys.stderr)
        return 2
    except (KeyboardInterrupt, ExternalShutdownException):
        return 0
    finally:
        signal.signal(signal.SIGINT, signal.SIG_IGN)  # a second Ctrl-C must not break the clean shutdown
        if node is not None:
            if hasattr(node, "flush"):
                node.flush()
            node.destroy_node()
        rclpy.try_shutdown()


def _node_base():
    from rclpy.event_handler import PublisherEventCallbacks, SubscriptionEventCallbacks
    from rclpy.node import Node

    class FormationNode(Node):
        """A Node whose publishers and subscriptions carry no QoS-event handlers.

        rclpy gives every publisher and subscription a default handler (a waitable the
        executor polls on every wake-up); a formation node has a dozen of each and wakes
        several times per control step, so they cost more than the work itself.
        """

        def pub(self, msg_type, topic, qos_profile):
            return self.create_publisher(msg_type, topic, qos_profile,
                                         event_callbacks=PublisherEventCallbacks(use_default_callbacks=False))

        def sub(self, msg_type, topic, callback, qos_profile, liveliness=None, **kw):
            """A subscription; ``liveliness(info)`` is called on every change of its writers'
            liveliness (``QoSLivelinessChangedInfo``), the one event handler a node may ask for."""
            events = SubscriptionEventCallbacks(liveliness=liveliness, use_default_callbacks=False)
            return self.create_subscription(msg_type, topic, callback, qos_profile, event_callbacks=events, **kw)

        def flush(self, timeout_s: float = 2.0) -> None:
            """Wait until every reader acknowledged this node's reliable samples (a recorder that fell
            behind loses what it had not taken when the writer goes away), ``timeout_s`` in all: a
            reader that never acknowledges cannot hold a shutdown past the launcher's patience."""
            import time

            from rclpy.duration import Duration

            deadline = time.monotonic() + timeout_s
            for pub in list(self.publishers):
                left = deadline - time.monotonic()
                if left <= 0:
                    return
                try:
                    pub.wait_for_all_acked(Duration(nanoseconds=int(left * 1e9)))
                except Exception:  # a context already shut down: nothing left to deliver
                    return

        def run(self) -> None:
            """Spin until shutdown (the simulator runs its own stepping loop instead)."""
            import rclpy

            rclpy.spin(self, executor=make_executor())

    return FormationNode


def __getattr__(name: str):
    if name == "FormationNode":  # built on first use, so this module imports without rclpy
        value = _node_base()
        globals()[name] = value
        return value
    raise AttributeError(name)
