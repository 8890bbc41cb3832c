"""A lean single-threaded executor for the formation nodes (``FORMATION_EXECUTOR=lean``, the default).

rclpy's ``SingleThreadedExecutor`` rebuilds its wait set at every wake-up (every entity of every
node gathered, filtered, entered in an ``ExitStack`` and added), then hands each ready entity out
of a generator as a ``Task`` wrapping a coroutine.  A formation node wakes several times per
lockstep step with a dozen subscriptions, so that machinery costs more than the callbacks.

:class:`LeanExecutor` does the same work with less: the wait set is rebuilt only when a node's
entities change (an agent re-subscribes at a reconfiguration); at a wake-up only the entities that
are ready are visited (looked up by their pointer), every ready subscription is drained (taken
until empty) and its callback called directly; timers, services, guard conditions and waitables
(the QoS event handlers: the simulator follows its participants' liveliness) are handled as the
stock executor does, without tasks.  Services and waitables are polled apart, without waiting, every
:data:`SLOW_POLL_S` at most (:func:`slow_poll_s`: less often in a process of many services): no step
waits on them, and they were most of every wait set (a pod of 50 UAVs has about 750 services, the 7
that rclpy gives each of its 100 nodes for its parameters and type descriptions and the monitors'
``leave``, against about 250 subscriptions).  It supports what
the formation nodes use: plain (not coroutine) callbacks, one thread, no callback groups beyond the
default.  It is the nodes' default; rclpy's executor stays the reference
(``FORMATION_EXECUTOR=single``; docs/design.md, "Speed", has the bench figures).
"""

from __future__ import annotations

import time
from typing import Optional

from rclpy.exceptions import InvalidHandle
from rclpy.executors import ExternalShutdownException
from rclpy.impl.implementation_singleton import rclpy_implementation as _rclpy
from rclpy.subscription import Subscription
from rclpy.utilities import get_default_context, timeout_sec_to_nsec
from rclpy.waitable import NumberOfEntities

_WITH_INFO = Subscription.CallbackType.WithMessageInfo
#: how often the services and the QoS event handlers are polled at most [s] (LeanExecutor.spin_once): a
#: parameter request or a liveliness change waits that long at most
SLOW_POLL_S = 0.2
#: a process with more services than this polls them less often, in proportion, up to :data:`SLOW_POLL_MAX_S`: a
#: pod of a 100-UAV flight (about 650 services and 400 event handlers, one poll about 3 ms) polled 5 times a second
SLOW_POLL_SERVICES = 150
SLOW_POLL_MAX_S = 1.0


def slow_poll_s(n_services: int) -> float:
    """How often services and QoS event handlers are polled in a process with ``n_services`` services [s]."""
    return min(SLOW_POLL_MAX_S, max(SLOW_POLL_S, SLOW_POLL_S * n_services / SLOW_POLL_SERVICES))


def _run(coroutine) -> None:
    """Run a waitable's ``execute`` coroutine to its end (a QoS event handler awaits a plain callback,
    so it never suspends)."""
    try:
        coroutine.send(None)
    except StopIteration:
        return
    coroutine.close()
    raise RuntimeError("a waitable's execute() suspended; the lean executor runs plain callbacks only")


