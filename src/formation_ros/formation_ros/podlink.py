"""One message per pod and step each way: the pod transport (``formation_pod --transport pod``).

With the per-UAV transport every agent publishes ``/uavN/cmd_vel`` and every monitor ``/uavN/fdi/index``
at every step, and every one of those samples is a DDS delivery, a wake-up and a Python message in each
process that reads it: at 100 UAVs in two pods about 1,660 callbacks a step, more than the 50 ms control
period on 2 cores with nothing computed (docs/design.md, "Speed: the levers").  :class:`PodLink` keeps the
nodes as they are, each with its name, parameters, services, logs and health, and moves only the two
step streams:

- a node's publisher of its own ``cmd_vel`` or ``fdi/index`` is a :class:`LinkPublisher`: the sample is
  handed, as the value published, to the pod's nodes that read that topic (an index array as the core's
  :class:`~formation_core.fdi.indices.IndexArray`, a command as a :class:`formation_ros.conversions.Command`,
  which no reader has to convert), and sent out with the pod's other samples of the same wake-up: the index
  arrays as one flat ``formation_msgs/PodIndices`` on ``/pods/<pod>/fdi/index`` (a few dozen fields whatever
  the number of arrays: a nested message of 50 arrays cost 3 ms to read), then the commands, with the monitors
  and steps of those arrays, as one flat ``formation_msgs/PodAnswers`` on ``/pods/<pod>/answers`` (what
  ``sim_world`` reads: it needs to know that a monitor answered its step, not the array, and taking 50 arrays a
  step as Python objects cost it more than the rest of its step; 50 nested ``TwistStamped`` cost it about
  1 ms to read);
- a node's subscription to a ``/uavN/cmd_vel`` or ``/uavN/fdi/index`` is a :class:`LinkSubscription`: it is
  given the samples of the pod's own nodes and each array of the other pods' ``PodIndices`` whose owner it
  names, an array as an ``IndexArray`` (``FormationNode.index_arrays_sub``; a plain ``sub`` is given the
  ``FdiIndexArray`` or ``TwistStamped`` it asked for) (``sim_world`` reads the pods' messages itself);
- the agents read their neighbours' states from the positioning broadcast (``uav_agent.node``), which
  carries the very values of the ``/uavN/odom`` of that step.

A message may be posted unfilled and filled in before the pod takes it (:meth:`PodLink.before_send`): a pod's
agents in lockstep post their commands so and the pod computes them all in one call (``uav_agent.node.CommandBatch``).

Delivery inside the pod is deferred to the pod's guard condition, so a callback never runs inside another
node's publish (a monitor's step would otherwise start inside its peer's); in lockstep the order of
deliveries changes nothing (each rule waits for its inputs of a step), so the flight equals ``sim`` as the
per-UAV transport does.  What a user gives up: ``ros2 topic echo /uav3/cmd_vel`` shows nothing in such a
flight; ``/pods/<pod>/answers`` carries the same samples, and the bag's flight record reads either.
"""

from __future__ import annotations

from collections import deque
from typing import Callable, Optional, Sequence

from formation_core.errors import BadMessage
from formation_msgs.msg import PodAnswers, PodIndices
from formation_ros import conversions as cv
from formation_ros import names, qos

#: the relative topics of a UAV that the pod transport carries in its pod's messages
BATCHED = (names.CMD_VEL, names.FDI_INDEX)


def batched_uav(topic: str) -> Optional[int]:
    """The UAV of ``/uavN/cmd_vel`` or ``/uavN/fdi/index`` (absolute), or None for any other topic."""
    head, _, rel = topic.strip("/").partition("/")
    if rel not in BATCHED:
        return None
    try:
        return names.uav_of_namespace(head)
    except ValueError:
        return None


class LinkPublisher:
    """A node's publisher of its own ``cmd_vel`` or ``fdi/index`` in a pod with the pod transport; ``convert``
    makes what the node publishes into what the pod carries (an ``FdiIndexArray`` into its ``IndexArray``)."""

    def __init__(self, link: "PodLink", topic: str, convert: Optional[Callable] = None):
        self.link, self.topic_name, self.convert = link, topic, convert

    def publish(self, msg) -> None:
        self.link.post(self.topic_name, msg if self.convert is None else self.convert(msg))

    def get_subscription_count(self) -> int:
        """The pod's readers of the topic, and one for the pod's message when anything outside reads it."""
        own = len(self.link.readers.get(self.topic_name, ()))
        pub = self.link.cmd_pub if self.topic_name.endswith(names.CMD_VEL) else self.link.index_pub
        return own + (1 if pub.get_subscription_count() > 0 else 0)


