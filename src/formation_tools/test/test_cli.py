"""The commands of scripts/formation, in-process (their output is what a user sees)."""

import json
import re
import shutil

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


def test_fly_into_a_folder_that_holds_a_flight_is_refused_before_anything_starts(tmp_path, capsys):
    # the recorder never overwrites a bag: it exited at the start, the simulator waited its 600 s start timeout for
    # it, flew unrecorded, and the results were the last flight's, read from the old bag
    (tmp_path / "run" / "bag").mkdir(parents=True)
    (tmp_path / "run" / "bag" / "metadata.yaml").write_text("rosbag2_bagfile_information: {}\n")
    assert cli.main(["fly", "--duration", "5", "--no-figures", "--out", str(tmp_path / "run")]) == 2
    err = capsys.readouterr().err
    assert "\nerror: --out " in err and "holds a flight already" in err and "nothing was started" in err, err
    assert sorted(p.name for p in (tmp_path / "run").iterdir()) == ["bag"]  # no logs, no summary: nothing started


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


def test_scenario_new_writes_a_scenario_that_flies_and_refuses_to_overwrite(tmp_path, capsys):
    argv = ["scenario", "new", "gen5", "--uavs", "5", "--shape", "grid", "--neighbours", "2", "--turns", "10:45",
            "--fail", "2@12", "--duration", "20", "--dir", str(tmp_path), "--calibrate"]
    assert cli.main(argv) == 0
    out = capsys.readouterr().out
    assert "stable on all 6 single-failure topologies" in out and "calibrate: wrote" in out
    assert cli.main(["sim", str(tmp_path / "gen5.yaml"), "--no-figures", "--out", str(tmp_path / "run")]) == 0
    s = json.loads((tmp_path / "run" / "summary.json").read_text())
    assert [d["uav"] for d in s["detections"]] == [2] and s["false_alarms"] == []
    assert cli.main(argv) == 2  # exists: nothing is overwritten without --force
    assert "exists; nothing was written. Give --force" in capsys.readouterr().err


@pytest.mark.parametrize("name", ["1e3", "123", "true", "null"])
def test_scenario_new_of_a_name_yaml_reads_as_a_number_writes_one_that_loads_as_that_name(name, tmp_path, capsys):
    """The name was written unquoted: ``name: 1e3`` read back as 1000.0 and was refused as no name."""
    assert cli.main(["scenario", "new", name, "--uavs", "3", "--fail", "none", "--dir", str(tmp_path)]) == 0
    assert S.load(str(tmp_path / f"{name}.yaml")).name == name


def test_scenario_new_writes_the_floor_alone_without_calibrate_and_it_loads(tmp_path, capsys):
    assert cli.main(["scenario", "new", "g8", "--uavs", "8", "--fail", "none", "--dir", str(tmp_path)]) == 0
    assert "calibrate: wrote" not in capsys.readouterr().out  # nothing was flown
    sc = S.load(str(tmp_path / "g8.yaml"))
    assert sc.fdi.method == "conformance" and sc.fdi.thresholds.floor_m == 0.3
    assert "conformance index" in (tmp_path / "g8.thresholds.yaml").read_text()


@pytest.mark.parametrize("option, value, words", [
    ("--shape", "star", "--shape: got 'star'; allowed: one of ['wedge', 'grid', 'ring']"),
    ("--neighbours", "9", "--neighbours: got 9; allowed: an integer from 1 to 5"),
    ("--uavs", "1", "--uavs: got 1; allowed: an integer from 2 to 255"),
    ("--seed", "-3", "--seed: got -3; allowed: an integer from 0 to"),
    ("--gains", "2,1", "--gains: got '2,1'; allowed: ALPHA,BETA,GAMMA"),
])
def test_scenario_new_names_a_bad_value(option, value, words, tmp_path, capsys):
    argv = ["scenario", "new", "bad", "--uavs", "6", "--dir", str(tmp_path), "--no-calibrate"]
    argv[argv.index("--uavs"):argv.index("--uavs") + 2] = ["--uavs", value] if option == "--uavs" else ["--uavs", "6"]
    if option != "--uavs":
        argv += [option, value]
    assert cli.main(argv) == 2
    assert words in capsys.readouterr().err
    assert not (tmp_path / "bad.yaml").exists()


