"""fly's StartGate: released processes come up no more than ``window`` at a time (real processes, no ROS)."""

import sys
import time

import pytest

from formation_tools.fly import StartGate
from formation_tools.processes import RosProcess

pytestmark = pytest.mark.unit

# a held process as fly starts it, without ROS: it waits for its release file, then writes <file>.up
HELD = ("import os, sys, time\n"
        "p = sys.argv[1]\n"
        "while not os.path.exists(p): time.sleep(0.01)\n"
        "time.sleep(float(sys.argv[2]))\n"
        "open(p + '.up', 'w').close()\n"
        "time.sleep(30)\n")


def test_the_gate_releases_the_next_process_only_when_one_comes_up(tmp_path):
    procs = [RosProcess([sys.executable, "-c", HELD, str(tmp_path / f"r{i}"), "0.5"], tmp_path / f"p{i}.log").start()
             for i in range(4)]
    try:
        gate = StartGate(window=2)
        t0 = time.monotonic()
        for i, p in enumerate(procs):
            gate.release(p, tmp_path / f"r{i}")
            up = sum((tmp_path / f"r{k}.up").exists() for k in range(i + 1))
            assert i + 1 - up <= 2  # never more than the window coming up at once
        gate.wait(0)
        assert all((tmp_path / f"r{i}.up").exists() for i in range(4))
        # two at a time, each up 0.5 s after its release: at least two rounds
        assert time.monotonic() - t0 >= 1.0
    finally:
        for p in procs:
            p.discard()
    assert not list(tmp_path.glob("p*.log"))  # discard removes the log of a process that never ran


def test_a_process_that_exits_or_never_comes_up_does_not_hold_the_gate(tmp_path):
    dead = RosProcess([sys.executable, "-c", "pass"], tmp_path / "dead.log").start()
    mute = RosProcess([sys.executable, "-c", "import time; time.sleep(30)"], tmp_path / "mute.log").start()
    try:
        gate = StartGate(window=1, patience_s=1.0)
        gate.release(dead, tmp_path / "r-dead")
        t0 = time.monotonic()
        gate.release(mute, tmp_path / "r-mute")  # room as soon as the first has exited
        gate.wait(0)  # the mute one is given up after its patience
        assert 0.9 <= time.monotonic() - t0 < 10.0
    finally:
        dead.discard()
        mute.discard()
