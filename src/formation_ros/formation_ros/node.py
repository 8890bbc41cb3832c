"""The node base every formation node builds on, the executor it spins in, and its ``main``.

:class:`FormationNode` creates publishers and subscriptions without rclpy's default QoS-event
handlers (docs/design.md, "No QoS-event handlers"), keeps the node's
:class:`~formation_core.health.Health` and publishes it on ``/diagnostics``, announces lockstep
readiness once its inputs have publishers, and waits for its reliable samples to be acknowledged
before it exits.  :func:`run_node` is the house-style ``main``.
"""

from __future__ import annotations

import faulthandler
import gc
import os
import signal
import sys
import threading
import time
from typing import Any, Callable, Optional, Sequence

import rclpy
from diagnostic_msgs.msg import DiagnosticArray
from geometry_msgs.msg import TwistStamped
from rcl_interfaces.msg import SetParametersResult
from rclpy.clock import Clock, ClockType
from rclpy.duration import Duration
from rclpy.event_handler import PublisherEventCallbacks, SubscriptionEventCallbacks
from rclpy.executors import ExternalShutdownException, SingleThreadedExecutor
from rclpy.node import Node
from rclpy.signals import SignalHandlerOptions

from formation_core.errors import BadMessage, ParameterError
from formation_core.health import Health
from formation_core.provenance import ACCEPTED, FOREIGN, WriterFilter
from formation_core.reference import step_index
from formation_msgs.msg import FdiIndexArray, LockstepAck
from formation_ros import conversions as cv
from formation_ros import podlink, qos, shared, teardown
from formation_ros.names import (
    CMD_VEL,
    DIAGNOSTICS,
    FDI_INDEX,
    LOCKSTEP_READY,
    STATES,
    input_topic,
    odom_topic,
    stream_writer,
)

#: wall-clock period of the /diagnostics report [s]
HEALTH_PERIOD_S = 1.0
WRITERS_REREAD_S = 30.0  #: a guarded topic's publishers are read again at least this often [s]
UNKNOWN_NODE = "_NODE_NAME_UNKNOWN_"  #: the graph's name for a node not discovered yet
#: wall-clock period of the readiness check before the first step [s]
READY_CHECK_S = 0.1
#: how long a spin waits at most before it looks at the stop flag again [s]
STOP_POLL_S = 0.1
#: at shutdown: at most this long for readers to acknowledge the last samples [s] (they were
#: delivered when sent, through shared memory on one host; an acknowledgement waits for the writer's
#: next heartbeat, up to ~1.5 s, which is not worth waiting for) ...
FLUSH_AT_STOP_S = 0.2
#: ... and at most this long to destroy the node and shut down (then stacks to the log, and the process ends
#: as formation_ros.teardown says: forced after a finished run, exit 1 after an error) [s];
#: FORMATION_TEARDOWN_LIMIT_S sets another (to catch a hang with FORMATION_HANG_PROBE_S, docs/design.md)
TEARDOWN_LIMIT_S = float(os.environ.get("FORMATION_TEARDOWN_LIMIT_S", "1.0"))
TEARDOWN_PER_NODE_S = 0.05  #: and this for every other node of the process [s] (teardown_limit_s)
#: the first line faulthandler writes when the teardown limit fired
TEARDOWN_TIMEOUT_MARK = teardown.TIMEOUT_MARK
#: a test hook: the teardown of a run that ended well first sleeps this long [s] (a hung teardown, on demand)
TEARDOWN_HANG_S = float(os.environ.get("FORMATION_TEARDOWN_HANG_S", "0"))

#: set by SIGINT or SIGTERM (run_node's handlers): the node stops spinning and shuts down
_stop = threading.Event()
#: a file the launcher creates (``formation_tools.fly``): a process started with it set does its imports,
#: then waits for the file before it joins the ROS domain, so that the launcher's look for another flight
#: on the domain (4 s) and the processes' imports (0.7 s of CPU each) overlap
RELEASE_ENV = "FORMATION_RELEASE_FILE"


_release: list[str] = []  #: the release file this process waited for (announce_up writes beside it)


class HealthBatch:
    """The health reports of the nodes of one process (a pod), sent as one ``DiagnosticArray`` once every
    node has reported (all of them every :data:`HEALTH_PERIOD_S`, on one timer): a 100-node pod sent 100 arrays
    a second, 6.7 % of its CPU in those publishes alone (py-spy, 2026-12-17; docs/design.md, "Speed").
    The array holds one status per node, as ``diagnostic_aggregator`` output does; every reader of
    ``/diagnostics`` here takes every status of an array (``conversions.diagnostic_values``).  A node's
    last report, at its shutdown, is sent on its own."""

    def __init__(self) -> None:
        self.members: set[str] = set()
        self.held: dict[str, Any] = {}
        self.reports: list[Callable[[], None]] = []
        self.timer = None

    def join(self, node: "FormationNode", report: Callable[[], None]) -> None:
        """``node`` reports with the others: one timer of the process calls every member's ``report`` in turn
        (a timer per node put 100 timers in every wait of a 100-node pod's executor, about 5 % of its CPU)."""
        self.members.add(node.get_fully_qualified_name())
        self.reports.append(report)
        if self.timer is None:
            self.timer = node.create_timer(HEALTH_PERIOD_S, self.tick, clock=node.wall)

    def tick(self) -> None:
        for report in list(self.reports):
            report()

    def add(self, node: "FormationNode", msg: DiagnosticArray) -> None:
        self.held[node.get_fully_qualified_name()] = msg
        if self.members.issubset(self.held):
            out = DiagnosticArray()
            out.header.stamp = msg.header.stamp
            out.status = [st for m in self.held.values() for st in m.status]
            self.held.clear()
            node._diag_pub.publish(out)


