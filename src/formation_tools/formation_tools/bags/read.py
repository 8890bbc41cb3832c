"""The one bag reader: ``bag play``, ``redetect`` and the run folder built from a bag all read with it.

A type whose definition in the bag differs from the installed one (hash mismatch), or that the
installed store lacks, is deserialized with the definition stored in the bag.  Each message comes
with its raw CDR bytes (what a player republishes) and is deserialized only when asked::

    with open_reader("runs/latest/bag") as reader:
        for m in reader.entries(topics=["/uav1/odom"]):
            m.topic, m.log_time_ns, m.raw, m.msg.header.stamp.sec
"""

from __future__ import annotations

from dataclasses import dataclass, field
from pathlib import Path
from typing import Iterable, Iterator, Optional

from rosbags.interfaces import Connection
from rosbags.rosbag2 import Reader
from rosbags.typesys.store import Typestore

from formation_tools.bags.typestore import store_from_bag, typestore


@dataclass
class BagMessage:
    """One recorded message: its topic, type, log time, raw bytes; ``msg`` deserializes it (once)."""

    connection: Connection
    log_time_ns: int
    raw: bytes
    _store: Typestore = field(repr=False)
    _msg: object = field(default=None, repr=False)

    @property
    def topic(self) -> str:
        return self.connection.topic

    @property
    def msgtype(self) -> str:
        return self.connection.msgtype

    @property
    def msg(self):
        if self._msg is None:
            self._msg = self._store.deserialize_cdr(self.raw, self.connection.msgtype)
        return self._msg


class BagReader:
    """A rosbag2 bag opened for reading (a context manager, or call :meth:`close`)."""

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
                self._stores[conn.id] = store_from_bag(conn)

    @property
    def connections(self) -> list[Connection]:
        return self.reader.connections

    @property
    def start_time_ns(self) -> int:
        return self.reader.start_time

    @property
    def end_time_ns(self) -> int:
        return self.reader.end_time

    def connections_of(self, topics: Optional[Iterable[str]] = None) -> list[Connection]:
        """The connections of ``topics`` (all with None)."""
        if topics is None:
            return list(self.reader.connections)
        wanted = set(topics)
        return [c for c in self.reader.connections if c.topic in wanted]

    def entries(self, topics: Optional[Iterable[str]] = None) -> Iterator[BagMessage]:
        """Every message of ``topics`` (all with None), in log-time order."""
        conns = self.connections_of(topics)
        if not conns:
            return
        for conn, t_ns, raw in self.reader.messages(connections=conns):
            yield BagMessage(conn, t_ns, bytes(raw), self._stores[conn.id])

    def messages(self, topics: Optional[Iterable[str]] = None) -> Iterator[tuple[str, str, int, object]]:
        """``(topic, msgtype, timestamp_ns, msg)`` in log-time order."""
        for m in self.entries(topics):
            yield m.topic, m.msgtype, m.log_time_ns, m.msg

    def close(self) -> None:
        self.reader.close()

    def __enter__(self) -> "BagReader":
        return self

    def __exit__(self, *exc) -> None:
        self.close()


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
