"""``scripts/formation fly``: the distributed system, one OS process per node.

Writes a ROS parameter file from the scenario, starts the bag recorder, then
``sim_world``, one ``uav_agent`` and one ``fdi_monitor`` per UAV (13 processes
for the paper scenario, each with its own log file), shows live progress, and
shuts everything down cleanly at the end or on Ctrl-C (SIGINT, then SIGTERM,
then SIGKILL).  ``summary.json``, ``states.csv``, ``fdi.csv`` and the figures are
then computed from the bag.
"""

from __future__ import annotations

import os
import resource
import shutil
import signal
import subprocess
import sys
import tempfile
import time
from dataclasses import dataclass, field
from pathlib import Path
from typing import Callable, Optional, Sequence

import rclpy
from rclpy.event_handler import SubscriptionEventCallbacks
from rclpy.executors import SingleThreadedExecutor
from rclpy.node import Node
from rclpy.signals import SignalHandlerOptions
from rosgraph_msgs.msg import Clock as ClockMsg

from formation_core.errors import BadMessage, ConfigError
from formation_core.scenario import Scenario
from formation_msgs.msg import FailureReport, FaultEvent, LockstepAck
from formation_ros import conversions as cv
from formation_ros import names, qos, teardown
from formation_ros.node import (
    FLUSH_AT_STOP_S,
    RELEASE_ENV,
    TEARDOWN_LIMIT_S,
    TEARDOWN_PER_NODE_S,
    make_executor,
    teardown_limit_s,
)
from formation_ros.params import parameter_file, write_parameter_file
from formation_ros.teardown import FORCED_EXIT_CODE
from formation_tools.bags.record import BAG_CLOSED
from formation_tools.foxglove_bridge import start_bridge
from formation_tools.netns import SIM_HOST, Hosts
from formation_tools.processes import CtrlC, RosProcess, find_executable


