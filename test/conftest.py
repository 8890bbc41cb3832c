"""Fixtures for the system tests in test/ (ROS isolation itself is in the root conftest.py)."""

import re

import pytest

from ros_process import RosProcess, TestNode


@pytest.fixture(autouse=True)
def no_process_outlives_its_test(monkeypatch):
    """Every process a test starts (``RosProcess.start``) is stopped when the test ends, pass or fail.

    A test that failed before it waited for its ``fly`` left that flight running: in CI on 2026-12-18 the next
    two tests found it on their ROS domain (``another flight is on ROS domain 1``), and one of them had already
    injected a failure into it.  Processes of module-scoped fixtures are started before this fixture and left
    to them (pytest sets up the larger scopes first)."""
    from formation_tools.processes import RosProcess as Process

    started: list = []
    start = Process.start

    def tracked(self, *args, **kwargs):
        out = start(self, *args, **kwargs)
        started.append(self)
        return out

    monkeypatch.setattr(Process, "start", tracked)
    yield
    for proc in started:
        proc.stop()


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
