"""``ros2 service``, ``ros2 node``, ``ros2 param`` and ``ros2 topic pub`` without ros2cli, and ``inject``.

The commands of ``scripts/formation service|node|param|inject`` and ``topic pub`` (their subparsers
are :func:`add_parsers` and :func:`add_topic_pub`).  Each command creates and shuts down its own
rclpy Context (a hidden node, as ros2cli's, so that ``node list`` does not show it), prints what its
``ros2`` namesake prints, and returns the exit code: 0 on success, 1 when the node, service or topic
asked for is not there within ``--timeout`` (with a message naming it and the ROS domain), or when
the node refused (a parameter it does not let change, an injection the simulator refused).  Bad input
(YAML that does not fit the type, a type that does not exist) raises
:class:`~formation_core.errors.ConfigError` naming the field, the value and what is allowed, before
anything is sent.

YAML to message is :func:`fill_message`, written here because rosidl_runtime_py has no wheel (its
``set_message_fields`` semantics: nested mappings, lists of messages, ``header: auto`` and
``stamp: now`` in ``topic pub``), with the project's error messages.  rclpy is imported inside the
command functions: building the parser must not load it (``sim`` never does).
"""

from __future__ import annotations

import argparse
import math
import os
import sys
import time
from typing import Any, Callable, Optional

import yaml

from formation_core.dynamics import FAILURE_KINDS
from formation_core.errors import ConfigError

#: how long a command waits for the node, service or subscription it needs [s] (--timeout)
DEFAULT_TIMEOUT_S = 10.0
#: ``topic pub`` keeps its publisher this long after the last message is acknowledged [s] (ros2's --keep-alive)
KEEP_ALIVE_S = 0.1
#: ``list`` commands listen to discovery at least this long [s] ...
LIST_WAIT_S = 1.0
#: ... and then until what they found has not changed for LIST_SETTLE_S, LIST_MAX_WAIT_S at most [s]
#: (ros2cli asks its daemon, which has been listening all along; a fresh participant on a busy machine
#: learns of a dozen others over a second or two, and of one whose first answer was lost only at its
#: next announcement: Fast DDS announces every 3 s, so the settling outlasts that period)
LIST_SETTLE_S, LIST_MAX_WAIT_S = 3.5, 12.0
#: ``node info`` prints a node's endpoints once they have not changed for this long [s]
INFO_SETTLE_S = 1.5


# ---------------------------------------------------------------------------------------------
# YAML -> message (pure: message classes need no rclpy.init)
# ---------------------------------------------------------------------------------------------
def parse_values(text: str, what: str = "VALUES") -> dict:
    """The YAML mapping of a request or message (``'{uav_id: 4, kind: stop}'``; empty text: ``{}``)."""
    try:
        values = yaml.safe_load(text) if text and text.strip() else {}
    except yaml.YAMLError as exc:
        raise ConfigError(f"{what}: not YAML ({str(exc).splitlines()[0]}); allowed: a YAML mapping such as "
                          "'{uav_id: 4, kind: stop}'") from None
    if values is None:
        values = {}
    if not isinstance(values, dict):
        raise ConfigError(f"{what}: got {text!r}; allowed: a YAML mapping of field names to values, such as "
                          "'{uav_id: 4, kind: stop}'")
    return values


def type_name(msg_or_cls: Any) -> str:
    """``pkg/msg/Type`` (or ``pkg/srv/Type_Request``) of a message instance or class."""
    cls = msg_or_cls if isinstance(msg_or_cls, type) else type(msg_or_cls)
    parts = cls.__module__.split(".")
    return f"{parts[0]}/{parts[1]}/{cls.__name__}" if len(parts) > 1 else cls.__name__


def _is_message(value: Any) -> bool:
    return hasattr(value, "get_fields_and_field_types") and hasattr(value, "SLOT_TYPES")


def _import_namespaced(t) -> type:
    import importlib

    return getattr(importlib.import_module(".".join(t.namespaces)), t.name)


_FLOATS = ("float", "double", "long double")
#: the range of each integer type (the generated setters check nothing unless ROS_PYTHON_CHECK_FIELDS is set)
_INTS = {f"{sign}int{bits}": ((0, 2 ** bits - 1) if sign else (-2 ** (bits - 1), 2 ** (bits - 1) - 1))
         for sign in ("", "u") for bits in (8, 16, 32, 64)}


def _slot_name(slot) -> str:
    """A field type as a .msg file writes it (``uint8``, ``string<=8``, ``formation_msgs/FdiIndex``)."""
    from rosidl_parser.definition import AbstractNestedType, BasicType, BoundedString, NamespacedType

    if isinstance(slot, NamespacedType):
        return f"{slot.namespaces[0]}/{slot.name}"
    if isinstance(slot, BasicType):
        return slot.typename
    if isinstance(slot, BoundedString):
        return f"string<={slot.maximum_size}"
    if isinstance(slot, AbstractNestedType):
        return _slot_name(slot.value_type)
    return "string"