@dataclass
class Flight:
    """The processes of one flight and what the launcher saw of them."""

    run_dir: Path
    processes: dict[str, RosProcess] = field(default_factory=dict)
    recorder: Optional[RosProcess] = None
    #: the Foxglove WebSocket bridge of ``fly --foxglove`` (formation_tools.foxglove_bridge), not a participant
    bridge: Optional[RosProcess] = None
    foxglove_port: Optional[int] = None
    died: dict[str, int] = field(default_factory=dict)
    #: nodes that did not stop on SIGINT or SIGTERM after the flight and were killed: a hang in
    #: their teardown, reported as a warning (their flight was over; the recorder, stopped last,
    #: keeps all they delivered)
    hung: list[str] = field(default_factory=list)
    #: nodes whose teardown passed formation_ros.node.teardown_limit_s and that exited by faulthandler
    forced: list[str] = field(default_factory=list)
    #: the most nodes one process holds (a pod's): its teardown limit sets the launcher's patience
    largest_process: int = 1
    #: the user pressed Ctrl-C (SIGINT to the launcher): the nodes were stopped mid-flight
    interrupted: bool = False
    #: the last sim time the launcher saw on /clock [s]
    t_reached_s: float = 0.0
    #: where the wall time went [s]: ``start_s`` (launch to the first /clock), ``flying_s`` (first to last
    #: /clock, ``flown_s`` of sim time in it) and ``stop_s`` (the last /clock to the simulator's exit)
    phases: dict = field(default_factory=dict)
    #: CPU seconds (user + system) of every process of the flight, the recorder included
    cpu_s: float = 0.0
    #: ``fly --hosts netns``: the namespaces the processes run in (formation_tools.netns), else None
    hosts: Optional[Hosts] = None
    #: ``--cut-link``: ``{uav, time_s, cut_at_s}`` for every link cut (``cut_at_s``: the sim time the
    #: launcher had seen on /clock when it set the link down)
    cuts: list[dict] = field(default_factory=list)
    #: process faults the launcher caused (--fail UAV@TIME:crash|hang): process name -> (kind, sim time)
    injected: dict[str, tuple[str, float]] = field(default_factory=dict)
    #: the launcher's own rclpy teardown, left for :func:`close_launcher`
    close_ros: Optional[Callable[[], None]] = None

    def shutdown_report(self) -> dict:
        """How the nodes stopped: the slowest from SIGINT to exit, and those forced or killed."""
        times = {n: p.exit_after_s for n, p in self.processes.items() if p.exit_after_s is not None}
        slowest = max(times, key=times.get) if times else None
        report = {"processes": len(self.processes), "slowest": slowest,
                  "slowest_s": round(times[slowest], 3) if slowest else None,
                  "over_2s": sorted(n for n, t in times.items() if t > 2.0),
                  "forced": list(self.forced), "killed": list(self.hung),
                  "process_faults": [{"process": n, "kind": k, "at_s": round(t, 3)}
                                     for n, (k, t) in self.injected.items()]}
        if self.bridge is not None:
            report["foxglove_bridge"] = {"port": self.foxglove_port, "exit_code": self.bridge.returncode,
                                         "exit_after_s": None if self.bridge.exit_after_s is None
                                         else round(self.bridge.exit_after_s, 3)}
        return report

    def on_host(self, host, argv: list) -> list:
        """``argv`` run on ``host`` (``sim`` or a UAV id): in its namespace with ``--hosts netns``."""
        return [*self.hosts.prefix(host), *argv] if self.hosts is not None else list(argv)

    def start(self, name: str, argv: list, log_dir: Path, host=SIM_HOST, env: Optional[dict] = None) -> RosProcess:
        proc = RosProcess(self.on_host(host, argv), log_dir / f"{name.replace('/', '_')}.log", env=env,
                          stack_dump_on_kill=True).start()
        self.processes[name] = proc
        return proc

    def check(self, report) -> None:
        """Note every node that died on its own (not sim_world finishing)."""
        for name, proc in self.processes.items():
            if name in self.died or proc.running:
                continue
            code = proc.popen.returncode
            if name == names.SIM_NODE and code == FORCED_EXIT_CODE:  # it ended its flight, then its teardown hung
                self.note_forced(name, report)
                continue
            if name == names.SIM_NODE and code == 0:
                continue
            if self.injected.get(name, ("",))[0] == "crash" and code == -signal.SIGKILL:
                continue  # the crash we caused, not a node dying
            self.died[name] = code
            report(f"fly: {name} died (exit code {code}); log {proc.log_path}")

    def note_forced(self, name: str, report) -> None:
        """``name`` ended its work, then passed its teardown limit (formation_ros.teardown): a warning."""
        if name in self.forced:
            return
        self.forced.append(name)
        report(f"fly: warning: {name} took over its time limit to tear down ({TEARDOWN_LIMIT_S:g} s, and "
               f"{TEARDOWN_PER_NODE_S:g} s more for each node past the first) and was stopped by it; its "
               f"stacks are at the end of {self.processes[name].log_path}")

    def stop_all(self, patience_s: float = 10.0) -> dict[str, int]:
        """SIGINT to every node at once; watch them all exit for ``patience_s`` (noting how long each
        took), then escalate one by one for those still running."""
        codes = {}
        for name, (kind, _t) in self.injected.items():
            if kind == "hang" and self.processes[name].running:  # a stopped process takes no SIGINT
                self.processes[name].popen.send_signal(signal.SIGCONT)
        for proc in self.processes.values():
            proc.interrupt()
        deadline = time.monotonic() + patience_s
        probe_at = time.monotonic() + float(os.environ.get("FORMATION_HANG_PROBE_S", "inf"))
        while time.monotonic() < deadline and not all(p.poll_exit() for p in self.processes.values()):
            if time.monotonic() > probe_at:  # a diagnosis aid: the native stacks of a slow teardown
                probe_at = float("inf")
                for name, p in self.processes.items():
                    if not p.poll_exit():
                        out = subprocess.run(["gdb", "-p", str(p.popen.pid), "-batch", "-ex", "thread apply all bt"],
                                             capture_output=True, text=True, timeout=60).stdout
                        (self.run_dir / "logs" / f"{name.replace('/', '_')}.gdb.txt").write_text(out)
            time.sleep(0.01)
        for name, proc in self.processes.items():
            codes[name] = proc.stop(sigint_timeout_s=max(0.1, deadline - time.monotonic()))
        if self.bridge is not None:  # after the nodes, before the recorder, which stays last
            self.bridge.interrupt()
            codes["foxglove_bridge"] = self.bridge.stop(sigint_timeout_s=10.0)
            self.bridge.poll_exit()  # notes its exit_after_s
        if self.recorder is not None:
            codes["bag_recorder"] = self.recorder.stop(sigint_timeout_s=30.0)
        return codes


