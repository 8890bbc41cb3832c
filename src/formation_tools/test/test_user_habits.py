"""What a ROS user trips over (issue 13): run folder names, the latest links, --compare, gains' wording,
bags' distro and plurals, and the figures and the animated replay a reader reads."""

import json
import os

import pytest
from PIL import Image

from formation_core import scenario as S
from formation_tools import animation, cli, domains, figures, results
from formation_tools.bags import play, record
from formation_tools.bags.info import format_info, info
from formation_tools.wording import plural

pytestmark = pytest.mark.unit


# --------------------------------------------------------------------------- names and links
def test_a_run_without_detection_is_named_so_and_every_override_is_in_the_name():
    base = S.load("paper")
    assert results.run_tags(base, base) == ["fdi"]
    assert results.run_tags(base, base.with_overrides(fdi=False)) == ["nofdi"]
    flown = base.with_overrides(failures=[S.parse_fail_option("3@52", base.ids)], duration_s=100, noise_sigma_m=0.1,
                                method="paper", threshold_model="paper")
    assert results.run_tags(base, flown) == ["fdi", "method-paper", "thresholds-paper", "fail-3@52", "100s",
                                            "noise0.1"]
    # a shorter flight leaves the scenario's later failures out: the duration says it, not a fail- tag
    assert results.run_tags(base, base.with_overrides(duration_s=60)) == ["fdi", "60s"]
    assert results.run_tags(base, base.with_overrides(failures=[])) == ["fdi", "fail-none"]


def test_default_run_dirs_of_fdi_and_nofdi_differ_and_never_reuse_a_folder(tmp_path):
    a = results.default_run_dir("paper", "batch", tmp_path, tags=["fdi"])
    b = results.default_run_dir("paper", "batch", tmp_path, tags=["nofdi"])
    assert a.name.endswith("-paper-batch-fdi") and b.name.endswith("-paper-batch-nofdi")
    a.mkdir()
    again = results.default_run_dir("paper", "batch", tmp_path, tags=["fdi"])
    assert again != a and again.name.startswith(a.name)


def test_a_sim_moves_latest_and_latest_sim_but_leaves_latest_fly_and_a_flight_is_still_found(tmp_path):
    flight, sim = tmp_path / "f", tmp_path / "s"
    flight.mkdir()
    sim.mkdir()
    (flight / "summary.json").write_text(json.dumps({"status": "flying", "domain_id": 42}))
    (sim / "summary.json").write_text(json.dumps({"status": "done"}))
    results.link_latest(flight, "fly")
    assert domains.running_flight(tmp_path) == (42, f"{tmp_path}/latest-fly")
    results.link_latest(sim, "sim")
    assert os.readlink(tmp_path / "latest") == "s" and os.readlink(tmp_path / "latest-sim") == "s"
    assert os.readlink(tmp_path / "latest-fly") == "f"
    assert domains.running_flight_domain(tmp_path) == 42
    (flight / "summary.json").write_text(json.dumps({"status": "done", "domain_id": 42}))
    assert domains.running_flight(tmp_path) is None
    with pytest.raises(ValueError, match="link_latest kind: got 'bench'; allowed: one of"):
        results.link_latest(sim, "bench")


def test_compare_output_is_a_file_only_with_an_image_suffix_and_the_same_run_is_recognised(tmp_path):
    run = tmp_path / "run"
    run.mkdir()
    assert cli.compare_output(run, None) == run / "figures" / "compare.png"
    assert cli.compare_output(run, tmp_path / "out") == tmp_path / "out" / "compare.png"
    assert cli.compare_output(run, tmp_path / "x.PNG") == tmp_path / "x.PNG"
    (tmp_path / "latest").symlink_to("run")
    assert cli.compare_same_run(tmp_path / "latest", run)
    assert not cli.compare_same_run(tmp_path / "latest", tmp_path)


@pytest.fixture(scope="module")
def pair(tmp_path_factory):
    """The first 100 s of the paper flight (UAV 1 fails at 85 s; its isolation renews the link 2-3 by
    Eq. 32), with and without detection (sim --both), with figures."""
    out = tmp_path_factory.mktemp("both")
    assert cli.main(["sim", "--both", "--duration", "100", "--out", str(out)]) == 0
    return out / "fdi", out / "nofdi"


