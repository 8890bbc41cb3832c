"""``bag record`` (the ``bag_recorder`` console script): topics to a rosbag2 bag, without rosbag2.

ros2cli and rosbag2 are not installable from PyPI (docs/install.md), so the project records with
its own node: raw (still serialized) subscriptions written as they arrive to a rosbag2 bag
(metadata.yaml + one MCAP file) by the ``rosbags`` library.  A bag written here is a regular
rosbag2 v9 bag: ``ros2 bag info`` / ``ros2 bag play`` on a full ROS install, the ``mcap`` CLI and
Foxglove read it::

    bag_recorder -a -o runs/flight_bag                 # every topic, new ones as they appear
    bag_recorder /uav1/adjacency /clock -o my_bag --use-sim-time
"""

from __future__ import annotations

import argparse
import faulthandler
import os
import re
import signal
import sys
import time
from pathlib import Path
from typing import Iterable, Optional, Sequence

import rclpy
from rclpy.clock import Clock, ClockType
from rclpy.context import Context
from rclpy.event_handler import SubscriptionEventCallbacks
from rclpy.node import Node
from rclpy.parameter import Parameter
from rclpy.qos import DurabilityPolicy, HistoryPolicy, QoSProfile, ReliabilityPolicy
from rclpy.signals import SignalHandlerOptions
from rclpy.utilities import remove_ros_args
from rosbags.interfaces import Connection
from rosbags.rosbag2 import StoragePlugin, Writer
from rosbags.typesys.store import Typestore

from formation_core.provenance import ACCEPTED, FOREIGN, WriterFilter
from formation_ros import teardown
from formation_ros.conversions import message_class
from formation_ros.names import stream_writer
from formation_ros.node import announce_up, make_executor, teardown_limit_s, wait_for_release
from formation_tools.bags.qos import SUBSCRIPTION_DEPTH, qos_from_endpoint, subscription_qos
from formation_tools.bags.typestore import typestore, usable_type

#: Topics that ``-a`` leaves out unless named explicitly (as ``ros2 bag record`` users do with
#: ``--exclude``): every node publishes them, and they are noise in a flight bag.
DEFAULT_EXCLUDED_TOPICS = frozenset({"/rosout", "/parameter_events"})
DISCOVERY_PERIOD_S = 0.5
#: recorded topics whose publishers one discovery pass counts (in turn); their QoS is read again only where
#: the count changed.  Reading a topic's publishers' QoS walks the DDS graph (about 0.6 ms a topic, against
#: 0.04 to 0.09 ms for the count, measured in one process with 300 topics), and a 100-UAV flight records about
#: 800 topics: reading 25 of them a pass was a third of the recorder's CPU.  A publisher whose QoS needs a new
#: subscription is met within ``DISCOVERY_PERIOD_S * topics / QOS_LOOKS_PER_PASS`` (0.5 s at 6 UAVs, 4 s at
#: 100), unless another publisher of the topic left in the same interval (the count did not change)
QOS_LOOKS_PER_PASS = 100
#: a one-writer topic's samples from another writer are recorded under this prefix (a hidden name)
FOREIGN_PREFIX = "/_foreign"
BAG_VERSION = 9
#: the ROS distro written into metadata.yaml (the wheels of requirements.txt are Jazzy's)
ROS_DISTRO = "jazzy"
#: printed once the bag is complete on disk (``fly`` then keeps it whatever the DDS teardown after does)
BAG_CLOSED = "bag closed: summary and metadata.yaml written"
#: the DDS teardown after the bag is closed may take this long more than a node's (destroying each of a large
#: flight's hundreds of subscriptions republishes the recorder's entities) [s]
RECORDER_TEARDOWN_S = 10.0


class _Recording:
    """One recorded topic: its subscription, its bag connection, its count."""

    __slots__ = ("topic", "msgtype", "connection", "subscription", "qos", "count", "writers", "foreign",
                 "publishers")

    def __init__(self, topic: str, msgtype: str, connection: Connection, qos: QoSProfile):
        self.topic = topic
        self.msgtype = msgtype
        self.connection = connection
        self.qos = qos
        self.subscription = None
        self.count = 0
        #: a topic with one writer by design follows the writer accepted first (formation_core.provenance)
        self.writers = WriterFilter() if stream_writer(topic) is not None else None
        self.foreign: Optional[Connection] = None  #: where another writer's samples go: /_foreign<topic>
        self.publishers = 0  #: how many publishers the topic had when their QoS was last read