#: the process's HealthBatch while several nodes share it (run_node), else empty
_health_batch: list[HealthBatch] = []


def wait_for_release() -> None:
    """Wait for the file :data:`RELEASE_ENV` names, if it is set (before ``rclpy.init``: no DDS participant
    exists yet, so a process the launcher never releases has touched nothing).  A SIGINT meanwhile exits 130,
    whatever SIGINT's disposition was at the start: a process started from a shell's background job (``fly ...
    &`` in a script) inherits SIGINT ignored, Python then leaves it ignored, and the launcher's stop went
    unheard until its SIGTERM 10 s later."""
    path = os.environ.pop(RELEASE_ENV, None)
    if not path:
        return
    _release.append(path)
    signal.signal(signal.SIGINT, signal.default_int_handler)  # run_node sets its own once released
    try:
        # said once the imports are done: a slow start shows which processes were still importing
        print(f"held until the launcher releases this process ({path})", file=sys.stderr, flush=True)
        while not os.path.exists(path):
            time.sleep(0.01)
    except KeyboardInterrupt:
        raise SystemExit(130) from None


def announce_up() -> None:
    """Tell the launcher that this process's DDS participant exists (its first node is made): it writes
    ``<release file>.up``, and the launcher releases the next process (``formation_tools.fly.StartGate``)."""
    while _release:
        open(_release.pop() + ".up", "w").close()


_resident: list[float] = [-1.0, float("nan")]  #: when resident_mb last read /proc, and what it read


def resident_mb() -> float:
    """This process's resident memory [MB] (Linux ``/proc/self/statm``; NaN elsewhere), read at most every
    0.1 s: the hundred nodes of a pod report it in the same tick."""
    now = time.monotonic()
    if now - _resident[0] < 0.1:
        return _resident[1]
    try:
        with open("/proc/self/statm") as fh:
            value = int(fh.read().split()[1]) * os.sysconf("SC_PAGE_SIZE") / 1e6
    except (OSError, ValueError, IndexError):
        value = float("nan")
    _resident[:] = [now, value]
    return value


class Stopped(Exception):
    """Raised out of a node's own loop (the simulator's stepping) once a stop was asked for."""


def stop_requested() -> bool:
    """True once SIGINT or SIGTERM reached this process."""
    return _stop.is_set()


def make_executor(context=None):
    """The executor the nodes (and the bag recorder) spin in, in ``context`` (default: rclpy's), by
    ``FORMATION_EXECUTOR``: ``lean``
    (:class:`formation_ros.executor.LeanExecutor`, the default: a step 23 % faster in the bench),
    ``single`` (rclpy's single-threaded one, the reference) or ``events`` (rclpy's experimental
    events executor; under ``rclpy.spin`` it never fires steady-clock timers, in the nodes'
    ``spin_once(timeout_sec=...)`` loops it runs).  docs/design.md, "Speed", has the measurements."""
    kind = os.environ.get("FORMATION_EXECUTOR", "lean")
    if kind == "single":
        return SingleThreadedExecutor(context=context)
    if kind == "lean":
        from formation_ros.executor import LeanExecutor

        return LeanExecutor(context=context)
    if kind == "events":
        from rclpy.experimental import EventsExecutor

        return EventsExecutor(context=context)
    raise ParameterError(f"FORMATION_EXECUTOR: got {kind!r}; allowed: single, lean, events")


#: every FormationNode's entity changes in this process (FormationNode.entity_changes)
ENTITY_CHANGES = [0]


