"""``foxglove_bridge``: the live topics of a flight on a Foxglove WebSocket server (``fly --foxglove``).

A node of its own process, outside the flight: no lockstep participant, nothing published on the
ROS graph. The server is the ``foxglove-sdk`` package's (the protocol is not written here). Each
watched topic that has a publisher is advertised as a Foxglove channel with message encoding
``cdr`` and a ``ros2msg`` schema (the type's definition with its dependencies, the same text a bag's
MCAP schema holds: :func:`formation_tools.bags.typestore.message_definition`), and the bridge
forwards the serialized bytes of a raw subscription unchanged: nothing is decoded or re-encoded.
That is how Foxglove reads ROS 2 data from its own ``foxglove_bridge`` and from MCAP files.

A topic is subscribed only while a Foxglove client subscribes to its channel (``has_sinks``), so
with no viewer the flight's publishers have no extra reader. The subscriptions are best effort and
volatile (a best-effort reader matches a reliable writer and never holds it up), except for the
failure reports, which follow :func:`formation_ros.qos.compatible` (reliable, transient local): a
viewer that connects late still gets the isolations decided so far from the monitors' history.
The log time of each message is the node's ROS clock (``use_sim_time``: the flight's ``/clock``),
and the server announces that time to its clients (the ``time`` capability), so Foxglove's
timeline is the flight's sim time.

    foxglove_bridge [--port 8765] [--host 127.0.0.1] [TOPIC ...]
"""

from __future__ import annotations

import argparse
import errno
import re
import signal
import socket
import sys
import time
from pathlib import Path
from typing import Iterable, Optional, Sequence

import foxglove
import rclpy
from foxglove import Channel, Schema
from foxglove.websocket import Capability
from rclpy.clock import Clock, ClockType
from rclpy.context import Context
from rclpy.event_handler import SubscriptionEventCallbacks
from rclpy.executors import SingleThreadedExecutor
from rclpy.node import Node
from rclpy.parameter import Parameter
from rclpy.signals import SignalHandlerOptions
from rclpy.utilities import remove_ros_args

from formation_core.errors import ConfigError
from formation_ros import names
from formation_ros.qos import compatible
from formation_tools.bags.typestore import message_definition, typestore, usable_type
from formation_tools.processes import RosProcess, find_executable

DEFAULT_PORT = 8765
DEFAULT_HOST = "127.0.0.1"
#: the topics a user watches: the picture, the states, the detector, the health reports, the clock
FIXED_TOPICS = (names.MARKERS, names.STATES, names.DIAGNOSTICS, names.CLOCK)
UAV_TOPICS = re.compile(r"^/uav\d+/(" + "|".join(re.escape(t) for t in (names.ODOM, names.FDI_INDEX,
                                                                          names.FDI_FAILURE)) + r")$")
#: topics subscribed reliable and, when every publisher is, transient local (one-off events)
HISTORY_TOPICS = re.compile(r"^/uav\d+/" + re.escape(names.FDI_FAILURE) + r"$")
STREAM_DEPTH, HISTORY_DEPTH = 10, 100
DISCOVERY_PERIOD_S = 0.5
RECONCILE_PERIOD_S = 0.1
READY_LINE = "foxglove_bridge: listening on"


def watched(topic: str) -> bool:
    """A topic ``fly --foxglove`` bridges."""
    return topic in FIXED_TOPICS or UAV_TOPICS.match(topic) is not None


def check_port_free(port: int, host: str = DEFAULT_HOST, option: str = "--foxglove") -> None:
    """Raise ConfigError, naming the port and what to do, when ``host:port`` cannot be listened on.
    SO_REUSEADDR as the server's own socket has it: a port left in TIME_WAIT by an earlier viewer is
    free, one another program listens on is not."""
    with socket.socket(socket.AF_INET, socket.SOCK_STREAM) as s:
        s.setsockopt(socket.SOL_SOCKET, socket.SO_REUSEADDR, 1)
        try:
            s.bind((host, port))
        except OSError as exc:
            in_use = exc.errno == errno.EADDRINUSE
            why = "is in use (another program listens on it)" if in_use else f"cannot be opened ({exc.strerror})"
            raise ConfigError(f"{option}: port {port} on {host} {why}; nothing was started. Choose another port "
                              f"({option} {port + 1 if port < 65535 else 8765}) or stop what holds it") from None


class _Bridged:
    """One bridged topic: its Foxglove channel and, while a client watches, its subscription."""

    __slots__ = ("topic", "msgtype", "msg_class", "channel", "subscription", "count")

    def __init__(self, topic: str, msgtype: str, msg_class, channel: Channel):
        self.topic, self.msgtype, self.msg_class, self.channel = topic, msgtype, msg_class, channel
        self.subscription = None
        self.count = 0


