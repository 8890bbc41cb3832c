"""``ros2 topic``-like tools (list, echo, hz) without ros2cli or rosidl_runtime_py.

Each command function takes plain arguments, creates and shuts down its own rclpy Context,
and returns a process exit code (0 = success, 1 = error or timeout, Ctrl-C = 0).

The echo output matches ``ros2 topic echo``: one YAML block per message (built by hand with
``message_to_dict``, the equivalent of rosidl_runtime_py's message_to_ordereddict), then a
``---`` line; ``--csv`` prints the flattened values (``flatten``) comma separated, like
rosidl_runtime_py's message_to_csv.
"""

from __future__ import annotations

import array
import math
import os
import sys
import tempfile
import time
from collections import deque
from contextlib import contextmanager, suppress
from typing import Any, Optional

import numpy
import rclpy
import yaml
from rclpy.context import Context
from rclpy.executors import ExternalShutdownException, SingleThreadedExecutor
from rclpy.node import Node

from formation_ros import teardown
from formation_ros.conversions import message_class
from formation_ros.qos import compatible
from formation_tools import processes
from formation_tools.processes import CtrlC

#: subscription history of echo and hz (what ros2 topic echo uses)
ECHO_DEPTH = 10

# ---------------------------------------------------------------------------------------------
# Pure conversion helpers (no rclpy.init needed)
# ---------------------------------------------------------------------------------------------


def _is_message(value: Any) -> bool:
    return hasattr(value, "get_fields_and_field_types") and hasattr(value, "__slots__")


def _convert_value(value: Any) -> Any:
    """A message field value as plain Python (dict / list / int / float / bool / str)."""
    if _is_message(value):
        return message_to_dict(value)
    if isinstance(value, (bytes, bytearray)):
        # A single ``byte`` field is a length-1 bytes object; byte[] are lists of those.
        ints = list(value)
        return ints[0] if isinstance(value, bytes) and len(ints) == 1 else ints
    if isinstance(value, array.array):
        return value.tolist()
    if isinstance(value, numpy.ndarray):
        return [_convert_value(v) for v in value.tolist()]
    if isinstance(value, numpy.generic):
        return value.item()
    if isinstance(value, (list, tuple)):
        return [_convert_value(v) for v in value]
    return value


def message_to_dict(msg: Any) -> dict:
    """A ROS message as a (recursively) ordered dict of plain Python values, in field order.

    Nested messages become dicts, sequences and numpy arrays become lists, bytes / uint8[]
    become lists of ints.
    """
    out: dict = {}
    for name in msg.get_fields_and_field_types():
        out[name] = _convert_value(getattr(msg, name))
    return out


def flatten(d: Any) -> list:
    """The leaf values of a message dict (or list / scalar) in field order, as ros2 --csv does.

    Nested mappings and lists are expanded depth first; an empty sequence contributes one
    empty string (message_to_csv leaves an empty column for it).
    """
    if _is_message(d):
        d = message_to_dict(d)
    out: list = []
    if isinstance(d, dict):
        for v in d.values():
            out.extend(flatten(v))
    elif isinstance(d, (list, tuple)):
        if not d:
            out.append("")
        for v in d:
            out.extend(flatten(v))
    else:
        out.append(d)
    return out


def to_csv(d: Any) -> str:
    return ",".join(str(v) for v in flatten(d))


def to_yaml(d: Any) -> str:
    """Block-style YAML as ros2 topic echo prints it (field order kept, no line wrapping)."""
    return yaml.safe_dump(d, sort_keys=False, default_flow_style=False, allow_unicode=True,
                          width=sys.maxsize)


def get_field(d: Any, field: Optional[str]) -> Any:
    """``d`` narrowed to the dotted ``field`` ("header.stamp.sec"; list items by index "indices.0")."""
    if not field:
        return d
    for part in field.split("."):
        if isinstance(d, dict) and part in d:
            d = d[part]
        elif isinstance(d, list) and part.lstrip("-").isdigit() and -len(d) <= int(part) < len(d):
            d = d[int(part)]
        else:
            raise KeyError(f"field '{part}' of '{field}' not found")
    return d


