"""Fixtures for the system tests in test/ (ROS isolation itself is in the root conftest.py)."""

import re

import pytest

from ros_process import RosProcess, TestNode


@pytest.fixture
def ros_node():
    """An rclpy node in the pytest process, on a fresh Context, shut down after the test."""
    node = TestNode(name="pytest_probe")
    try:
        yield node
    finally:
        node.close()


@pytest.fixture
def ros_process(tmp_path, request):
    """Factory: ``ros_process(argv, env=None)`` starts a node process logging to tmp_path.

    Every process still running at teardown is stopped (SIGINT, SIGTERM, SIGKILL). A test that
    checks the shutdown calls ``proc.stop()`` itself and asserts on the returned exit code.
    """
    started: list[RosProcess] = []

    def start(argv, env=None, log_name=None) -> RosProcess:
        stem = log_name or re.sub(r"[^A-Za-z0-9_.-]+", "_", str(argv[0]).rsplit("/", 1)[-1])
        log_path = tmp_path / f"{len(started):02d}_{stem}.log"
        proc = RosProcess(argv, log_path, env=env).start()
        started.append(proc)
        return proc

    yield start
    for proc in started:
        proc.stop()