class BagRecorder(Node):
    """Record topics, still serialized, to a rosbag2 (MCAP) bag in ``output``.

    Parameters
    ----------
    output
        Bag directory to create; must not exist.
    topics
        Topics to record (relative names are resolved against the node's namespace). They need
        not exist yet: they are subscribed as soon as a publisher shows up.
    all_topics
        Record every topic with a publisher, re-discovering every ``discovery_period_s``;
        /rosout and /parameter_events and hidden topics (a ``_``-prefixed name component) are
        left out unless named in ``topics``.
    use_sim_time
        Timestamps from /clock instead of the wall clock (``ros2 bag record --use-sim-time``).
    exclude_regex
        With ``all_topics``: the topics whose whole name matches are not recorded unless named in ``topics``
        (``ros2 bag record --exclude-regex``).

    The receive time of the node's clock, in ns, is each message's log time. Messages are
    written from the subscription callbacks. Call :meth:`close` (in a ``finally``) to write
    the MCAP summary and metadata.yaml: without it the bag cannot be read.
    """

    def __init__(self, output, topics: Iterable[str] = (), all_topics: bool = False, *,
                 use_sim_time: bool = False, node_name: str = "bag_recorder",
                 context: Optional[Context] = None,
                 discovery_period_s: float = DISCOVERY_PERIOD_S,
                 store: Optional[Typestore] = None, exclude_regex: Optional[str] = None) -> None:
        overrides = [Parameter("use_sim_time", value=True)] if use_sim_time else None
        super().__init__(node_name, context=context, parameter_overrides=overrides)
        self.output = Path(output)
        self.all_topics = all_topics
        self.requested = {self.resolve_topic_name(t) for t in topics}
        self.exclude = re.compile(exclude_regex) if exclude_regex else None
        self.store = store if store is not None else typestore()
        self.recordings: dict[str, _Recording] = {}
        self._skipped: set[str] = set()  # topics warned about once (unknown type, ...)
        self._qos_turn = 0  # where the next discovery pass starts checking the recorded topics' QoS
        self._clock = self.get_clock()
        self.first_message_ns: Optional[int] = None
        self.last_message_ns: Optional[int] = None

        self.writer = Writer(self.output, version=BAG_VERSION,
                             storage_plugin=StoragePlugin.MCAP)  # refuses an existing dir
        self.writer.set_custom_data("recorder", "formation_tools.bag_recorder")
        self.writer.open()
        self._closed = False
        try:
            self.discover()
        except BaseException:
            self.close()
            raise
        # Discovery runs on the wall clock: with --use-sim-time the node's clock stands at 0 until /clock
        # arrives, and a sim-time timer would never look for the /clock publisher it waits for (the
        # recorder then saw only the publishers that existed when it started).
        self._timer = self.create_timer(discovery_period_s, self.discover,
                                        clock=Clock(clock_type=ClockType.STEADY_TIME))

    # ---------------------------------------------------------------- discovery

    def _wanted(self, topic: str) -> bool:
        if topic in self.requested:
            return True
        if not self.all_topics or topic in DEFAULT_EXCLUDED_TOPICS:
            return False
        if self.exclude is not None and self.exclude.fullmatch(topic):
            return False
        return not any(part.startswith("_") for part in topic.split("/"))

    def discover(self) -> None:
        """Subscribe to every wanted topic that has a publisher and is not recorded yet."""
        if self._closed:
            return
        topics = self.get_topic_names_and_types()
        recorded = [t for t, _ in topics if t in self.recordings]
        if recorded:
            start = self._qos_turn % len(recorded)
            for topic in (recorded[start:] + recorded[:start])[:QOS_LOOKS_PER_PASS]:
                rec = self.recordings[topic]
                count = self.count_publishers(topic)
                if count != rec.publishers:  # one came or went: read their QoS
                    rec.publishers = count
                    self._check_qos(rec)
            self._qos_turn = start + QOS_LOOKS_PER_PASS
        for topic, types in topics:
            if topic in self.recordings:
                continue
            if topic in self._skipped or not self._wanted(topic):
                continue
            publishers = [p for p in self.get_publishers_info_by_topic(topic)]
            if not publishers:
                continue  # only subscribers so far: wait for a publisher (its QoS, its type)
            if len(types) > 1:
                self.get_logger().warning(
                    f"{topic} has several types {types}; recording {types[0]} only")
            self._subscribe(topic, types[0], publishers)

    def _subscribe(self, topic: str, msgtype: str, publishers) -> None:
        msg_class, why = usable_type(self.store, msgtype)
        if msg_class is None:
            self._skip(topic, why)
            return
        offered = [p.qos_profile for p in publishers]
        have_hash = self.store.hash_rihs01(msgtype)
        for p in publishers:
            pub_hash = str(p.topic_type_hash)
            if pub_hash.startswith("RIHS01_") and pub_hash != have_hash:
                self.get_logger().warning(
                    f"{topic}: publisher {p.node_namespace.rstrip('/')}/{p.node_name} has type "
                    f"hash {pub_hash}, the installed {msgtype} {have_hash}: definitions differ")
        qos = subscription_qos(offered)
        try:
            connection = self.writer.add_connection(
                topic, msgtype, typestore=self.store, serialization_format="cdr",
                offered_qos_profiles=[qos_from_endpoint(q) for q in offered])
        except Exception as exc:  # a definition rosbags cannot render (msgdef, hash)
            self._skip(topic, f"cannot add {msgtype} to the bag ({exc})")
            return
        rec = _Recording(topic, msgtype, connection, qos)
        rec.publishers = len(publishers)
        rec.subscription = self._raw_subscription(msg_class, topic, rec, qos)
        self.recordings[topic] = rec
        self.get_logger().info(
            f"subscribed to {topic} [{msgtype}] ({qos.reliability.name.lower()}, "
            f"{qos.durability.name.lower()})")

    def _check_qos(self, rec: _Recording) -> None:
        """Re-subscribe if a publisher appeared that the subscription's QoS cannot match
        (best effort, or volatile while the subscription is transient local)."""
        offered = [p.qos_profile for p in self.get_publishers_info_by_topic(rec.topic)]
        if not offered:
            return
        need = subscription_qos(offered)
        downgrade_rel = (rec.qos.reliability == ReliabilityPolicy.RELIABLE
                         and need.reliability == ReliabilityPolicy.BEST_EFFORT)
        downgrade_dur = (rec.qos.durability == DurabilityPolicy.TRANSIENT_LOCAL
                         and need.durability == DurabilityPolicy.VOLATILE)
        if not (downgrade_rel or downgrade_dur):
            return
        qos = QoSProfile(
            history=HistoryPolicy.KEEP_LAST, depth=SUBSCRIPTION_DEPTH,
            reliability=ReliabilityPolicy.BEST_EFFORT if downgrade_rel else rec.qos.reliability,
            durability=DurabilityPolicy.VOLATILE if downgrade_dur else rec.qos.durability)
        self.get_logger().warning(
            f"{rec.topic}: a new publisher needs {qos.reliability.name.lower()}/"
            f"{qos.durability.name.lower()}; re-subscribing")
        self.destroy_subscription(rec.subscription)
        rec.qos = qos
        rec.subscription = self._raw_subscription(message_class(rec.msgtype), rec.topic, rec, qos)

    def _raw_subscription(self, msg_class, topic: str, rec: "_Recording", qos):
        """A raw subscription without rclpy's default QoS-event handlers: the recorder chooses a
        QoS compatible with every publisher itself (:meth:`_check_qos`), and with ~40 topics the
        handlers made up most of the wait set the executor rebuilds at every wake-up."""
        return self.create_subscription(msg_class, topic, self._callback(rec), qos, raw=True,
                                        event_callbacks=SubscriptionEventCallbacks(use_default_callbacks=False))

    def _skip(self, topic: str, why: str) -> None:
        self._skipped.add(topic)
        self.get_logger().warning(f"not recording {topic}: {why}")

    def _callback(self, rec: _Recording):
        write = self.writer.write
        connection = rec.connection
        now = self._clock.now

        def on_message(data: bytes) -> None:
            if self._closed:
                return
            t_ns = now().nanoseconds
            write(connection, t_ns, data)
            rec.count += 1
            if self.first_message_ns is None:
                self.first_message_ns = t_ns
            self.last_message_ns = t_ns

        if rec.writers is None:
            return on_message

        def on_stream_message(data: bytes, info) -> None:
            seq = info.get("publication_sequence_number")
            verdict = rec.writers.admit(seq, lambda: rec.subscription.get_publisher_count())
            if verdict == FOREIGN:
                self._write_foreign(rec, now().nanoseconds, data)
            elif verdict == ACCEPTED:
                on_message(data)
            # a replay of the accepted writer's history is in the bag already

        return on_stream_message

    def _write_foreign(self, rec: _Recording, t_ns: int, data: bytes) -> None:
        """Another writer's sample on a one-writer topic: kept, but on ``/_foreign<topic>``, so that a
        reader of the bag's ``<topic>`` sees only the writer the flight's nodes used."""
        if rec.foreign is None:
            rec.foreign = self.writer.add_connection(FOREIGN_PREFIX + rec.topic, rec.msgtype, typestore=self.store,
                                                     serialization_format="cdr",
                                                     offered_qos_profiles=[qos_from_endpoint(rec.qos)])
            self.get_logger().warning(f"{rec.topic}: a second writer; its samples are recorded on "
                                      f"{FOREIGN_PREFIX + rec.topic}")
        self.writer.write(rec.foreign, t_ns, data)

    # ---------------------------------------------------------------- results

    @property
    def message_count(self) -> int:
        return sum(r.count for r in self.recordings.values())

    def counts(self) -> dict[str, int]:
        """Messages recorded so far, per topic (another writer's under /_foreign<topic>)."""
        out = {t: r.count for t, r in self.recordings.items()}
        out.update({FOREIGN_PREFIX + t: r.writers.foreign for t, r in self.recordings.items()
                    if r.writers is not None and r.writers.foreign})
        return dict(sorted(out.items()))

    def close(self) -> None:
        """Stop recording; write the MCAP summary and metadata.yaml, and only then destroy the subscriptions.
        Idempotent.  The bag comes first: in CI (2026-12-18) a recorder hung in ``destroy_subscription`` (inside
        DDS) until it was killed, and with the bag closed after the subscriptions the flight's bag was lost."""
        if self._closed:
            return
        self._closed = True  # nothing is written from now on: no callback runs after the last spin
        self.writer.close()
        _set_ros_distro(Path(self.output) / "metadata.yaml")
        print(BAG_CLOSED, flush=True)
        for rec in self.recordings.values():
            if rec.subscription is not None:
                self.destroy_subscription(rec.subscription)
                rec.subscription = None

    def destroy_node(self) -> None:
        try:
            self.close()
        finally:
            super().destroy_node()