def _scalar(value: Any, slot, path: str) -> Any:
    """A YAML scalar as the Python value of a basic or string field (the range is the setter's to check)."""
    from rosidl_parser.definition import AbstractGenericString, BasicType

    def bad(allowed: str):
        return ConfigError(f"field {path!r}: got {value!r}; allowed: {allowed}")

    if isinstance(slot, AbstractGenericString):
        if isinstance(value, (dict, list, bool)) or value is None:
            raise bad("a string")
        limit = getattr(slot, "maximum_size", None)
        if limit is not None and len(str(value)) > limit:
            raise bad(f"a string of at most {limit} characters")
        return str(value)
    if isinstance(slot, BasicType):
        kind = slot.typename
        if kind in _FLOATS:
            if isinstance(value, bool) or not isinstance(value, (int, float)):
                raise bad(f"a number ({kind})")
            return float(value)
        if kind in _INTS:
            if isinstance(value, float) and value.is_integer():
                value = int(value)
            lo, hi = _INTS[kind]
            if isinstance(value, bool) or not isinstance(value, int) or not lo <= value <= hi:
                raise bad(f"an integer from {lo} to {hi} ({kind})")
            return value
        if kind == "boolean":
            if not isinstance(value, bool):
                raise bad("true or false")
            return value
        if kind == "octet":
            if isinstance(value, bool) or not isinstance(value, int) or not 0 <= value <= 255:
                raise bad("an integer from 0 to 255 (byte)")
            return bytes([value])
        if kind in ("char", "wchar"):
            if not isinstance(value, str) or len(value) != 1:
                raise bad("one character")
            return value
    raise bad(f"a value of {_slot_name(slot)}")


def fill_message(msg: Any, values: dict, path: str = "", stamp_now: Optional[list] = None) -> Any:
    """Set the fields of ``msg`` from ``values`` (a YAML mapping), as rosidl_runtime_py's
    ``set_message_fields`` does; returns ``msg``.

    A nested message takes a mapping, a sequence of messages a list of mappings.  With
    ``stamp_now`` (a list), a ``std_msgs/Header`` given as ``auto`` and a ``builtin_interfaces/Time``
    given as ``now`` are left for the caller to stamp: ``stamp_now`` gets a setter taking a
    ``Time`` for each.  Raises :class:`ConfigError` naming the field, the value and what is allowed.
    """
    from rosidl_parser.definition import AbstractNestedType, NamespacedType

    if not isinstance(values, dict):
        raise ConfigError(f"field {path or type_name(msg)!r}: got {values!r}; allowed: a mapping of the fields of "
                          f"{type_name(msg)}")
    fields = list(msg.get_fields_and_field_types())
    slots = dict(zip(fields, msg.SLOT_TYPES))
    for name, value in values.items():
        where = f"{path}.{name}" if path else str(name)
        if name not in slots:
            raise ConfigError(f"{type_name(msg)} has no field {name!r}" + (f" (in {path!r})" if path else "")
                              + f"; allowed: {', '.join(fields) or 'none (an empty message)'}")
        slot, current = slots[name], getattr(msg, name)
        if isinstance(slot, NamespacedType):
            full = f"{'/'.join(slot.namespaces)}/{slot.name}"
            if stamp_now is not None and full == "std_msgs/msg/Header" and value == "auto":
                stamp_now.append(lambda t, h=current: setattr(h, "stamp", t))
                continue
            if stamp_now is not None and full == "builtin_interfaces/msg/Time" and value == "now":
                stamp_now.append(lambda t, m=msg, n=name: setattr(m, n, t))
                continue
            fill_message(current, value, where, stamp_now)
            continue
        if isinstance(slot, AbstractNestedType):
            size, item = getattr(slot, "size", None), _slot_name(slot)
            limit = getattr(slot, "maximum_size", None)
            if not isinstance(value, (list, tuple)):
                raise ConfigError(f"field {where!r}: got {value!r}; allowed: a list of {item}")
            if (size is not None and len(value) != size) or (limit is not None and len(value) > limit):
                n = f"exactly {size}" if size is not None else f"at most {limit}"
                raise ConfigError(f"field {where!r}: got {len(value)} items; allowed: {n} {item}")
            if isinstance(slot.value_type, NamespacedType):
                cls = _import_namespaced(slot.value_type)
                value = [fill_message(cls(), v, f"{where}.{i}", stamp_now) for i, v in enumerate(value)]
            else:
                value = [_scalar(v, slot.value_type, f"{where}.{i}") for i, v in enumerate(value)]
        else:
            value = _scalar(value, slot, where)
        try:
            setattr(msg, name, value)
        except (AssertionError, ValueError, TypeError) as exc:  # the generated setter's range and size checks
            raise ConfigError(f"field {where!r}: got {values[name]!r}; allowed: {exc}") from None
    return msg


