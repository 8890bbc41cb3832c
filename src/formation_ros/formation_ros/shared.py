"""One subscription per topic for all the nodes of a process (``formation_pod``).

rclpy has no intra-process communication: every node of a pod that subscribes to a topic gets a
DDS reader of its own, and every sample is taken and turned into Python objects once per node.  In a
pod of 50 UAVs each monitor hears a dozen monitors' index arrays, so the pod took about 650 index
arrays a step where 100 different ones were sent, and its one executor waited on every one of those
readers at every wake-up.  :class:`SharedSubscriptions` makes one reader per topic (and QoS, and
type) on a node of its own, ``/pods/<name>``, takes each sample once and hands it to every node's
callback in the order they subscribed.  What each node does with a sample is unchanged: its own
callback, its own writer filter (``FormationNode.sub``), its own counters.

A node that subscribes to a topic the pod reads already would have had, from a new DDS reader of a
transient-local topic, the writer's history (up to its depth).  The hub keeps the serialized samples
of such a topic (keep last ``depth``, as a reader of that QoS would) and gives them, in order, to a
node that joins late, before any new sample; that is what an agent relies on when it re-subscribes
to a new neighbour's odometry at a reconfiguration.

The nodes must not change a message they are given (the nodes of this project only read them).
``FORMATION_SHARED_SUBSCRIPTIONS=0`` gives every node its own readers again (the baseline of
``bench``).  ``ros2 node info`` shows the shared readers on the hub node, not on the nodes that use
them (docs/design.md, "Speed").
"""

from __future__ import annotations

import os
from collections import OrderedDict, deque
from typing import Any, Callable, Optional

from rclpy.event_handler import SubscriptionEventCallbacks
from rclpy.qos import DurabilityPolicy, HistoryPolicy
from rclpy.serialization import deserialize_message

#: the namespace of a pod's hub node
NAMESPACE = "/pods"
_ENV = "FORMATION_SHARED_SUBSCRIPTIONS"


def enabled() -> bool:
    """``FORMATION_SHARED_SUBSCRIPTIONS`` is not ``0``."""
    return os.environ.get(_ENV, "1") != "0"


def _qos_key(qos) -> tuple:
    return (qos.history, qos.depth, qos.reliability, qos.durability, qos.liveliness,
            qos.liveliness_lease_duration.nanoseconds, qos.deadline.nanoseconds, qos.lifespan.nanoseconds)


class SharedSubscription:
    """What a node holds for a shared subscription: it counts the topic's writers like a
    subscription, and the node destroys it like one (``FormationNode.destroy_subscription``)."""

    def __init__(self, hub: "SharedSubscriptions", topic: "_Topic", callback: Callable, with_info: bool):
        self.hub, self.topic, self.callback, self.with_info = hub, topic, callback, with_info
        self.pending = topic.history is not None and len(topic.history) > 0  # owed the history first

    @property
    def topic_name(self) -> str:
        return self.topic.name

    def get_publisher_count(self) -> int:
        return self.topic.subscription.get_publisher_count()

    def deliver(self, msg, info) -> None:
        if self.with_info:
            self.callback(msg, info)
        else:
            self.callback(msg)


class _Topic:
    """One shared reader: its readers in the pod and, on a transient-local topic, its history."""

    def __init__(self, name: str, msg_type: Any, depth: Optional[int]):
        self.name, self.msg_type = name, msg_type
        self.readers: list[SharedSubscription] = []
        self.history: Optional[deque] = deque(maxlen=depth) if depth else None  # (serialized, info)
        self.subscription = None