def _set_ros_distro(metadata: Path, distro: str = ROS_DISTRO) -> None:
    """``ros_distro`` of a closed bag's metadata.yaml: the distro the bag was recorded on, not the
    ``rosbags`` library's name that its writer puts there (``ros2 bag info`` shows the field)."""
    if not metadata.is_file():
        return
    text = metadata.read_text()
    fixed = re.sub(r"^(\s*ros_distro:).*$", rf"\1 {distro}", text, count=1, flags=re.MULTILINE)
    if fixed != text:
        metadata.write_text(fixed)


# --------------------------------------------------------------------------- CLI


def _parser(prog: str = "bag_recorder") -> argparse.ArgumentParser:
    p = argparse.ArgumentParser(
        prog=prog,
        description="Record ROS 2 topics to a rosbag2 bag (MCAP storage), like "
                    "`ros2 bag record -s mcap`. Stop with Ctrl-C (SIGINT) or SIGTERM.",
        epilog="ROS arguments go after --ros-args, e.g. --ros-args -r __node:=my_recorder.")
    p.add_argument("topics", nargs="*", metavar="TOPIC", help="topics to record")
    p.add_argument("-a", "--all", action="store_true",
                   help="record every topic, also those appearing later (without /rosout, "
                        "/parameter_events and hidden topics unless named)")
    p.add_argument("-o", "--output", required=True, type=Path, metavar="DIR",
                   help="bag directory to create (must not exist)")
    p.add_argument("--exclude-regex", metavar="REGEX", type=_regex,
                   help="with -a: leave out the topics whose whole name matches REGEX (as ros2 bag record)")
    p.add_argument("--use-sim-time", action="store_true",
                   help="timestamp messages with /clock time instead of the wall clock")
    return p