def interface_class(name: str, kind: str) -> type:
    """The rclpy class of ``pkg/msg/Type`` (``kind`` msg) or ``pkg/srv/Type`` (srv); ``pkg/Type`` too."""
    from formation_ros.conversions import message_class

    example = "formation_msgs/srv/InjectFailure" if kind == "srv" else "geometry_msgs/msg/TwistStamped"
    try:
        cls = message_class(name, kind)
    except ValueError:
        raise ConfigError(f"type {name!r}: allowed: pkg/{kind}/Type, such as {example}") from None
    except (ImportError, AttributeError):
        raise ConfigError(f"type {name!r}: no such {'service' if kind == 'srv' else 'message'} type in the "
                          f"workspace (such as {example})") from None
    if kind == "srv" and not (hasattr(cls, "Request") and hasattr(cls, "Response")):
        raise ConfigError(f"type {name!r}: not a service type")
    if kind == "msg" and not _is_message(cls):
        raise ConfigError(f"type {name!r}: not a message type")
    return cls


# ---------------------------------------------------------------------------------------------
# ROS side
# ---------------------------------------------------------------------------------------------
def _domain() -> str:
    return os.environ.get("ROS_DOMAIN_ID", "0")


def _absolute(name: str) -> str:
    return name if name.startswith("/") else "/" + name


def _session(purpose: str):
    from formation_tools.topic import _Session

    return _Session(purpose)


def _spin_until(session, condition: Callable[[], bool], timeout_s: float) -> bool:
    """Spin until ``condition()``; False when ``timeout_s`` passed first."""
    deadline = time.monotonic() + timeout_s
    while not condition():
        if time.monotonic() >= deadline:
            return False
        session.spin_once(0.05)
    return True


def _settled(session, look: Callable[[], Any], wait_s: float = LIST_WAIT_S) -> Any:
    """``look()`` once discovery has settled: after ``wait_s``, when it has not changed for
    :data:`LIST_SETTLE_S` (at most :data:`LIST_MAX_WAIT_S` in all)."""
    start = time.monotonic()
    session.spin_for(wait_s)
    seen, since = sorted(look()), time.monotonic()
    while time.monotonic() - since < LIST_SETTLE_S and time.monotonic() - start < max(wait_s, LIST_MAX_WAIT_S):
        session.spin_for(0.2)
        now = sorted(look())
        if now != seen:
            seen, since = now, time.monotonic()
    return seen


def _is_hidden(name: str) -> bool:
    return any(part.startswith("_") for part in name.split("/"))


def _node_names(session) -> list[str]:
    out = []
    for name, ns in session.node.get_node_names_and_namespaces():
        if name and not name.startswith("_"):
            out.append(ns + ("" if ns.endswith("/") else "/") + name)
    return out


def _run(body: Callable[[], int]) -> int:
    """``body()``'s exit code; Ctrl-C and a closed pipe end a command cleanly (exit 0), as in topic.py."""
    from formation_tools.topic import INTERRUPTED

    try:
        return body()
    except INTERRUPTED:
        return 0
    except BrokenPipeError:
        return 0


def _not_found(what: str, timeout_s: float) -> int:
    print(f"{what}: not found on ROS domain {_domain()} within {timeout_s:g} s", file=sys.stderr, flush=True)
    return 1


def _wait_for_node(session, node: str, timeout_s: float) -> bool:
    return _spin_until(session, lambda: node in _node_names(session), timeout_s)


# -- service ----------------------------------------------------------------------------------
def list_services(show_types: bool, wait_s: float = LIST_WAIT_S) -> int:
    """``ros2 service list [-t]``: every service on the graph, sorted (``/name [pkg/srv/Type]``)."""

    def body() -> int:
        session = _session("service")
        try:
            for name, types in sorted(_settled(session, session.node.get_service_names_and_types, wait_s)):
                if not _is_hidden(name):
                    print(f"{name} [{', '.join(types)}]" if show_types else name)
            sys.stdout.flush()
            return 0
        finally:
            session.close()

    return _run(body)


def _service_response(session, srv_cls, service: str, request, timeout_s: float, quiet: bool = False):
    """The response of ``service`` to ``request``, or an exit code after a message (not there, other type,
    no answer within ``timeout_s``)."""
    start = time.monotonic()
    client = session.node.create_client(srv_cls, service)
    if not client.service_is_ready():
        if not quiet:
            print("waiting for service to become available...", flush=True)
        if not _spin_until(session, client.service_is_ready, timeout_s):
            types = dict(session.node.get_service_names_and_types()).get(service)
            if types and type_name(srv_cls) not in types:
                print(f"service {service}: its type is {', '.join(types)}, not {type_name(srv_cls)}",
                      file=sys.stderr, flush=True)
                return 1
            return _not_found(f"service {service}", timeout_s)
    if not quiet:
        print(f"requester: making request: {request!r}\n", flush=True)
    future = client.call_async(request)
    if not _spin_until(session, future.done, max(0.0, timeout_s - (time.monotonic() - start)) + 1.0):
        print(f"service {service}: no response within {timeout_s:g} s", file=sys.stderr, flush=True)
        return 1
    if future.exception() is not None:
        print(f"service {service}: the call failed: {future.exception()}", file=sys.stderr, flush=True)
        return 1
    return future.result()