def test_the_scale_benchs_scenarios_load_with_their_floor_table(tmp_path):
    from formation_tools import bench

    sc = S.load(str(bench.scale_scenario(12, tmp_path)))
    assert len(sc.ids) == 12 and sc.failures == ()
    assert {t.straight_m for t in sc.fdi.thresholds.scheduled.values()} == {0.3}


def test_evaluate_grids_fit_the_flight_paper_times_on_the_paper_turns(tmp_path):
    from formation_core import generate as G
    from formation_tools import evaluate

    paper = S.load("paper")
    assert evaluate.default_times(paper) == list(evaluate.PAPER_TIMES)
    path = tmp_path / "g.yaml"
    turns = (G.parse_turn("30:90:12"), G.parse_turn("70:-45:9"))
    path.write_text(G.generate("g", 7, turns=turns, duration_s=90.0).text)
    sc = S.load(str(path), require_thresholds=False)
    times = evaluate.default_times(sc)
    assert {30.0, 37.5, 70.0, 75.0} <= set(times)  # the start and end of each turn
    assert max(times) <= sc.duration_s - sc.fdi.buffer_s - evaluate.SLACK_S and min(times) > 0


def test_evaluate_flies_a_table_per_link_condition_and_names_a_bad_one(capsys):
    args = ["evaluate", "--configs", "conformance/scheduled", "--noise", "0.1", "--times", "30", "--free", "0",
            "--workers", "2"]
    assert cli.main([*args, "--delay", "2", "--loss", "0.05"]) == 0
    out, err = capsys.readouterr()
    assert "### conformance index, scheduled thresholds, noise 0.1 m, delay 2 steps, loss 0.05\n" in out
    assert "| stop | [5, 7] | 6 | 6 | 0 | 0 | 0 |" in out  # every UAV stopping at 30 s, isolated on time
    assert "6 / 6 flights flown" in err  # progress
    assert cli.main([*args, "--delay", "51"]) == 2
    assert "--delay (links.delay_steps): got 51; allowed:" in capsys.readouterr().err


@pytest.mark.parametrize("time_s", ["500", "213.5", "-1", "nan"])
def test_evaluate_refuses_a_failure_time_its_grid_cannot_score_before_it_flies(time_s, capsys):
    """A failure time past the paper's 220 s ended ``evaluate`` in a KeyError traceback from the forked grid (no case
    started in it); one too late to score (``buffer_s`` and the slack must follow it) is refused as well."""
    from formation_tools import evaluate

    assert cli.main(["evaluate", "--configs", "conformance/scheduled", "--noise", "0.1", "--free", "0",
                     "--times", "30", time_s]) == 2
    out, err = capsys.readouterr()
    assert f"error: --times: got {float(time_s):g}; allowed: failure times from 0 to 213 s" in err, err
    assert "Traceback" not in err and "flights flown" not in err and out == ""
    with pytest.raises(ValueError, match=r"--times: got 500"):  # the library's grid refuses it too
        evaluate.grid(S.load("paper"), [500.0])


def test_a_wind_without_its_compensation_is_pointed_out_and_with_it_is_not(tmp_path, capsys):
    """The monitors predict still air unless told of the wind: a careless ``sim --wind 2,45`` isolated three
    healthy UAVs at 7 s and missed both failures, with nothing said of why."""
    argv = ["sim", "--wind", "2,45", "--duration", "0.5", "--no-figures"]
    assert cli.main([*argv, "--out", str(tmp_path / "a")]) == 0
    assert "note: wind (2 m/s towards 45 deg" in capsys.readouterr().err
    assert cli.main([*argv, "--wind-compensation", "--out", str(tmp_path / "b")]) == 0
    assert "without --wind-compensation" not in capsys.readouterr().err