class FormationNode(Node):
    """A Node whose publishers and subscriptions carry no QoS-event handlers, with its health.

    rclpy gives every publisher and subscription a default handler (a waitable the executor polls
    on every wake-up); a formation node has a dozen of each and wakes several times per control
    step, so they cost more than the work itself.

    Parameters
    ----------
    node_name : the node's name (its namespace comes from the command line, ``-r __ns:=/uavN``)
    health_name : the name it reports on ``/diagnostics`` (default: its fully qualified name)
    """

    def __init__(self, node_name: str, health_name: Optional[str] = None, **node_kw) -> None:
        """``node_kw`` go to rclpy's ``Node`` (a process holding several nodes gives each its own
        ``cli_args``: namespace and parameter file)."""
        super().__init__(node_name, **node_kw)
        #: the process's shared readers (formation_ros.shared), when it holds several nodes
        self.shared = shared.current()
        #: the pod transport of its process (formation_ros.podlink: one message per pod and step), or None
        self.pod_link = podlink.current()
        self.health = Health(health_name or self.get_fully_qualified_name().lstrip("/"))
        self.wall = Clock(clock_type=ClockType.STEADY_TIME)
        self._diag_pub = self.pub(DiagnosticArray, DIAGNOSTICS, qos.STATUS)
        self._diag_held: dict = {}  # the health report's message, filled again at each report (diagnostics_msg)
        self._ready_timer = None
        self._report: Optional[Callable[[], None]] = None
        self._guarded: dict[str, tuple[str, Any]] = {}  # topic -> (its designed writer, the subscription)
        self._foreign_seen: set = set()
        self._writers_seen: dict[str, tuple[int, float, list]] = {}  # topic -> (count, when, foreign) last read
        # parameters a running node lets `param set` change: name -> (refuse() -> reason or None, apply(value))
        self._runtime: dict[str, tuple[Callable[[], Optional[str]], Callable[[Any], None]]] = {}
        self.add_on_set_parameters_callback(self._check_parameter_change)
        self.add_post_set_parameters_callback(self._apply_parameter_change)

    #: incremented whenever the node creates or destroys a subscription, timer, service, client, guard
    #: condition or waitable, so the lean executor rebuilds its wait set only then (formation_ros.executor)
    entities_version = 0
    #: the same changes counted for every FormationNode of the process at once: an executor of a pod's 100 nodes
    #: reads one number at a wake-up instead of 100 (formation_ros.executor.LeanExecutor._gather)
    entity_changes = ENTITY_CHANGES

    def _entities_changed(self, result):
        self.entities_version += 1
        ENTITY_CHANGES[0] += 1
        return result

    def create_subscription(self, *args, **kwargs):
        return self._entities_changed(super().create_subscription(*args, **kwargs))

    def destroy_subscription(self, subscription) -> bool:
        self._guarded = {t: g for t, g in self._guarded.items() if g[1] is not subscription}
        if isinstance(subscription, shared.SharedSubscription):
            return subscription.hub.unsubscribe(subscription)
        if isinstance(subscription, podlink.LinkSubscription):
            return subscription.link.unsubscribe(subscription)
        return self._entities_changed(super().destroy_subscription(subscription))

    def _subscribe(self, msg_type, topic: str, resolved: str, callback, qos_profile, events, with_info: bool,
                   shareable: bool, **kw):
        """Through the process's shared readers when it has them (and the subscription asks for no event
        handler and nothing else of rclpy), else a subscription of this node."""
        if self.shared is not None and shareable and not kw:
            return self.shared.subscribe(msg_type, resolved, qos_profile, callback, with_info)
        return self.create_subscription(msg_type, topic, callback, qos_profile, event_callbacks=events, **kw)

    def create_timer(self, *args, **kwargs):
        return self._entities_changed(super().create_timer(*args, **kwargs))

    def destroy_timer(self, timer) -> bool:
        return self._entities_changed(super().destroy_timer(timer))

    def create_service(self, *args, **kwargs):
        return self._entities_changed(super().create_service(*args, **kwargs))

    def destroy_service(self, service) -> bool:
        return self._entities_changed(super().destroy_service(service))

    def create_client(self, *args, **kwargs):
        return self._entities_changed(super().create_client(*args, **kwargs))

    def destroy_client(self, client) -> bool:
        return self._entities_changed(super().destroy_client(client))

    def create_guard_condition(self, *args, **kwargs):
        return self._entities_changed(super().create_guard_condition(*args, **kwargs))

    def destroy_guard_condition(self, guard) -> bool:
        return self._entities_changed(super().destroy_guard_condition(guard))

    def add_waitable(self, waitable) -> None:
        return self._entities_changed(super().add_waitable(waitable))

    def remove_waitable(self, waitable) -> None:
        return self._entities_changed(super().remove_waitable(waitable))

    def pub(self, msg_type, topic: str, qos_profile):
        """A publisher without event handlers; in a pod with the pod transport, a node's own ``cmd_vel`` and
        ``fdi/index`` go out in the pod's messages (formation_ros.podlink)."""
        if self.pod_link is not None:
            resolved = self.resolve_topic_name(topic)
            uav = podlink.batched_uav(resolved)
            if uav is not None:  # the pod carries an index array as the core's value, a command as a cv.Command
                return self.pod_link.publisher(resolved, cv.index_array_of if resolved.endswith(FDI_INDEX)
                                               else lambda msg, uav=uav: cv.command_value_of(msg, uav))
        return self.create_publisher(msg_type, topic, qos_profile,
                                     event_callbacks=PublisherEventCallbacks(use_default_callbacks=False))

    def index_arrays_pub(self):
        """The publisher of this node's index arrays on its ``fdi/index``: ``publish`` takes the core's
        :class:`~formation_core.fdi.indices.IndexArray` and sends it as an ``FdiIndexArray``, or, with the pod
        transport, hands it as it is to the pod's readers and sends it in the pod's flat ``PodIndices``
        (formation_ros.podlink), so that no message is built for a reader of the pod."""
        if self.pod_link is not None:
            return self.pod_link.publisher(self.resolve_topic_name(FDI_INDEX))
        return _Converting(self.pub(FdiIndexArray, FDI_INDEX, qos.STREAM), cv.index_array_msg)

    def commands_pub(self):
        """The publisher of this agent's commands on its ``cmd_vel``: ``publish`` takes a
        :class:`formation_ros.conversions.Command` and sends it as a ``geometry_msgs/TwistStamped``, or, with the
        pod transport, hands it as it is to the pod, which sends it in its flat ``PodAnswers``."""
        if self.pod_link is not None:
            return self.pod_link.publisher(self.resolve_topic_name(CMD_VEL))
        return _Converting(self.pub(TwistStamped, CMD_VEL, qos.STREAM), cv.command_msg_of)

    def index_arrays_sub(self, topic: str, callback: Callable[[Any], None]):
        """A subscription to an ``fdi/index`` whose ``callback`` is given each sample's
        :class:`~formation_core.fdi.indices.IndexArray`, converted once for the nodes of a pod
        (formation_ros.shared.once); a malformed sample is dropped and counted (``dropped_fdi_index``).  With the
        pod transport the pod hands the values themselves."""
        resolved = self.resolve_topic_name(topic)
        if self.pod_link is not None and podlink.batched_uav(resolved) is not None:
            return self._link_sub(resolved, callback)

        def converted(msg) -> None:
            try:
                arr = shared.once(self.shared, cv.index_array_of, msg)
            except BadMessage as exc:
                self.drop("fdi_index", exc, resolved)
                return
            callback(arr)

        return self.sub(FdiIndexArray, topic, converted, qos.STREAM)

    def _link_sub(self, resolved: str, callback):
        counters = self.health.counters
        counters.setdefault("callbacks", 0)

        def delivered(msg) -> None:
            counters["callbacks"] += 1
            callback(msg)

        return self.pod_link.subscribe(resolved, delivered)

    def sub(self, msg_type, topic: str, callback, qos_profile, liveliness=None, **kw):
        """A subscription; ``liveliness(info)`` is called on every change of its writers'
        liveliness (``QoSLivelinessChangedInfo``), the one event handler a node may ask for.

        On a topic that has one writer by design (:func:`formation_ros.names.stream_writer`) only the
        writer accepted first reaches ``callback`` (:class:`formation_core.provenance.WriterFilter`);
        another writer's samples are dropped and counted (``dropped_foreign_writer``) and the
        topic's unexpected publishers are listed in the health report (``foreign_writers``)."""
        events = SubscriptionEventCallbacks(liveliness=liveliness, use_default_callbacks=False)
        resolved = self.resolve_topic_name(topic)
        expected = stream_writer(resolved)
        counters = self.health.counters
        counters.setdefault("callbacks", 0)
        if self.pod_link is not None and podlink.batched_uav(resolved) is not None and liveliness is None and not kw:
            # the pod transport: from the pod's own nodes, or from another pod's message (whose writer the pod's
            # node checks as any stream's); an index array comes as the core's value, given as the message asked for
            if resolved.endswith(FDI_INDEX):
                return self._link_sub(resolved, lambda value: callback(cv.index_array_msg(value)))
            return self._link_sub(resolved, lambda value: callback(cv.command_msg_of(value)))
        if expected is None:
            def counted(msg) -> None:
                counters["callbacks"] += 1
                callback(msg)

            return self._subscribe(msg_type, topic, resolved, counted, qos_profile, events, False,
                                   liveliness is None, **kw)
        writers = WriterFilter()
        holder: list = []

        def guarded(msg, info) -> None:
            counters["callbacks"] += 1
            seq = info.get("publication_sequence_number")
            verdict = writers.admit(seq, lambda: holder[0].get_publisher_count())
            if verdict == ACCEPTED:
                callback(msg)
            elif verdict == FOREIGN:
                # named by the next health report (check_writers), not here: a flood must not cost a
                # graph query per sample
                self.health.drop("foreign_writer", f"{resolved}: sample {seq} is not from the writer accepted "
                                                   f"first (sample {writers.last})")
            else:
                self.health.count("replayed")

        sub = self._subscribe(msg_type, topic, resolved, guarded, qos_profile, events, True, liveliness is None, **kw)
        holder.append(sub)
        self._guarded[resolved] = (expected, sub)
        return sub

    def settle(self, fn: Callable[[], None]) -> None:
        """Run ``fn`` now, or, while the pod transport delivers a batch, once it is delivered
        (formation_ros.podlink.PodLink.settle)."""
        if self.pod_link is not None:
            self.pod_link.settle(fn)
        else:
            fn()

    def after_answer(self, fn: Callable[[], None]) -> None:
        """Run ``fn`` once what this node published is out: with the pod transport once the pod has sent its
        batch (formation_ros.podlink.PodLink.after_flush), else now (a publish goes out at once).  For work a
        lockstep answer does not need, done while the simulator integrates the next step."""
        if self.pod_link is not None:
            self.pod_link.after_flush(fn)
        else:
            fn()

    def check_writers(self) -> None:
        """List the publishers of the guarded topics that are not their designed writer (a second one
        of the same name counts too) in the health report; a new one is logged once.

        A topic's publishers are read from the graph only when the number its subscription matched changed, or
        :data:`WRITERS_REREAD_S` after the last read: a pod of 50 UAVs guards about 1,500 topics, and
        reading them all at every report kept it busy while idle.  A publisher whose node the graph
        does not know yet (``_NODE_NAME_UNKNOWN_``: its participant's node list arrives after its
        endpoints) is neither foreign nor designed: the topic is read again at the next report."""
        found = []
        now = time.monotonic()
        for topic, (expected, sub) in sorted(self._guarded.items()):
            count = sub.get_publisher_count()  # the writers matched: no walk of the graph
            seen = self._writers_seen.get(topic)
            if seen is not None and seen[0] == count and now - seen[1] < WRITERS_REREAD_S:
                foreign = seen[2]
            else:
                infos = self.get_publishers_info_by_topic(topic)
                names_ = [f"{i.node_namespace.rstrip('/')}/{i.node_name}" for i in infos]
                unknown = any(UNKNOWN_NODE in n for n in names_)
                foreign = [n for n in names_ if n != expected and UNKNOWN_NODE not in n]
                if names_.count(expected) > 1:
                    foreign.append(f"{expected} (a second one)")
                if unknown:
                    self._writers_seen.pop(topic, None)
                else:
                    self._writers_seen[topic] = (count, now, foreign)
            for name in foreign:
                if (topic, name) not in self._foreign_seen:
                    self._foreign_seen.add((topic, name))
                    self.get_logger().warning(f"{topic}: a second writer, {name}; only the writer accepted first "
                                              f"is used")
            if foreign:
                found.append(f"{topic}<-{','.join(foreign)}")
        self.health.values["foreign_writers"] = ";".join(found)

    # -- parameters at run time ---------------------------------------------------------------
    def allow_runtime_change(self, name: str, apply: Callable[[Any], None],
                             refuse: Callable[[], Optional[str]] = lambda: None) -> None:
        """Let a set-parameters request change the declared parameter ``name`` while the node runs:
        ``apply(value)`` puts a new value in force; ``refuse()`` returns why not now (or None).  Every
        other parameter is refused with a reason (:meth:`fixed_reason`): the nodes read their parameters
        once, at start-up, into the core's frozen configuration."""
        self._runtime[name] = (refuse, apply)

    def fixed_reason(self, name: str) -> str:
        settable = ", ".join(sorted(self._runtime)) or "none"
        node = self.get_fully_qualified_name()
        if name == "use_sim_time":
            why = "every node of a flight runs on the simulator's /clock"
        else:
            why = (f"{node} read it once at start-up, and every node flies the whole flight with the values it "
                   "started with (the monitors must agree without a vote; a lockstep flight must stay equal to "
                   "`sim`); set it in the scenario or the parameter file and fly again")
        return f"parameter {name!r} cannot change during a flight: {why}. Settable at run time on {node}: {settable}"

    def _check_parameter_change(self, params) -> SetParametersResult:
        for p in params:
            if not self.has_parameter(p.name):
                continue  # being declared (start-up), not changed
            if p.name not in self._runtime:
                return SetParametersResult(successful=False, reason=self.fixed_reason(p.name))
            reason = self._runtime[p.name][0]()
            if reason:
                return SetParametersResult(successful=False, reason=f"parameter {p.name!r}: {reason}")
        return SetParametersResult(successful=True)

    def _apply_parameter_change(self, params) -> None:
        for p in params:
            if p.name in self._runtime:
                self._runtime[p.name][1](p.value)
                self.get_logger().info(f"parameter {p.name} set to {p.value!r} at run time")

    def input_topic(self, kind: str, uav: int) -> str:
        """The topic a lockstep input (``(kind, uav)`` of :mod:`formation_core.lockstep`) comes on, as a user
        would echo it: with the pod transport a UAV's state comes with the positioning broadcast and an index
        array with its pod's ``PodIndices`` (formation_ros.podlink)."""
        if self.pod_link is not None:
            if kind == "odom":
                return STATES
            if kind == "fdi_index":
                return self.pod_link.carrier(uav)
        return input_topic(kind, uav)

    # -- health -------------------------------------------------------------------------------
    def start_health(self, values: Callable[[], dict], waiting_for: Optional[Callable[[], Sequence]] = None,
                     step: Optional[Callable[[], int]] = None) -> None:
        """Publish the health every :data:`HEALTH_PERIOD_S` (wall clock) with ``values()``; in lockstep,
        a step that has not moved since the last report lists ``waiting_for()`` (``(kind, uav)``
        inputs of :mod:`formation_core.lockstep`) as the topics it lacks."""

        def report(last: bool = False) -> None:
            if waiting_for is not None and step is not None and self._ready_timer is None:
                self.health.note_progress(step(), lambda: [self.input_topic(kind, u) for kind, u in waiting_for()])
            self.health.values.update({k: str(v) for k, v in values().items()})
            self.health.values["rss_mb"] = f"{resident_mb():.1f}"
            self.health.values["cpu_s"] = f"{time.process_time():.3f}"  # this process's, all threads
            self.health.values["pid"] = str(os.getpid())
            self.check_writers()
            msg = cv.diagnostics_msg(self.health, self.get_clock().now().to_msg(), self._diag_held)
            if _health_batch and not last:
                _health_batch[0].add(self, msg)
            else:
                self._diag_pub.publish(msg)

        if _health_batch:
            _health_batch[0].join(self, report)
        else:
            self.create_timer(HEALTH_PERIOD_S, report, clock=self.wall)
        self._report = report

    def final_report(self) -> None:
        """The last health report, at shutdown (the bag's last word on what this node dropped)."""
        if self._report is not None:
            try:
                self._report(last=True)
            except Exception as exc:  # never let the report stop the teardown
                self.get_logger().error(f"last health report failed: {exc}")

    def clock_step(self, dt_s: float, mode: str) -> Callable[[], int]:
        """What the core's screen (formation_core.plausibility) takes as the step this node is at besides
        its own: in real time the step of its clock (sim time from ``/clock``), which goes on while a
        starved node falls behind; in lockstep nothing (0): the node's own step alone, so what it drops
        does not depend on timing."""
        if mode == "lockstep":
            return lambda: 0
        return lambda: step_index(self.get_clock().now().nanoseconds * 1e-9, dt_s)

    def drop(self, reason: str, exc: Exception, topic: str = "") -> None:
        """A malformed message: dropped and counted, never a crash."""
        self.health.drop(reason, f"{topic}: {exc}" if topic else str(exc))

    def take_broadcast(self, msg, ids, dt_s: float, bounds) -> tuple[int, dict, dict]:
        """The step of a positioning broadcast, its states (UAV -> state) and the screen's verdict on them
        (``bounds.failing``: formation_core.plausibility), each computed once for the nodes of a pod
        (formation_ros.shared.once); raises :class:`BadMessage` for a malformed broadcast (``cv.states_of``)."""
        states = shared.once(self.shared, cv.states_of, msg, ids)
        k = cv.grid_step(msg.header.stamp, dt_s)
        return k, states, shared.once(self.shared, lambda _m: bounds.failing(k, states), msg, key="plausibility")

    def take_odometry(self, uav: int, msg, dt_s: float, steps) -> bool:
        """Hand UAV ``uav``'s odometry to a lockstep rule (``steps.add_odometry``); a malformed message
        (NaN, another UAV's frame, a stamp off the grid of ``dt_s``) is dropped and counted.  True
        when it was new."""
        try:
            state, k = cv.state_of(msg, uav), cv.grid_step(msg.header.stamp, dt_s)
        except BadMessage as exc:
            self.drop("odom", exc, odom_topic(uav))
            return False
        return steps.add_odometry(uav, k, state)

    # -- lockstep readiness ----------------------------------------------------------------------
    def announce_ready_when(self, subscriptions: Callable[[], Sequence], participant: str, note: str) -> None:
        """Publish ``participant`` on ``/lockstep/ready`` once every one of ``subscriptions()`` has a
        publisher (checked every :data:`READY_CHECK_S`, wall clock, and no more after that)."""
        ready_pub = self.pub(LockstepAck, LOCKSTEP_READY, qos.EVENTS)

        def check() -> None:
            if all(s.get_publisher_count() > 0 for s in subscriptions()):
                self.destroy_timer(self._ready_timer)
                self._ready_timer = None
                ready_pub.publish(cv.ack_msg(participant, 0))
                self.get_logger().info(f"ready: {note}")

        self._ready_timer = self.create_timer(READY_CHECK_S, check, clock=self.wall)

    # -- shutdown ------------------------------------------------------------------------------------
    def flush(self, timeout_s: float = 2.0) -> None:
        """Wait until every reader acknowledged this node's reliable samples (a recorder that fell
        behind loses what it had not taken when the writer goes away), ``timeout_s`` in all: a
        reader that never acknowledges cannot hold a shutdown past the launcher's patience."""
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
        """Spin until SIGINT or SIGTERM (the simulator runs its own stepping loop instead)."""
        spin_together([self])


