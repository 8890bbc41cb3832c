"""System test of the built workspace: formation_msgs over real DDS between two processes.

probe_node (formation_tools) runs as a separate OS process from install/, as ``ros2 run``
would start it; the pytest process subscribes on the isolated ROS domain.
"""

import pytest

from formation_msgs.msg import Adjacency
from ros_process import find_executable

pytestmark = pytest.mark.system

TOPIC = "probe/adjacency"


@pytest.fixture
def probe_node_exe():
    return find_executable("formation_tools", "probe_node")


def test_probe_node_publishes_adjacency_and_exits_cleanly(ros_node, ros_process, probe_node_exe):
    proc = ros_process([probe_node_exe, "--ros-args", "-p", "uav_id:=3"])

    ros_node.wait_for_publisher(TOPIC, timeout_s=20.0, processes=[proc])
    msg = ros_node.wait_for_message(Adjacency, TOPIC, timeout_s=20.0, processes=[proc])

    assert msg.uav_id == 3
    assert msg.stable and msg.spanning_tree
    assert msg.stability_margin < 0.0

    # Post-shutdown checks: SIGINT is a clean exit, and nothing went wrong on the way.
    returncode = proc.stop()
    log = proc.log_text()
    assert returncode == 0, f"exit code {returncode}; log:\n{log}"
    assert "Traceback" not in log, log
    assert "uav_id=3" in log


def test_probe_node_rejects_out_of_range_uav_id(ros_process, probe_node_exe):
    proc = ros_process([probe_node_exe, "--ros-args", "-p", "uav_id:=0"])

    returncode = proc.wait(timeout_s=20.0)
    log = proc.log_text()

    assert returncode != 0, log
    assert "uav_id" in log, log
    assert "Traceback" not in log, log
