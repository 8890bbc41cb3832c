"""rosbag2 recording and reading without rosbag2: ``bag_recorder``, ``read_messages``, ``info``.

ros2cli and rosbag2 are not installable from PyPI (see /work/shared/docs/ros-on-pip.md), so
the project records with its own node: raw (still serialized) subscriptions written as they
arrive to a rosbag2 bag (metadata.yaml + one MCAP file) by the ``rosbags`` library. A bag
written here is a regular rosbag2 v9 bag: ``ros2 bag info`` / ``ros2 bag play`` on a full ROS
install, the ``mcap`` CLI and Foxglove read it.

Recording (the console script)::

    bag_recorder -a -o runs/flight_bag                 # every topic, new ones as they appear
    bag_recorder /uav1/adjacency /clock -o my_bag --use-sim-time

Reading::

    from formation_tools import bag
    for topic, msgtype, t_ns, msg in bag.read_messages("my_bag", topics=["/uav1/adjacency"]):
        ...
    print(bag.format_info(bag.info("my_bag")))

Types: :func:`typestore` is the ``rosbags`` store of ROS 2 Jazzy extended with every
formation_msgs .msg (names in the rosbags form ``formation_msgs/msg/FdiIndex``); other modules
that (de)serialize with rosbags should take it from here so that all agree.
"""

from __future__ import annotations

import argparse
import functools
import importlib
import signal
import sys
import time
from datetime import datetime
from pathlib import Path
from typing import Iterable, Iterator, Optional, Sequence

import rclpy
from rclpy.context import Context
from rclpy.executors import SingleThreadedExecutor
from rclpy.node import Node
from rclpy.parameter import Parameter
from rclpy.qos import DurabilityPolicy, HistoryPolicy, QoSProfile, ReliabilityPolicy
from rclpy.signals import SignalHandlerOptions
from rclpy.utilities import remove_ros_args

from rosbags.interfaces import (
    Connection,
    Qos,
    QosDurability,
    QosHistory,
    QosLiveliness,
    QosReliability,
    QosTime,
)
from rosbags.rosbag2 import Reader, StoragePlugin, Writer
from rosbags.typesys import Stores, get_types_from_msg, get_typestore
from rosbags.typesys.store import Typestore

#: Topics that ``-a`` leaves out unless named explicitly (as ``ros2 bag record`` users do with
#: ``--exclude``): every node publishes them, and they are noise in a flight bag.
DEFAULT_EXCLUDED_TOPICS = frozenset({"/rosout", "/parameter_events"})
DISCOVERY_PERIOD_S = 0.5
#: Subscription history depth: the DDS reader buffers this many messages per topic while the
#: Python callback catches up (50 s at 20 Hz), so a short stall loses nothing.
SUBSCRIPTION_DEPTH = 1000
STORAGE_ID = "mcap"
BAG_VERSION = 9
INFO_INDENT = 19  # width of "Topic information: ", the longest label of ros2 bag info

_RMW_INFINITE_NS = 2**63 - 1  # RMW_DURATION_INFINITE as rclpy reports it


# --------------------------------------------------------------------------- types


def _load_msg_dir(store: Typestore, package: str) -> list[str]:
    """Register every ``<share>/<package>/msg/*.msg`` in ``store``; return the type names."""
    from ament_index_python.packages import get_package_share_directory

    msg_dir = Path(get_package_share_directory(package)) / "msg"
    types = {}
    for path in sorted(msg_dir.glob("*.msg")):
        types.update(get_types_from_msg(path.read_text(), f"{package}/msg/{path.stem}"))
    if types:
        store.register(types)
    return sorted(types)


@functools.lru_cache(maxsize=None)
def typestore() -> Typestore:
    """The rosbags typestore of ROS 2 Jazzy plus every formation_msgs message (cached).

    The .msg files come from the installed formation_msgs share directory (ament index), so
    the definitions and their RIHS01 hashes are those the nodes were built with.
    """
    store = get_typestore(Stores.ROS2_JAZZY)
    _load_msg_dir(store, "formation_msgs")
    return store


def _ensure_type(store: Typestore, msgtype: str) -> bool:
    """Make ``msgtype`` (``pkg/msg/Name``) known to ``store``, loading its package's .msg files
    from the ament index if needed. False if that is not possible."""
    if msgtype in store.fielddefs:
        return True
    package = msgtype.split("/", 1)[0]
    try:
        _load_msg_dir(store, package)
    except Exception:  # package not installed, or a .msg rosbags cannot parse
        return False
    return msgtype in store.fielddefs