def _regex(text: str) -> str:
    """An ``--exclude-regex`` value, checked: a bad one names itself and why."""
    try:
        re.compile(text)
    except re.error as exc:
        raise argparse.ArgumentTypeError(f"got {text!r}: not a regular expression ({exc})") from None
    return text


def _drain(executor, recorder: BagRecorder, max_s: float = 0.25) -> None:
    """Take what the DDS readers hold already (at most ``max_s``) before closing the bag."""
    deadline = time.monotonic() + max_s
    idle = 0
    while idle < 3 and time.monotonic() < deadline:
        before = recorder.message_count
        executor.spin_once(timeout_sec=0.01)
        idle = idle + 1 if recorder.message_count == before else 0


def record_main(argv: Optional[Sequence[str]] = None, prog: str = "bag_recorder") -> int:
    """``bag_recorder [TOPICS ...] [-a|--all] -o|--output DIR [--use-sim-time]``."""
    argv = list(sys.argv[1:] if argv is None else argv)
    parser = _parser(prog)
    args = parser.parse_args(remove_ros_args(["bag_recorder", *argv])[1:])
    if not args.topics and not args.all:
        parser.error("give topics to record, or -a/--all")
    if args.output.exists():
        print(f"bag_recorder: output directory '{args.output}' already exists; refusing to "
              "overwrite it (choose another -o/--output or remove it)", file=sys.stderr)
        return 2

    wait_for_release()  # started by fly: joins the domain when the launcher says (formation_ros.node)
    stop = []

    def on_signal(signum, _frame) -> None:
        stop.append(signum)

    context = Context()
    # Our own handlers, not rclpy's: a signal only sets a flag, so it can never interrupt a
    # Writer.write half-way, and the finally below always closes the bag.
    rclpy.init(args=["bag_recorder", *argv], context=context,
               signal_handler_options=SignalHandlerOptions.NO)
    previous = {s: signal.signal(s, on_signal) for s in (signal.SIGINT, signal.SIGTERM)}
    faulthandler.register(signal.SIGUSR1, all_threads=True)  # fly asks for the stacks before a SIGKILL
    recorder = None
    executor = make_executor(context)  # the nodes' executor: the lean one unless FORMATION_EXECUTOR says
    started = time.monotonic()
    try:
        recorder = BagRecorder(args.output, args.topics, args.all,
                               use_sim_time=args.use_sim_time, context=context, exclude_regex=args.exclude_regex)
        announce_up()
        executor.add_node(recorder)
        # One discovery period, so that -a has seen the topics already up.
        deadline = time.monotonic() + DISCOVERY_PERIOD_S
        while not stop and time.monotonic() < deadline:
            executor.spin_once(timeout_sec=0.05)
        n = len(recorder.recordings) if args.all else len(recorder.requested)
        print(f"recording {n} topics to {args.output}", flush=True)
        while not stop:
            executor.spin_once(timeout_sec=0.1)
        _drain(executor, recorder)
    finally:
        try:
            if recorder is not None:
                executor.remove_node(recorder)
                recorder.close()  # the bag: summary + metadata.yaml, before any DDS teardown
                # the rest is DDS's: bounded as a node's teardown is (formation_ros.node.teardown_limit_s), the
                # stacks to the log if it passes the limit, then the forced exit (the bag is safe either way)
                with teardown.bounded(teardown_limit_s(1) + RECORDER_TEARDOWN_S, "forced"):
                    time.sleep(float(os.environ.get("FORMATION_RECORDER_TEARDOWN_HANG_S", "0")))  # tests: a hang
                    recorder.destroy_node()
                    executor.shutdown()
                    context.try_shutdown()
            else:
                executor.shutdown()
                context.try_shutdown()
        finally:
            # Only now: a second Ctrl-C while the bag is being closed must not interrupt it.
            for signum, handler in previous.items():
                signal.signal(signum, handler)
    elapsed = time.monotonic() - started
    counts = recorder.counts()
    print(f"recorded {sum(counts.values())} messages on {len(counts)} topics in "
          f"{elapsed:.1f} s to {args.output}", flush=True)
    for topic, count in counts.items():
        print(f"  {topic}: {count}", flush=True)
    return 0


if __name__ == "__main__":
    sys.exit(record_main())
