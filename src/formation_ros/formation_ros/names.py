"""Every topic, frame and node name of the system, in one place.

A node's own topics are relative (:data:`ODOM`, :data:`CMD_VEL`, :data:`ADJACENCY`,
:data:`FDI_INDEX`, :data:`FDI_FAILURE`) and resolve in its ``/uavN`` namespace, so
``--ros-args -r cmd_vel:=...`` remaps them as a ROS user expects; the topics of other UAVs
are absolute, from :func:`uav_topic` and its shorthands.  Frames follow REP 103: ``world`` is
ENU, each UAV's body frame is ``uavN/base_link``.
"""

from __future__ import annotations

import re

WORLD_FRAME = "world"

# -- system-wide topics (absolute) -------------------------------------------------------------
CLOCK = "/clock"
FAULT_EVENTS = "/sim/fault_events"
INJECT_FAILURE = "/sim/inject_failure"
LOCKSTEP_READY = "/lockstep/ready"
LOCKSTEP_DEAD = "/lockstep/dead"
MARKERS = "/formation/markers"
STATES = "/formation/states"  #: the positioning broadcast (formation_msgs/FormationStates)
DIAGNOSTICS = "/diagnostics"
#: lockstep: the simulator's notice that a UAV's radio is lost from a step on (formation_msgs/LockstepAck:
#: participant = the UAV id, step = the onset step): the agents then hold its last sample
RADIO_SILENT = "/lockstep/radio_silent"
LEAVE_NOTICES = "/formation/leave"  #: formation_msgs/LeaveNotice: a UAV leaves the formation

# -- one UAV's topics, relative to its namespace /uavN ------------------------------------------
ODOM = "odom"
GROUND_TRUTH = "ground_truth"
CMD_VEL = "cmd_vel"
ADJACENCY = "adjacency"
FDI_INDEX = "fdi/index"
FDI_FAILURE = "fdi/failure"
LEAVE = "leave"  #: the monitor's service formation_msgs/srv/LeaveFormation (/uavN/leave)

# -- node names ------------------------------------------------------------------------------------
SIM_NODE = "sim_world"
AGENT_NODE = "uav_agent"
MONITOR_NODE = "fdi_monitor"


def namespace(uav: int) -> str:
    """``/uavN``: the namespace of UAV ``uav``'s agent and monitor."""
    return f"/uav{uav}"


def uav_of_namespace(ns: str) -> int:
    """The id in ``/uavN``; raises ValueError otherwise."""
    head = ns.strip("/")
    if not head.startswith("uav") or not head[3:].isdigit():
        raise ValueError(f"namespace {ns!r} is not /uavN")
    return int(head[3:])


def uav_topic(uav: int, relative: str) -> str:
    """The absolute name of UAV ``uav``'s topic ``relative`` (``uav_topic(2, ODOM) == '/uav2/odom'``)."""
    return f"{namespace(uav)}/{relative}"


def odom_topic(uav: int) -> str:
    return uav_topic(uav, ODOM)


def ground_truth_topic(uav: int) -> str:
    return uav_topic(uav, GROUND_TRUTH)


def cmd_topic(uav: int) -> str:
    return uav_topic(uav, CMD_VEL)


def adjacency_topic(uav: int) -> str:
    return uav_topic(uav, ADJACENCY)


def fdi_index_topic(uav: int) -> str:
    return uav_topic(uav, FDI_INDEX)


def failure_topic(uav: int) -> str:
    return uav_topic(uav, FDI_FAILURE)


# -- a pod's topics (formation_ros.podlink: fly --layout pods --transport pod) -----------------------
PODS_NAMESPACE = "/pods"  #: the namespace of a pod process's own node (/pods/pod1)
#: how a flight's nodes send their step streams: each node its own topics, or one message per pod (--layout pods)
TRANSPORTS = ("topics", "pod")
_POD_NAME = re.compile(r"[A-Za-z][A-Za-z0-9_]*")


def is_pod_name(name: str) -> bool:
    """A pod's name is a ROS name of one token: a letter, then letters, digits or ``_`` (``pod1``)."""
    return _POD_NAME.fullmatch(name) is not None


def pod_node(pod: str) -> str:
    """``/pods/<pod>``: the pod's own node, the writer of its messages."""
    return f"{PODS_NAMESPACE}/{pod}"


POD_ANSWERS = "answers"


def pod_answers_topic(pod: str) -> str:
    """``/pods/<pod>/answers``: the pod's agent commands and its monitors' answers (formation_msgs/PodAnswers)."""
    return f"{pod_node(pod)}/{POD_ANSWERS}"


def pod_index_topic(pod: str) -> str:
    """``/pods/<pod>/fdi/index``: the pod's monitors' index arrays (formation_msgs/PodIndices)."""
    return f"{pod_node(pod)}/{FDI_INDEX}"


def pod_of_topic(topic: str) -> "str | None":
    """The pod of ``/pods/<pod>/answers`` or ``/pods/<pod>/fdi/index``, else None."""
    prefix = PODS_NAMESPACE + "/"
    if not topic.startswith(prefix):
        return None
    pod, _, rel = topic[len(prefix):].partition("/")
    return pod if pod and rel in (POD_ANSWERS, FDI_INDEX) else None


def body_frame(uav: int) -> str:
    """``uavN/base_link``: the child frame of UAV ``uav``'s odometry."""
    return f"uav{uav}/base_link"


def agent_name(uav: int) -> str:
    """``uavN/uav_agent``: agent ``uav`` as a lockstep participant (and its node's full name)."""
    return f"uav{uav}/{AGENT_NODE}"


def monitor_name(uav: int) -> str:
    """``uavN/fdi_monitor``: monitor ``uav`` as a lockstep participant (and its node's full name)."""
    return f"uav{uav}/{MONITOR_NODE}"


def stream_writer(topic: str) -> "str | None":
    """The one node that writes ``topic`` by design, fully qualified (``/uav3/odom`` -> ``/sim_world``),
    or None for a topic with many writers (``/diagnostics``, ``/lockstep/ready``, ...)."""
    if topic in (CLOCK, STATES):
        return "/" + SIM_NODE
    pod = pod_of_topic(topic)
    if pod is not None:
        return pod_node(pod)
    head, _, rel = topic.strip("/").partition("/")
    try:
        uav_of_namespace(head)
    except ValueError:
        return None
    if rel in (ODOM, GROUND_TRUTH):
        return "/" + SIM_NODE
    if rel == CMD_VEL:
        return f"/{head}/{AGENT_NODE}"
    if rel in (ADJACENCY, FDI_INDEX, FDI_FAILURE):
        return f"/{head}/{MONITOR_NODE}"
    return None


def parameter_section(node_name: str) -> str:
    """The key of a node's section in a parameter file: its fully qualified name (``/uav2/fdi_monitor``)."""
    return "/" + node_name.lstrip("/")


def input_topic(kind: str, uav: int) -> str:
    """The topic of an input named by the lockstep rules (``('odom', 3)`` -> ``/uav3/odom``; a
    monitor's ``('states', 3)`` -> the positioning broadcast, which carries UAV 3's state)."""
    if kind == "states":
        return STATES
    return uav_topic(uav, {"odom": ODOM, "fdi_index": FDI_INDEX, "adjacency": ADJACENCY}[kind])