def call_service(service: str, srv_type: str, values: str = "{}", timeout_s: float = DEFAULT_TIMEOUT_S) -> int:
    """``ros2 service call SERVICE TYPE VALUES``: prints the request and the response (their Python repr, as
    ros2 does); exit 1 when the service is not there or does not answer within ``timeout_s``."""
    srv_cls = interface_class(srv_type, "srv")
    request = fill_message(srv_cls.Request(), parse_values(values))
    service = _absolute(service)

    def body() -> int:
        session = _session("call")
        try:
            response = _service_response(session, srv_cls, service, request, timeout_s)
            if isinstance(response, int):
                return response
            print(f"response:\n{response!r}\n", flush=True)
            return 0
        finally:
            session.close()

    return _run(body)


def inject(uav: int, kind: str, time_s: float = 0.0, timeout_s: float = DEFAULT_TIMEOUT_S,
           value: float = math.nan) -> int:
    """``/sim/inject_failure`` of a running flight: UAV ``uav`` fails (``kind``) at sim time ``time_s``
    (0: now).  Prints the simulator's confirmation; a refusal prints its reason and exits 1."""
    from formation_msgs.srv import InjectFailure
    from formation_ros import names

    if not 1 <= uav <= 255:
        raise ConfigError(f"UAV: got {uav}; allowed: a UAV id from 1 to 255")
    if not math.isfinite(time_s) or time_s < 0:
        raise ConfigError(f"TIME: got {time_s}; allowed: a sim time >= 0 [s], 0 (the default) for now")
    request = InjectFailure.Request(uav_id=uav, kind=kind, time_s=float(time_s), value=float(value))

    def body() -> int:
        session = _session("inject")
        try:
            response = _service_response(session, InjectFailure, names.INJECT_FAILURE, request, timeout_s, quiet=True)
            if isinstance(response, int):
                if response == 1:
                    print("inject: is a flight running? (scripts/formation fly; or --domain N of its ROS domain)",
                          file=sys.stderr)
                return response
            if not response.accepted:
                print(f"inject: refused: {response.message}", file=sys.stderr, flush=True)
                return 1
            print(f"inject: {response.message}", flush=True)
            return 0
        finally:
            session.close()

    return _run(body)


# -- node -------------------------------------------------------------------------------------
def list_nodes(wait_s: float = LIST_WAIT_S) -> int:
    """``ros2 node list``: every node's full name, sorted (hidden nodes, ``_``..., left out)."""

    def body() -> int:
        session = _session("node")
        try:
            found = sorted(_settled(session, lambda: _node_names(session), wait_s))
            if len(set(found)) < len(found):
                print("WARNING: Be aware that there are nodes in the graph that share an exact name, which can "
                      "have unintended side effects.", file=sys.stderr)
            for name in found:
                print(name)
            sys.stdout.flush()
            return 0
        finally:
            session.close()

    return _run(body)


def _node_endpoints(session, node: str) -> list:
    """(title, [(name, types)]) of a node's endpoints, in ros2 node info's order, hidden names left out."""
    ns, _, base = node.rpartition("/")
    ns = ns or "/"
    g = session.node
    sections = [("Subscribers", g.get_subscriber_names_and_types_by_node(base, ns)),
                ("Publishers", g.get_publisher_names_and_types_by_node(base, ns)),
                ("Service Servers", g.get_service_names_and_types_by_node(base, ns)),
                ("Service Clients", g.get_client_names_and_types_by_node(base, ns))]
    try:
        from rclpy.action import get_action_client_names_and_types_by_node, get_action_server_names_and_types_by_node

        sections += [("Action Servers", get_action_server_names_and_types_by_node(g, base, ns)),
                     ("Action Clients", get_action_client_names_and_types_by_node(g, base, ns))]
    except ImportError:  # pragma: no cover - rclpy without actions
        pass
    return [(title, sorted((n, list(t)) for n, t in entries if not _is_hidden(n))) for title, entries in sections]


