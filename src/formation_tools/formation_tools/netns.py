"""``fly --hosts netns``: every UAV on a "host" of its own, made of Linux network namespaces.

One flight makes, and removes at its end (or on Ctrl-C, or at the next flight's start when a
killed launcher left them):

- a Linux bridge ``fmbr<T>`` in the launcher's namespace, the flight's network ``10.<T>.0.0/16``;
- the namespace ``formation-<T>-sim`` (``sim_world`` and the bag recorder, at ``10.<T>.0.2``) and
  one ``formation-<T>-uav<N>`` per UAV (its ``uav_agent`` and ``fdi_monitor``, at ``10.<T>.1.<N>``),
  each with its loopback and one veth pair, ``eth0`` inside and ``fm<T>h<k>`` on the bridge, and a
  multicast route (DDS discovery is multicast);
- a veth pair ``fmh<T>`` / ``fmh<T>p`` that puts the launcher itself (its progress node) on the
  bridge at ``10.<T>.0.1``.

``T`` (10 to 250) is claimed per flight with a lock file, as the ROS domain is
(``/tmp/formation-netns-<T>.lock``), so two flights never share a name or a subnet.  Every node
process runs under ``ip netns exec`` with ``FASTDDS_BUILTIN_TRANSPORTS=UDPv4``: no shared-memory
transport, so the "hosts" share nothing but the UDP network, as separate machines do.
``cut(uav)`` sets that UAV's ``eth0`` down: its messages are cut both ways.
"""

from __future__ import annotations

import os
import re
import shutil
import signal
import subprocess
import threading
from dataclasses import dataclass, field
from typing import IO, Optional, Sequence

from formation_core.errors import ConfigError
from formation_tools.domains import try_lock

TAGS = range(10, 251)
LOCK_PATH = "/tmp/formation-netns-{}.lock"
SIM_HOST = "sim"


class HostsError(ConfigError):
    """``--hosts netns`` cannot run here (the reason and what to do in the message)."""


def unavailable() -> Optional[str]:
    """Why namespaces cannot be made here, or None when they can."""
    if os.geteuid() != 0:
        return "--hosts netns needs root (it makes network namespaces, veth pairs and a bridge); run it as root"
    if shutil.which("ip") is None:
        return "--hosts netns needs the `ip` command (iproute2), which is not installed"
    probe = subprocess.run(["ip", "netns", "list"], capture_output=True, text=True)
    if probe.returncode != 0:
        return f"--hosts netns: `ip netns` does not work here: {probe.stderr.strip() or probe.returncode}"
    return None


def _ip(*args: str, check: bool = True) -> subprocess.CompletedProcess:
    proc = subprocess.run(["ip", *args], capture_output=True, text=True)
    if check and proc.returncode != 0:
        raise HostsError(f"`ip {' '.join(args)}` failed: {proc.stderr.strip()}")
    return proc


