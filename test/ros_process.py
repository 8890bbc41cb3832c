"""System-test helpers: the launch_testing pattern, written with pytest.

The process management (``RosProcess``: start a node process with its log file, check it,
stop it with SIGINT, SIGTERM, SIGKILL) is the launcher's own, in
``formation_tools.processes``; this module adds ``TestNode``, an rclpy node in the pytest
process with spin-until helpers.
"""

from __future__ import annotations

import time
from typing import Callable, Sequence

import rclpy
from rclpy.context import Context
from rclpy.executors import SingleThreadedExecutor
from rclpy.node import Node

from formation_tools.processes import RosProcess, RosProcessError, find_executable  # noqa: F401 (re-exported)


class TestNode:
    """An rclpy node in the pytest process, on its own Context, with spin-until helpers."""

    __test__ = False  # not a test class, despite the name

    def __init__(self, name: str = "pytest_probe") -> None:
        self.context = Context()
        rclpy.init(context=self.context)
        self.node = Node(name, context=self.context)
        self.executor = SingleThreadedExecutor(context=self.context)
        self.executor.add_node(self.node)

    def spin_until(self, condition: Callable[[], bool], timeout_s: float, what: str,
                   processes: Sequence[RosProcess] = ()) -> None:
        """Spin until ``condition()`` is true; fail naming ``what`` after ``timeout_s``.

        Any of ``processes`` dying meanwhile fails at once, with its log tail.
        """
        deadline = time.monotonic() + timeout_s
        while not condition():
            for p in processes:
                p.check_alive()
            if time.monotonic() > deadline:
                raise RosProcessError(f"timed out after {timeout_s} s waiting for {what}")
            self.executor.spin_once(timeout_sec=0.05)

    def wait_for_publisher(self, topic: str, timeout_s: float = 20.0,
                           processes: Sequence[RosProcess] = ()) -> None:
        """Wait until discovery shows at least one publisher on ``topic``."""
        self.spin_until(lambda: self.node.count_publishers(topic) > 0, timeout_s,
                        f"a publisher on {topic}", processes)

    def wait_for_message(self, msg_type, topic: str, timeout_s: float = 20.0,
                         predicate: Callable[[object], bool] = lambda _msg: True,
                         processes: Sequence[RosProcess] = ()):
        """Subscribe to ``topic`` and return the first message satisfying ``predicate``."""
        received = []

        def on_msg(msg) -> None:
            if not received and predicate(msg):
                received.append(msg)

        sub = self.node.create_subscription(msg_type, topic, on_msg, 10)
        try:
            self.spin_until(lambda: bool(received), timeout_s,
                            f"a {msg_type.__name__} on {topic}", processes)
        finally:
            self.node.destroy_subscription(sub)
        return received[0]

    def close(self) -> None:
        self.executor.shutdown()
        self.node.destroy_node()
        self.context.try_shutdown()