def node_info(node: str, timeout_s: float = DEFAULT_TIMEOUT_S) -> int:
    """``ros2 node info NODE``: its subscribers, publishers, service servers and clients (and actions) with
    their types; exit 1 when there is no such node within ``timeout_s``."""
    node = _absolute(node)

    def body() -> int:
        session = _session("node")
        try:
            if not _wait_for_node(session, node, timeout_s):
                return _not_found(f"node {node}", timeout_s)
            # the node is known before all its endpoints are, and on a loaded machine they come in batches
            # more than 0.3 s apart: wait until they have not changed for INFO_SETTLE_S
            deadline = time.monotonic() + timeout_s
            info, since = _node_endpoints(session, node), time.monotonic()
            while time.monotonic() < deadline and time.monotonic() - since < INFO_SETTLE_S:
                session.spin_for(0.2)
                again = _node_endpoints(session, node)
                if again != info:
                    info, since = again, time.monotonic()
            if _node_names(session).count(node) > 1:
                print(f'There are {_node_names(session).count(node)} nodes in the graph with the exact name '
                      f'"{node}". You are seeing information about only one of them.', file=sys.stderr)
            print(node)
            for title, entries in info:
                print(f"  {title}:")
                for name, types in entries:
                    print(f"    {name}: {', '.join(types)}")
            sys.stdout.flush()
            return 0
        finally:
            session.close()

    return _run(body)


# -- param ------------------------------------------------------------------------------------
_TYPE_NAMES = {1: "boolean", 2: "integer", 3: "double", 4: "string", 5: "byte array", 6: "boolean array",
               7: "integer array", 8: "double array", 9: "string array", 0: "not set"}


def _param_client(session, node: str, timeout_s: float):
    """An AsyncParameterClient of ``node`` once its parameter services answer, or an exit code after a message."""
    from rclpy.parameter_client import AsyncParameterClient

    if not _wait_for_node(session, node, timeout_s):
        return _not_found(f"node {node}", timeout_s)
    client = AsyncParameterClient(session.node, node)
    if not _spin_until(session, client.services_are_ready, timeout_s):
        print(f"node {node}: its parameter services (rcl_interfaces/srv/*Parameters) did not appear within "
              f"{timeout_s:g} s", file=sys.stderr, flush=True)
        return 1
    return client


def _answer(session, future, node: str, timeout_s: float):
    if not _spin_until(session, future.done, timeout_s) or future.result() is None:
        print(f"node {node}: no answer from its parameter service within {timeout_s:g} s"
              + (f" ({future.exception()})" if future.done() and future.exception() else ""),
              file=sys.stderr, flush=True)
        return 1
    return future.result()


def _param_command(node: str, timeout_s: float, work: Callable[[Any, Any, str], int]) -> int:
    node = _absolute(node)

    def body() -> int:
        session = _session("param")
        try:
            client = _param_client(session, node, timeout_s)
            return client if isinstance(client, int) else work(session, client, node)
        finally:
            session.close()

    return _run(body)


def param_list(node: str, show_types: bool = False, timeout_s: float = DEFAULT_TIMEOUT_S) -> int:
    """``ros2 param list NODE [--param-type]``: the node's parameter names, sorted, indented by two."""

    def work(session, client, node) -> int:
        got = _answer(session, client.list_parameters(), node, timeout_s)
        if isinstance(got, int):
            return got
        found = sorted(got.result.names)
        kinds = {}
        if show_types and found:
            described = _answer(session, client.describe_parameters(found), node, timeout_s)
            if isinstance(described, int):
                return described
            kinds = {d.name: _TYPE_NAMES.get(d.type, str(d.type)) for d in described.descriptors}
        for name in found:
            print(f"  {name} (type: {kinds[name]})" if show_types else f"  {name}")
        sys.stdout.flush()
        return 0

    return _param_command(node, timeout_s, work)


_LABELS = {1: ("Boolean value is:", "bool_value"), 2: ("Integer value is:", "integer_value"),
           3: ("Double value is:", "double_value"), 4: ("String value is:", "string_value"),
           5: ("Byte values are:", "byte_array_value"), 6: ("Boolean values are:", "bool_array_value"),
           7: ("Integer values are:", "integer_array_value"), 8: ("Double values are:", "double_array_value"),
           9: ("String values are:", "string_array_value")}


def param_get(node: str, name: str, hide_type: bool = False, timeout_s: float = DEFAULT_TIMEOUT_S) -> int:
    """``ros2 param get NODE NAME``: ``Double value is: 5.0`` (``--hide-type``: the value alone)."""

    def work(session, client, node) -> int:
        got = _answer(session, client.get_parameters([name]), node, timeout_s)
        if isinstance(got, int):
            return got
        if not got.values or got.values[0].type == 0:
            print(f"Parameter not set: {node} has no parameter {name!r} (scripts/formation param list {node})",
                  file=sys.stderr, flush=True)
            return 1
        value = got.values[0]
        label, attr = _LABELS[value.type]
        v = getattr(value, attr)
        v = v.tolist() if hasattr(v, "tolist") else (list(v) if isinstance(v, (list, tuple)) else v)
        print(v if hide_type else f"{label} {v}", flush=True)
        return 0

    return _param_command(node, timeout_s, work)