class LinkSubscription:
    """A node's subscription to a ``/uavN/cmd_vel`` or ``/uavN/fdi/index`` in a pod with the pod transport."""

    def __init__(self, link: "PodLink", topic: str, callback: Callable):
        self.link, self.topic_name, self.callback = link, topic, callback

    def get_publisher_count(self) -> int:
        """1 when a node of the pod writes the topic; else the writers of the other pods' messages
        (the fewest of any pod: every other pod must be there)."""
        if self.topic_name in self.link.writers:
            return 1
        counts = [s.get_publisher_count() for s in self.link.peer_subs]
        return min(counts) if counts else 0


class PodLink:
    """The pod transport of one pod process (see the module).

    Parameters
    ----------
    pod : this pod's name (``pod1``: its messages are ``/pods/pod1/answers`` and ``/pods/pod1/fdi/index``)
    peers : every pod of the flight (this one may be among them); the others' ``PodIndices`` are read
    node : the pod's own node, ``/pods/<pod>`` (a :class:`formation_ros.node.FormationNode`): it owns the
        pod's two writers, its readers of the other pods, and the guard condition of the deliveries
    """

    def __init__(self, pod: str, peers: Sequence[str], node):
        self.pod, self.node = pod, node
        self.peers = tuple(p for p in peers if p != pod)
        self.readers: dict[str, list[LinkSubscription]] = {}
        self.writers: set[str] = set()  # the per-UAV topics a node of this pod writes
        self.queue: deque = deque()
        self._triggered = False
        self.cmd_pub = node.pub(PodAnswers, names.pod_answers_topic(pod), qos.STREAM)
        self.index_pub = node.pub(PodIndices, names.pod_index_topic(pod), qos.STREAM)
        self.guard = node.create_guard_condition(self.flush)
        self.peer_subs = [node.sub(PodIndices, names.pod_index_topic(p), lambda m, p=p: self.on_peer(p, m),
                                   qos.STREAM) for p in self.peers]
        self._depth = 0  # > 0 while the pod delivers a batch
        self._pending: dict[Callable, None] = {}  # what the nodes asked to run once the batch is delivered
        self._after: dict[Callable, None] = {}  # ... and once it is sent (after_flush)
        self._before: dict[Callable, None] = {}  # ... before what they posted is taken (before_send)
        #: helpers the nodes of the pod share, by name (uav_agent.node.command_batch)
        self.helpers: dict[str, object] = {}
        self._cmds, self._arrays = PodAnswers(), PodIndices()  # filled anew at each send
        self.sent = {"commands": 0, "arrays": 0, "messages": 0}
        self.owner_pod: dict[int, str] = {}  # a monitor of another pod -> the pod its arrays came from

    # -- the nodes' side ------------------------------------------------------------------------------
    def publisher(self, topic: str, convert: Optional[Callable] = None) -> LinkPublisher:
        """A node's publisher of ``topic``: a ``cmd_vel`` carries :class:`formation_ros.conversions.Command`
        values, an ``fdi/index`` the core's ``IndexArray`` values (``convert`` makes them of what the node
        publishes)."""
        self.writers.add(topic)
        return LinkPublisher(self, topic, convert)

    def subscribe(self, topic: str, callback: Callable) -> LinkSubscription:
        sub = LinkSubscription(self, topic, callback)
        self.readers.setdefault(topic, []).append(sub)
        return sub

    def unsubscribe(self, sub: LinkSubscription) -> bool:
        readers = self.readers.get(sub.topic_name, [])
        if sub not in readers:
            return False
        readers.remove(sub)
        return True

    def post(self, topic: str, msg) -> None:
        """A node published ``msg`` on ``topic``: delivered and sent at the pod's next wake-up."""
        self.queue.append((topic, msg))
        if not self._triggered:
            self._triggered = True
            self.guard.trigger()

    def settle(self, fn: Callable[[], None]) -> None:
        """Run ``fn`` once the batch being delivered is (at once outside a batch): a monitor hears a dozen arrays
        in one batch and tries its step once, not after each."""
        if self._depth:
            self._pending[fn] = None
        else:
            fn()

    def after_flush(self, fn: Callable[[], None]) -> None:
        """Run ``fn`` once the pod has sent what its nodes published (the end of the next :meth:`flush`): work
        the lockstep answers do not wait for, such as a monitor's ranging solve
        (formation_core.fdi.monitor.MonitorCore.settle_ranging), done while the simulator integrates."""
        self._after[fn] = None
        if not self._triggered:
            self._triggered = True
            self.guard.trigger()

    def before_send(self, fn: Callable[[], None]) -> None:
        """Run ``fn`` before the pod next takes what its nodes posted: it may fill in messages posted unfilled,
        such as the agents' lockstep commands, computed together (uav_agent.node.CommandBatch)."""
        self._before[fn] = None

    def _run_before(self) -> None:
        while self._before:
            before, self._before = self._before, {}
            for fn in before:
                fn()

    def _run_pending(self) -> None:
        while self._pending:
            fns = list(self._pending)
            self._pending.clear()
            for fn in fns:
                fn()

    def carrier(self, uav: int) -> str:
        """The topic that carries monitor ``uav``'s index arrays in this flight: its pod's ``PodIndices`` (this
        pod's for its own monitors; for another's, the pod it was last heard from, else every pod's)."""
        if names.fdi_index_topic(uav) in self.writers:
            return names.pod_index_topic(self.pod)
        pod = self.owner_pod.get(uav)
        return names.pod_index_topic(pod) if pod is not None else names.pod_index_topic("*")

    # -- delivery -----------------------------------------------------------------------------------------
    def deliver(self, topic: str, msg) -> None:
        readers = self.readers.get(topic)
        if readers:
            for sub in list(readers):  # a callback may unsubscribe a reader
                if sub in readers:
                    sub.callback(msg)

    def flush(self) -> None:
        """Deliver what the pod's nodes published to the pod's readers (what they publish meanwhile too), then
        send it out: one ``PodIndices`` (when a monitor published) and one ``PodAnswers``; then run what the
        nodes asked to run after it (:meth:`after_flush`)."""
        self._send()
        while self._after:
            after, self._after = self._after, {}
            for fn in after:
                fn()

    def _send(self) -> None:
        commands, arrays = [], []
        self._depth += 1
        try:
            while self.queue or self._pending:
                while self.queue:
                    if self._before:
                        self._run_before()
                    topic, msg = self.queue.popleft()
                    if topic.endswith(names.CMD_VEL):  # a Command
                        commands.append(msg)
                    else:  # an IndexArray
                        arrays.append(msg)
                    self.deliver(topic, msg)
                self._run_pending()
        finally:
            self._depth -= 1
        self._triggered = False  # what a delivery posted is in the lists above
        if not commands and not arrays:
            return
        answers = cv.pod_answers_msg(self.pod, commands, arrays, self._cmds)  # stamped the newest of them all
        if arrays:  # the arrays first: a monitor answered once its array is out
            msg = cv.pod_indices_msg(self.pod, arrays, self._arrays)
            cv.set_stamp_ns(msg.header.stamp, cv.stamp_ns(answers.header.stamp))  # a copy: each keeps its own
            self.index_pub.publish(msg)
        self.cmd_pub.publish(answers)
        self.sent["messages"] += 1 + bool(arrays)
        self.sent["commands"] += len(commands)
        self.sent["arrays"] += len(arrays)

    def on_peer(self, pod: str, msg: PodIndices) -> None:
        """Another pod's index arrays: each, as an ``IndexArray``, to the pod's readers of its owner's
        ``fdi/index``; a malformed message is dropped and counted whole (``dropped_pod_indices``), and an array
        that claims a monitor of this pod alone (``dropped_pod_array``: that monitor's arrays are the ones it
        made)."""
        try:
            values = cv.pod_indices_of(msg)
        except BadMessage as exc:
            self.node.health.drop("pod_indices", f"{names.pod_index_topic(pod)}: {exc}")
            return
        self._depth += 1
        try:
            for arr in values:
                topic = names.fdi_index_topic(arr.owner)
                if topic in self.writers:
                    self.node.health.drop("pod_array", f"{names.pod_index_topic(pod)}: an array of monitor "
                                                       f"{arr.owner}, which runs in this pod")
                    continue
                self.owner_pod[arr.owner] = pod
                self.deliver(topic, arr)
            self._run_pending()
        finally:
            self._depth -= 1


_CURRENT: Optional[PodLink] = None


def install(link: Optional[PodLink]) -> None:
    """Make ``link`` the pod transport of the nodes created from now on in this process."""
    global _CURRENT
    _CURRENT = link


def current() -> Optional[PodLink]:
    return _CURRENT