def test_a_command_started_with_sigint_ignored_still_stops_on_it(tmp_path):
    """A shell script's background job (``scripts/formation fly ... &``) starts with SIGINT ignored, and Python
    leaves it so: a ``kill -INT`` of a flight still starting its nodes was lost. The commands hear it whatever it
    came as (here a 220 s ``sim``, which takes far longer than the wait below)."""
    import signal
    import subprocess
    import sys
    import time

    code = ("import os, signal, sys; signal.signal(signal.SIGINT, signal.SIG_IGN); "
            "os.execv(sys.executable, [sys.executable, '-m', 'formation_tools.cli', *sys.argv[1:]])")
    argv = [sys.executable, "-c", code, "sim", "paper", "--no-figures", "--out", str(tmp_path / "run")]
    proc = subprocess.Popen(argv, stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True)
    try:
        first = proc.stdout.readline()  # said once the command runs (its handler set before it)
        assert first.startswith("sim: paper"), first
        t0 = time.monotonic()
        proc.send_signal(signal.SIGINT)
        out, _ = proc.communicate(timeout=60)
    finally:
        proc.kill()
    assert proc.returncode == 130 and "interrupted" in out, out
    assert time.monotonic() - t0 < 15.0


def paper_with(tmp_path, name: str, edit) -> str:
    """The paper scenario written to ``tmp_path / name`` after ``edit(raw)``; its path."""
    raw = yaml.safe_load(S.resolve("paper").read_text())
    edit(raw)
    path = tmp_path / name
    path.write_text(yaml.safe_dump(raw))
    (tmp_path / "paper.thresholds.yaml").write_text((S.scenarios_dir() / "paper.thresholds.yaml").read_text())
    return str(path)


@pytest.mark.parametrize("name, edit, words", [
    # the name went unchecked into runs/<stamp>-<name>-...: this one wrote the run outside runs/ and replaced
    # a file called latest there with a symlink
    ("esc.yaml", lambda r: r.update(name="a/../../victim"), "name: got 'a/../../victim'; allowed: letters, digits"),
    ("my scen.yaml", lambda r: r.pop("name"), "name: got 'my scen'; allowed: letters, digits, '-', '_' and '.', as "
                                              "it names the run folders (no name key: the file's name)"),
    # NaN and inf flew a formation of NaN states to exit 0
    ("c.yaml", lambda r: r["formation"].update(centre0=[float("nan"), 0.0]), "formation.centre0: got [nan, 0.0]"),
    ("d.yaml", lambda r: r["formation"].update(centre0=[float("inf"), 0.0]), "formation.centre0: got [inf, 0.0]"),
    # a NaN VALUE silently became the kind's default
    ("v.yaml", lambda r: r.update(failures=[{"uav": 2, "time_s": 3.0, "kind": "drift", "value": float("nan")}]),
     "failures[0].value: got nan; allowed: for kind 'drift'"),
])
def test_a_scenario_file_that_cannot_be_flown_as_written_is_refused_naming_the_key(tmp_path, monkeypatch, capsys,
                                                                                   name, edit, words):
    path = paper_with(tmp_path, name, edit)
    monkeypatch.chdir(tmp_path)
    assert cli.main(["sim", path, "--duration", "2", "--no-figures"]) == 2
    err = capsys.readouterr().err
    assert words in err and "Traceback" not in err, err
    assert sorted(p.name for p in tmp_path.iterdir()) == sorted([name, "paper.thresholds.yaml"])  # nothing written


def test_a_scenario_that_is_no_utf8_text_or_a_folder_is_refused_saying_what_it_is(tmp_path, capsys):
    (tmp_path / "bin.yaml").write_bytes(b"\xff\xfe\x00 random bytes")
    assert cli.main(["gains", str(tmp_path / "bin.yaml")]) == 2
    assert "bin.yaml: not a UTF-8 text file" in capsys.readouterr().err
    assert cli.main(["sim", str(tmp_path), "--duration", "2"]) == 2
    assert f"scenario {tmp_path}: not a file" in capsys.readouterr().err


