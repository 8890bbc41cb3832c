"""The QoS profiles of the system, as named constants, and the one rule for a QoS that matches
the publishers already on a topic (what the recorder, ``topic echo`` and ``bag play`` use).

- :data:`STREAM` (odometry, commands, indices): reliable, keep last :data:`STREAM_DEPTH`,
  transient local, so a subscription made at a reconfiguration still receives the current step's
  sample; liveliness automatic with a lease of :data:`LIVELINESS_LEASE_S`, so a reader learns
  within that lease that a writer's process is gone (the DDS participant asserts it from its own
  thread, so a busy Python node normally stays alive).  The history is short because a new reader
  is sent all of it at once (docs/design.md, "Streams are transient local").
- :data:`RESUBSCRIBE` (the odometry an agent subscribes to): :data:`STREAM` with keep last 10 on
  the reader, so a new subscription takes the current step's sample, not one Python callback per
  sample of the writer's history.
- :data:`LATCHED` (adjacency): reliable, transient local, keep last 10: a late joiner gets the latest rows,
  and an agent slow to take a row still finds it when its monitor changes epoch at two successive steps
  (an isolation, then the removal it hears of the next step: fdi.local).
- :data:`EVENTS` (ready, dead, fault events, failure reports): reliable, transient local, keep
  last 100 on the writer, so a late reader still gets each publisher's one-off messages.
- :data:`EVENTS_IN`: what every reader of an :data:`EVENTS` topic subscribes with: the same, but keep
  all.  A reader's keep-last depth bounds its history across *all* the topic's writers, not per
  writer: at 100 UAVs the 200 nodes' ``/lockstep/ready`` samples came in one burst, the simulator's
  reader of depth 100 kept the last 100 it had not yet taken and dropped the others, and the
  simulator waited its whole start timeout (603 s) for two nodes that had announced themselves.
- :data:`CLOCK`: best effort, keep last 1, as rclpy's time source subscribes.
- :data:`STATUS` (``/diagnostics``, markers): the ROS default, keep last 10.
"""

from __future__ import annotations

from typing import Iterable, Optional

from rclpy.duration import Duration
from rclpy.qos import DurabilityPolicy, HistoryPolicy, LivelinessPolicy, QoSProfile, ReliabilityPolicy

LIVELINESS_LEASE_S = 2.0  #: the stream writers' liveliness lease [s] (asserted by DDS, not by Python)
STREAM_DEPTH = 100        #: the stream writers' history (5 s of a 20 Hz stream)
#: how long a look for another flight on a domain lasts [s]: Fast DDS repeats a participant's
#: announcement every 3 s after its first burst, so a shorter look can miss a flight (2 s did, in
#: ``fly`` once and in ``sim_world`` once, on a loaded machine)
DISCOVERY_S = 4.0


def _stream(depth: int) -> QoSProfile:
    return QoSProfile(depth=depth, history=HistoryPolicy.KEEP_LAST, reliability=ReliabilityPolicy.RELIABLE,
                      durability=DurabilityPolicy.TRANSIENT_LOCAL, liveliness=LivelinessPolicy.AUTOMATIC,
                      liveliness_lease_duration=Duration(seconds=LIVELINESS_LEASE_S))


STREAM = _stream(STREAM_DEPTH)
RESUBSCRIBE = _stream(10)
LATCHED = QoSProfile(depth=10, history=HistoryPolicy.KEEP_LAST, reliability=ReliabilityPolicy.RELIABLE,
                     durability=DurabilityPolicy.TRANSIENT_LOCAL)
EVENTS = QoSProfile(depth=100, history=HistoryPolicy.KEEP_LAST, reliability=ReliabilityPolicy.RELIABLE,
                    durability=DurabilityPolicy.TRANSIENT_LOCAL)
EVENTS_IN = QoSProfile(history=HistoryPolicy.KEEP_ALL, reliability=ReliabilityPolicy.RELIABLE,
                       durability=DurabilityPolicy.TRANSIENT_LOCAL)
CLOCK = QoSProfile(depth=1, history=HistoryPolicy.KEEP_LAST, reliability=ReliabilityPolicy.BEST_EFFORT,
                   durability=DurabilityPolicy.VOLATILE)
STATUS = QoSProfile(depth=10, history=HistoryPolicy.KEEP_LAST, reliability=ReliabilityPolicy.RELIABLE,
                    durability=DurabilityPolicy.VOLATILE)


def _policy_name(policy) -> str:
    """``RELIABLE``, ``BEST_EFFORT``, ``TRANSIENT_LOCAL``...: rclpy's and rosbags' enums alike."""
    return getattr(policy, "name", str(policy)).upper()


def compatible(offered: Iterable, depth: int, reliability: Optional[str] = None,
               durability: Optional[str] = None) -> QoSProfile:
    """A QoS that matches every profile in ``offered``, with keep last ``depth``.

    The rule ``ros2 topic echo``, ``ros2 bag record`` and ``ros2 bag play`` follow: reliable unless
    some publisher is best effort (a reliable reader never matches a best-effort writer, such as a
    simulator's ``/clock``); transient local when every publisher is (latched topics: a late reader
    still gets the last messages), else volatile (a transient-local reader would not match a
    volatile writer).  ``offered`` holds rclpy ``QoSProfile``s (from the graph) or the rosbags
    ``Qos`` of a bag's metadata.  ``reliability`` (``reliable``/``best_effort``) and ``durability``
    (``volatile``/``transient_local``) override the rule.
    """
    offered = list(offered)
    if reliability is None:
        best_effort = any(_policy_name(q.reliability) == "BEST_EFFORT" for q in offered)
        rel = ReliabilityPolicy.BEST_EFFORT if best_effort else ReliabilityPolicy.RELIABLE
    else:
        rel = ReliabilityPolicy[reliability.replace("-", "_").upper()]
    if durability is None:
        transient = bool(offered) and all(_policy_name(q.durability) == "TRANSIENT_LOCAL" for q in offered)
        dur = DurabilityPolicy.TRANSIENT_LOCAL if transient else DurabilityPolicy.VOLATILE
    else:
        dur = DurabilityPolicy[durability.replace("-", "_").upper()]
    return QoSProfile(history=HistoryPolicy.KEEP_LAST, depth=depth, reliability=rel, durability=dur)