class FoxgloveBridge(Node):
    """Forward the watched topics (or ``topics``), still serialized, to ``server``'s clients.

    ``after_recorder``: subscribe ``/formation/markers`` only once another node (the recorder) has:
    ``sim_world`` starts flying when that topic has a subscriber, which is meant to be the recorder.
    Call :meth:`reconcile` regularly from the spinning thread (it subscribes and unsubscribes as
    Foxglove clients come and go, and announces the time).
    """

    def __init__(self, server, topics: Iterable[str] = (), *, after_recorder: bool = False,
                 context: Optional[Context] = None, discovery_period_s: float = DISCOVERY_PERIOD_S) -> None:
        super().__init__("foxglove_bridge", context=context,
                         parameter_overrides=[Parameter("use_sim_time", value=True)])
        self.server = server
        self.requested = {self.resolve_topic_name(t) for t in topics}
        self.after_recorder = after_recorder
        self.store = typestore()
        self.bridged: dict[str, _Bridged] = {}
        self._skipped: set[str] = set()
        self._clock = self.get_clock()
        self._last_time_ns = -1
        self._next_reconcile = 0.0
        self._timer = self.create_timer(discovery_period_s, self.discover,
                                        clock=Clock(clock_type=ClockType.STEADY_TIME))
        self.discover()

    def _wanted(self, topic: str) -> bool:
        return topic in self.requested if self.requested else watched(topic)

    def discover(self) -> None:
        """Advertise every wanted topic that has a publisher and is not advertised yet."""
        for topic, types in self.get_topic_names_and_types():
            if topic in self.bridged or topic in self._skipped or not self._wanted(topic):
                continue
            if not self.get_publishers_info_by_topic(topic):
                continue  # subscribers only so far: the type is the publisher's to say
            self._advertise(topic, types[0])

    def _advertise(self, topic: str, msgtype: str) -> None:
        msg_class, why = usable_type(self.store, msgtype)
        if msg_class is None:
            self._skip(topic, why)
            return
        schema = Schema(name=msgtype, encoding="ros2msg", data=message_definition(self.store, msgtype).encode())
        self.bridged[topic] = _Bridged(topic, msgtype, msg_class, Channel(topic, schema=schema, message_encoding="cdr"))
        self.get_logger().info(f"advertised {topic} [{msgtype}]")

    def _skip(self, topic: str, why: str) -> None:
        self._skipped.add(topic)
        self.get_logger().warning(f"not bridging {topic}: {why}")

    def _qos(self, topic: str):
        offered = [p.qos_profile for p in self.get_publishers_info_by_topic(topic)]
        if HISTORY_TOPICS.match(topic):
            return compatible(offered, HISTORY_DEPTH)
        return compatible(offered, STREAM_DEPTH, reliability="best_effort", durability="volatile")

    def _callback(self, b: _Bridged):
        log, now = b.channel.log, self._clock.now

        def forward(data: bytes) -> None:
            log(data, log_time=now().nanoseconds)
            b.count += 1

        return forward

    def reconcile(self) -> None:
        """Subscribe the channels a client watches, drop those no client does; announce the time."""
        mono = time.monotonic()
        if mono < self._next_reconcile:
            return
        self._next_reconcile = mono + RECONCILE_PERIOD_S
        for b in self.bridged.values():
            want = b.channel.has_sinks()
            if want and b.subscription is None:
                if self.after_recorder and b.topic == names.MARKERS and not self.count_subscribers(b.topic):
                    continue  # not before the recorder: sim_world would take this reader for it
                qos = self._qos(b.topic)
                b.subscription = self.create_subscription(
                    b.msg_class, b.topic, self._callback(b), qos, raw=True,
                    event_callbacks=SubscriptionEventCallbacks(use_default_callbacks=False))
                self.get_logger().info(f"a client watches {b.topic}: subscribed ({qos.reliability.name.lower()}, "
                                       f"{qos.durability.name.lower()})")
            elif not want and b.subscription is not None:
                self.destroy_subscription(b.subscription)
                b.subscription = None
                self.get_logger().info(f"no client watches {b.topic}: unsubscribed")
        now_ns = self._clock.now().nanoseconds
        if now_ns != self._last_time_ns:
            self._last_time_ns = now_ns
            self.server.broadcast_time(now_ns)

    def counts(self) -> dict[str, int]:
        return {t: b.count for t, b in sorted(self.bridged.items())}

    def close(self) -> None:
        for b in self.bridged.values():
            if b.subscription is not None:
                self.destroy_subscription(b.subscription)
                b.subscription = None
            b.channel.close()


