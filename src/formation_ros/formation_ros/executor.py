"""A lean single-threaded executor for the formation nodes (``FORMATION_EXECUTOR=lean``, the default).

rclpy's ``SingleThreadedExecutor`` rebuilds its wait set at every wake-up (every entity of every
node gathered, filtered, entered in an ``ExitStack`` and added), then hands each ready entity out
of a generator as a ``Task`` wrapping a coroutine.  A formation node wakes several times per
lockstep step with a dozen subscriptions, so that machinery costs more than the callbacks.

:class:`LeanExecutor` does the same work with less: the wait set is rebuilt only when a node's
entities change (an agent re-subscribes at a reconfiguration); at a wake-up every ready
subscription is drained (taken until empty) and its callback called directly; timers, services
and guard conditions are handled as the stock executor does, without tasks.  It supports what
the formation nodes use: plain (not coroutine) callbacks, one thread, no callback groups beyond
the default.  It is the nodes' default; rclpy's executor stays the reference
(``FORMATION_EXECUTOR=single``; docs/design.md, "Speed", has the bench figures).
"""

from __future__ import annotations

from typing import Optional

from rclpy.exceptions import InvalidHandle
from rclpy.executors import ExternalShutdownException
from rclpy.impl.implementation_singleton import rclpy_implementation as _rclpy
from rclpy.subscription import Subscription
from rclpy.utilities import get_default_context, timeout_sec_to_nsec

_WITH_INFO = Subscription.CallbackType.WithMessageInfo


class LeanExecutor:
    """Spin nodes in the calling thread (the ``add_node``/``remove_node``/``spin_once`` subset of
    rclpy's executors)."""

    def __init__(self, context=None) -> None:
        self._context = context or get_default_context()
        self._nodes: list = []
        self._key: Optional[tuple] = None
        self._wait_set = None
        self._entities: tuple = ((), (), (), (), ())

    # -- nodes --------------------------------------------------------------------------------------
    def add_node(self, node) -> bool:
        if node in self._nodes:
            return False
        self._nodes.append(node)
        self._key = None
        return True

    def remove_node(self, node) -> None:
        if node in self._nodes:
            self._nodes.remove(node)
            self._key = None

    def get_nodes(self) -> list:
        return list(self._nodes)

    def shutdown(self, timeout_sec: Optional[float] = None) -> bool:
        self._nodes.clear()
        self._wait_set = None
        return True

    # -- the loop -----------------------------------------------------------------------------------
    def _gather(self) -> tuple:
        """The entities to wait on; the wait set is rebuilt only when they changed."""
        subs = [s for n in self._nodes for s in n.subscriptions]
        timers = [t for n in self._nodes for t in n.timers]
        services = [s for n in self._nodes for s in n.services]
        clients = [c for n in self._nodes for c in n.clients]
        guards = [g for n in self._nodes for g in n.guards]
        key = tuple(map(id, subs)), tuple(map(id, timers)), tuple(map(id, services)), tuple(map(id, clients)), \
            tuple(map(id, guards))
        if key != self._key:
            self._wait_set = _rclpy.WaitSet(len(subs), len(guards), len(timers), len(clients), len(services), 0,
                                            self._context.handle)
            self._entities = (subs, timers, services, clients, guards)
            self._key = key
        return self._entities

    def spin_once(self, timeout_sec: Optional[float] = None) -> None:
        """Wait up to ``timeout_sec`` (None: forever) and handle everything that is ready."""
        subs, timers, services, clients, guards = self._gather()
        ws = self._wait_set
        ws.clear_entities()
        for s in subs:
            ws.add_subscription(s.handle)
        for t in timers:
            ws.add_timer(t.handle)
        for s in services:
            ws.add_service(s.handle)
        for c in clients:
            ws.add_client(c.handle)
        for g in guards:
            ws.add_guard_condition(g.handle)
        ws.wait(timeout_sec_to_nsec(timeout_sec))
        if not self._context.ok():
            raise ExternalShutdownException()
        ready = ws.get_ready_entities("timer")
        for t in timers:
            if t.handle.pointer in ready:
                try:
                    if not t.handle.is_timer_ready():
                        continue
                    t.handle.call_timer()
                except InvalidHandle:
                    continue
                t.callback()
        ready = ws.get_ready_entities("subscription")
        for s in subs:
            if s.handle.pointer not in ready:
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
        ready = ws.get_ready_entities("service")
        for srv in services:
            if srv.handle.pointer in ready:
                try:
                    request, header = srv.handle.service_take_request(srv.srv_type.Request)
                except InvalidHandle:
                    continue
                if header is not None:
                    srv.send_response(srv.callback(request, srv.srv_type.Response()), header)
        ready = ws.get_ready_entities("client")
        for c in clients:
            if c.handle.pointer in ready:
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
        ready = ws.get_ready_entities("guard_condition")
        for g in guards:
            if g.handle.pointer in ready and g.callback is not None:
                g.callback()

    def spin(self) -> None:
        while self._context.ok():
            self.spin_once()

    def create_task(self, callback, *args, **kwargs):  # a Future's done callbacks ask for it
        raise NotImplementedError("the lean executor runs plain callbacks only")