def format_message(msg: Any, field: Optional[str] = None, csv: bool = False) -> str:
    """The text echo prints for one message (without the trailing ``---`` line)."""
    value = get_field(message_to_dict(msg), field)
    if csv:
        return to_csv(value)
    if isinstance(value, (dict, list)):
        return to_yaml(value).rstrip("\n")
    return str(value)


# ---------------------------------------------------------------------------------------------
# ROS side
# ---------------------------------------------------------------------------------------------

_node_counter = 0


def _fmt_s(seconds: float) -> str:
    return f"{seconds:g}"


def _resolve(topic: str) -> str:
    return topic if topic.startswith("/") else "/" + topic


#: the transports of the command-line tools' participants, unless the user's environment names its own: UDP only.
#: A tool's participant lives a second or two beside a flight's;
#: with shared memory it opens the port of every node it talks to, and under load one (a ``param set``, in CI on
#: 2026-12-18) waited past Fast DDS's 2 s for a port's lock (``Failed init_port ... open_and_lock_file failed``),
#: after which the agent it had talked to stopped asserting liveliness (README, "Reliability").
TOOL_TRANSPORTS = "UDPv4"

#: the tools' participant under localhost discovery: what rmw_fastrtps's LOCALHOST range makes (announcements by
#: unicast to 127.0.0.1 for the first 32 participants of the domain, no multicast), without its shared memory.
#: With ``ROS_AUTOMATIC_DISCOVERY_RANGE=LOCALHOST`` rmw_fastrtps turns Fast DDS's builtin transports off and adds
#: shared memory and UDP itself, so ``FASTDDS_BUILTIN_TRANSPORTS`` is never read (rmw_fastrtps_shared_cpp's
#: ``participant.cpp``; a tool's ``/proc/PID/maps`` listed ``/dev/shm/fastrtps_port*``). So a tool's command takes
#: this profile (``FASTRTPS_DEFAULT_PROFILES_FILE``, the name Fast DDS 2.14 reads) with the range SYSTEM_DEFAULT,
#: under which rmw leaves the participant as the profile makes it (:func:`tool_transports`)
LOCALHOST_UDP_PROFILE = """<?xml version="1.0" encoding="UTF-8"?>
<profiles xmlns="http://www.eprosima.com/XMLSchemas/fastRTPS_Profiles">
  <transport_descriptors>
    <transport_descriptor>
      <transport_id>formation_tool_udp</transport_id>
      <type>UDPv4</type>
      <maxInitialPeersRange>32</maxInitialPeersRange>
    </transport_descriptor>
  </transport_descriptors>
  <participant profile_name="formation_tool" is_default_profile="true">
    <rtps>
      <userTransports><transport_id>formation_tool_udp</transport_id></userTransports>
      <useBuiltinTransports>false</useBuiltinTransports>
      <builtin>
        <metatrafficUnicastLocatorList>
          <locator><udpv4><address>127.0.0.1</address></udpv4></locator>
        </metatrafficUnicastLocatorList>
        <initialPeersList>
          <locator><udpv4><address>127.0.0.1</address></udpv4></locator>
        </initialPeersList>
      </builtin>
      <defaultUnicastLocatorList>
        <locator><udpv4><address>127.0.0.1</address></udpv4></locator>
      </defaultUnicastLocatorList>
    </rtps>
  </participant>
</profiles>
"""

#: what :func:`tool_transports` may set while a tool's participant is made
_TOOL_ENVIRONMENT = ("FASTDDS_BUILTIN_TRANSPORTS", "ROS_AUTOMATIC_DISCOVERY_RANGE", "FASTRTPS_DEFAULT_PROFILES_FILE",
                     "ROS_LOCALHOST_ONLY")


def _localhost_discovery() -> bool:
    """The environment asks rcl for localhost discovery (the range LOCALHOST, or Humble's ``ROS_LOCALHOST_ONLY=1``,
    which Jazzy still honours over the range)."""
    return (os.environ.get("ROS_LOCALHOST_ONLY") == "1"
            or os.environ.get("ROS_AUTOMATIC_DISCOVERY_RANGE", "").upper() == "LOCALHOST")