def test_sim_and_plot_out_onto_a_run_refuse_and_leave_it_as_it_was(tmp_path, capsys):
    """``sim --out`` and ``plot BAG --out`` onto an earlier run replaced its tables without a word."""
    run = tmp_path / "run"
    assert cli.main(["sim", "--duration", "2", "--no-figures", "--out", str(run)]) == 0
    before = {p.name: p.read_bytes() for p in run.iterdir() if p.is_file()}
    for args in (["sim", "--duration", "3", "--seed", "7", "--no-figures", "--out", str(run)],
                 ["sim", "--duration", "2", "--no-figures", "--out", str(run / "summary.json")]):
        capsys.readouterr()
        assert cli.main(args) == 2
        err = capsys.readouterr().err
        assert "error: --out " in err and ("holds a run already" in err or "it is a file" in err), err
    assert {p.name: p.read_bytes() for p in run.iterdir() if p.is_file()} == before
    (tmp_path / "both" / "fdi").mkdir(parents=True)
    (tmp_path / "both" / "fdi" / "summary.json").write_text("{}")
    assert cli.main(["sim", "--both", "--duration", "2", "--no-figures", "--out", str(tmp_path / "both")]) == 2
    assert not (tmp_path / "both" / "nofdi").exists()  # refused before the first of the two flew


def test_a_sibling_folder_with_a_summary_that_is_no_run_s_leaves_plot_and_sim_alone(tmp_path, capsys):
    """One ``summary.json`` holding a list beside a run ended ``sim`` (figures on) and ``plot`` in a traceback."""
    (tmp_path / "other").mkdir()
    (tmp_path / "other" / "summary.json").write_text("[1, 2]")
    assert cli.main(["sim", "--duration", "2", "--out", str(tmp_path / "run")]) == 0
    assert "Traceback" not in capsys.readouterr().err


@pytest.mark.parametrize("args, words", [
    (["echo", ""], "topic '': not a ROS topic name (topic name must not be empty string)"),
    (["echo", "/with space"], "topic '/with space': not a ROS topic name"),
    (["hz", "/1abc"], "topic '/1abc': not a ROS topic name (topic name token must not start with a number)"),
    (["echo", "/clock", "--timeout", "nan"], "--timeout: got nan; allowed: a number of seconds > 0"),  # it hung
    (["echo", "/clock", "--timeout", "-1"], "--timeout: got -1.0; allowed: a number of seconds > 0"),
    (["hz", "/clock", "--window", "0"], "--window: got 0; allowed: a number of messages >= 1"),
])
def test_a_topic_command_with_a_name_or_number_it_cannot_use_is_refused_before_joining(args, words, capsys):
    """These ended in an rclpy traceback, waited for ever (NaN) or were taken (a window of 0 messages)."""
    assert cli.main(["topic", *args]) == 2
    err = capsys.readouterr().err
    assert words in err and "Traceback" not in err and "ROS domain" not in err, err


def test_a_bag_cut_short_is_named_as_one_by_bag_play_not_a_rosbags_traceback(tmp_path, capsys):
    from rosbags.rosbag2 import StoragePlugin, Writer

    bag = tmp_path / "run" / "bag"
    writer = Writer(bag, version=8, storage_plugin=StoragePlugin.MCAP)
    writer.open()
    writer.close()
    mcap = next(bag.glob("*.mcap"))
    mcap.write_bytes(mcap.read_bytes()[:-20])  # its end cut off, as a recorder killed before closing it
    assert cli.main(["bag", "play", str(bag), "--domain", "0"]) == 2  # plot and redetect read it the same way
    err = capsys.readouterr().err
    assert f"{bag}: cannot be read as a rosbag2 bag" in err and "Traceback" not in err, err


