"""Session-wide ROS isolation for every test under the repo root.

This file is imported by pytest before any test module, hence before any ``import rclpy``:
it picks a ROS domain that no other test run on this machine holds, and keeps DDS discovery
on localhost, so parallel runs (and other users' nodes) never see each other. Child
processes started by the tests inherit both variables through ``os.environ``.
"""

import fcntl
import os

DOMAIN_IDS = range(1, 102)  # 1..101; 0 is the ROS default and left to interactive use
LOCK_PATH = "/tmp/formation-ros-domain-{}.lock"

_domain_lock = None  # open file holding the flock; closed (released) when the session ends


def _claim_domain_id() -> int:
    """Take an exclusive, non-blocking flock on the first free domain lock file."""
    global _domain_lock
    for domain_id in DOMAIN_IDS:
        f = open(LOCK_PATH.format(domain_id), "a+")
        try:
            fcntl.flock(f, fcntl.LOCK_EX | fcntl.LOCK_NB)
        except OSError:
            f.close()
            continue
        f.seek(0)
        f.truncate()
        f.write(f"{os.getpid()}\n")
        f.flush()
        _domain_lock = f
        return domain_id
    raise RuntimeError(
        f"no free ROS domain id in {DOMAIN_IDS.start}..{DOMAIN_IDS.stop - 1}: "
        f"all {LOCK_PATH.format('<id>')} are locked by other test runs"
    )


ROS_DOMAIN_ID = _claim_domain_id()
os.environ["ROS_DOMAIN_ID"] = str(ROS_DOMAIN_ID)
os.environ["ROS_AUTOMATIC_DISCOVERY_RANGE"] = "LOCALHOST"
os.environ.pop("ROS_STATIC_PEERS", None)
os.environ.pop("ROS_LOCALHOST_ONLY", None)  # deprecated in Jazzy; would override the range


def pytest_report_header(config):
    return f"ROS_DOMAIN_ID={ROS_DOMAIN_ID} (locked: {LOCK_PATH.format(ROS_DOMAIN_ID)}), discovery LOCALHOST"


def pytest_unconfigure(config):
    global _domain_lock
    if _domain_lock is not None:
        _domain_lock.close()
        _domain_lock = None