class _Converting:
    """A publisher that publishes ``convert(value)`` of each value it is given."""

    def __init__(self, publisher, convert: Callable):
        self.publisher, self.convert = publisher, convert

    def publish(self, value) -> None:
        self.publisher.publish(self.convert(value))

    def get_subscription_count(self) -> int:
        return self.publisher.get_subscription_count()

    @property
    def topic_name(self) -> str:
        return self.publisher.topic_name


def node_arguments(namespace: str, params_file: str) -> dict:
    """The ``Node`` keywords of one node among several in a process: its own namespace and parameter
    file, and none of the process's command-line arguments (as ROS 2 composition loads a node)."""
    args = ["--ros-args", "--params-file", str(params_file)]
    if namespace.strip("/"):
        args += ["-r", f"__ns:={namespace}"]
    return {"cli_args": args, "use_global_arguments": False}


def run_node(make_node: Callable[[], FormationNode] | Sequence[Callable[[], FormationNode]],
             args: Optional[list[str]] = None, pod: Optional[tuple[str, Sequence[str]]] = None) -> int:
    """The house-style ``main``: init, build, spin, then flush, destroy and shut down, in that order.

    ``make_node`` may be several factories: the nodes then share the process and one executor
    (``formation_pod``; the simulator, with its own stepping loop, is always alone).

    rclpy's own SIGINT handler shuts the context down from the signal, under the spinning executor;
    the node was then destroyed on a context already shut down, and now and then that hung inside
    ``destroy_node`` (a publisher's or the node's native destruction) until the launcher killed it
    (docs/design.md, "Shutdown").  Here SIGINT and SIGTERM only set a flag; the spin sees it within
    :data:`STOP_POLL_S`, and the node delivers its last samples, is destroyed and then the context
    shut down.  The whole teardown is bounded: past :func:`teardown_limit_s` faulthandler writes every
    thread's stack to the log, so a hang says where and never outlives the flight, and the process ends
    (:mod:`formation_ros.teardown`): after a run that ended well with
    :data:`~formation_ros.teardown.FORCED_EXIT_CODE` (its work was done; ``fly`` warns), after an error with 1.
    A bad parameter exits 2 with its message.  A process of several nodes (a pod), or one that stops on
    an error (exit 2, or a node's ``SystemExit`` such as the simulator's 3), is not destroyed
    node by node: once its samples are delivered it shuts the context down and leaves
    (``os._exit``) with its code: every entity destroyed republishes the participant's entity list
    (100 nodes took over 16 s that way), and an error's teardown cut short by the limit under load
    exited 1 and lost its code (docs/design.md, "Shutdown").

    ``FORMATION_PROFILE=DIR`` profiles the process with cProfile from start to stop, timed by the CPU
    time of the Python thread (a wait, or another process running meanwhile, costs nothing: on 2
    cores a publish that wakes a reader is otherwise charged the reader's work), and writes
    ``DIR/<node names>-<pid>.prof`` (read it with ``python -m pstats``; docs/design.md, "Speed").

    ``pod``: ``(name, every pod of the flight)`` gives the process the pod transport
    (:class:`formation_ros.podlink.PodLink`, on the node ``/pods/<name>``): its nodes' ``cmd_vel`` and
    ``fdi/index`` go out as one message per pod and wake-up."""
    wait_for_release()
    makers = list(make_node) if isinstance(make_node, (list, tuple)) else [make_node]
    profile_dir = os.environ.get("FORMATION_PROFILE")
    profiler = None
    if profile_dir:
        import cProfile

        profiler = cProfile.Profile(time.thread_time)
        profiler.enable()
    # SIGUSR1 prints every thread's Python stack to the log: the launcher sends it to a node that
    # ignored SIGINT and SIGTERM, just before SIGKILL, so a hang says where it hung.
    faulthandler.register(signal.SIGUSR1, all_threads=True)
    rclpy.init(args=args, signal_handler_options=SignalHandlerOptions.NO)
    for signum in (signal.SIGINT, signal.SIGTERM):
        signal.signal(signum, lambda _signum, _frame: _stop.set())
    nodes: list[FormationNode] = []
    code: Optional[int] = None  # set on every way out but an unexpected exception
    hub = None
    if pod is not None and not shared.enabled():
        print("error: the pod transport needs the shared subscriptions of a pod: unset "
              "FORMATION_SHARED_SUBSCRIPTIONS=0, or fly without --transport pod", file=sys.stderr)
        return 2
    if (len(makers) > 1 or pod is not None) and shared.enabled():
        hub = shared.SharedSubscriptions(pod[0] if pod is not None else f"process_{os.getpid()}",
                                         lambda name, **kw: FormationNode(name, **kw))
    shared.install(hub)
    if len(makers) > 1:
        _health_batch[:] = [HealthBatch()]
    try:
        if pod is not None:
            link = podlink.PodLink(pod[0], pod[1], hub.ensure_node())
            hub.node.start_health(lambda: {"pod": link.pod, **{f"{k}_sent": v for k, v in link.sent.items()}})
            podlink.install(link)
        for make in makers:
            nodes.append(make())
            announce_up()  # after the first: the participant exists
        shared.install(None)
        podlink.install(None)
        if hub is not None and hub.node is not None:
            nodes.append(hub.node)  # spun, flushed and destroyed with the others, last
        share_clock(nodes)
        # what exists now (modules, nodes, the scenario) lives as long as the process: out of the cyclic
        # collector's sight, so its full collections walk only what the flight makes (a 100-UAV pod
        # spent 5.6 % of its CPU in gc_collect_main). What is frozen and later dropped is still freed when its
        # last reference goes; only a frozen cycle stays (a guarded subscription and its callback, when an agent
        # re-subscribes: a few per reconfiguration)
        gc.collect()
        gc.freeze()
        if len(nodes) == 1:
            nodes[0].run()  # the simulator's own loop, or spin_together
        else:
            spin_together(nodes)
        code = 0
        return code
    except ParameterError as exc:
        print(f"error: {exc}", file=sys.stderr)
        code = 2
        return code
    except (KeyboardInterrupt, ExternalShutdownException, Stopped):
        code = 0
        return code
    except SystemExit as exc:  # a node's decided stop (the simulator's refusal to fly, exit 3)
        code = exc.code if isinstance(exc.code, int) else 1
        raise
    finally:
        _stop.set()  # a signal from now on changes nothing: the teardown below always runs to its end
        if profiler is not None:
            profiler.disable()
            _write_profile(profiler, profile_dir, nodes)
        for node in nodes:
            node.final_report()
        deadline = time.monotonic() + FLUSH_AT_STOP_S
        for node in nodes:
            node.flush(max(0.0, deadline - time.monotonic()))
        teardown.arm(teardown_limit_s(len(nodes)), "forced" if code == 0 else "error")
        if code == 0 and TEARDOWN_HANG_S > 0:
            time.sleep(TEARDOWN_HANG_S)
        if code is not None and (len(nodes) > 1 or code != 0):
            # a pod: its samples are delivered (flushed above); destroying its thousands of entities one by
            # one republishes the participant's whole entity list each time (16 s and more for 100 nodes),
            # so the process leaves with its participant instead, as a crashed one would but announced.
            # A node that stops on an error (a bad parameter, 2; a simulator that will not fly, 3) leaves the
            # same way: a teardown cut short by the limit under load exited 1 and lost the reason
            rclpy.try_shutdown()
            sys.stdout.flush()
            sys.stderr.flush()
            os._exit(code)
        for node in nodes:
            node.destroy_node()
        rclpy.try_shutdown()
        teardown.disarm()


