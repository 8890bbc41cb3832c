"""Session-wide ROS isolation for every test under the repo root, and the property tests' settings.

This file is imported by pytest before any test module, hence before any ``import rclpy``: it
claims a ROS domain that no other test run or flight on this machine holds (the lock files of
``formation_tools.domains``, which ``scripts/formation fly`` takes too), and keeps DDS discovery
on localhost, so parallel runs, flights and other users' nodes never see each other. Child
processes started by the tests inherit both variables through ``os.environ``.
"""

from hypothesis import settings

from formation_tools import domains, shm

# Property tests assert what holds, not how fast: on a loaded 2-core machine the first example of a
# test (imports, first calls) can take longer than hypothesis's default 200 ms deadline.
settings.register_profile("formation", deadline=None)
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