def param_set(node: str, name: str, value: str, timeout_s: float = DEFAULT_TIMEOUT_S) -> int:
    """``ros2 param set NODE NAME VALUE`` (VALUE read as YAML, as ros2 does; an integer given for a double
    parameter is sent as a double).  The node's verdict: ``Set parameter successful``, or ``Setting parameter
    failed: REASON`` and exit 1 (the nodes say which parameters they let change at run time, and why not)."""
    from rcl_interfaces.msg import Parameter as ParameterMsg
    from rcl_interfaces.msg import ParameterType
    from rclpy.parameter import get_parameter_value

    def work(session, client, node) -> int:
        pvalue = get_parameter_value(value)
        described = _answer(session, client.describe_parameters([name]), node, timeout_s)
        if isinstance(described, int):
            return described
        if not described.descriptors:
            print(f"Setting parameter failed: {node} has no parameter {name!r} (scripts/formation param list {node})",
                  file=sys.stderr, flush=True)
            return 1
        declared = described.descriptors[0].type
        if declared == ParameterType.PARAMETER_DOUBLE and pvalue.type == ParameterType.PARAMETER_INTEGER:
            pvalue.type, pvalue.double_value = ParameterType.PARAMETER_DOUBLE, float(pvalue.integer_value)
        got = _answer(session, client.set_parameters([ParameterMsg(name=name, value=pvalue)]), node, timeout_s)
        if isinstance(got, int):
            return got
        result = got.results[0]
        if result.successful:
            print("Set parameter successful" + (f": {result.reason}" if result.reason else ""), flush=True)
            return 0
        print("Setting parameter failed" + (f": {result.reason}" if result.reason else ""), file=sys.stderr,
              flush=True)
        return 1

    return _param_command(node, timeout_s, work)


# -- topic pub --------------------------------------------------------------------------------
def offered_qos(requested, reliability: Optional[str] = None, durability: Optional[str] = None, depth: int = 10):
    """The QoS a publisher offers so that every subscription in ``requested`` (rclpy QoSProfiles from the
    graph) matches it: reliable; transient local if any asks for it; the shortest liveliness lease and
    deadline asked for.  ``reliability``/``durability`` override (as ``--qos-*`` of ros2 topic pub)."""
    from rclpy.duration import Duration
    from rclpy.qos import DurabilityPolicy, HistoryPolicy, LivelinessPolicy, QoSProfile, ReliabilityPolicy

    requested = list(requested)
    finite = 10 ** 9 * 3600 * 24 * 365  # anything longer is "infinite" (the graph reports a huge number)
    q = QoSProfile(history=HistoryPolicy.KEEP_LAST, depth=depth, reliability=ReliabilityPolicy.RELIABLE,
                   durability=DurabilityPolicy.VOLATILE)
    if any(r.durability == DurabilityPolicy.TRANSIENT_LOCAL for r in requested):
        q.durability = DurabilityPolicy.TRANSIENT_LOCAL
    leases = [r.liveliness_lease_duration.nanoseconds for r in requested]
    leases = [n for n in leases if 0 < n < finite]
    if leases:
        q.liveliness = LivelinessPolicy.AUTOMATIC
        q.liveliness_lease_duration = Duration(nanoseconds=min(leases))
    deadlines = [n for n in (r.deadline.nanoseconds for r in requested) if 0 < n < finite]
    if deadlines:
        q.deadline = Duration(nanoseconds=min(deadlines))
    if reliability:
        q.reliability = ReliabilityPolicy[reliability.upper()]
    if durability:
        q.durability = DurabilityPolicy[durability.upper()]
    return q


