"""ROS domains for flights and test runs: one per flight, claimed so that two never mix.

A flight (``scripts/formation fly``) and a test session each hold an exclusive ``flock`` on
``/tmp/formation-ros-domain-<id>.lock`` for the domain they use, for as long as they run, so two
flights started at once on one machine, or a flight and the test suite, never hear each other.
The lock goes with the process: a killed launcher frees its domain.  ``ROS_DOMAIN_ID`` set by the
user (or ``fly --domain N``) is honoured instead, and printed.

ROS-free (no rclpy import): the root ``conftest.py`` claims the suite's domain with it before
anything imports rclpy.
"""

from __future__ import annotations

import fcntl
import json
import os
from pathlib import Path
from typing import IO, Optional

from formation_core.errors import ConfigError

DOMAIN_IDS = range(1, 102)  #: 1..101; 0 is the ROS default, left to interactive use
LOCK_PATH = "/tmp/formation-ros-domain-{}.lock"
_held: dict[int, IO] = {}  # domain -> the open lock file (closing it releases the lock)


def try_lock(path: str) -> Optional[IO]:
    """The open file ``path`` with an exclusive ``flock`` on it, or None when another process holds it
    (closing the file, or the process ending, releases it)."""
    f = open(path, "a+")
    try:
        fcntl.flock(f, fcntl.LOCK_EX | fcntl.LOCK_NB)
    except OSError:
        f.close()
        return None
    return f


def claim(domain_ids: range = DOMAIN_IDS) -> int:
    """Take the first domain no other flight or test run holds; the lock lasts as long as this process.

    Raises
    ------
    RuntimeError : every domain of ``domain_ids`` is held
    """
    for domain_id in domain_ids:
        if domain_id in _held:
            continue
        f = try_lock(LOCK_PATH.format(domain_id))
        if f is None:
            continue
        f.seek(0)
        f.truncate()
        f.write(f"{os.getpid()}\n")
        f.flush()
        _held[domain_id] = f
        return domain_id
    raise RuntimeError(f"no free ROS domain id in {domain_ids.start}..{domain_ids.stop - 1}: all "
                       f"{LOCK_PATH.format('<id>')} are held by other flights or test runs")


def release(domain_id: int) -> None:
    """Give a claimed domain back (it is released anyway when the process ends)."""
    f = _held.pop(domain_id, None)
    if f is not None:
        f.close()


def user_domain() -> Optional[int]:
    """The ``ROS_DOMAIN_ID`` of the environment, when set and not empty; raises :class:`ConfigError`
    for a value ROS would refuse."""
    text = os.environ.get("ROS_DOMAIN_ID", "")
    if not text.strip():
        return None
    return check_domain(text, "ROS_DOMAIN_ID")


def check_domain(value, key: str) -> int:
    """``value`` as a ROS domain id (0 to 232 on Linux with Fast DDS's default ports)."""
    try:
        d = int(value)
    except (TypeError, ValueError):
        d = -1
    if not 0 <= d <= 232:
        raise ConfigError(f"{key}: got {value!r}; allowed: an integer from 0 to 232")
    return d


#: DDS participants (processes) that localhost discovery found each other among here: with 53 (25 UAVs, one
#: process per node) the monitors of UAVs 15 to 25 never discovered every peer (2026-12-15; with subnet
#: discovery all did); ``fly`` discovers over the subnet above this many
LOCALHOST_MAX_PARTICIPANTS = 30


def isolate_environment(domain_id: int, localhost: bool = True) -> None:
    """Put ``domain_id`` (and, with ``localhost``, localhost-only discovery) into ``os.environ``, which
    every node process inherits; call before rclpy is initialised."""
    os.environ["ROS_DOMAIN_ID"] = str(domain_id)
    if localhost:
        os.environ["ROS_AUTOMATIC_DISCOVERY_RANGE"] = "LOCALHOST"
        os.environ.pop("ROS_STATIC_PEERS", None)
    os.environ.pop("ROS_LOCALHOST_ONLY", None)  # deprecated in Jazzy; it would override the range


def running_flight(runs: Path = Path("runs")) -> Optional[tuple[int, str]]:
    """(domain, link) of the flight ``runs/latest-fly`` (else ``runs/latest``) names, while it flies (its
    ``summary.json`` says ``status: flying``); None when there is none. ``fly`` points both at its run
    folder as its nodes start, and a ``sim`` meanwhile moves only ``runs/latest``."""
    for link in ("latest-fly", "latest"):
        try:
            s = json.loads((runs / link / "summary.json").read_text())
        except (OSError, ValueError):
            continue
        if s.get("status") == "flying" and "domain_id" in s:
            return int(s["domain_id"]), f"{runs}/{link}"
    return None


def running_flight_domain(runs: Path = Path("runs")) -> Optional[int]:
    """The domain of :func:`running_flight`, or None."""
    found = running_flight(runs)
    return None if found is None else found[0]


def domain_for_tools(explicit: Optional[int] = None) -> tuple[Optional[int], str]:
    """The domain a second-terminal command (``topic``, ``bag play``) joins, and where it came from:
    ``--domain``, else ``ROS_DOMAIN_ID``, else the running flight of ``runs/latest-fly`` (or
    ``runs/latest``), else ROS's default."""
    if explicit is not None:
        return check_domain(explicit, "--domain"), "--domain"
    d = user_domain()
    if d is not None:
        return d, "ROS_DOMAIN_ID"
    found = running_flight()
    if found is not None:
        return found[0], f"the flight in {found[1]}"
    return None, "the ROS default"