@pytest.mark.parametrize("args, words", [
    (["bag", "play", "BAG", "--rate", "nan"], "--rate: got nan; allowed: a finite number > 0"),  # played all at once
    (["bag", "play", "BAG", "--delay", "-1"], "--delay: got -1.0; allowed: a number of seconds >= 0"),  # traceback
    (["bag", "play", "BAG", "--start-offset", "-5"], "--start-offset: got -5.0; allowed: a number of seconds >= 0"),
    (["plot", "LIST"], "LIST/summary.json: not a run's summary (expected a JSON object"),  # AttributeError
    (["plot", "BROKEN"], "BROKEN/summary.json: not a run's summary"),  # JSONDecodeError
    (["plot", "RUN", "--compare", "BROKEN"], "--compare BROKEN/summary.json: not a run's summary"),
    (["plot", "RUN", "--animate", "--speed", "0"], "--speed: got 0.0; allowed: a finite number > 0"),  # ValueError
    (["plot", "RUN", "--animate", "--fps", "nan"], "--fps: got nan; allowed: a finite number > 0"),
    # options that did nothing without the one they belong to, taken without a word
    (["plot", "RUN", "--speed", "5"], "--speed is an option of --animate: add --animate"),
    (["plot", "RUN", "--fps", "5"], "--fps is an option of --animate"),
    (["sim", "--no-fdi", "--wind-compensation"], "--wind-compensation sets the failure detection, and --no-fdi "
                                                 "flies without it: leave out one or the other"),
    (["fly", "--no-fdi", "--method", "residual", "--threshold-model", "paper"],
     "--method and --threshold-model set the failure detection, and --no-fdi"),
])
def test_bag_play_and_plot_refuse_numbers_and_folders_they_cannot_use_naming_them(tmp_path, capsys, args, words):
    from rosbags.rosbag2 import StoragePlugin, Writer

    writer = Writer(tmp_path / "BAG", version=8, storage_plugin=StoragePlugin.MCAP)
    writer.open()
    writer.close()
    for name, text in (("LIST", "[1, 2]"), ("BROKEN", "{oops"), ("RUN", "{}")):
        (tmp_path / name).mkdir()
        (tmp_path / name / "summary.json").write_text(text)
    assert cli.main([str(tmp_path / a) if a.isupper() else a for a in args]) == 2
    err = capsys.readouterr().err
    assert words.replace("LIST", str(tmp_path / "LIST")).replace("BROKEN", str(tmp_path / "BROKEN")) in err, err
    assert "Traceback" not in err


def test_a_thresholds_file_that_is_no_table_is_refused_without_repeating_what_it_holds(tmp_path, capsys):
    """``fdi.thresholds_file`` pointed at any text file printed the whole of it in the error (``/etc/passwd``);
    ``redetect --thresholds`` with one replayed nothing and ended "monitors not ready", the cause in their logs."""
    secret = tmp_path / "not_a_table.txt"
    secret.write_text("root:x:0:0:the-secret-line\n")
    raw = yaml.safe_load(S.resolve("paper").read_text())
    raw["fdi"]["thresholds_file"] = str(secret)
    (tmp_path / "p.yaml").write_text(yaml.safe_dump(raw))
    assert cli.main(["sim", str(tmp_path / "p.yaml"), "--duration", "2", "--no-figures"]) == 2
    err = capsys.readouterr().err
    assert f"fdi.thresholds_file: {secret}: not a thresholds table" in err and "the-secret-line" not in err, err
    run = tmp_path / "run"
    (run / "bag").mkdir(parents=True)
    (run / "params.yaml").write_text("{}\n")
    (run / "bag" / "metadata.yaml").write_text("{}\n")
    assert cli.main(["redetect", str(run), "--thresholds", str(secret)]) == 2
    err = capsys.readouterr().err
    assert f"--thresholds: {secret}: not a thresholds table" in err and "the-secret-line" not in err, err
    assert not (run / "redetect").exists()  # nothing was started


def test_scenario_new_into_a_dir_that_is_a_file_is_refused_naming_it(tmp_path, capsys):
    (tmp_path / "afile").write_text("")
    assert cli.main(["scenario", "new", "t", "--uavs", "3", "--dir", str(tmp_path / "afile")]) == 2
    assert f"--dir {tmp_path / 'afile'}: it is a file; allowed: a folder" in capsys.readouterr().err


