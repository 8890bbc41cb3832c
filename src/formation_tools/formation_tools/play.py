"""``scripts/formation bag play``: republish a rosbag2 bag's recorded bytes with the recorded timing and QoS.

What ``ros2 bag play`` does, built on ``rosbags`` (reading) and rclpy (publishing the serialized
bytes as they are): ``--rate``, ``--topics``, ``--start-offset``, ``--loop``, ``--delay`` and
``--clock`` (``/clock`` from the bag's time, so nodes with ``use_sim_time`` run against the
recording).
"""

from __future__ import annotations

import time
from pathlib import Path
from typing import Optional, Sequence

from formation_tools.bag import _import_msg_class

CLOCK_PERIOD_S = 0.025  #: /clock at 40 Hz of playback time, as ros2 bag play --clock


def _publisher_qos(offered):
    """The QoS the recording's publishers offered (reliable and transient local if they all were)."""
    from rclpy.qos import DurabilityPolicy, HistoryPolicy, QoSProfile, ReliabilityPolicy

    reliable = all(getattr(q.reliability, "name", "") != "BEST_EFFORT" for q in offered)
    transient = bool(offered) and all(getattr(q.durability, "name", "") == "TRANSIENT_LOCAL" for q in offered)
    return QoSProfile(history=HistoryPolicy.KEEP_LAST, depth=1000,
                      reliability=ReliabilityPolicy.RELIABLE if reliable else ReliabilityPolicy.BEST_EFFORT,
                      durability=DurabilityPolicy.TRANSIENT_LOCAL if transient else DurabilityPolicy.VOLATILE)


def play(bag_dir: Path, rate: float = 1.0, topics: Optional[Sequence[str]] = None, start_offset_s: float = 0.0,
         loop: bool = False, clock: bool = False, delay_s: float = 0.0) -> int:
    """Play ``bag_dir``; returns an exit code (0 at the end or on Ctrl-C)."""
    import rclpy
    from rclpy.context import Context
    from rclpy.node import Node
    from rosbags.rosbag2 import Reader
    from rosgraph_msgs.msg import Clock

    if rate <= 0:
        raise ValueError(f"--rate: got {rate}; allowed: a number > 0")
    ctx = Context()
    rclpy.init(context=ctx)
    node = Node("bag_player", context=ctx)
    played = 0
    try:
        with Reader(Path(bag_dir)) as reader:
            conns = [c for c in reader.connections if topics is None or c.topic in set(topics)]
            missing = sorted(set(topics or ()) - {c.topic for c in conns})
            if missing:
                print(f"bag play: topics not in the bag: {missing}")
                return 2
            pubs = {}
            for c in conns:
                if c.topic not in pubs:
                    pubs[c.topic] = node.create_publisher(_import_msg_class(c.msgtype), c.topic,
                                                          _publisher_qos(c.ext.offered_qos_profiles))
            clock_pub = node.create_publisher(Clock, "/clock", 10) if clock else None
            start_ns = reader.start_time + int(start_offset_s * 1e9)
            print(f"bag play: {len(conns)} topics from {bag_dir} at rate {rate:g}")
            while True:
                time.sleep(delay_s)
                wall0 = time.monotonic()
                last_clock = -1.0
                for conn, t_ns, raw in reader.messages(connections=conns):
                    if t_ns < start_ns:
                        continue
                    due = wall0 + (t_ns - start_ns) / 1e9 / rate
                    while (now := time.monotonic()) < due:
                        time.sleep(min(due - now, 0.01))
                    if clock_pub is not None and now - last_clock >= CLOCK_PERIOD_S:
                        msg = Clock()
                        msg.clock.sec, msg.clock.nanosec = divmod(t_ns, 1_000_000_000)
                        clock_pub.publish(msg)
                        last_clock = now
                    pubs[conn.topic].publish(bytes(raw))
                    played += 1
                if not loop:
                    break
        print(f"bag play: {played} messages played")
        return 0
    except KeyboardInterrupt:
        print(f"bag play: interrupted after {played} messages")
        return 0
    finally:
        node.destroy_node()
        rclpy.try_shutdown(context=ctx)