def publish(topic: str, msg_type: str, values: str = "{}", once: bool = False, rate_hz: float = 1.0,
            times: int = 0, timeout_s: float = DEFAULT_TIMEOUT_S, reliability: Optional[str] = None,
            durability: Optional[str] = None) -> int:
    """``ros2 topic pub TOPIC TYPE VALUES [--once | --times N] [--rate HZ]``.

    With ``--once`` or ``--times`` it waits (``timeout_s``) until every subscription on the topic
    has matched (it goes on with those that did, and says so), and exits 1 naming the topic when none
    does; otherwise it publishes at ``rate_hz`` until Ctrl-C.  The QoS offered
    matches the subscriptions found (:func:`offered_qos`).  Prints ``publisher: beginning loop`` and each
    message (``publishing #1: ...``) as ros2 does."""
    from rclpy.duration import Duration

    msg_cls = interface_class(msg_type, "msg")
    stamp_now: list = []
    msg = fill_message(msg_cls(), parse_values(values), stamp_now=stamp_now)
    if not (rate_hz > 0 and math.isfinite(rate_hz)):
        raise ConfigError(f"--rate: got {rate_hz}; allowed: a rate > 0 [Hz]")
    if times < 0:
        raise ConfigError(f"--times: got {times}; allowed: a count >= 1 (0: until Ctrl-C)")
    topic = _absolute(topic)
    times = 1 if once else times
    want = type_name(msg_cls)

    def body() -> int:
        session = _session("pub")
        try:
            g = session.node
            wait = timeout_s if times else min(timeout_s, LIST_WAIT_S)
            _spin_until(session, lambda: bool(g.get_subscriptions_info_by_topic(topic)), wait)
            # the QoS offered must suit every subscription: the first one seen (the recorder's) may be
            # discovered before a stricter one (the simulator's liveliness lease), so let discovery settle
            _settled(session, lambda: [f"{i.node_namespace}/{i.node_name}" for i in
                                       g.get_subscriptions_info_by_topic(topic)], 0.0)
            subs = g.get_subscriptions_info_by_topic(topic)
            carried = sorted({i.topic_type for i in subs + g.get_publishers_info_by_topic(topic)})
            if carried and want not in carried:
                print(f"topic {topic}: carries {', '.join(carried)}, not {want}", file=sys.stderr, flush=True)
                return 1
            offered = offered_qos([i.qos_profile for i in subs], reliability, durability)
            pub = g.create_publisher(msg_cls, topic, offered)
            if times:
                if not subs:
                    print(f"topic {topic}: no subscription on ROS domain {_domain()} within {timeout_s:g} s",
                          file=sys.stderr, flush=True)
                    return 1
                # every subscription the graph shows, so that each one gets the messages (a writer that
                # leaves before a late reader matched takes its transient-local history with it).  On a
                # loaded host a subscription may be discovered only now, asking for more than was offered
                # (the simulator's liveliness lease after the recorder's plain one): then the publisher is
                # made again with the QoS that suits them all, before anything is sent
                start = time.monotonic()
                while time.monotonic() - start < timeout_s:
                    subs = g.get_subscriptions_info_by_topic(topic)
                    wanted = offered_qos([i.qos_profile for i in subs], reliability, durability)
                    if wanted != offered:
                        g.destroy_publisher(pub)
                        offered = wanted
                        pub = g.create_publisher(msg_cls, topic, offered)
                    if pub.get_subscription_count() >= len(subs):
                        break
                    session.spin_once(0.1)
                matched = pub.get_subscription_count()
                if not matched:
                    print(f"topic {topic}: none of its {len(subs)} subscription(s) matched the QoS offered within "
                          f"{timeout_s:g} s (try --qos-reliability / --qos-durability)", file=sys.stderr, flush=True)
                    return 1
                if matched < len(subs):
                    print(f"topic {topic}: {matched} of its {len(subs)} subscriptions matched within {timeout_s:g} s; "
                          "publishing to those", file=sys.stderr, flush=True)
            print("publisher: beginning loop", flush=True)
            count, period, next_at = 0, 1.0 / rate_hz, time.monotonic()
            while times == 0 or count < times:
                now = time.monotonic()
                if now < next_at:
                    session.spin_once(min(0.05, next_at - now))
                    continue
                stamp = g.get_clock().now().to_msg()
                for set_stamp in stamp_now:
                    set_stamp(stamp)
                count += 1
                print(f"publishing #{count}: {msg!r}\n", flush=True)
                pub.publish(msg)
                next_at += period
            pub.wait_for_all_acked(Duration(seconds=1.0))  # delivered before the writer goes away
            session.spin_for(KEEP_ALIVE_S)
            return 0
        finally:
            session.close()

    return _run(body)


# ---------------------------------------------------------------------------------------------
# Command line (registered by formation_tools.cli.build_parser)
# ---------------------------------------------------------------------------------------------
def _timeout_arg(p: argparse.ArgumentParser, what: str) -> None:
    p.add_argument("--timeout", type=float, default=DEFAULT_TIMEOUT_S, metavar="S",
                   help=f"give up after S seconds without {what} (exit 1; default {DEFAULT_TIMEOUT_S:g})")


def _join(args: argparse.Namespace, command: str) -> None:
    from formation_tools.cli import _join_domain

    _join_domain(args, command)  # it checks --timeout too


def cmd_service(args: argparse.Namespace) -> int:
    _join(args, "service")
    if args.service_command == "list":
        return list_services(args.show_types)
    return call_service(args.service, args.type, args.values, timeout_s=args.timeout)


def cmd_node(args: argparse.Namespace) -> int:
    _join(args, "node")
    if args.node_command == "list":
        return list_nodes()
    return node_info(args.node, timeout_s=args.timeout)


def cmd_param(args: argparse.Namespace) -> int:
    _join(args, "param")
    if args.param_command == "list":
        return param_list(args.node, show_types=args.param_type, timeout_s=args.timeout)
    if args.param_command == "get":
        return param_get(args.node, args.name, hide_type=args.hide_type, timeout_s=args.timeout)
    return param_set(args.node, args.name, args.value, timeout_s=args.timeout)


def cmd_inject(args: argparse.Namespace) -> int:
    _join(args, "inject")
    return inject(args.uav, args.kind, args.time, timeout_s=args.timeout, value=args.value)


def cmd_topic_pub(args: argparse.Namespace) -> int:
    _join(args, "topic pub")
    return publish(args.topic, args.type, args.values, once=args.once, rate_hz=args.rate, times=args.times,
                   timeout_s=args.timeout, reliability=args.qos_reliability, durability=args.qos_durability)