def test_the_graph_commands_refuse_a_timeout_they_cannot_wait_by_the_same_rule_as_topic(capsys):
    assert cli.main(["param", "get", "/sim_world", "duration_s", "--timeout", "nan"]) == 2
    err = capsys.readouterr().err
    assert "--timeout: got nan; allowed: a number of seconds > 0" in err and "ROS domain" not in err, err


@pytest.fixture(scope="module")
def a_short_run(tmp_path_factory):
    """A 3 s ``sim`` run folder, made once: each test copies it."""
    run = tmp_path_factory.mktemp("short") / "run"
    assert cli.main(["sim", "--duration", "3", "--no-figures", "--out", str(run)]) == 0
    return run


def _swap_first_two_rows_of_uav_1(text: str) -> str:
    lines = text.splitlines(True)
    first, second = [i for i, line in enumerate(lines) if line.split(",")[1:2] == ["1"]][:2]
    lines[first], lines[second] = lines[second], lines[first]
    return "".join(lines)


@pytest.mark.parametrize("table, cut, words", [
    # a partial last row, as a writer killed mid-line leaves it
    ("states.csv", lambda text: text[:text.index("\n", len(text) // 2) + 1] + "1.5,3,7.0", "has 3 fields, not 9"),
    ("states.csv", lambda text: text[:text.rindex("\n", 0, len(text) - 1) + 1], "rows for"),  # a time's rows lost
    ("states.csv", lambda text: "", "empty"),
    ("states.csv", lambda text: text.replace("\n0.0,1,", "\n0.0,1,east", 1), "x is 'east"),
    ("states.csv", lambda text: text.replace("\n0.0,1,", "\n0.0,nan,", 1), "uav is 'nan', not a finite number"),
    ("states.csv", lambda text: text.replace("\n0.0,1,", "\n0.0,1.5,", 1), "uav is '1.5', not a UAV's id"),
    ("states.csv", lambda text: text.replace("\n0.0,1,", "\nnan,1,", 1), "t is 'nan', not a finite number"),
    ("states.csv", _swap_first_two_rows_of_uav_1, "UAV 1's times are not the table's, one each in time order"),
    ("states.csv", lambda text: text + "\0" * 200_000, "field larger than field limit"),  # a tail of NUL blocks
    ("fdi.csv", lambda text: text[:text.index("\n", len(text) // 2) + 1] + "2.5,1", "has 2 fields, not 9"),
    ("fdi.csv", lambda text: text.replace("threshold_m", "limit", 1), "no column threshold_m"),
])
def test_plot_on_a_table_cut_short_names_the_file_and_line_and_how_to_get_it_back(a_short_run, tmp_path, capsys,
                                                                                 table, cut, words):
    """``plot`` on a run whose ``states.csv`` was cut short (a full disk, a killed writer) ended in numpy's
    ``ValueError: Some errors were detected`` traceback."""
    run = tmp_path / "run"
    shutil.copytree(a_short_run, run)
    path = run / table
    path.write_text(cut(path.read_text()))
    capsys.readouterr()
    assert cli.main(["plot", str(run)]) == 2
    err = capsys.readouterr().err
    assert "Traceback" not in err and f"error: {path}: " in err and words in err, err
    assert "nothing was plotted; no bag is beside it: fly the run again" in err
    assert not (run / "figures").exists()
    (run / "bag").mkdir()
    (run / "bag" / "metadata.yaml").write_text("{}")  # a flight of fly: its bag is the way back
    assert cli.main(["plot", str(run)]) == 2
    assert f"its bag holds the flight: scripts/formation plot {run / 'bag'} rebuilds" in capsys.readouterr().err
    shutil.move(run / "bag", tmp_path / "bag")  # a RUN/from_bag folder, rebuilt from RUN/bag: the same way back
    shutil.move(run, tmp_path / "from_bag")
    assert cli.main(["plot", str(tmp_path / "from_bag")]) == 2
    assert f"scripts/formation plot {tmp_path / 'bag'} rebuilds" in capsys.readouterr().err
