"""``formation_pod``: several formation nodes in one process, as ROS 2 composition loads them.

Each node keeps its own name, namespace, parameters and topics (its own ``--ros-args``, not the
process's); only the process boundary moves.  The nodes share one executor; in lockstep the monitors
of a pod share one :class:`~formation_core.fdi.twin.TwinPool`, as the in-process run's monitors do
(``fdi_monitor.node.process_pool``: they are all at one step, so each judged UAV's predictions are
flown once per pod; the numbers are the same either way).  In real time each keeps its own: the
monitors of a pod are at different steps there, and a shared pool dropped the predictions a monitor
one step behind still needed (a ``KeyError`` that stopped the pod).  The simulator is never in a pod
(it runs its own stepping loop)::

    formation_pod --params-file runs/latest/params.yaml uav_agent@/uav1 fdi_monitor@/uav1

``--transport pod --pod pod1 --pods pod1,pod2`` sends the pod's commands and index arrays as one message per
pod and wake-up (``/pods/pod1/answers``, ``/pods/pod1/fdi/index``) instead of one per UAV, and its agents read
their neighbours from the positioning broadcast (formation_ros.podlink; docs/design.md, "Speed: the levers").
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


def parse(argv: list[str]) -> tuple[str, list[tuple[str, str]], Optional[tuple[str, list[str]]]]:
    parser = argparse.ArgumentParser(prog="formation_pod", description=__doc__.splitlines()[0])
    parser.add_argument("--params-file", required=True, help="the ROS parameter file of the flight")
    parser.add_argument("--transport", choices=names.TRANSPORTS, default="topics",
                        help="topics: every node its own topics (default); pod: one message per pod and step each "
                             "way (needs --pod and --pods)")
    parser.add_argument("--pod", help="this pod's name (--transport pod): a ROS name, e.g. pod1")
    parser.add_argument("--pods", help="every pod of the flight, comma-separated (--transport pod), e.g. pod1,pod2")
    parser.add_argument("nodes", nargs="+", metavar="NODE@NAMESPACE",
                        help=f"a node to run: one of {sorted(KINDS)}, '@', its namespace (/uavN)")
    args = parser.parse_args(argv)
    nodes = []
    for item in args.nodes:
        kind, _, ns = item.partition("@")
        if kind not in KINDS or not ns.startswith("/"):
            parser.error(f"node {item!r}: allowed: <{'|'.join(sorted(KINDS))}>@/uavN")
        nodes.append((kind, ns))
    pod = None
    if args.transport == "pod":
        pods = [p for p in (args.pods or "").split(",") if p]
        for name, value in (("--pod", [args.pod] if args.pod else []), ("--pods", pods)):
            if not value or any(not names.is_pod_name(p) for p in value):
                parser.error(f"{name} {','.join(value) or '(missing)'}: allowed with --transport pod: ROS names "
                             f"(a letter, then letters, digits or _), e.g. --pod pod1 --pods pod1,pod2")
        if args.pod not in pods:
            parser.error(f"--pod {args.pod}: allowed: one of --pods {','.join(pods)}")
        pod = (args.pod, pods)
    elif args.pod or args.pods:
        parser.error("--pod and --pods: allowed with --transport pod only")
    return args.params_file, nodes, pod


def main(argv: Optional[list[str]] = None) -> int:
    params, nodes, pod = parse(list(sys.argv[1:] if argv is None else argv))
    makers = [lambda kind=kind, ns=ns: KINDS[kind](**node_arguments(ns, params)) for kind, ns in nodes]
    return run_node(makers, args=["formation_pod"], pod=pod)


if __name__ == "__main__":
    sys.exit(main())