def add_topic_pub(topic_sub, domain: argparse.ArgumentParser) -> None:
    """``topic pub``, under the ``topic`` subparsers."""
    t = topic_sub.add_parser("pub", help="what ros2 topic pub does: publish a message given in YAML",
                             parents=[domain])
    t.add_argument("topic")
    t.add_argument("type", metavar="TYPE", help="message type, e.g. geometry_msgs/msg/TwistStamped")
    t.add_argument("values", nargs="?", default="{}", metavar="YAML",
                   help="the message's fields in YAML, e.g. \"{twist: {linear: {x: 1.0}}}\"; 'header: auto' and "
                        "'stamp: now' take the time of sending (default: {}, all fields zero)")
    once = t.add_mutually_exclusive_group()
    once.add_argument("-1", "--once", action="store_true", help="publish one message and exit")
    once.add_argument("-t", "--times", type=int, default=0, metavar="N", help="publish N messages and exit")
    t.add_argument("-r", "--rate", type=float, default=1.0, metavar="HZ", help="publishing rate (default 1)")
    _timeout_arg(t, "a matching subscription (with --once or --times)")
    t.add_argument("--qos-reliability", choices=("reliable", "best_effort"))
    t.add_argument("--qos-durability", choices=("volatile", "transient_local"))
    t.set_defaults(func=cmd_topic_pub)


def add_parsers(sub, domain: argparse.ArgumentParser) -> None:
    """``service``, ``node``, ``param`` and ``inject``, under the top-level subparsers."""
    p = sub.add_parser("service", help="services of the running system: list [-t] | call SERVICE TYPE YAML")
    s = p.add_subparsers(dest="service_command", required=True, metavar="SERVICE_COMMAND")
    c = s.add_parser("list", help="what ros2 service list shows", parents=[domain])
    c.add_argument("-t", "--show-types", action="store_true", help="with each service's type")
    c = s.add_parser("call", help="what ros2 service call prints: the request, then the response",
                     parents=[domain])
    c.add_argument("service")
    c.add_argument("type", metavar="TYPE", help="service type, e.g. formation_msgs/srv/InjectFailure")
    c.add_argument("values", nargs="?", default="{}", metavar="YAML",
                   help="the request's fields in YAML, e.g. \"{uav_id: 4, kind: stop}\" (default: {})")
    _timeout_arg(c, "the service or its response")
    p.set_defaults(func=cmd_service)

    p = sub.add_parser("node", help="nodes of the running system: list | info NODE")
    s = p.add_subparsers(dest="node_command", required=True, metavar="NODE_COMMAND")
    s.add_parser("list", help="what ros2 node list shows", parents=[domain])
    c = s.add_parser("info", help="what ros2 node info shows: topics and services with their types",
                     parents=[domain])
    c.add_argument("node", help="full node name, e.g. /uav2/uav_agent")
    _timeout_arg(c, "the node")
    p.set_defaults(func=cmd_node)

    p = sub.add_parser("param", help="parameters of a running node: list NODE | get NODE NAME | set NODE NAME VALUE")
    s = p.add_subparsers(dest="param_command", required=True, metavar="PARAM_COMMAND")
    c = s.add_parser("list", help="what ros2 param list NODE shows", parents=[domain])
    c.add_argument("node", help="full node name, e.g. /uav3/fdi_monitor")
    c.add_argument("--param-type", action="store_true", help="with each parameter's type")
    _timeout_arg(c, "the node")
    c = s.add_parser("get", help="what ros2 param get prints", parents=[domain])
    c.add_argument("node")
    c.add_argument("name")
    c.add_argument("--hide-type", action="store_true", help="print the value alone")
    _timeout_arg(c, "the node")
    c = s.add_parser("set", help="ask the node to change a parameter; it says which it allows (README)",
                     parents=[domain])
    c.add_argument("node")
    c.add_argument("name")
    c.add_argument("value", help="the new value, in YAML (1.5, true, text)")
    _timeout_arg(c, "the node")
    p.set_defaults(func=cmd_param)

    p = sub.add_parser("inject", help="fail a UAV of the running flight (/sim/inject_failure)", parents=[domain])
    p.add_argument("uav", type=int, metavar="UAV", help="the UAV's id")
    p.add_argument("kind", metavar="KIND", help=f"failure kind, one of {', '.join(FAILURE_KINDS)} (the simulator "
                   "refuses others, with the reason)")
    p.add_argument("time", type=float, nargs="?", default=0.0, metavar="TIME",
                   help="sim time of the failure [s] (default 0: now; a past time is now)")
    p.add_argument("--value", type=float, default=math.nan, metavar="VALUE",
                   help="the kind's VALUE (default: the kind's; README, \"Failure kinds\")")
    _timeout_arg(p, "the simulator's service")
    p.set_defaults(func=cmd_inject)
