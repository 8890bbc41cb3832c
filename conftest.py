"""Session-wide ROS isolation for every test under the repo root, and the property tests' settings.

This file is imported by pytest before any test module, hence before any ``import rclpy``: it
claims a ROS domain that no other test run or flight on this machine holds (the lock files of
``formation_tools.domains``, which ``scripts/formation fly`` takes too), and keeps DDS discovery
on localhost, so parallel runs, flights and other users' nodes never see each other. Child
processes started by the tests inherit both variables through ``os.environ``.
"""

import json
import os
from pathlib import Path

import pytest
from hypothesis import settings

from formation_tools import domains, shm

#: the seconds each test file took in a measured run of the suite's first part (scripts/test), to hand the
#: longest out first (pytest_collection_modifyitems)
DURATIONS = Path(__file__).parent / "test" / "durations.json"

# Property tests assert what holds, not how fast: on a loaded 2-core machine the first example of a
# test (imports, first calls) can take longer than hypothesis's default 200 ms deadline. And they draw the same
# examples every run (derandomize): a clean clone has no example database, so each CI run drew new ones, and a
# run could fail on an example no earlier run had met (a ranging tolerance, 2026-12-22). `scripts/test
# --hypothesis-profile explore` draws new ones, as a search for such cases.
settings.register_profile("formation", deadline=None, derandomize=True)
settings.register_profile("explore", deadline=None)
settings.load_profile("formation")

ROS_DOMAIN_ID = domains.claim()
domains.isolate_environment(ROS_DOMAIN_ID, localhost=True)
# the Fast DDS shared-memory files earlier processes left in /dev/shm, which in hundreds hang the start of
# a participant (formation_tools.shm)
shm.clean_stale()


def pytest_report_header(config):
    return (f"ROS_DOMAIN_ID={ROS_DOMAIN_ID} (locked: {domains.LOCK_PATH.format(ROS_DOMAIN_ID)}), "
            "discovery LOCALHOST")


def pytest_unconfigure(config):
    domains.release(ROS_DOMAIN_ID)


@pytest.hookimpl(trylast=True)
def pytest_collection_modifyitems(session, config, items):
    """Under pytest-xdist (``scripts/test``'s first part, ``--dist loadfile --no-loadscope-reorder``): the test
    files in the order of the seconds they took in the last measured run (``test/durations.json``), the longest
    first, each file's tests together and in their order; a file not measured goes after them, in collection
    order.  xdist's own order, by the number of tests in a file, handed the detection grid (3 tests, about 6
    minutes) out at the end.  Every worker sorts the same collection the same way."""
    if not os.environ.get("PYTEST_XDIST_WORKER") or not DURATIONS.is_file():
        return
    seconds = json.loads(DURATIONS.read_text())["seconds"]
    root = Path(config.rootpath)
    files = [_file_of(item, root) for item in items]
    first: dict[str, int] = {}
    for i, f in enumerate(files):
        first.setdefault(f, i)
    order = sorted(range(len(items)), key=lambda i: (-float(seconds.get(files[i], 0.0)), first[files[i]]))
    items[:] = [items[i] for i in order]


def _file_of(item, root: Path) -> str:
    try:
        return Path(item.path).relative_to(root).as_posix()
    except ValueError:
        return str(item.path)