@contextmanager
def tool_transports():
    """While a tool's participant is made: UDP only.

    - ``FASTDDS_BUILTIN_TRANSPORTS`` is :data:`TOOL_TRANSPORTS`, unless the user's environment names its own.
    - Under localhost discovery, where rmw_fastrtps never reads that variable, a command that is its process
      (``processes.COMMAND_IS_PROCESS``: ``scripts/formation``) takes :data:`LOCALHOST_UDP_PROFILE`, written to a
      temporary file that is removed once the participant exists. Not when the user names a Fast DDS profile
      (``FASTRTPS_DEFAULT_PROFILES_FILE``) or static peers (``ROS_STATIC_PEERS``, which rmw adds under LOCALHOST
      only). Fast DDS makes the profile it reads the default of every later participant of the process, so a tool
      called inside a longer process (a test) keeps rmw's transports, shared memory included.

    Afterwards the environment is as it was, so the processes started later inherit the user's."""
    saved = {name: os.environ.get(name) for name in _TOOL_ENVIRONMENT}
    profile = None
    try:
        if not saved["FASTDDS_BUILTIN_TRANSPORTS"]:
            os.environ["FASTDDS_BUILTIN_TRANSPORTS"] = TOOL_TRANSPORTS
        if (processes.COMMAND_IS_PROCESS and _localhost_discovery() and not saved["FASTRTPS_DEFAULT_PROFILES_FILE"]
                and not os.environ.get("ROS_STATIC_PEERS")):
            try:
                fd, profile = tempfile.mkstemp(prefix="formation-tool-", suffix=".xml")
                with os.fdopen(fd, "w") as f:
                    f.write(LOCALHOST_UDP_PROFILE)
            except OSError:
                # no writable temporary folder: rmw's transports, as without the profile; a file made but not
                # written is removed below
                pass
            else:
                os.environ["FASTRTPS_DEFAULT_PROFILES_FILE"] = profile
                os.environ["ROS_AUTOMATIC_DISCOVERY_RANGE"] = "SYSTEM_DEFAULT"
                os.environ.pop("ROS_LOCALHOST_ONLY", None)
        yield
    finally:
        for name, value in saved.items():
            if value is None:
                os.environ.pop(name, None)
            else:
                os.environ[name] = value
        if profile is not None:
            with suppress(OSError):  # a cleaner of the temporary folder was first: the participant has read it
                os.unlink(profile)


#: the longest a command's rclpy teardown may take [s] (_Session.close)
TEARDOWN_S = 10.0


class _Session:
    """A Context, a hidden node and an executor, shut down on close().

    While it is open, Ctrl-C only sets a flag, and :meth:`spin_once` raises ``KeyboardInterrupt`` itself
    between spins (:class:`formation_tools.processes.CtrlC` says why): the command ends cleanly, with no
    traceback."""

    def __init__(self, purpose: str) -> None:
        global _node_counter
        _node_counter += 1
        self.context = Context()
        self.node = None
        self.executor = None
        self._ctrl_c = CtrlC()
        try:
            # only while the participant is made: a tool called inside a longer process (a test) leaves the
            # transports of the processes it starts later as they were
            with tool_transports():
                rclpy.init(context=self.context)
                self.node = Node(f"_formation_topic_{purpose}_{os.getpid()}_{_node_counter}",
                                 context=self.context, start_parameter_services=False,
                                 enable_rosout=False)
            self.executor = SingleThreadedExecutor(context=self.context)
            self.executor.add_node(self.node)
            self._ctrl_c.install()
        except BaseException:
            self.close()
            raise

    def spin_once(self, timeout_sec: float) -> None:
        """One spin of the executor; ``KeyboardInterrupt`` once Ctrl-C was pressed (see the class)."""
        self._ctrl_c.check()
        self.executor.spin_once(timeout_sec=timeout_sec)
        self._ctrl_c.check()

    def spin_for(self, seconds: float) -> None:
        end = time.monotonic() + seconds
        while True:
            left = end - time.monotonic()
            if left <= 0:
                return
            self.spin_once(min(left, 0.1))

    def close(self) -> None:
        """Destroy the executor, the node and the context.  rclpy's teardown once never came back (the launcher's,
        fly.close_launcher; and once a ``topic hz`` on Ctrl-C, in CI, 2026-12-21): past :data:`TEARDOWN_S`
        faulthandler prints the stacks on stderr, so the log says where; where the command is the process
        (``processes.COMMAND_IS_PROCESS``) it then exits 1: its output is out, and a teardown stuck in DDS's C
        code no second Ctrl-C could interrupt."""
        self._ctrl_c.restore()
        with teardown.bounded(TEARDOWN_S, "error" if processes.COMMAND_IS_PROCESS else None):
            time.sleep(float(os.environ.get("FORMATION_TOPIC_TEARDOWN_HANG_S", "0")))  # tests: a hung teardown
            try:
                if self.executor is not None:
                    self.executor.shutdown()
                if self.node is not None:
                    self.node.destroy_node()
            finally:
                self.context.try_shutdown()


