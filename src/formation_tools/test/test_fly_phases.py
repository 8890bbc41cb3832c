"""Where a distributed flight's wall time goes: the start, the flying and the stop, said apart."""

import json

import pytest

from formation_tools import cli, results
from formation_tools.fly import phases

pytestmark = pytest.mark.unit


def test_a_flight_s_wall_time_splits_into_its_start_its_flying_and_its_stop():
    # launched at 100 s, first /clock (sim 0.05 s) at 120 s, last (sim 10 s) at 134 s, the simulator gone at 140 s
    got = phases(100.0, 140.0, [(120.0, 0.05), (134.0, 10.0)])
    assert got == {"start_s": 20.0, "flying_s": 14.0, "flown_s": 9.95, "stop_s": 6.0,
                   "flying_real_time_factor": round(9.95 / 14.0, 3)}
    assert phases(100.0, 140.0, []) == {}  # the simulator never flew a step


def test_the_summary_says_the_flying_real_time_apart_from_the_start(tmp_path, capsys):
    assert cli.main(["sim", "--fail", "none", "--duration", "2", "--no-figures", "--out", str(tmp_path / "r")]) == 0
    summary = json.loads((tmp_path / "r" / "summary.json").read_text())
    head = results.human_summary(summary).splitlines()[0]
    assert "to start" not in head  # an in-process run has no start to speak of
    summary["resources"] = {**summary.get("resources", {}), **phases(0.0, 40.0, [(20.0, 0.05), (34.0, 10.0)])}
    head = results.human_summary(summary).splitlines()[0]
    assert ": 20.0 s to start, 14.0 s flying (x0.71 real time), 6.0 s to stop" in head, head
