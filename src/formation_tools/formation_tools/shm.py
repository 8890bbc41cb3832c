"""Fast DDS shared-memory files that no process uses any more, removed (``/dev/shm/fastrtps_*``).

Every Fast DDS participant on a host opens shared-memory ports and segments as files in ``/dev/shm``
(``fastrtps_port7001`` with its ``sem.fastrtps_port7001_mutex``, ``fastrtps_<16 hex>`` segments).
A process that is killed leaves its files behind, and so do many that stop cleanly: 282 were left
after three flights here, and with 324 a 12-UAV and a 25-UAV flight hung at start, inside
``rclpy.Node()``, creating their participants (README, "How the commands grow with N").

Fast DDS's own cleaner (``fastdds shm clean``) finds the files it may remove by their ``_el``/``_sl``
lock files, which the Fast DDS of these wheels does not write: it finds nothing here.  This module
is written by hand for that reason: a file is stale when no live process maps it (``/proc/*/maps``, as
every participant that uses a port or segment maps it) and it is older than ``min_age_s`` (a file
just created is not mapped yet), and nothing is removed while any Fast DDS file is mapped: a
live participant opens a port's files again by name, so a file it does not map at the moment may
still be its own (removing them under a running flight stalled it: a node's input stopped
arriving).  Only files of this user are touched: with their ``0644`` mode no
other user's process can map them for writing, so the processes whose maps this user can read are
all that could use them.
"""

from __future__ import annotations

import os
import time
from pathlib import Path

SHM_DIR = Path("/dev/shm")
PREFIXES = ("fastrtps_", "sem.fastrtps_")


def mapped_files(proc: Path = Path("/proc")) -> set[str]:
    """The paths every process this user can read maps (``/proc/<pid>/maps``)."""
    out: set[str] = set()
    for entry in proc.iterdir():
        if not entry.name.isdigit():
            continue
        try:
            text = (entry / "maps").read_text()
        except (OSError, UnicodeDecodeError):  # gone, or not ours to read
            continue
        for line in text.splitlines():
            parts = line.split(None, 5)
            if len(parts) == 6 and parts[5].startswith("/"):
                out.add(parts[5].removesuffix(" (deleted)"))
    return out


def clean_stale(shm_dir: Path = SHM_DIR, min_age_s: float = 30.0) -> tuple[list[str], int]:
    """Remove this user's Fast DDS files in ``shm_dir`` that no process maps and that are older than
    ``min_age_s``; returns the names removed and how many Fast DDS files are left."""
    try:
        files = [p for p in shm_dir.iterdir() if p.name.startswith(PREFIXES)]
    except OSError:
        return [], 0
    if not files:
        return [], 0
    in_use, uid, now = mapped_files(), os.getuid(), time.time()
    if any(str(path) in in_use for path in files):
        # a participant is alive on this host (another flight, a test's node): it may open a port's
        # files again by name at any time (a port's semaphore is opened for a send and closed), and one
        # removed under it splits its port in two, so samples stop arriving; remove nothing
        return [], len(files)
    removed = []
    for path in files:
        try:
            st = path.stat()
        except OSError:
            continue
        if st.st_uid != uid or now - st.st_mtime < min_age_s or str(path) in in_use:
            continue
        try:
            path.unlink()
        except OSError:
            continue
        removed.append(path.name)
    return sorted(removed), len(files) - len(removed)