#: what ends a command cleanly (exit 0): Ctrl-C, before or after rclpy took over SIGINT
INTERRUPTED = (KeyboardInterrupt, ExternalShutdownException)


def list_topics(show_types: bool, wait_s: float = 1.0) -> int:
    """Print every topic on the graph, sorted, one per line (``/t [pkg/msg/T]`` with types).

    It spins ``wait_s`` first: a fresh participant learns the others' endpoints over several
    discovery messages, so printing as soon as the list stops changing can leave topics out on a
    loaded machine."""
    session = None
    try:
        session = _Session("list")
        session.spin_for(wait_s)
        for name, types in sorted(session.node.get_topic_names_and_types()):
            if show_types:
                print(f"{name} [{', '.join(types)}]")
            else:
                print(name)
        sys.stdout.flush()
        return 0
    except INTERRUPTED:
        return 0
    except BrokenPipeError:
        return 0
    finally:
        if session is not None:
            session.close()


def _wait_for_publishers(session: _Session, topic: str, deadline: Optional[float]):
    """Publisher infos of ``topic`` once there is one, or None after ``deadline``."""
    waiting_printed = False
    while True:
        infos = session.node.get_publishers_info_by_topic(topic)
        if infos:
            return infos
        if deadline is not None and time.monotonic() >= deadline:
            return None
        if deadline is None and not waiting_printed:
            print(f"waiting for a publisher on {topic}...", file=sys.stderr, flush=True)
            waiting_printed = True
        session.spin_for(0.1)


def _discover(session: _Session, topic: str, timeout_s: Optional[float], start: float):
    """(message class, publisher infos) of ``topic``, or an exit code after printing why."""
    deadline = None if timeout_s is None else start + timeout_s
    infos = _wait_for_publishers(session, topic, deadline)
    if infos is None:
        print(f"topic {topic}: no publisher within {_fmt_s(timeout_s)} s", file=sys.stderr,
              flush=True)
        return 1
    types = sorted({i.topic_type for i in infos})
    if len(types) > 1:
        print(f"topic {topic}: several types published ({', '.join(types)}); using {types[0]}",
              file=sys.stderr, flush=True)
    try:
        msg_cls = message_class(types[0])
    except (ImportError, AttributeError, ValueError) as exc:
        print(f"topic {topic}: cannot import message type {types[0]}: {exc}", file=sys.stderr,
              flush=True)
        return 1
    return msg_cls, [i for i in infos if i.topic_type == types[0]]