#: processes released to join the domain whose DDS participant does not exist yet, at most this many per
#: core at once (docs/design.md, "Starting the processes"): 53 processes started together (25 UAVs, one
#: process per node) kept 2 cores at a load of 70, a participant waited over Fast DDS's fixed 2 s for a
#: shared-memory port's lock ("Failed init_port ... open_and_lock_file failed"), and the port it then rebuilt
#: deadlocked every process that wrote to it (``SharedMemManager::Port::regenerate_port``), the simulator too
STARTING_PER_CPU = 2
#: how long the launcher waits for one released process to come up before it releases the next anyway [s]
START_PATIENCE_S = 30.0


class StartGate:
    """Releases held processes no faster than they come up: before each release, at most ``window``
    processes released earlier may still be without their DDS participant (a process is up once it writes
    ``<its release file>.up``, ``formation_ros.node.announce_up``, or once it exits, or after ``patience_s``)."""

    def __init__(self, window: int, patience_s: float = START_PATIENCE_S):
        self.window, self.patience_s = max(1, int(window)), patience_s
        self._pending: list[tuple[RosProcess, Path, float]] = []

    def release(self, proc: RosProcess, release: Path) -> None:
        """Wait for room (:meth:`wait`), then let ``proc`` join the domain (it waits for ``release``)."""
        self.wait()
        release.touch()
        self._pending.append((proc, release.with_name(release.name + ".up"), time.monotonic()))

    def wait(self, most: Optional[int] = None) -> None:
        """Until at most ``most`` (default: ``window - 1``, room for one more) released processes are not up."""
        most = self.window - 1 if most is None else most
        while True:
            now = time.monotonic()
            self._pending = [(p, up, t0) for p, up, t0 in self._pending
                             if p.running and not up.exists() and now - t0 < self.patience_s]
            if len(self._pending) <= most:
                return
            time.sleep(0.01)


#: the longest the launcher's own rclpy teardown may take once the results are written [s]
LAUNCHER_TEARDOWN_S = 20.0


def close_launcher(flight: Flight) -> None:
    """The launcher's node, executor and context, destroyed after the flight's results are written: once,
    in a clean-clone CI run, the launcher never came back from that teardown after a flight with a killed
    agent (the nodes and the recorder had stopped, the bag was closed, no result was written; not seen
    again in the runs after). So the results come first, and past :data:`LAUNCHER_TEARDOWN_S` faulthandler
    prints the launcher's stacks and exits 1."""
    if flight.close_ros is None:
        return
    try:
        with teardown.bounded(LAUNCHER_TEARDOWN_S, "error"):
            flight.close_ros()
    finally:
        flight.close_ros = None


class FlightError(RuntimeError):
    """A flight that cannot start (another simulator on its domain); nothing was started."""


def other_simulator(node: Node, wait_s: float = qos.DISCOVERY_S) -> list[str]:
    """What of another flight ``node`` sees on its domain after ``wait_s`` of discovery: a ``/clock``
    publisher, the ``/sim/inject_failure`` service (:data:`formation_ros.qos.DISCOVERY_S` says why
    that long)."""
    executor = SingleThreadedExecutor(context=node.context)
    executor.add_node(node)
    deadline = time.monotonic() + wait_s
    while time.monotonic() < deadline:
        executor.spin_once(timeout_sec=0.05)
    executor.remove_node(node)
    found = []
    if node.count_publishers(names.CLOCK):
        found.append(f"a {names.CLOCK} publisher")
    if any(name == names.INJECT_FAILURE for name, _types in node.get_service_names_and_types()):
        found.append(f"the {names.INJECT_FAILURE} service")
    return found