class SharedSubscriptions:
    """The readers of a process's nodes, one per topic, QoS and type, on the node ``/pods/<name>``
    (made when the first node subscribes)."""

    def __init__(self, name: str, make_node: Callable[..., Any]):
        self.name, self._make_node = name, make_node
        self.node = None
        self._topics: dict[tuple, _Topic] = {}
        self._guard = None
        #: (id(msg), fn, args) -> (msg, result, error): the conversions :func:`once` made for the pod's nodes
        self.conversions: "OrderedDict[tuple, tuple]" = OrderedDict()

    def ensure_node(self):
        """The hub's node, ``/pods/<name>`` (made on first use)."""
        if self.node is None:
            self.node = self._make_node(self.name, namespace=NAMESPACE)
            self._guard = self.node.create_guard_condition(self._replay_pending)
        return self.node

    def subscribe(self, msg_type, topic: str, qos, callback: Callable, with_info: bool) -> SharedSubscription:
        """A node's subscription to the absolute ``topic``: ``callback(msg, info)`` (``with_info``) or
        ``callback(msg)`` for every sample, after the topic's history when the pod reads it already."""
        self.ensure_node()
        key = (topic, msg_type, _qos_key(qos))
        entry = self._topics.get(key)
        if entry is None:
            keeps = qos.durability == DurabilityPolicy.TRANSIENT_LOCAL and qos.history == HistoryPolicy.KEEP_LAST
            entry = _Topic(topic, msg_type, qos.depth if keeps else None)
            entry.subscription = self.node.create_subscription(
                msg_type, topic, lambda raw, info, e=entry: self._take(e, raw, info), qos, raw=True,
                event_callbacks=SubscriptionEventCallbacks(use_default_callbacks=False))
            self._topics[key] = entry
        reader = SharedSubscription(self, entry, callback, with_info)
        entry.readers.append(reader)
        if reader.pending:
            self._guard.trigger()  # its history comes at the next wake-up, or before the next sample
        return reader

    def unsubscribe(self, reader: SharedSubscription) -> bool:
        """Stop delivering to ``reader``; the topic's reader goes when its last user does."""
        entry = reader.topic
        if reader not in entry.readers:
            return False
        entry.readers.remove(reader)
        if not entry.readers:
            self.node.destroy_subscription(entry.subscription)
            self._topics = {k: e for k, e in self._topics.items() if e is not entry}
        return True

    # -- delivery -----------------------------------------------------------------------------------
    def _take(self, entry: _Topic, raw: bytes, info) -> None:
        self._replay(entry)
        msg = deserialize_message(raw, entry.msg_type)
        if entry.history is not None:
            entry.history.append((raw, info))
        for reader in list(entry.readers):  # a callback may unsubscribe a reader (its own or another's)
            if reader in entry.readers:
                reader.deliver(msg, info)

    def _replay(self, entry: _Topic) -> None:
        late = [r for r in entry.readers if r.pending]
        if not late:
            return
        held = list(entry.history or ())
        for reader in late:
            reader.pending = False
        for raw, info in held:
            msg = deserialize_message(raw, entry.msg_type)
            for reader in late:
                if reader in entry.readers:
                    reader.deliver(msg, info)

    def _replay_pending(self) -> None:
        for entry in list(self._topics.values()):
            self._replay(entry)


_CURRENT: Optional[SharedSubscriptions] = None

#: how many conversions a hub keeps (:func:`once`): every reader of a pod takes a sample before the next comes
ONCE_KEEP = 16


def once(hub: Optional[SharedSubscriptions], fn: Callable, msg, *args, key: Optional[str] = None):
    """``fn(msg, *args)``, computed once for every node of the pod of ``hub`` (a node's ``shared``) that is handed
    the same ``msg``: a shared reader gives one message object to all its readers, and a conversion of it
    (``index_array_of``, ``states_of``) is a pure function of it.  The result is shared, so a caller must not
    change it (the nodes only read what they convert), and an error is raised again to each caller (each
    counts its own drop).  The message is held with its result, so its ``id`` cannot be reused while the
    result is kept.  Without a hub (one node per process) it is ``fn(msg, *args)``.  ``key`` names the result
    instead of ``fn`` and ``args`` (a closure made by each node, over what is the same for every node of the pod)."""
    if hub is None:
        return fn(msg, *args)
    memo = hub.conversions
    key = (id(msg), fn, args) if key is None else (id(msg), key)
    held = memo.get(key)
    if held is None or held[0] is not msg:
        try:
            held = (msg, fn(msg, *args), None)
        except Exception as exc:  # noqa: BLE001 - raised again to every caller below
            held = (msg, None, exc)
        memo[key] = held
        while len(memo) > ONCE_KEEP:
            memo.popitem(last=False)
    if held[2] is not None:
        raise held[2]
    return held[1]


def install(hub: Optional[SharedSubscriptions]) -> None:
    """Make ``hub`` the one the nodes created from now on in this process subscribe through."""
    global _CURRENT
    _CURRENT = hub


def current() -> Optional[SharedSubscriptions]:
    return _CURRENT
