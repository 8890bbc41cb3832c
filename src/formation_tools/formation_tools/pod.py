"""``formation_pod``: several formation nodes in one process, as ROS 2 composition loads them.

Each node keeps its own name, namespace, parameters and topics (its own ``--ros-args``, not the
process's); only the process boundary moves.  The nodes share one executor, and the monitors of a
pod share one :class:`~formation_core.fdi.twin.TwinPool`, as the in-process run's monitors do: in
lockstep they reset their predictions on the same step from the same broadcast, so one twin is
advanced per pod instead of one per monitor (the numbers are the same either way).  The simulator
is never in a pod (it runs its own stepping loop)::

    formation_pod --params-file runs/latest/params.yaml uav_agent@/uav1 fdi_monitor@/uav1
"""

from __future__ import annotations

import argparse
import sys
from typing import Optional

from fdi_monitor.node import MonitorNode
from formation_ros import names
from formation_ros.node import node_arguments, run_node
from uav_agent.node import AgentNode

KINDS = {names.AGENT_NODE: AgentNode, names.MONITOR_NODE: MonitorNode}


def parse(argv: list[str]) -> tuple[str, list[tuple[str, str]]]:
    parser = argparse.ArgumentParser(prog="formation_pod", description=__doc__.splitlines()[0])
    parser.add_argument("--params-file", required=True, help="the ROS parameter file of the flight")
    parser.add_argument("nodes", nargs="+", metavar="NODE@NAMESPACE",
                        help=f"a node to run: one of {sorted(KINDS)}, '@', its namespace (/uavN)")
    args = parser.parse_args(argv)
    nodes = []
    for item in args.nodes:
        kind, _, ns = item.partition("@")
        if kind not in KINDS or not ns.startswith("/"):
            parser.error(f"node {item!r}: allowed: <{'|'.join(sorted(KINDS))}>@/uavN")
        nodes.append((kind, ns))
    return args.params_file, nodes


def share_twins(node: MonitorNode, pools: dict) -> MonitorNode:
    """Give ``node``'s monitor the pod's twin pool for its parameters (the first monitor's own)."""
    own = node.core.twins
    node.core.twins = pools.setdefault(own.signature(), own)
    if node.core.conformance is not None:
        node.core.conformance.pool = node.core.twins.predictions
    return node


def main(argv: Optional[list[str]] = None) -> int:
    params, nodes = parse(list(sys.argv[1:] if argv is None else argv))
    pools: dict = {}

    def make(kind: str, ns: str):
        node = KINDS[kind](**node_arguments(ns, params))
        return share_twins(node, pools) if kind == names.MONITOR_NODE else node

    makers = [lambda kind=kind, ns=ns: make(kind, ns) for kind, ns in nodes]
    return run_node(makers, args=["formation_pod"])


if __name__ == "__main__":
    sys.exit(main())