def start_bridge(port: int, log_path: Path, timeout_s: float = 30.0) -> RosProcess:
    """Start the ``foxglove_bridge`` process for ``fly`` and wait until it listens on ``port``.

    Raises
    ------
    ConfigError : it exited instead (the port was taken meanwhile, ...), with the reason from its log
    """
    proc = RosProcess([find_executable("formation_tools", "foxglove_bridge"), "--port", str(port),
                       "--after-recorder"], log_path).start()
    deadline = time.monotonic() + timeout_s
    while READY_LINE not in proc.log_text():
        if not proc.running or time.monotonic() > deadline:
            code = proc.stop(sigint_timeout_s=2.0)
            reason = [ln for ln in proc.log_text().splitlines() if "error:" in ln] or [proc.log_tail(5)]
            raise ConfigError(f"the Foxglove bridge did not start on port {port} (exit code {code}): "
                              f"{reason[-1].split('error: ', 1)[-1]}; log {log_path}")
        time.sleep(0.05)
    return proc


# --------------------------------------------------------------------------- CLI


def port_number(value: str, option: str = "--port") -> int:
    """A TCP port from the command line, or ConfigError naming the value and what is allowed."""
    try:
        port = int(value)
    except ValueError:
        port = None
    if port is None or not 1 <= port <= 65535:
        raise ConfigError(f"{option}: got {value!r}; allowed: a TCP port number from 1 to 65535 "
                          f"(default {DEFAULT_PORT})")
    return port


def _parser() -> argparse.ArgumentParser:
    p = argparse.ArgumentParser(
        prog="foxglove_bridge",
        description="Serve ROS 2 topics to Foxglove over its WebSocket protocol (foxglove-sdk): the serialized "
                    "CDR bytes with their ros2msg schemas, forwarded unchanged. Stop with Ctrl-C or SIGTERM.",
        epilog="ROS arguments go after --ros-args.")
    p.add_argument("topics", nargs="*", metavar="TOPIC",
                   help="topics to bridge (default: /formation/markers, /formation/states, /diagnostics, /clock "
                        "and every /uavN/odom, /uavN/fdi/index, /uavN/fdi/failure)")
    p.add_argument("--port", default=str(DEFAULT_PORT), help=f"TCP port to listen on (default {DEFAULT_PORT})")
    p.add_argument("--host", default=DEFAULT_HOST, help=f"address to listen on (default {DEFAULT_HOST})")
    p.add_argument("--after-recorder", action="store_true",
                   help="subscribe /formation/markers only after another node (fly's recorder) has")
    return p


def main(argv: Optional[Sequence[str]] = None) -> int:
    argv = list(sys.argv[1:] if argv is None else argv)
    args = _parser().parse_args(remove_ros_args(["foxglove_bridge", *argv])[1:])
    try:
        port = port_number(args.port)
        check_port_free(port, args.host, "--port")
        server = foxglove.start_server(name="formation foxglove_bridge", host=args.host, port=port,
                                       capabilities=[Capability.Time])
    except (ConfigError, RuntimeError) as exc:
        print(f"foxglove_bridge: error: {exc}", file=sys.stderr, flush=True)
        return 2
    stop = []
    previous = {s: signal.signal(s, lambda signum, _f: stop.append(signum)) for s in (signal.SIGINT, signal.SIGTERM)}
    context = Context()
    rclpy.init(args=["foxglove_bridge", *argv], context=context, signal_handler_options=SignalHandlerOptions.NO)
    executor = SingleThreadedExecutor(context=context)
    bridge = None
    try:
        bridge = FoxgloveBridge(server, args.topics, after_recorder=args.after_recorder, context=context)
        executor.add_node(bridge)
        print(f"{READY_LINE} ws://{args.host}:{server.port} (Foxglove: Open connection, Foxglove WebSocket)",
              flush=True)
        while not stop:
            executor.spin_once(timeout_sec=RECONCILE_PERIOD_S)
            bridge.reconcile()
    finally:
        try:
            server.stop()
            if bridge is not None:
                executor.remove_node(bridge)
                bridge.close()
                bridge.destroy_node()
            executor.shutdown()
            context.try_shutdown()
        finally:
            for signum, handler in previous.items():
                signal.signal(signum, handler)
    counts = bridge.counts() if bridge is not None else {}
    print(f"foxglove_bridge: forwarded {sum(counts.values())} messages on {len(counts)} topics", flush=True)
    for topic, count in counts.items():
        print(f"  {topic}: {count}", flush=True)
    return 0


if __name__ == "__main__":
    sys.exit(main())
