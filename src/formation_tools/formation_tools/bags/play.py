"""``scripts/formation bag play``: republish a rosbag2 bag's recorded bytes with the recorded timing and QoS.

What ``ros2 bag play`` does, built on the project's bag reader (:mod:`formation_tools.bags.read`)
and rclpy (publishing the serialized bytes as they are): ``--rate``, ``--topics``,
``--start-offset``, ``--loop``, ``--delay``, ``--clock`` (``/clock`` from the bag's time, so
nodes with ``use_sim_time`` run against the recording) and ``--wait-for-all-acked MS`` (before it
exits, wait until every reliable subscriber acknowledged every played message: without it the
last samples still in flight when the player's writers are destroyed can be lost).
"""

from __future__ import annotations

import sys
import time
from pathlib import Path
from typing import Optional, Sequence

import rclpy
from rclpy.context import Context
from rclpy.node import Node
from rosgraph_msgs.msg import Clock

from formation_core.errors import ConfigError
from formation_ros import conversions as cv
from formation_ros import names
from formation_ros.qos import compatible
from formation_tools.bags.qos import SUBSCRIPTION_DEPTH
from formation_tools.bags.read import open_reader
from formation_tools.wording import plural

CLOCK_PERIOD_S = 0.025  #: /clock at 40 Hz of playback time, as ros2 bag play --clock
PROGRESS_PERIOD_S = 5.0  #: a progress line every this many wall seconds (off a terminal; on one it is redrawn)


def progress_line(bag_s: float, total_s: float, played: int, rate: float) -> str:
    """``bag play: 12.5 / 220.0 s of the bag (6 %), 1520 messages, rate 1``."""
    pct = 100.0 * bag_s / total_s if total_s > 0 else 100.0
    return (f"bag play: {bag_s:.1f} / {total_s:.1f} s of the bag ({pct:.0f} %), {plural(played, 'message')}, "
            f"rate {rate:g}")


def _wait_for_all_acked(pubs: dict, timeout_ms: int) -> None:
    """As ``ros2 bag play --wait-for-all-acked``: up to ``timeout_ms`` in all (0: no limit)."""
    from rclpy.duration import Duration

    end = time.monotonic() + timeout_ms / 1e3
    unacked = []
    for topic, pub in pubs.items():
        left = -1.0 if timeout_ms == 0 else max(end - time.monotonic(), 0.0)
        if not pub.wait_for_all_acked(Duration(seconds=left)):
            unacked.append(topic)
    if unacked:
        print(f"bag play: not every subscriber acknowledged the last messages within {timeout_ms} ms on "
              f"{', '.join(unacked)}")


def play(bag_dir: Path, rate: float = 1.0, topics: Optional[Sequence[str]] = None, start_offset_s: float = 0.0,
         loop: bool = False, clock: bool = False, delay_s: float = 0.0,
         wait_for_all_acked_ms: Optional[int] = None) -> int:
    """Play ``bag_dir``; returns an exit code (0 at the end or on Ctrl-C)."""
    if rate <= 0:
        raise ValueError(f"--rate: got {rate}; allowed: a number > 0")
    with open_reader(Path(bag_dir)) as reader:
        # before joining the domain: an offset past the end plays nothing, a topic not in the bag nothing of it
        length_s = max(reader.end_time_ns - reader.start_time_ns, 0) / 1e9  # rosbags: start > end when empty
        if start_offset_s > length_s:  # (with --loop it spun a core for ever)
            raise ConfigError(f"--start-offset: got {start_offset_s:g} s; allowed: at most the bag's length, "
                              f"{length_s:.2f} s (nothing would play)")
        conns = reader.connections_of(topics)
        missing = sorted(set(topics or ()) - {c.topic for c in conns})
        if missing:
            print(f"bag play: topics not in the bag: {missing}")
            return 2
        ctx = Context()
        node = None
        played = 0
        try:
            rclpy.init(context=ctx)
            node = Node("bag_player", context=ctx)
            pubs = {}
            for c in conns:
                if c.topic not in pubs:  # the QoS the recording's publishers offered
                    pubs[c.topic] = node.create_publisher(cv.message_class(c.msgtype), c.topic,
                                                          compatible(c.ext.offered_qos_profiles, SUBSCRIPTION_DEPTH))
            clock_pub = node.create_publisher(Clock, names.CLOCK, 10) if clock else None
            start_ns = reader.start_time_ns + int(start_offset_s * 1e9)
            topic_count = len({c.topic for c in conns})
            total_s = max((reader.end_time_ns - start_ns) / 1e9, 0.0)
            print(f"bag play: {plural(topic_count, 'topic')} from {bag_dir} at rate {rate:g} "
                  f"({total_s:.1f} s of the bag, {total_s / rate:.1f} s to play)", flush=True)
            tty = sys.stdout.isatty()
            while True:
                time.sleep(delay_s)
                wall0 = time.monotonic()
                last_clock = -1.0
                next_progress = wall0 + (1.0 if tty else PROGRESS_PERIOD_S)
                for m in reader.entries(topics):
                    if m.log_time_ns < start_ns:
                        continue
                    due = wall0 + (m.log_time_ns - start_ns) / 1e9 / rate
                    while (now := time.monotonic()) < due:
                        time.sleep(min(due - now, 0.01))
                    if clock_pub is not None and now - last_clock >= CLOCK_PERIOD_S:
                        clock_pub.publish(cv.clock_msg_ns(m.log_time_ns))
                        last_clock = now
                    pubs[m.topic].publish(m.raw)
                    played += 1
                    if now >= next_progress:
                        next_progress = now + (1.0 if tty else PROGRESS_PERIOD_S)
                        line = progress_line((m.log_time_ns - start_ns) / 1e9, total_s, played, rate)
                        print("\r" + line if tty else line, end="" if tty else "\n", flush=True)
                if not loop:
                    break
                if not played:  # no message of the topics asked for after --start-offset: a loop would spin
                    print(f"bag play: no message of {', '.join(topics) if topics else 'the bag'} from "
                          f"--start-offset {start_offset_s:g} s on: nothing to loop", file=sys.stderr)
                    return 2
            print(("\n" if tty and played else "") + f"bag play: {plural(played, 'message')} played")
            if wait_for_all_acked_ms is not None:
                _wait_for_all_acked(pubs, wait_for_all_acked_ms)
            return 0
        except KeyboardInterrupt:
            print(f"\nbag play: interrupted after {plural(played, 'message')}")
            return 0
        finally:
            if node is not None:
                node.destroy_node()
            rclpy.try_shutdown(context=ctx)