@dataclass
class Hosts:
    """The namespaces of one flight: ``prefix(host)`` runs a command on a host, ``cut(uav)`` cuts its link."""

    uavs: Sequence[int]
    tag: int = 0
    made: list[str] = field(default_factory=list)  #: the namespaces made, to remove
    links: list[str] = field(default_factory=list)  #: the links made in the launcher's namespace, to remove
    cut_uavs: list[int] = field(default_factory=list)
    _lock: Optional[IO] = None

    # names -----------------------------------------------------------------------------------
    def namespace(self, host: str | int) -> str:
        """``formation-<T>-sim`` or ``formation-<T>-uav<N>``."""
        return f"formation-{self.tag}-{host if host == SIM_HOST else f'uav{host}'}"

    @property
    def bridge(self) -> str:
        return f"fmbr{self.tag}"

    @property
    def subnet(self) -> str:
        return f"10.{self.tag}.0.0/16"

    def address(self, host: str | int) -> str:
        return f"10.{self.tag}.0.2" if host == SIM_HOST else f"10.{self.tag}.1.{int(host)}"

    def prefix(self, host: str | int) -> list[str]:
        """The argv prefix that runs a command on ``host`` (``sim`` or a UAV id)."""
        return ["ip", "netns", "exec", self.namespace(host)]

    # life ------------------------------------------------------------------------------------
    def __enter__(self) -> "Hosts":
        self.create()
        return self

    def __exit__(self, *exc) -> None:
        self.destroy()

    def _claim(self) -> None:
        for tag in TAGS:
            f = try_lock(LOCK_PATH.format(tag))
            if f is None:
                continue
            if _ip("-4", "-o", "addr", "show", "to", f"10.{tag}.0.0/16").stdout.strip() and \
                    not _ip("link", "show", f"fmh{tag}", check=False).returncode == 0:
                f.close()  # someone else's network uses this subnet: not ours to take
                continue
            self.tag, self._lock = tag, f
            return
        raise HostsError(f"no free network tag in {TAGS.start}..{TAGS.stop - 1} ({LOCK_PATH.format('<T>')})")

    def _sweep(self) -> None:
        """Remove what a killed flight with this tag left (its lock is free now, so it is gone)."""
        for ns in _ip("netns", "list").stdout.split("\n"):
            name = ns.split(" ")[0]
            if name.startswith(f"formation-{self.tag}-"):
                _ip("netns", "del", name, check=False)
        for link in [*_host_links(self.tag), f"fmh{self.tag}", self.bridge]:
            _ip("link", "del", link, check=False)

    def create(self) -> None:
        """Make the bridge, the launcher's link and every host; on an error, remove what was made."""
        if (why := unavailable()) is not None:
            raise HostsError(why)
        self._claim()
        self._sweep()
        try:
            _ip("link", "add", self.bridge, "type", "bridge")
            self.links.append(self.bridge)
            with open(f"/sys/class/net/{self.bridge}/bridge/multicast_snooping", "w") as fh:
                fh.write("0")  # flood multicast: no IGMP querier on this network
            _ip("link", "set", self.bridge, "up")
            own = f"fmh{self.tag}"
            _ip("link", "add", own, "type", "veth", "peer", "name", f"{own}p")
            self.links.append(own)
            _ip("link", "set", f"{own}p", "master", self.bridge, "up")
            _ip("addr", "add", f"10.{self.tag}.0.1/16", "dev", own)
            _ip("link", "set", own, "up")
            for k, host in enumerate([SIM_HOST, *self.uavs]):
                self._host(host, f"fm{self.tag}h{k}")
        except BaseException:
            self.destroy()
            raise

    def _host(self, host: str | int, veth: str) -> None:
        ns = self.namespace(host)
        _ip("netns", "add", ns)
        self.made.append(ns)
        _ip("link", "add", veth, "type", "veth", "peer", "name", f"{veth}p")
        self.links.append(veth)  # removed by name: a deleted namespace frees its veths only later
        _ip("link", "set", f"{veth}p", "netns", ns)
        _ip("-n", ns, "link", "set", f"{veth}p", "name", "eth0")
        _ip("link", "set", veth, "master", self.bridge, "up")
        _ip("-n", ns, "addr", "add", f"{self.address(host)}/16", "dev", "eth0")
        _ip("-n", ns, "link", "set", "lo", "up")
        _ip("-n", ns, "link", "set", "eth0", "up")
        _ip("-n", ns, "route", "add", "224.0.0.0/4", "dev", "eth0")

    def cut(self, uav: int) -> None:
        """``ip link set eth0 down`` in the UAV's namespace: nothing in or out but its own loopback."""
        _ip("-n", self.namespace(uav), "link", "set", "eth0", "down")
        self.cut_uavs.append(uav)

    def destroy(self) -> None:
        """Remove every namespace (their veths go with them), the launcher's link and the bridge; a Ctrl-C
        meanwhile is ignored, so that nothing is left half removed."""
        main = threading.current_thread() is threading.main_thread()
        previous = signal.signal(signal.SIGINT, signal.SIG_IGN) if main else None
        try:
            for link in reversed(self.links):  # the veths first: deleting one end removes the pair at once
                _ip("link", "del", link, check=False)
            for ns in reversed(self.made):
                _ip("netns", "del", ns, check=False)
            self.made, self.links = [], []
            if self._lock is not None:
                self._lock.close()
                self._lock = None
        finally:
            if main:
                signal.signal(signal.SIGINT, previous)

    def leftovers(self) -> list[str]:
        """The namespaces and links of this tag still there (none after :meth:`destroy`)."""
        tag = self.tag
        out = [n.split(" ")[0] for n in _ip("netns", "list").stdout.split("\n") if n.startswith(f"formation-{tag}-")]
        links = _ip("-o", "link", "show").stdout
        out += [name for name in (f"fmbr{tag}", f"fmh{tag}") if f": {name}:" in links or f": {name}@" in links]
        return out + _host_links(tag)


def _host_links(tag: int) -> list[str]:
    """The bridge-side veths ``fm<T>h<k>`` in the launcher's namespace.  The kernel removes a deleted
    namespace's devices asynchronously, so after ``ip netns del`` a veth can outlive its namespace for a
    moment; the next flight with this tag (its lock free again) would then fail on ``File exists``."""
    names = re.findall(r"^\d+: (fm%dh\d+)[@:]" % tag, _ip("-o", "link", "show").stdout, flags=re.M)
    return sorted(set(names))


#: the nodes' teardown limit in a netns flight [s] (formation_ros.node.TEARDOWN_LIMIT_S, 1 s on one host):
#: after a cut, destroying the entities matched with the unreachable host's took 2.1 s in sim_world
#: (2026-12-15), until DDS drops that host's participant at the end of its lease
TEARDOWN_LIMIT_S = "5"


def environment() -> dict[str, str]:
    """What every process of a netns flight needs in its environment: DDS over UDPv4 only (no shared
    memory between hosts), discovery on the subnet (multicast), not on localhost, and the teardown
    limit above (unless the user set one)."""
    return {"FASTDDS_BUILTIN_TRANSPORTS": "UDPv4", "ROS_AUTOMATIC_DISCOVERY_RANGE": "SUBNET",
            "FORMATION_TEARDOWN_LIMIT_S": os.environ.get("FORMATION_TEARDOWN_LIMIT_S", TEARDOWN_LIMIT_S)}


def parse_cut(text: str, ids: Sequence[int]) -> tuple[int, float]:
    """``UAV@TIME`` of ``--cut-link``: the UAV and the sim time [s] its link goes down."""
    from formation_core.scenario import parse_failure

    try:
        uav_s, _, time_s = text.partition("@")
        f = parse_failure({"uav": int(uav_s), "time_s": float(time_s)}, f"--cut-link {text}", ids)
    except ValueError as exc:
        if isinstance(exc, ConfigError):
            raise
        raise ConfigError(f"--cut-link {text}: got {text!r}; allowed: UAV@TIME, a UAV id and a sim time >= 0 s, "
                          "for example 3@20") from None
    return f.uav, f.time_s