def _children_cpu_s() -> float:
    """User + system CPU seconds of every child process waited for so far."""
    r = resource.getrusage(resource.RUSAGE_CHILDREN)
    return r.ru_utime + r.ru_stime


#: the per-UAV odometry topics, which the recorder leaves out of a flight with the pod transport
ODOMETRY_REGEX = r"/uav[0-9]+/odom"


def check_transport(layout: str, transport: str) -> None:
    """Raise :class:`ConfigError` unless ``transport`` is one of :data:`formation_ros.names.TRANSPORTS` and, for
    ``pod``, the layout is ``pods``."""
    if transport not in names.TRANSPORTS:
        raise ConfigError(f"--transport: got {transport!r}; allowed: {', '.join(names.TRANSPORTS)}")
    if transport == "pod" and layout != "pods":
        raise ConfigError(f"--transport pod sends one message per pod and step: it needs --layout pods (got "
                          f"--layout {layout})")


def pods(ids: list[int], layout: str, n_cpu: int) -> list[list[tuple[str, int]]]:
    """The agents and monitors of UAVs ``ids`` as groups of ``(node, uav)`` sharing a process:
    ``processes`` one node each, ``uav`` a UAV's agent and monitor together, ``pods`` as many
    groups as ``n_cpu``, UAVs dealt round (every group holds whole UAVs)."""
    if layout == "processes":
        return [[(kind, u)] for u in ids for kind in (names.AGENT_NODE, names.MONITOR_NODE)]
    per_uav = [[(names.AGENT_NODE, u), (names.MONITOR_NODE, u)] for u in ids]
    if layout == "uav":
        return per_uav
    if layout != "pods":
        raise ValueError(f"layout: got {layout!r}; allowed: processes, uav, pods")
    n = max(1, min(n_cpu, len(ids)))
    return [[node for group in per_uav[i::n] for node in group] for i in range(n)]


def pod_name(uavs: list[int]) -> str:
    """A pod process's name (its log file's): its UAVs, or, for many (a file name has at most 255 bytes),
    the first, the last and how many."""
    name = "pod_" + "_".join(f"uav{u}" for u in uavs)
    return name if len(name) <= 100 else f"pod_uav{uavs[0]}_to_uav{uavs[-1]}_{len(uavs)}uavs"


def phases(t0: float, end: float, clocks: Sequence[tuple[float, float]]) -> dict:
    """Where a flight's wall time went, from the launch ``t0`` to ``end`` (monotonic [s]) and the ``(wall, sim)``
    of its first and latest ``/clock``: the start, the flying and the stop [s], and the real-time factor of the
    flying alone (the sim time flown over its wall time).  Empty when no /clock came."""
    if len(clocks) < 2:
        return {}
    (w0, s0), (w1, s1) = clocks[0], clocks[-1]
    out = {"start_s": round(w0 - t0, 3), "flying_s": round(w1 - w0, 3), "flown_s": round(s1 - s0, 3),
           "stop_s": round(end - w1, 3)}
    if w1 > w0:
        out["flying_real_time_factor"] = round((s1 - s0) / (w1 - w0), 3)
    return out


