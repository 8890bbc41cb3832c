"""Nothing foreign is taken as truth: a second writer on a UAV's streams during a real flight.

The attack of the hardening issue, on the real system: the test process publishes a spoofed
``/uav3/odom`` and a spoofed positioning broadcast ``/formation/states`` (UAV 3 30 m off, at each
new sim time, with the simulator's own stamps) and a rogue ``/uav4/cmd_vel`` (5 m/s) while a
lockstep flight flies.  Every reader follows the writer it
accepted first, so the flight's numbers are those of the in-process run, bit for bit; the second
writer is named on /diagnostics and in the summary, and its samples are kept in the bag apart.
"""

from __future__ import annotations

import json

import numpy as np
import pytest
from geometry_msgs.msg import TwistStamped
from nav_msgs.msg import Odometry
from rosgraph_msgs.msg import Clock
from test_fly_system import assert_same_as_the_in_process_run, node_logs_are_clean, start_fly

from formation_core import scenario as S
from formation_msgs.msg import FormationStates
from formation_ros import conversions as cv
from formation_ros import names, qos
from formation_tools.bags.read import read_messages

pytestmark = [pytest.mark.system, pytest.mark.slow]


@pytest.mark.lockstep
@pytest.mark.timeout(300)
def test_a_spoofed_odometry_and_a_rogue_command_change_nothing_and_are_reported(tmp_path, ros_node):
    fly, run_dir = start_fly(tmp_path, "--fail", "2@4", "--duration", "14")
    node = ros_node.node
    odom_pub = node.create_publisher(Odometry, names.odom_topic(3), qos.STREAM)
    cmd_pub = node.create_publisher(TwistStamped, names.cmd_topic(4), qos.STREAM)
    states_pub = node.create_publisher(FormationStates, names.STATES, qos.STREAM)
    now = [0.0]
    node.create_subscription(Clock, names.CLOCK, lambda m: now.__setitem__(0, cv.clock_s(m)), qos.CLOCK)
    sent = [0, 0]
    last = [None]

    def attack() -> bool:
        # once per new sim time, with that step's stamp, 30 m off / 5 m/s.  A spoofer that sends faster
        # than the simulator could reach the accepted writer's next sequence number first and take the
        # stream over: the limit of a filter by sequence numbers (formation_core.provenance)
        if 1.0 <= now[0] <= 12.0 and now[0] != last[0]:
            last[0] = now[0]
            odom_pub.publish(cv.odometry_msg(3, np.array([30.0 + now[0], 30.0, 0.0, 10.0, 0.0]), now[0]))
            states_pub.publish(cv.states_msg([3], np.array([[30.0 + now[0], 30.0, 0.0, 10.0, 0.0]]), now[0]))
            cmd_pub.publish(cv.command_msg(4, np.array([5.0, 0.0]), now[0]))
            sent[0] += 1
        return not fly.running

    ros_node.spin_until(attack, 240, "the end of the flight")
    assert fly.wait(timeout_s=10) == 0, fly.log_tail(40)
    assert sent[0] > 50
    node_logs_are_clean(run_dir)

    sc = S.load("paper").with_overrides(failures=[S.Failure(2, 4.0, "stop")], duration_s=14.0)
    got = assert_same_as_the_in_process_run(run_dir, sc, tmp_path / "batch")
    assert [d["uav"] for d in got["detections"]] == [2] and got["false_alarms"] == []

    integ = got["integrity"]
    me = f"/{node.get_name()}"
    assert integ["foreign_writers"][names.odom_topic(3)] == [me]
    assert integ["foreign_writers"][names.cmd_topic(4)] == [me]
    assert integ["foreign_writers"][names.STATES] == [me]
    assert set(integ["foreign_writers"]) == {names.odom_topic(3), names.cmd_topic(4), names.STATES}
    recorded = integ["foreign_samples_recorded"]
    assert all(0 < recorded[t] <= sent[0] for t in (names.odom_topic(3), names.cmd_topic(4), names.STATES))
    # the readers dropped and counted the spoofed samples: the simulator the commands, agents the
    # odometry, every monitor the broadcast
    dropped = integ["dropped_by_nodes"]
    assert dropped["sim_world"]["foreign_writer"] > 0 and dropped["uav3/uav_agent"]["foreign_writer"] > 0
    assert all(dropped[f"uav{u}/fdi_monitor"]["foreign_writer"] > 0 for u in range(1, 7))
    assert "FOREIGN WRITER on /uav3/odom" in fly.log_text()
    # the bag keeps the foreign samples apart, under a hidden name, and nothing of them on the real topic
    spoofed = [m for _t, _ty, _ns, m in read_messages(run_dir / "bag", topics=["/_foreign/uav3/odom"])]
    assert len(spoofed) == recorded[names.odom_topic(3)]
    assert all(m.pose.pose.position.y == 30.0 for m in spoofed)
    real = [m for _t, _ty, _ns, m in read_messages(run_dir / "bag", topics=[names.odom_topic(3)])]
    assert real and all(m.pose.pose.position.y != 30.0 for m in real)
    assert json.loads((run_dir / "summary.json").read_text())["integrity"] == integ
    # and the spoofed flight still stops cleanly: every node on its first SIGINT
    assert got["shutdown"]["killed"] == [] and got["shutdown"]["over_2s"] == []


@pytest.mark.timeout(200)
def test_the_shutdown_soak_script_runs_a_flight_and_reports_every_node_stopped_in_time(tmp_path):
    import subprocess
    import sys

    from formation_tools import soak

    root = tmp_path / "soak"
    proc = subprocess.run([sys.executable, "-m", "formation_tools.soak", "--flights", "1", "--duration", "1",
                           "--keep", str(root)], capture_output=True, text=True, timeout=180)
    assert proc.returncode == 0, proc.stdout + proc.stderr
    assert "1 flights (13 process stops)" in proc.stdout and "0 over 2 s" in proc.stdout
    report = json.loads((root / "flight01" / "summary.json").read_text())["shutdown"]
    # within the limit on the first SIGINT; a teardown that hung and was cut short by the node's own
    # limit (its stacks in its log, seen once in CI) still counts as within it
    assert report["processes"] == 13 and report["slowest_s"] < soak.LIMIT_S
    assert report["killed"] == [] and report["over_2s"] == []