def test_sim_both_pairs_the_runs_and_plot_compare_warns_on_the_same_run(pair, capsys, tmp_path):
    fdi, nofdi = pair
    assert json.loads((fdi / "summary.json").read_text())["fdi"] is True
    assert json.loads((nofdi / "summary.json").read_text())["fdi"] is False
    assert results.counterpart(fdi) == nofdi and results.counterpart(nofdi) == fdi
    assert cli.main(["plot", str(fdi), "--compare", str(fdi), "--out", str(tmp_path / "cmp")]) == 0
    cap = capsys.readouterr()
    assert "warning: --compare" in cap.err and "the two panels are the same run" in cap.err
    assert cap.out.strip() == str(tmp_path / "cmp" / "compare.png") and (tmp_path / "cmp" / "compare.png").is_file()
    assert cli.main(["plot", str(fdi), "--compare", str(nofdi), "--out", str(tmp_path / "c.png")]) == 0
    assert "warning" not in capsys.readouterr().err and (tmp_path / "c.png").is_file()


def test_no_counterpart_for_another_flight_or_the_same_setting(pair, tmp_path):
    fdi, _ = pair
    s = json.loads((fdi / "summary.json").read_text())
    for name, change in (("other_failures", {"fdi": False, "failures": []}), ("same_fdi", {})):
        (tmp_path / name).mkdir()
        (tmp_path / name / "summary.json").write_text(json.dumps({**s, **change}))
    (tmp_path / "this").mkdir()
    (tmp_path / "this" / "summary.json").write_text(json.dumps(s))
    assert results.counterpart(tmp_path / "this") is None


# --------------------------------------------------------------------------- gains, wording, bags
def test_gains_says_why_a_graph_without_a_spanning_tree_is_stable(capsys):
    assert cli.main(["gains"]) == 0
    out = capsys.readouterr().out
    assert "    NO     yes" in out  # there are such rows in the paper scenario ...
    assert "all stable; the rows with spanning NO (no spanning tree) are stable too" in out  # ... and why
    assert "beta = 1 term of Eq. 13" in out and "i<-j,k means UAV i receives from UAVs j and k" in out
    assert cli.gains_verdict(0, 1.0, any_without_tree=False) == "all stable"
    assert cli.gains_verdict(2, 1.0, any_without_tree=True) == "2 UNSTABLE topologies: change the gains"


def test_plural():
    assert [plural(n, "topic") for n in (0, 1, 2)] == ["0 topics", "1 topic", "2 topics"]
    assert plural(1, "index", "indices") == "1 index" and plural(3, "index", "indices") == "3 indices"


def test_bag_play_progress_line():
    assert play.progress_line(55.0, 220.0, 1, 2.0) == "bag play: 55.0 / 220.0 s of the bag (25 %), 1 message, rate 2"
    assert "(100 %), 0 messages" in play.progress_line(0.0, 0.0, 0, 1.0)


def test_a_bag_closed_by_the_recorder_says_jazzy_as_its_ros_distro(tmp_path):
    from rosbags.rosbag2 import StoragePlugin, Writer

    bag = tmp_path / "bag"
    writer = Writer(bag, version=record.BAG_VERSION, storage_plugin=StoragePlugin.MCAP)
    writer.open()
    writer.close()
    assert info(bag)["ros_distro"] == "rosbags"  # what the rosbags writer puts there
    record._set_ros_distro(bag / "metadata.yaml")
    assert info(bag)["ros_distro"] == "jazzy"
    assert "ROS Distro:        jazzy\n" in format_info(info(bag))


def test_bag_record_help_is_the_recorders_help(capsys):
    with pytest.raises(SystemExit) as exc:
        cli.main(["bag", "record", "--help"])
    assert exc.value.code == 0
    out = capsys.readouterr().out
    assert out.startswith("usage: scripts/formation bag record") and "-a, --all" in out and "-o DIR" in out


# --------------------------------------------------------------------------- figures
def test_link_pairs_and_dropped_links_of_a_topology_history():
    summary = {"topology": [{"time_s": 0.0, "neighbors": {"1": [2, 3], "2": [1, 4], "3": [1], "4": [2]}},
                            {"time_s": 90.5, "neighbors": {"2": [4, 3], "3": [2], "4": [2]}}]}
    initial, renewed = figures.link_pairs(summary)
    assert initial == [(1, 2), (1, 3), (2, 4)] and renewed == {(2, 3): 90.5}
    assert figures.dropped_at(summary) == {(1, 2): 90.5, (1, 3): 90.5}


def test_over_spans():
    import numpy as np

    t = np.arange(8.0)
    assert figures.over_spans(t, [0, 1, 1, 0, 0, 1, 1, 1]) == [(1.0, 3.0), (5.0, 7.0)]
    assert figures.over_spans(t, [0] * 8) == []