def fly(sc: Scenario, mode: str, run_dir: Path, progress: bool = True, domain_id: Optional[int] = None,
        domain_source: str = "", on_start=None, layout: str = "processes",
        foxglove_port: Optional[int] = None, hosts: Optional[Hosts] = None,
        cut_links: tuple[tuple[int, float], ...] = (), transport: str = "topics") -> tuple[Flight, float]:
    """Fly ``sc`` as separate processes on ROS domain ``domain_id`` (already in ``os.environ``);
    returns the flight and its wall time [s].  ``on_start()`` is called once the nodes are started.
    ``foxglove_port``: also serve the live topics to Foxglove on that port (formation_tools.foxglove_bridge).
    ``hosts``: the namespaces made for ``--hosts netns`` (the simulator and the recorder in ``sim``, each
    UAV's nodes in its own); ``cut_links``: ``(uav, sim time)`` at which that UAV's link is set down.
    ``transport``: ``topics`` (every node its own topics) or, with ``layout="pods"``, ``pod`` (one message per pod
    and step each way, formation_ros.podlink).

    Raises
    ------
    FlightError : another simulator is on the domain, or the Foxglove bridge did not start (nothing
        else is started)
    """
    process_faults = sorted((f for f in sc.failures if f.spec.process), key=lambda f: f.time_s)
    if process_faults and layout == "pods":
        raise ConfigError(f"--fail {process_faults[0].uav}@{process_faults[0].time_s:g}:{process_faults[0].kind}: a "
                          "process fault needs the agent in a process of its own or with its own monitor; allowed "
                          "with --layout processes or uav (in pods one process holds several UAVs' nodes)")
    check_transport(layout, transport)
    groups = pods(list(sc.ids), layout, os.cpu_count() or 1)
    pod_names = [f"pod{i + 1}" for i in range(len(groups))] if transport == "pod" else []
    run_dir.mkdir(parents=True, exist_ok=True)
    log_dir = run_dir / "logs"
    log_dir.mkdir(exist_ok=True)
    thresholds = run_dir / "thresholds.yaml"
    if sc.thresholds_path is not None:
        shutil.copyfile(sc.thresholds_path, thresholds)
    if sc.path is not None:
        shutil.copyfile(sc.path, run_dir / "scenario.yaml")
    params = write_parameter_file(run_dir / "params.yaml", parameter_file(sc, mode, thresholds.resolve(),
                                                                           pods=pod_names),
                                  "ROS parameter file of this flight, written by scripts/formation fly")

    def say(msg: str) -> None:
        print(msg, file=sys.stderr, flush=True)

    # The launcher's own Ctrl-C handling, not rclpy's: rclpy's handler would shut the context down
    # and raise ExternalShutdownException out of spin_once, before the nodes were stopped and the
    # part flown was written up.
    rclpy.init(signal_handler_options=SignalHandlerOptions.NO)
    node = Node("fly_progress")
    flight = Flight(run_dir, foxglove_port=foxglove_port, hosts=hosts)
    cpu0 = _children_cpu_s()
    agent_process: dict[int, str] = {}  # UAV -> the process its agent runs in
    # Every process starts at once but is held before it joins the domain (formation_ros.node.wait_for_release):
    # its imports overlap the look for another flight, and a flight refused leaves no trace on the domain.
    release_dir = Path(tempfile.mkdtemp(prefix="formation-release-"))
    held: list[tuple[RosProcess, Path]] = []  # in start order: the process and its release file

    def release_env(name: str) -> tuple[dict, Path]:
        release = release_dir / name.replace("/", "_")
        return {RELEASE_ENV: str(release)}, release

    def start_held() -> None:
        env, release = release_env("bag_recorder")
        # with the pod transport nobody in the flight reads a UAV's odometry (the broadcast carries its values), so
        # the simulator publishes it only to a subscriber (a user's echo): the bag keeps the broadcast instead
        lean = ["--exclude-regex", ODOMETRY_REGEX] if transport == "pod" else []
        flight.recorder = RosProcess(flight.on_host(SIM_HOST, [find_executable("formation_tools", "bag_recorder"), "-a",
                                                               *lean, "-o", str(run_dir / "bag")]),
                                     log_dir / "bag_recorder.log", env=env, stack_dump_on_kill=True).start()
        held.append((flight.recorder, release))
        args = ["--ros-args", "--params-file", str(params)]
        env, release = release_env(names.SIM_NODE)
        held.append((flight.start(names.SIM_NODE, [find_executable("sim_world", "sim_world"), *args], log_dir,
                                  env=env), release))
        for i, group in enumerate(groups):
            if len(group) == 1:
                (kind, u), = group
                name = f"uav{u}/{kind}"
                argv = [find_executable(kind, kind), *args, "-r", f"__ns:={names.namespace(u)}"]
            else:  # one process, several nodes, each with its own namespace and parameters
                uavs = sorted({u for _k, u in group})
                name = pod_name(uavs)
                argv = [find_executable("formation_tools", "formation_pod"), "--params-file", str(params),
                        *(["--transport", "pod", "--pod", pod_names[i], "--pods", ",".join(pod_names)]
                          if pod_names else []),
                        *(f"{kind}@{names.namespace(u)}" for kind, u in group)]
            env, release = release_env(name)
            proc = flight.start(name, argv, log_dir, host=min(u for _k, u in group), env=env)
            held.append((proc, release))
            agent_process.update({u: name for kind, u in group if kind == names.AGENT_NODE})
            flight.largest_process = max(flight.largest_process, len(group))

    def leave_start() -> None:  # no flight: the release files and the launcher's own node go
        shutil.rmtree(release_dir, ignore_errors=True)
        node.destroy_node()
        rclpy.try_shutdown()

    def discard_all() -> None:
        for proc, _release in held:
            proc.discard()
        flight.processes.clear()
        flight.recorder = None
        leave_start()

    try:
        start_held()
        found = other_simulator(node)
        if found:
            discard_all()
            raise FlightError(f"another flight is on ROS domain {domain_id} ({', '.join(found)}); nothing was "
                              f"started. Give this one its own domain: unset ROS_DOMAIN_ID (fly then claims a free "
                              f"one) or pass --domain N")
        if foxglove_port is not None:
            try:
                flight.bridge = start_bridge(foxglove_port, log_dir / "foxglove_bridge.log")
            except ConfigError as exc:
                discard_all()
                raise FlightError(f"{exc}; nothing else was started") from None
            say(f"fly: Foxglove: open a Foxglove WebSocket connection to ws://localhost:{foxglove_port} "
                f"(layout: docs/foxglove/formation-layout.json)")
        gate = StartGate(STARTING_PER_CPU * (os.cpu_count() or 1))
        for proc, release in held:
            gate.release(proc, release)
    except KeyboardInterrupt:  # the start is paced (StartGate): Ctrl-C may come before the flight
        say("\nfly: interrupted while starting the nodes; stopping those started (nothing was flown)")
        signal.signal(signal.SIGINT, signal.SIG_IGN)
        flight.interrupted = True
        flight.stop_all()
        leave_start()
        raise
    n_nodes = 1 + 2 * len(sc.ids)
    say(f"fly: {sc.name}, {n_nodes} nodes in {len(flight.processes)} processes ({mode}, layout {layout}"
        f"{', one message per pod and step' if pod_names else ''}) on ROS "
        f"domain {domain_id}{f' ({domain_source})' if domain_source else ''}, logs in {log_dir}")
    if hosts is not None:
        say(f"fly: --hosts netns: {len(sc.ids) + 1} network namespaces ({hosts.namespace(SIM_HOST)} with sim_world "
            f"and the recorder at {hosts.address(SIM_HOST)}, {hosts.namespace(sc.ids[0])} ... at "
            f"{hosts.address(sc.ids[0])} ...) on the bridge {hosts.bridge} ({hosts.subnet}), DDS over UDPv4 only")
    pending_cuts = sorted(cut_links, key=lambda c: c[1])
    if on_start is not None:
        on_start()

    # no QoS-event handlers: rclpy polls each one on every wake-up, and this node reads a topic per UAV
    # (at 100 UAVs the default handlers made this process cost a tenth of a core while it only watched)
    quiet = SubscriptionEventCallbacks(use_default_callbacks=False)

    def subscribe(*args):
        return node.create_subscription(*args, event_callbacks=quiet)

    seen = {"t": 0.0}  # and "clock" from the simulator's first /clock on: the start is over
    events: list[str] = []
    ready: set[str] = set()
    clocks: list[tuple[float, float]] = []  # (wall, sim) of the first and the latest /clock

    def on_clock(msg) -> None:
        t = cv.clock_s(msg)
        seen.update(t=t, clock=True)
        clocks[1:] = [(time.monotonic(), t)]
        if len(clocks) == 1:
            clocks.append(clocks[0])

    subscribe(ClockMsg, names.CLOCK, on_clock, qos.CLOCK)
    subscribe(LockstepAck, names.LOCKSTEP_READY, lambda m: ready.add(cv.ack_of(m)[0]), qos.EVENTS_IN)

    def on_fault(m) -> None:
        try:
            f = cv.fault_event_of(m)
        except ValueError:  # a kind this launcher does not know: shown as it is
            events.append(f"UAV {m.uav_id} failed ({m.kind})")
            return
        events.append(f"UAV {f.uav} failed ({f.kind}) at {f.time_s:.2f} s")

    subscribe(FaultEvent, names.FAULT_EVENTS, on_fault, qos.EVENTS_IN)
    reported: set[tuple] = set()

    def on_failure(m) -> None:
        try:
            n = cv.failure_report_of(m)
        except BadMessage as exc:
            events.append(f"a malformed failure report, not taken: {exc}")
            return
        if (n.before, n.failed) not in reported:  # every monitor announces the decisions it took
            reported.add((n.before, n.failed))
            events.append(f"UAV {n.failed} isolated at {n.time_s:.2f} s"
                          + (f" (with the entries of monitors {list(n.stale)} stale)" if n.stale else ""))

    for u in sc.ids:
        subscribe(FailureReport, names.failure_topic(u), on_failure, qos.EVENTS_IN)
    subscribe(LockstepAck, names.LOCKSTEP_DEAD, lambda m: events.append(f"{cv.ack_of(m)[0]} lost"),
                             qos.EVENTS_IN)
    executor = make_executor()  # formation_ros.node's (LeanExecutor by default)
    executor.add_node(node)
    t0 = time.monotonic()
    last = 0.0
    tty = sys.stderr.isatty()
    ctrl_c = CtrlC().install()  # Ctrl-C only sets a flag; the loop raises KeyboardInterrupt itself (CtrlC says why)
    try:
        sim = flight.processes[names.SIM_NODE]
        while sim.running:
            ctrl_c.check()
            executor.spin_once(timeout_sec=0.1)
            while pending_cuts and seen["t"] >= pending_cuts[0][1] and hosts is not None:
                u, at = pending_cuts.pop(0)
                hosts.cut(u)
                flight.cuts.append({"uav": u, "time_s": at, "cut_at_s": round(seen["t"], 3)})
                events.append(f"UAV {u}'s link cut (ip link set eth0 down in {hosts.namespace(u)}) at "
                              f"t = {seen['t']:.2f} s")
            while process_faults and seen["t"] >= process_faults[0].time_s - 1e-9:
                f = process_faults.pop(0)
                name = agent_process[f.uav]
                flight.processes[name].popen.send_signal(signal.SIGKILL if f.kind == "crash" else signal.SIGSTOP)
                flight.injected[name] = (f.kind, seen["t"])
                events.append(f"{f.kind}: {'SIGKILL' if f.kind == 'crash' else 'SIGSTOP'} to {name} (UAV {f.uav}'s "
                              f"agent) at t = {seen['t']:.2f} s")
            flight.check(say)
            if flight.recorder is not None and not flight.recorder.running:
                # nothing of the flight would be kept: stop it now (the simulator would wait its whole start
                # timeout for the recorder's subscriptions, 600 s, then fly unrecorded)
                say(f"fly: the bag recorder exited (code {flight.recorder.popen.returncode}) before the flight's end: "
                    f"stopping the flight, whose results come from its bag; log {log_dir / 'bag_recorder.log'}")
                break
            while events:
                say(("\n" if tty else "") + f"fly: {events.pop(0)}")
            now = time.monotonic()
            if progress and now - last > (0.5 if tty else 10.0):
                last = now
                # of the flying so far, from the first /clock: the start is not flying (Flight.phases)
                rtf = (seen["t"] - clocks[0][1]) / (now - clocks[0][0]) if clocks and now > clocks[0][0] else 0.0
                line = f"fly: t = {seen['t']:6.1f} / {sc.duration_s:g} s  (x{rtf:.1f} real time)"
                if "clock" not in seen and mode == "lockstep":  # the simulator waits for every node's /lockstep/ready
                    line = (f"fly: starting: {len(ready)} of {2 * len(sc.ids)} nodes ready "
                            f"({now - t0:.0f} s)")
                print(("\r" + line) if tty else line, end="" if tty else "\n", file=sys.stderr, flush=True)
        wall = time.monotonic() - t0
        flight.phases = phases(t0, t0 + wall, clocks)
        for _ in range(5):
            executor.spin_once(timeout_sec=0.05)
        while events:
            say(f"fly: {events.pop(0)}")
        if tty:
            print(file=sys.stderr)
    except KeyboardInterrupt:
        flight.interrupted = True
        say(f"\nfly: interrupted at t = {seen['t']:.2f} s, stopping every node (the bag keeps the part flown)")
        wall = time.monotonic() - t0
        flight.phases = phases(t0, t0 + wall, clocks)
    finally:
        signal.signal(signal.SIGINT, signal.SIG_IGN)  # a second Ctrl-C must not lose the results
        try:
            flight.t_reached_s = seen["t"]
            flight.check(say)
            # a pod's teardown is bounded by its own limit, which grows with its nodes: wait that long
            codes = flight.stop_all(max(10.0, FLUSH_AT_STOP_S + teardown_limit_s(flight.largest_process) + 2.0))
            shutil.rmtree(release_dir, ignore_errors=True)
            flight.cpu_s = _children_cpu_s() - cpu0

            def close_ros() -> None:
                executor.shutdown()
                node.destroy_node()
                rclpy.try_shutdown()
            flight.close_ros = close_ros  # after the results are written (close_launcher)
        finally:
            ctrl_c.restore()
    for name, code in codes.items():
        if name not in flight.processes:  # the recorder and the bridge: below
            continue
        if flight.injected.get(name, ("",))[0] == "crash":  # killed by --fail UAV@TIME:crash, on purpose
            continue
        if code == FORCED_EXIT_CODE and name not in flight.died:
            flight.note_forced(name, say)
        elif code == -9 and name not in flight.died and name != "bag_recorder":
            flight.hung.append(name)
            say(f"fly: warning: {name} did not stop on SIGINT or SIGTERM and was killed; its Python "
                f"stacks are at the end of {flight.processes[name].log_path}")
        elif code not in (0, -2, 130) and name not in flight.died and name != "bag_recorder":
            flight.died[name] = code
            say(f"fly: {name} exited with code {code} at shutdown; log {flight.processes[name].log_path}")
    if codes.get("foxglove_bridge") not in (0, None):
        flight.died["foxglove_bridge"] = codes["foxglove_bridge"]
        say(f"fly: the Foxglove bridge exited with code {codes['foxglove_bridge']}; "
            f"log {log_dir / 'foxglove_bridge.log'}")
    if codes.get("bag_recorder") not in (0, None):
        log = flight.recorder.log_tail(200) if flight.recorder is not None else ""
        if BAG_CLOSED in log and codes["bag_recorder"] in (FORCED_EXIT_CODE, -9):
            # its bag was complete before DDS's teardown hung: a warning, as for a node's
            forced = codes["bag_recorder"] == FORCED_EXIT_CODE
            (flight.forced if forced else flight.hung).append("bag_recorder")
            say(f"fly: warning: the bag recorder closed its bag, then hung in its DDS teardown and was "
                f"{'stopped by its time limit' if forced else 'killed'}; its stacks are at the "
                f"end of {log_dir / 'bag_recorder.log'}")
        else:
            flight.died["bag_recorder"] = codes["bag_recorder"]
            say(f"fly: the bag recorder exited with code {codes['bag_recorder']}; log {log_dir / 'bag_recorder.log'}")
    return flight, wall