def _import_msg_class(msgtype: str):
    """The rclpy message class of ``pkg/msg/Name`` (what rosidl_runtime_py.get_message does)."""
    package, kind, name = msgtype.split("/")
    return getattr(importlib.import_module(f"{package}.{kind}"), name)


# --------------------------------------------------------------------------- QoS


def _qos_time(duration) -> QosTime:
    ns = duration.nanoseconds
    return QosTime(ns // 1_000_000_000, ns % 1_000_000_000)


def _enum_by_name(enum_cls, policy):
    """Map an rclpy policy enum onto the rosbags enum of the same name (UNKNOWN otherwise)."""
    return enum_cls.__members__.get(getattr(policy, "name", str(policy)).upper(),
                                    enum_cls.UNKNOWN)


def qos_from_endpoint(profile) -> Qos:
    """rosbags ``Qos`` of an rclpy ``QoSProfile`` (as in ``TopicEndpointInfo.qos_profile``).

    Discovery reports history UNKNOWN and depth 0 for remote writers; they are kept as they
    are, which is what rosbag2 writes into offered_qos_profiles too.
    """
    return Qos(
        history=_enum_by_name(QosHistory, profile.history),
        depth=int(profile.depth),
        reliability=_enum_by_name(QosReliability, profile.reliability),
        durability=_enum_by_name(QosDurability, profile.durability),
        deadline=_qos_time(profile.deadline),
        lifespan=_qos_time(profile.lifespan),
        liveliness=_enum_by_name(QosLiveliness, profile.liveliness),
        liveliness_lease_duration=_qos_time(profile.liveliness_lease_duration),
        avoid_ros_namespace_conventions=bool(profile.avoid_ros_namespace_conventions),
    )


def subscription_qos(offered: Sequence) -> QoSProfile:
    """Subscription QoS that matches every publisher in ``offered`` (rclpy QoSProfiles).

    Reliable unless some publisher is best effort (a reliable reader never matches a
    best-effort writer, e.g. a simulator's /clock); transient local when every publisher is
    transient local (latched topics such as /uavN/adjacency: the reader gets the last
    messages even though it joined late), else volatile (a transient-local reader would not
    match a volatile writer). KEEP_LAST with a deep history, so nothing is dropped while the
    callback catches up. This is the adaptation ``ros2 bag record`` does.
    """
    reliable = all(p.reliability != ReliabilityPolicy.BEST_EFFORT for p in offered)
    transient = bool(offered) and all(
        p.durability == DurabilityPolicy.TRANSIENT_LOCAL for p in offered)
    return QoSProfile(
        history=HistoryPolicy.KEEP_LAST,
        depth=SUBSCRIPTION_DEPTH,
        reliability=ReliabilityPolicy.RELIABLE if reliable else ReliabilityPolicy.BEST_EFFORT,
        durability=DurabilityPolicy.TRANSIENT_LOCAL if transient else DurabilityPolicy.VOLATILE,
    )


# --------------------------------------------------------------------------- recorder


class _Recording:
    """One recorded topic: its subscription, its bag connection, its count."""

    __slots__ = ("topic", "msgtype", "connection", "subscription", "qos", "count")

    def __init__(self, topic: str, msgtype: str, connection: Connection, qos: QoSProfile):
        self.topic = topic
        self.msgtype = msgtype
        self.connection = connection
        self.qos = qos
        self.subscription = None
        self.count = 0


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

    The receive time of the node's clock, in ns, is each message's log time. Messages are
    written from the subscription callbacks. Call :meth:`close` (in a ``finally``) to write
    the MCAP summary and metadata.yaml: without it the bag cannot be read.
    """

    def __init__(self, output, topics: Iterable[str] = (), all_topics: bool = False, *,
                 use_sim_time: bool = False, node_name: str = "bag_recorder",
                 context: Optional[Context] = None,
                 discovery_period_s: float = DISCOVERY_PERIOD_S,
                 store: Optional[Typestore] = None) -> None:
        overrides = [Parameter("use_sim_time", value=True)] if use_sim_time else None
        super().__init__(node_name, context=context, parameter_overrides=overrides)
        self.output = Path(output)
        self.all_topics = all_topics
        self.requested = {self.resolve_topic_name(t) for t in topics}
        self.store = store if store is not None else typestore()
        self.recordings: dict[str, _Recording] = {}
        self._skipped: set[str] = set()  # topics warned about once (unknown type, ...)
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
        self._timer = self.create_timer(discovery_period_s, self.discover)

    # ---------------------------------------------------------------- discovery

    def _wanted(self, topic: str) -> bool:
        if topic in self.requested:
            return True
        if not self.all_topics or topic in DEFAULT_EXCLUDED_TOPICS:
            return False
        return not any(part.startswith("_") for part in topic.split("/"))

    def discover(self) -> None:
        """Subscribe to every wanted topic that has a publisher and is not recorded yet."""
        if self._closed:
            return
        for topic, types in self.get_topic_names_and_types():
            if topic in self.recordings:
                self._check_qos(self.recordings[topic])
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
        try:
            msg_class = _import_msg_class(msgtype)
        except (ImportError, AttributeError, ValueError) as exc:
            self._skip(topic, f"type {msgtype} cannot be imported here ({exc})")
            return
        if not _ensure_type(self.store, msgtype):
            self._skip(topic, f"no message definition of {msgtype} on the ament index")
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
        rec.subscription = self._raw_subscription(_import_msg_class(rec.msgtype), rec.topic, rec, qos)

    def _raw_subscription(self, msg_class, topic: str, rec: "_Recording", qos):
        """A raw subscription without rclpy's default QoS-event handlers: the recorder chooses a
        QoS compatible with every publisher itself (:meth:`_check_qos`), and with ~40 topics the
        handlers made up most of the wait set the executor rebuilds at every wake-up."""
        from rclpy.event_handler import SubscriptionEventCallbacks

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
            t_ns = now().nanoseconds
            write(connection, t_ns, data)
            rec.count += 1
            if self.first_message_ns is None:
                self.first_message_ns = t_ns
            self.last_message_ns = t_ns

        return on_message

    # ---------------------------------------------------------------- results

    @property
    def message_count(self) -> int:
        return sum(r.count for r in self.recordings.values())

    def counts(self) -> dict[str, int]:
        """Messages recorded so far, per topic."""
        return {t: r.count for t, r in sorted(self.recordings.items())}

    def close(self) -> None:
        """Stop recording; write the MCAP summary and metadata.yaml. Idempotent."""
        if self._closed:
            return
        self._closed = True
        for rec in self.recordings.values():
            if rec.subscription is not None:
                self.destroy_subscription(rec.subscription)
                rec.subscription = None
        self.writer.close()

    def destroy_node(self) -> None:
        try:
            self.close()
        finally:
            super().destroy_node()


# --------------------------------------------------------------------------- CLI


def _parser() -> argparse.ArgumentParser:
    p = argparse.ArgumentParser(
        prog="bag_recorder",
        description="Record ROS 2 topics to a rosbag2 bag (MCAP storage), like "
                    "`ros2 bag record -s mcap`. Stop with Ctrl-C (SIGINT) or SIGTERM.",
        epilog="ROS arguments go after --ros-args, e.g. --ros-args -r __node:=my_recorder.")
    p.add_argument("topics", nargs="*", metavar="TOPIC", help="topics to record")
    p.add_argument("-a", "--all", action="store_true",
                   help="record every topic, also those appearing later (without /rosout, "
                        "/parameter_events and hidden topics unless named)")
    p.add_argument("-o", "--output", required=True, type=Path, metavar="DIR",
                   help="bag directory to create (must not exist)")
    p.add_argument("--use-sim-time", action="store_true",
                   help="timestamp messages with /clock time instead of the wall clock")
    return p


def _drain(executor, recorder: BagRecorder, max_s: float = 0.25) -> None:
    """Take what the DDS readers hold already (at most ``max_s``) before closing the bag."""
    deadline = time.monotonic() + max_s
    idle = 0
    while idle < 3 and time.monotonic() < deadline:
        before = recorder.message_count
        executor.spin_once(timeout_sec=0.01)
        idle = idle + 1 if recorder.message_count == before else 0


def record_main(argv: Optional[Sequence[str]] = None) -> int:
    """``bag_recorder [TOPICS ...] [-a|--all] -o|--output DIR [--use-sim-time]``."""
    argv = list(sys.argv[1:] if argv is None else argv)
    parser = _parser()
    args = parser.parse_args(remove_ros_args(["bag_recorder", *argv])[1:])
    if not args.topics and not args.all:
        parser.error("give topics to record, or -a/--all")
    if args.output.exists():
        print(f"bag_recorder: output directory '{args.output}' already exists; refusing to "
              "overwrite it (choose another -o/--output or remove it)", file=sys.stderr)
        return 2

    stop = []

    def on_signal(signum, _frame) -> None:
        stop.append(signum)

    context = Context()
    # Our own handlers, not rclpy's: a signal only sets a flag, so it can never interrupt a
    # Writer.write half-way, and the finally below always closes the bag.
    rclpy.init(args=["bag_recorder", *argv], context=context,
               signal_handler_options=SignalHandlerOptions.NO)
    previous = {s: signal.signal(s, on_signal) for s in (signal.SIGINT, signal.SIGTERM)}
    recorder = None
    executor = SingleThreadedExecutor(context=context)
    started = time.monotonic()
    try:
        recorder = BagRecorder(args.output, args.topics, args.all,
                               use_sim_time=args.use_sim_time, context=context)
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
                recorder.destroy_node()  # closes the bag: summary + metadata.yaml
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


# --------------------------------------------------------------------------- reading


class BagReader:
    """A rosbag2 bag opened for reading, with messages deserialized by :func:`typestore`.

    A type whose definition in the bag differs from the installed one (hash mismatch), or
    that the installed store lacks, is deserialized with the definition stored in the bag.
    Use as a context manager, or call :meth:`close`.
    """

    def __init__(self, bag_dir) -> None:
        self.path = Path(bag_dir)
        self.reader = Reader(self.path)
        self.reader.open()
        self._stores: dict[int, Typestore] = {}
        store = typestore()
        for conn in self.reader.connections:
            if conn.msgtype in store.fielddefs and (
                    not conn.digest or store.hash_rihs01(conn.msgtype) == conn.digest):
                self._stores[conn.id] = store
            else:
                self._stores[conn.id] = _store_from_bag(conn)

    @property
    def connections(self) -> list[Connection]:
        return self.reader.connections

    def messages(self, topics: Optional[Iterable[str]] = None
                 ) -> Iterator[tuple[str, str, int, object]]:
        """``(topic, msgtype, timestamp_ns, msg)`` in log-time order."""
        conns = self.reader.connections
        if topics is not None:
            wanted = set(topics)
            conns = [c for c in conns if c.topic in wanted]
            if not conns:
                return
        for conn, t_ns, raw in self.reader.messages(connections=conns):
            yield conn.topic, conn.msgtype, t_ns, \
                self._stores[conn.id].deserialize_cdr(raw, conn.msgtype)

    def close(self) -> None:
        self.reader.close()

    def __enter__(self) -> "BagReader":
        return self

    def __exit__(self, *exc) -> None:
        self.close()


def _store_from_bag(conn: Connection) -> Typestore:
    """A typestore built from the message definition embedded in the bag for ``conn``."""
    store = get_typestore(Stores.EMPTY)
    store.register(get_types_from_msg(conn.msgdef.data, conn.msgtype))
    return store


def open_reader(bag_dir) -> BagReader:
    """Open a bag directory for reading (``with open_reader(d) as r: r.messages()``)."""
    return BagReader(bag_dir)


def read_messages(bag_dir, topics: Optional[Iterable[str]] = None
                  ) -> Iterator[tuple[str, str, int, object]]:
    """Yield ``(topic, msgtype, timestamp_ns, msg)`` of a bag in log-time order.

    ``topics`` restricts to those topic names; ``msg`` is a rosbags message object (fields as
    in the .msg, e.g. ``msg.header.stamp.sec``).
    """
    with open_reader(bag_dir) as reader:
        yield from reader.messages(topics)


# --------------------------------------------------------------------------- info


def _local_date(ns: int) -> str:
    """``Mon dd yyyy HH:MM:SS.nnnnnnnnn`` in local time (``%b %e %Y``, as ros2 bag info)."""
    dt = datetime.fromtimestamp(ns // 1_000_000_000)
    return f"{dt.strftime('%b')} {dt.day:2d} {dt.year} {dt.strftime('%H:%M:%S')}." \
           f"{ns % 1_000_000_000:09d}"


def _seconds(ns: int) -> str:
    return f"{ns // 1_000_000_000}.{ns % 1_000_000_000:09d}"


def _file_size(size: int) -> str:
    units = ("B", "KiB", "MiB", "GiB", "TiB")
    value, index = float(size), 0
    while value >= 1024 and index < len(units) - 1:
        value /= 1024
        index += 1
    return f"{value:.0f} {units[index]}" if index == 0 else f"{value:.1f} {units[index]}"


def info(bag_dir) -> dict:
    """What ``ros2 bag info`` shows, as a dict (from metadata.yaml and the storage files).

    Keys: path, files, bag_size_bytes, storage_id, ros_distro, message_count, duration_ns,
    start_ns, end_ns (start + duration, as ros2 bag info), duration_s, start_s, end_s,
    start_date, end_date (local time), topics: list of {name, type, count,
    serialization_format, offered_qos_profiles} sorted by name.
    """
    import yaml

    path = Path(bag_dir)
    meta_path = path / "metadata.yaml"
    if not meta_path.is_file():
        raise FileNotFoundError(f"{meta_path} not found: not a rosbag2 bag, or its recording "
                                "was not closed")
    meta = yaml.safe_load(meta_path.read_text())["rosbag2_bagfile_information"]
    files = list(meta.get("relative_file_paths") or [])
    start_ns = int(meta["starting_time"]["nanoseconds_since_epoch"])
    duration_ns = int(meta["duration"]["nanoseconds"])
    count = int(meta["message_count"])
    if count == 0:
        start_ns = duration_ns = 0  # rosbags writes 2**63-1 as the start of an empty bag
    end_ns = start_ns + duration_ns
    topics = []
    for t in meta.get("topics_with_message_count") or []:
        tm = t["topic_metadata"]
        qos = tm.get("offered_qos_profiles") or []
        if isinstance(qos, str):  # version <= 8 stores them as a YAML string
            qos = yaml.safe_load(qos) or []
        topics.append({
            "name": tm["name"],
            "type": tm["type"],
            "count": int(t["message_count"]),
            "serialization_format": tm["serialization_format"],
            "offered_qos_profiles": qos,
        })
    topics.sort(key=lambda t: t["name"])
    return {
        "path": str(path),
        "files": files,
        "bag_size_bytes": sum((path / f).stat().st_size for f in files if (path / f).exists()),
        "storage_id": meta["storage_identifier"],
        "ros_distro": meta.get("ros_distro") or "unknown",
        "message_count": count,
        "duration_ns": duration_ns,
        "start_ns": start_ns,
        "end_ns": end_ns,
        "duration_s": duration_ns / 1e9,
        "start_s": start_ns / 1e9,
        "end_s": end_ns / 1e9,
        "start_date": _local_date(start_ns),
        "end_date": _local_date(end_ns),
        "topics": topics,
    }


def format_info(d: dict) -> str:
    """Text of :func:`info` laid out as ``ros2 bag info`` prints it."""
    pad = " " * INFO_INDENT

    def lines(label: str, items: list[str]) -> list[str]:
        head = label.ljust(INFO_INDENT)
        if not items:
            return [head]
        return [head + items[0]] + [pad + x for x in items[1:]]

    topic_lines = [f"Topic: {t['name']} | Type: {t['type']} | Count: {t['count']} | "
                   f"Serialization Format: {t['serialization_format']}" for t in d["topics"]]
    out = [""]
    out += lines("Files:", d["files"])
    out += lines("Bag size:", [_file_size(d["bag_size_bytes"])])
    out += lines("Storage id:", [d["storage_id"]])
    out += lines("ROS Distro:", [d["ros_distro"]])
    out += lines("Duration:", [_seconds(d["duration_ns"]) + "s"])
    out += lines("Start:", [f"{_local_date(d['start_ns'])} ({_seconds(d['start_ns'])})"])
    out += lines("End:", [f"{_local_date(d['end_ns'])} ({_seconds(d['end_ns'])})"])
    out += lines("Messages:", [str(d["message_count"])])
    out += lines("Topic information:", topic_lines)
    out += lines("Service:", ["0"])
    out += ["Service information: "]
    return "\n".join(out) + "\n"


if __name__ == "__main__":
    sys.exit(record_main())