def test_the_figures_have_both_runs_the_renewed_links_two_distance_panels_and_the_buffer_shaded(pair):
    import matplotlib.pyplot as plt

    fdi, nofdi = pair
    made = {p.name for p in figures.write_figures(fdi, partner=nofdi)}
    assert made == {"trajectories.png", "distances.png", "headings.png", "detection.png", "indices.png"}
    run, other = figures.load_run(fdi), figures.load_run(nofdi)
    fig = plt.figure()
    left, right = figures.trajectory_pair(fig, run, other)
    assert left.get_xlim() == right.get_xlim() and left.get_ylim() == right.get_ylim()
    assert "with detection" in left.get_title() and "without detection" in right.get_title()
    texts = [t.get_text() for t in left.texts]
    # the isolation time is the run's own (its summary), so the figure is checked against the flight it shows
    t_iso = next(d["time_s"] for d in json.loads((fdi / "summary.json").read_text())["detections"] if d["uav"] == 1)
    assert 90.0 <= t_iso <= 92.0  # UAV 1 fails at 85 s: isolated within [T_buffer, T_buffer + 2]
    assert any(f"UAV 1 fails 85 s, isolated {t_iso:.1f} s" in t for t in texts), texts  # the label has 0.1 s
    plt.close(fig)
    fig = plt.figure()
    healthy, with_failed = figures.distances(fig, run)
    labels = [ln.get_label() for ln in healthy.lines]
    assert f"d23 (renewed at {t_iso:.1f} s)" in labels, labels  # Eq. 32's link after UAV 1's isolation
    assert all("1" not in lab.split()[0] for lab in labels if lab.startswith("d"))
    assert with_failed.get_yscale() == "log"
    assert f"d13 (dropped at {t_iso:.1f} s)" in [ln.get_label() for ln in with_failed.lines]
    colours = [ln.get_color() for ln in healthy.lines + with_failed.lines if ln.get_label().startswith("d")]
    assert len(set(map(str, colours))) == len(colours)  # every pair its own colour
    plt.close(fig)
    fig = plt.figure()
    axes = figures.indices(fig, run)
    uav1 = axes[run.ids.index(1)]
    spans = list(uav1.patches)
    assert spans and uav1.get_yscale() == "symlog"
    x0, x1 = spans[0].get_x(), spans[0].get_x() + spans[0].get_width()  # over threshold, then isolated
    iso = json.loads((fdi / "summary.json").read_text())["detections"][0]["time_s"]
    assert 85.0 <= x0 < iso and x1 >= iso - 0.1
    plt.close(fig)


def test_a_false_isolation_is_marked_on_the_trajectories(pair, tmp_path):
    import matplotlib.pyplot as plt

    fdi, _ = pair
    run = figures.load_run(fdi)
    run.summary = {**run.summary, "false_alarms": [{"uav": 2, "time_s": 70.0}]}
    fig, ax = plt.subplots()
    figures.trajectories(ax, run)
    assert any("UAV 2 FALSELY isolated 70.0 s" in t.get_text() for t in ax.texts)
    assert "false isolation" in [t.get_text() for t in ax.get_legend().get_texts()]
    plt.close(fig)


# --------------------------------------------------------------------------- the animated replay
def test_frame_times_graph_status_and_events():
    ft = animation.frame_times(10.0, speed=20.0, fps=10.0)
    assert ft[0] == 0.0 and ft[-1] == 10.0 and len(ft) == 6
    assert len(animation.frame_times(220.0, 1.0, 100.0, max_frames=50)) <= 51
    with pytest.raises(ValueError, match="--speed: got 0"):
        animation.frame_times(10.0, 0.0, 10.0)
    summary = {"topology": [{"time_s": 0.0, "neighbors": {"1": [2], "2": [1]}},
                            {"time_s": 90.5, "neighbors": {"2": []}}],
               "failures": [{"uav": 1, "time_s": 85.0, "kind": "stop"}],
               "detections": [{"uav": 1, "time_s": 90.5}], "false_alarms": [{"uav": 2, "time_s": 100.0}]}
    assert animation.graph_at(summary, 90.0) == {1: [2], 2: [1]} and animation.graph_at(summary, 90.5) == {2: []}
    assert [animation.status_at(summary, 1, t) for t in (80, 86, 91)] == ["healthy", "failed", "isolated"]
    assert animation.status_at(summary, 2, 100.0) == "isolated"
    assert animation.events_until(summary, 95.0) == ["UAV 1 fails (stop) at 85 s", "UAV 1 isolated at 90.5 s"]


def test_plot_animate_writes_a_small_gif_of_the_replay(pair, capsys):
    fdi, _ = pair
    assert cli.main(["plot", str(fdi), "--animate", "--speed", "50", "--fps", "4"]) == 0
    gif = fdi / "figures" / "formation.gif"
    assert capsys.readouterr().out.strip() == str(gif)
    with Image.open(gif) as im:
        assert im.format == "GIF" and im.n_frames == 9  # 100 s at 12.5 s a frame, the end included
    assert gif.stat().st_size < 3_000_000
