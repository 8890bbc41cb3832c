"""The commands of scripts/formation, in-process (their output is what a user sees)."""

import json
import re

import pytest
import yaml

from formation_core import scenario as S
from formation_tools import cli

pytestmark = pytest.mark.slow


def test_sim_writes_the_run_folder_with_summary_tables_and_figures(tmp_path, capsys):
    out = tmp_path / "run"
    assert cli.main(["sim", "--fail", "2@30", "--duration", "60", "--out", str(out)]) == 0
    s = json.loads((out / "summary.json").read_text())
    for key in ("scenario", "mode", "fdi", "duration_s", "dt_s", "failures", "detections", "false_alarms", "missed",
                "index_sets", "topology", "formation_error_m", "wall_time_s", "real_time_factor"):
        assert key in s
    assert s["mode"] == "batch" and s["failures"] == [{"uav": 2, "time_s": 30.0, "kind": "stop", "value": None}]
    assert [d["uav"] for d in s["detections"]] == [2]
    header = (out / "states.csv").read_text().splitlines()[0]
    assert header == "t,uav,x,y,psi,v,omega,v_c,omega_c"
    assert len((out / "states.csv").read_text().splitlines()) == 1 + 6 * (1200 + 1)
    assert (out / "fdi.csv").read_text().startswith("t,owner,members,")
    for fig in ("trajectories", "distances", "headings", "detection", "indices"):
        assert (out / "figures" / f"{fig}.png").stat().st_size > 10_000
    text = capsys.readouterr().out
    assert "isolated:     UAV 2 at" in text and "false alarms: none" in text


def test_fail_none_flies_without_failures(tmp_path, capsys):
    assert cli.main(["sim", "--fail", "none", "--duration", "20", "--no-figures", "--out", str(tmp_path / "r")]) == 0
    s = json.loads((tmp_path / "r" / "summary.json").read_text())
    assert s["failures"] == [] and s["detections"] == [] and s["false_alarms"] == []


def test_a_bad_command_line_names_the_value_and_exits_2(capsys):
    assert cli.main(["sim", "--fail", "9@10"]) == 2
    err = capsys.readouterr().err
    assert "9" in err and "UAV ids" in err


def test_gains_checks_every_reachable_topology(capsys):
    assert cli.main(["gains"]) == 0
    out = capsys.readouterr().out
    rows = [ln for ln in out.splitlines() if re.match(r"^\s+(none|[\d,]+)\s+-?\d+\.\d+\s", ln)]
    assert "all stable" in out and len(rows) == 1 + 6 + 6 * 5  # initial, single and double isolations


def test_gains_exits_non_zero_on_unstable_gains(tmp_path, capsys):
    raw = yaml.safe_load(S.resolve("paper").read_text())
    raw["graph"]["receive_from"] = {i: [i % 6 + 1] for i in range(1, 7)}  # a directed cycle
    raw["gains"] = {"alpha": 0.01, "beta": 1.0, "gamma": 0.01}
    f = tmp_path / "cycle.yaml"
    f.write_text(yaml.safe_dump(raw))
    assert cli.main(["gains", str(f)]) == 1
    assert "UNSTABLE" in capsys.readouterr().out


@pytest.mark.parametrize("option, value, words", [
    ("--duration", "-1", ["--duration (duration_s)", "-1.0", "a duration > 0"]),
    ("--duration", "nan", ["--duration (duration_s)", "nan"]),
    ("--duration", "0", ["--duration (duration_s)", "0.0"]),
    ("--seed", "-1", ["--seed (noise.seed)", "-1", "an integer from 0"]),
    ("--noise", "-1", ["--noise (noise.position_sigma_m)", "-1.0", "from 0 to 10 m"]),
    ("--noise", "nan", ["--noise (noise.position_sigma_m)", "nan"]),
    ("--noise", "inf", ["--noise (noise.position_sigma_m)", "inf"]),
])
@pytest.mark.parametrize("command", ["sim", "fly"])
def test_an_override_is_checked_like_its_scenario_key_before_anything_starts(command, option, value, words, tmp_path,
                                                                            capsys):
    # fly refuses before it starts a single process (no run folder is made)
    assert cli.main([command, option, value, "--out", str(tmp_path / "run")]) == 2
    err = capsys.readouterr().err
    assert err.startswith("error: ") and "Traceback" not in err
    for w in words:
        assert w in err, err
    assert not (tmp_path / "run").exists()


def test_a_shortened_flight_leaves_out_the_failures_it_never_reaches(tmp_path, capsys):
    assert cli.main(["sim", "--duration", "100", "--no-figures", "--out", str(tmp_path / "r")]) == 0
    s = json.loads((tmp_path / "r" / "summary.json").read_text())
    assert [f["uav"] for f in s["failures"]] == [1]       # UAV 1 at 85 s is flown
    assert s["failures_left_out"] == [{"uav": 5, "time_s": 135.0, "kind": "stop", "value": None}]
    captured = capsys.readouterr()
    assert "UAV 5 at 135 s is after the end of this 100 s flight: left out" in captured.err
    assert "left out:     UAV 5 at 135 s" in captured.out


def test_an_explicit_failure_after_the_end_is_still_an_error(capsys):
    assert cli.main(["sim", "--fail", "3@50", "--duration", "20"]) == 2
    assert "failures[0].time_s" in capsys.readouterr().err