def share_clock(nodes: Sequence[Node]) -> int:
    """One ``/clock`` reader for the nodes of a process: every node on sim time but the first gives up its time
    source's subscription, and its clock is set by the first one's (rclpy's ``TimeSource.attach_clock``, as a node
    drives its own clock).  Each node had its own reader: in a pod of a 100-UAV flight that was 100 samples a
    step taken, converted and handed to a callback, for one time.  ``use_sim_time`` cannot change during a flight
    (:meth:`FormationNode.fixed_reason`), so no time source subscribes again.  Returns how many gave theirs up."""
    source, shared_with = None, 0
    for node in nodes:
        ts = node._time_source  # rclpy's own: the attributes of the pinned rclpy (requirements.txt)
        if not ts.ros_time_is_active or ts._clock_sub is None:
            continue
        if source is None:
            source = ts
            continue
        node.destroy_subscription(ts._clock_sub)
        ts._clock_sub = None
        source.attach_clock(node.get_clock())
        shared_with += 1
    return shared_with


def teardown_limit_s(n_nodes: int) -> float:
    """The teardown limit of a process holding ``n_nodes`` nodes [s]: :data:`TEARDOWN_LIMIT_S` and
    :data:`TEARDOWN_PER_NODE_S` for each node past the first (a pod's last health reports and flush)."""
    return TEARDOWN_LIMIT_S + TEARDOWN_PER_NODE_S * max(0, n_nodes - 1)


def _write_profile(profiler, directory: str, nodes: Sequence[FormationNode]) -> None:
    """``FORMATION_PROFILE``: the process's profile as ``<node names>-<pid>.prof`` in ``directory``."""
    label = "+".join(n.get_fully_qualified_name().strip("/").replace("/", "_") for n in nodes) or "node"
    if len(label) > 200:  # a pod of many UAVs: a file name has at most 255 bytes
        label = f"{label.split('+')[0]}+{len(nodes) - 1}_more"
    try:
        os.makedirs(directory, exist_ok=True)
        profiler.dump_stats(os.path.join(directory, f"{label}-{os.getpid()}.prof"))
    except OSError as exc:
        print(f"FORMATION_PROFILE: could not write the profile to {directory}: {exc}", file=sys.stderr)


def spin_together(nodes: Sequence[FormationNode]) -> None:
    """Spin nodes (one, or several sharing a process) in one executor until SIGINT or SIGTERM."""
    executor = make_executor()
    for node in nodes:
        executor.add_node(node)
    while not _stop.is_set():
        executor.spin_once(timeout_sec=STOP_POLL_S)
    for node in nodes:
        executor.remove_node(node)