def echo(topic: str, once: bool = False, field: Optional[str] = None, csv: bool = False,
         timeout_s: Optional[float] = None, reliability: Optional[str] = None,
         durability: Optional[str] = None, count: Optional[int] = None) -> int:
    """Print the messages of ``topic`` as ``ros2 topic echo`` does; see the module docstring."""
    topic = _resolve(topic)
    start = time.monotonic()
    limit = 1 if once else count
    session = None
    try:
        session = _Session("echo")
        found = _discover(session, topic, timeout_s, start)
        if isinstance(found, int):
            return found
        msg_cls, infos = found
        if field:
            try:
                get_field(message_to_dict(msg_cls()), field)
            except KeyError as exc:
                print(f"topic {topic}: {exc.args[0]} in {msg_cls.__name__}", file=sys.stderr,
                      flush=True)
                return 1
        qos = compatible([i.qos_profile for i in infos], ECHO_DEPTH, reliability, durability)
        received = [0]

        def on_msg(msg) -> None:
            if limit is not None and received[0] >= limit:
                return
            received[0] += 1
            sys.stdout.write(format_message(msg, field, csv) + "\n")
            if not csv:
                sys.stdout.write("---\n")
            sys.stdout.flush()

        session.node.create_subscription(msg_cls, topic, on_msg, qos)
        deadline = None if timeout_s is None else start + timeout_s
        while limit is None or received[0] < limit:
            if received[0] == 0 and deadline is not None and time.monotonic() >= deadline:
                print(f"topic {topic}: no message within {_fmt_s(timeout_s)} s",
                      file=sys.stderr, flush=True)
                return 1
            session.spin_once(0.1)
        return 0
    except INTERRUPTED:
        return 0
    except BrokenPipeError:
        return 0
    finally:
        if session is not None:
            session.close()


def hz_stats(arrivals) -> Optional[tuple]:
    """(rate, min, max, std dev, window) of monotonic arrival times, as ros2 topic hz prints."""
    times = list(arrivals)
    if len(times) < 2:
        return None
    deltas = [b - a for a, b in zip(times, times[1:])]
    n = len(deltas)
    mean = sum(deltas) / n
    if mean <= 0:
        return None
    std_dev = math.sqrt(sum((d - mean) ** 2 for d in deltas) / n)
    return 1.0 / mean, min(deltas), max(deltas), std_dev, len(times)


def format_hz(stats: tuple) -> str:
    rate, min_d, max_d, std_dev, window = stats
    return (f"average rate: {rate:.3f}\n"
            f"\tmin: {min_d:.3f}s max: {max_d:.3f}s std dev: {std_dev:.5f}s window: {window}")


def hz(topic: str, window: int = 100, timeout_s: Optional[float] = None,
       duration_s: Optional[float] = None) -> int:
    """Print the receive rate of ``topic`` about once a second, like ``ros2 topic hz``.

    ``window`` arrival intervals enter the statistics; ``timeout_s`` bounds the wait for a
    publisher and the first message; ``duration_s`` ends the command (exit 0).
    """
    topic = _resolve(topic)
    start = time.monotonic()
    end = None if duration_s is None else start + duration_s
    session = None
    try:
        session = _Session("hz")
        wait_s = timeout_s
        if end is not None and (wait_s is None or duration_s < wait_s):
            wait_s = duration_s
        found = _discover(session, topic, wait_s, start)
        if isinstance(found, int):
            return found
        msg_cls, infos = found
        # volatile, as ros2 topic hz: a transient-local reader would first get the writer's whole
        # history in one burst, and the first rates would be that burst's
        qos = compatible([i.qos_profile for i in infos], ECHO_DEPTH, durability="volatile")
        arrivals: deque = deque(maxlen=max(int(window), 1) + 1)
        state = {"count": 0, "printed_at": 0}

        def on_msg(_raw) -> None:
            arrivals.append(time.monotonic())
            state["count"] += 1

        session.node.create_subscription(msg_cls, topic, on_msg, qos, raw=True)
        next_print = time.monotonic() + 1.0
        while True:
            now = time.monotonic()
            if end is not None and now >= end:
                return 0
            if (state["count"] == 0 and timeout_s is not None
                    and now >= start + timeout_s):
                print(f"topic {topic}: no message within {_fmt_s(timeout_s)} s",
                      file=sys.stderr, flush=True)
                return 1
            if now >= next_print:
                next_print = now + 1.0
                stats = hz_stats(arrivals)
                if stats is not None and state["count"] != state["printed_at"]:
                    state["printed_at"] = state["count"]
                    print(format_hz(stats), flush=True)
            session.spin_once(0.05)
    except INTERRUPTED:
        return 0
    except BrokenPipeError:
        return 0
    finally:
        if session is not None:
            session.close()