class LeanExecutor:
    """Spin nodes in the calling thread (the ``add_node``/``remove_node``/``spin_once`` subset of
    rclpy's executors)."""

    def __init__(self, context=None) -> None:
        self._context = context or get_default_context()
        self._nodes: list = []
        self._key: Optional[tuple] = None
        self._wait_set = None
        self._slow_set = None
        self._slow_due = 0.0
        self._entities: tuple = ((), (), (), (), (), ())
        self._versions: Optional[tuple] = None
        self._counter: Optional[list] = None
        self._handles: tuple = ((), (), (), (), ())
        self._at: tuple = ({}, {}, {}, {}, {})

    # -- nodes --------------------------------------------------------------------------------------
    def add_node(self, node) -> bool:
        if node in self._nodes:
            return False
        self._nodes.append(node)
        self._nodes_changed()
        return True

    def remove_node(self, node) -> None:
        if node in self._nodes:
            self._nodes.remove(node)
            self._nodes_changed()

    def _nodes_changed(self) -> None:
        self._key = self._versions = None
        # formation_ros.node.FormationNode.entity_changes, when every node counts in it
        counters = {id(getattr(n, "entity_changes", None)): getattr(n, "entity_changes", None) for n in self._nodes}
        self._counter = next(iter(counters.values())) if len(counters) == 1 else None

    def get_nodes(self) -> list:
        return list(self._nodes)

    def shutdown(self, timeout_sec: Optional[float] = None) -> bool:
        self._nodes.clear()
        self._wait_set = self._slow_set = None
        return True

    # -- the loop -----------------------------------------------------------------------------------
    def _gather(self) -> tuple:
        """The entities to wait on; the wait set is rebuilt only when they changed.  A node that counts
        its entity changes (``entities_version``, as :class:`formation_ros.node.FormationNode` does) is
        not walked at every wake-up: an unchanged count means unchanged entities; when every node counts them in
        one process-wide counter too (``entity_changes``), only that one is read."""
        counter = self._counter
        if counter is not None:  # every node counts its changes in one process-wide counter: one number to read
            versions = (len(self._nodes), counter[0])
        else:
            versions = tuple(getattr(n, "entities_version", None) for n in self._nodes)
        if versions == self._versions and None not in versions:
            return self._entities
        self._versions = versions
        subs = [s for n in self._nodes for s in n.subscriptions]
        timers = [t for n in self._nodes for t in n.timers]
        services = [s for n in self._nodes for s in n.services]
        clients = [c for n in self._nodes for c in n.clients]
        guards = [g for n in self._nodes for g in n.guards]
        waitables = [w for n in self._nodes for w in n.waitables]
        key = tuple(map(id, subs)), tuple(map(id, timers)), tuple(map(id, services)), tuple(map(id, clients)), \
            tuple(map(id, guards)), tuple(map(id, waitables))
        if key != self._key:
            extra = NumberOfEntities()
            for w in waitables:
                extra += w.get_num_entities()
            self._wait_set = _rclpy.WaitSet(len(subs), len(guards), len(timers), len(clients), 0, 0,
                                            self._context.handle)
            self._slow_set = _rclpy.WaitSet(
                extra.num_subscriptions, extra.num_guard_conditions, extra.num_timers, extra.num_clients,
                len(services) + extra.num_services, extra.num_events, self._context.handle) \
                if services or waitables else None
            self._entities = (subs, timers, services, clients, guards, waitables)
            # a wake-up looks up what is ready by its pointer, not by walking every entity: a pod of
            # 50 UAVs has about 1,200 of them, and a handful are ready at each wake-up
            groups = (subs, timers, services, clients, guards)
            self._handles = tuple(tuple(e.handle for e in group) for group in groups)
            self._at = tuple({e.handle.pointer: e for e in group} for group in groups)
            self._key = key
        return self._entities

    def spin_once(self, timeout_sec: Optional[float] = None) -> None:
        """Wait up to ``timeout_sec`` (None: forever; with services or waitables, until the next poll at
        most) and handle everything that is ready.

        The services and the waitables are not in the wait: they are polled, without waiting, at most
        every :func:`slow_poll_s` (and the wait lasts no longer than the next poll).  In every wait they
        cost more than the callbacks: the simulator wakes at every answer, 60 times a step at 50 UAVs,
        and walked its 200 liveliness handlers each time."""
        _subs, _timers, services, _clients, _guards, waitables = self._gather()
        if services or waitables:
            now = time.monotonic()
            if now >= self._slow_due:
                self._slow_due = now + slow_poll_s(len(services))
                self._poll_slow(waitables)
                self._gather()  # a service's or a handler's callback may have made or destroyed entities
            cap = max(0.0, self._slow_due - now)
            timeout_sec = cap if timeout_sec is None or timeout_sec < 0 else min(timeout_sec, cap)
        sub_h, timer_h, _service_h, client_h, guard_h = self._handles
        if not (sub_h or timer_h or client_h or guard_h):  # rcl refuses to wait on an empty set
            if timeout_sec is None or timeout_sec < 0:
                raise RuntimeError("the lean executor has nothing to wait on (no subscription, timer, client, "
                                   "guard condition, service or QoS event handler)")
            time.sleep(timeout_sec)
            return
        sub_at, timer_at, _service_at, client_at, guard_at = self._at
        ws = self._wait_set
        ws.clear_entities()
        for h in sub_h:
            ws.add_subscription(h)
        for h in timer_h:
            ws.add_timer(h)
        for h in client_h:
            ws.add_client(h)
        for h in guard_h:
            ws.add_guard_condition(h)
        ws.wait(timeout_sec_to_nsec(timeout_sec))
        if not self._context.ok():
            raise ExternalShutdownException()
        # each kind in the order it was added (the nodes' order), as before
        for pointer in ws.get_ready_entities("timer"):
            t = timer_at.get(pointer)
            if t is None:
                continue
            try:
                if not t.handle.is_timer_ready():
                    continue
                t.handle.call_timer()
            except InvalidHandle:
                continue
            t.callback()
        for pointer in ws.get_ready_entities("subscription"):
            s = sub_at.get(pointer)
            if s is None:
                continue
            while True:  # drain it: every sample it holds now, one wake-up
                try:
                    taken = s.handle.take_message(s.msg_type, s.raw)
                except (InvalidHandle, _rclpy.RCLError):  # destroyed by an earlier callback of this wake-up
                    break
                if taken is None:
                    break
                if s._callback_type is _WITH_INFO:
                    s.callback(*taken)
                else:
                    s.callback(taken[0])
        for pointer in ws.get_ready_entities("client"):
            c = client_at.get(pointer)
            if c is None:
                continue
            try:
                header, response = c.handle.take_response(c.srv_type.Response)
            except InvalidHandle:
                continue
            if header is not None:
                try:
                    future = c.get_pending_request(header.request_id.sequence_number)
                except KeyError:
                    continue
                future._set_executor(self)
                future.set_result(response)
        for pointer in ws.get_ready_entities("guard_condition"):
            g = guard_at.get(pointer)
            if g is not None and g.callback is not None:
                g.callback()

    def _poll_slow(self, waitables: list) -> None:
        """The services and the QoS event handlers that are ready now, handled.  An event handler's status
        must be taken, or the middleware reports it again at every poll."""
        es = self._slow_set
        es.clear_entities()
        for h in self._handles[2]:
            es.add_service(h)
        for w in waitables:
            w.add_to_wait_set(es)
        es.wait(0)
        if not self._context.ok():
            raise ExternalShutdownException()
        service_at = self._at[2]
        for pointer in es.get_ready_entities("service"):
            srv = service_at.get(pointer)
            if srv is None:
                continue
            while True:  # every request it holds now
                try:
                    request, header = srv.handle.service_take_request(srv.srv_type.Request)
                except InvalidHandle:
                    break
                if header is None:
                    break
                srv.send_response(srv.callback(request, srv.srv_type.Response()), header)
        for w in waitables:
            if w.is_ready(es):
                _run(w.execute(w.take_data()))

    def spin(self) -> None:
        while self._context.ok():
            self.spin_once()

    def create_task(self, callback, *args, **kwargs):  # a Future's done callbacks ask for it
        raise NotImplementedError("the lean executor runs plain callbacks only")
