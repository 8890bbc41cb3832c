"""``scripts/formation``: the project's one command-line entry.

Subcommands: ``sim`` (the whole system in one process), ``calibrate``
(threshold table from failure-free flights), ``gains`` (Sec. 4 check on every
reachable topology), ``plot`` (the paper's figures from a run folder).
"""

from __future__ import annotations

import argparse
import contextlib
import json
import math
import sys
from pathlib import Path
from typing import Optional, Sequence

from formation_core import scenario as S
from formation_core.errors import ConfigError
from formation_core.fdi.indices import METHODS
from formation_ros import names
from formation_tools import (
    graph_cli,  # its parsers; it loads rclpy only when a command runs
    scenario_cli,
)

# Subcommands import what they need when they run: `sim`, `gains` and `calibrate` never load rclpy.


def _scenario_arg(p: argparse.ArgumentParser) -> None:
    p.add_argument("scenario", nargs="?", default="paper",
                   help="scenario name in scenarios/ or a path to a YAML file (default: paper)")


def _flight_args(p: argparse.ArgumentParser) -> None:
    _scenario_arg(p)
    p.add_argument("--no-fdi", action="store_true", help="fly without failure detection (Fig. 6, 7, 11)")
    p.add_argument("--method", choices=METHODS, help="FDI index method (default: the scenario's)")
    p.add_argument("--threshold-model", choices=("scheduled", "paper"),
                   help="thresholds: scheduled (calibrated) or paper (Eq. 28/29, T_min = 0) (default: the scenario's)")
    p.add_argument("--fail", action="append", metavar="UAV@TIME[:KIND[:VALUE]]",
                   help="replace the scenario's failures (repeatable), e.g. --fail 3@62.5:stop, --fail 2@60:drift:0.05;"
                        " "
                        "--fail none for none. Kinds: " + S.kinds_help().replace("%", "%%")
                        + ". crash and hang act on the agent's process in fly; sim flies them as the stop they "
                          "become")
    p.add_argument("--wind", metavar="SPEED[,DIR[,GUST[,TAU]]]",
                   help="wind (default: the scenario's, none unless its wind key says): mean speed [m/s], the "
                        "direction it blows towards [deg, ENU: 0 east, 90 north], gust sigma per axis [m/s] and "
                        "gust time constant [s], e.g. --wind 2,45,0.5,5; --wind none for still air")
    p.add_argument("--wind-compensation", action="store_true", default=None,
                   help="the monitors predict in the wind they estimate from the broadcast and leave the "
                        "formation's common displacement out of the residuals (fdi.wind_compensation)")
    p.add_argument("--duration", type=float, metavar="S", help="flight duration [s] (default: the scenario's)")
    p.add_argument("--seed", type=int, metavar="N", help="noise seed (default: the scenario's)")
    p.add_argument("--noise", type=float, metavar="SIGMA_M",
                   help="standard deviation of the noise on every observed position [m] (default: the scenario's)")
    p.add_argument("--delay", type=int, metavar="STEPS",
                   help="neighbour information this many control steps old (links.delay_steps; default: the "
                        "scenario's)")
    p.add_argument("--loss", type=float, metavar="P",
                   help="each neighbour sample lost with probability P, seeded per link (links.loss; default: the "
                        "scenario's)")
    p.add_argument("--leave", action="append", metavar="UAV@TIME",
                   help="replace the scenario's leaves (repeatable): the UAV leaves the formation gracefully at TIME; "
                        "--leave none for none")
    p.add_argument("--out", type=Path, metavar="DIR",
                   help="run folder (default: runs/<timestamp>-<scenario>-<mode>-<fdi|nofdi>[-<what else differs>])")
    p.add_argument("--no-figures", action="store_true", help="skip the PNG figures")


def _load_flight(args: argparse.Namespace):
    """(the scenario as its file says, the scenario with the command line's overrides)."""
    if args.no_fdi:  # options of the monitors that a flight without them would have dropped without a word
        given = [flag for flag, on in (("--method", args.method is not None),
                                       ("--threshold-model", args.threshold_model is not None),
                                       ("--wind-compensation", args.wind_compensation)) if on]
        if given:
            raise ConfigError(f"{' and '.join(given)} set{'s' if len(given) == 1 else ''} the failure detection, "
                              f"and --no-fdi flies without it: leave out one or the other")
    base = sc = S.load(args.scenario)
    failures = None
    if args.fail:
        if args.fail == ["none"]:
            failures = []
        else:
            if "none" in args.fail:
                raise ConfigError("--fail none cannot be combined with other --fail values")
            failures = [S.parse_fail_option(f, sc.ids) for f in args.fail]
    leaves = None
    if args.leave:
        if "none" in args.leave and args.leave != ["none"]:
            raise ConfigError("--leave none cannot be combined with other --leave values")
        leaves = [] if args.leave == ["none"] else [S.parse_leave_option(v, sc.ids) for v in args.leave]
    from formation_core.wind import parse_spec

    sc = sc.with_overrides(fdi=False if args.no_fdi else None, failures=failures, duration_s=args.duration,
                           seed=args.seed, noise_sigma_m=args.noise, method=args.method,
                           threshold_model=args.threshold_model, delay_steps=args.delay, loss=args.loss,
                           leaves=leaves, wind=None if args.wind is None else parse_spec(args.wind),
                           wind_compensation=args.wind_compensation)
    for f in sc.left_out:
        print(f"note: the scenario's failure of UAV {f.uav} at {f.time_s:g} s is after the end of this "
              f"{sc.duration_s:g} s flight: left out", file=sys.stderr)
    if sc.wind.enabled and sc.fdi.enabled and not sc.fdi.wind_compensation and sc.fdi.method != "paper":
        print(f"note: wind ({sc.wind.describe()}) without --wind-compensation (fdi.wind_compensation): the monitors "
              f"predict still air, and the wind's displacement reads as a failure (even 0.5 m/s can isolate a "
              f"healthy UAV; README, \"Wind\")", file=sys.stderr)
    return base, sc


def cmd_sim(args: argparse.Namespace) -> int:
    from formation_core import batch
    from formation_tools import results

    base, sc = _load_flight(args)
    if args.both and args.no_fdi:
        raise ConfigError("--both flies with and without detection: leave out --no-fdi")
    # --both: without detection first, so that runs/latest ends on the run with it
    flights = [sc.with_overrides(fdi=False), sc.with_overrides(fdi=True)] if args.both else [sc]
    if args.out is not None:  # before anything flies: a run already there would be replaced
        if args.out.exists() and not args.out.is_dir():
            results.refuse_a_run_in(args.out)  # a file: says so
        for d in ([args.out / "nofdi", args.out / "fdi"] if args.both else [args.out]):
            results.refuse_a_run_in(d)
    done = []
    for flown in flights:
        if args.out is None:
            run_dir = results.default_run_dir(sc.name, "batch", tags=results.run_tags(base, flown))
        else:
            run_dir = args.out / ("fdi" if flown.fdi.enabled else "nofdi") if args.both else args.out
        print(f"sim: {flown.name}, {len(flown.ids)} UAVs, {flown.duration_s:g} s at {1 / flown.dt_s:g} Hz, "
              f"FDI {'on (' + flown.fdi.method + ')' if flown.fdi.enabled else 'off'}", file=sys.stderr)
        _finish_run(run_dir, batch.run(flown, progress=print_progress), args, "sim", figures=not args.both)
        done.append(run_dir)
    if args.both and not args.no_figures:
        from formation_tools import figures

        for run_dir in done:
            figures.write_figures(run_dir)
        print(f"figures:      {done[-1] / 'figures'} (trajectories with and without detection side by side)")
    return 0


def print_progress(t_s: float, duration_s: float) -> None:
    """A one-line progress bar on stderr when it is a terminal."""
    if sys.stderr.isatty():
        frac = t_s / duration_s if duration_s else 1.0
        bar = "#" * int(frac * 30)
        print(f"\rsim {t_s:7.1f} / {duration_s:.0f} s [{bar:<30}]", end="" if frac < 1 else "\n", file=sys.stderr)


def _finish_run(run_dir: Path, record, args: argparse.Namespace, kind: str, figures: bool = True) -> dict:
    """Write the run folder (and runs/latest and runs/latest-<kind>, and the figures) and print the summary."""
    from formation_tools import results

    summary = results.write_run(run_dir, record)
    if args.out is None:
        results.link_latest(run_dir, kind)
    beside = None
    if figures and not args.no_figures:
        from formation_tools import figures as figs

        beside = results.counterpart(run_dir)
        figs.write_figures(run_dir)
    print(results.human_summary(summary, run_dir))
    if beside is not None:
        print(f"figures:      trajectories.png beside the run {'with' if not summary['fdi'] else 'without'} "
              f"detection in {beside}")
    return summary


def _foxglove_port(value: str) -> int:
    """``--foxglove PORT``: a TCP port, or argparse's error naming the value and what is allowed."""
    try:
        port = int(value)
    except ValueError:
        port = 0
    if not 1 <= port <= 65535:
        raise argparse.ArgumentTypeError(f"got {value!r}; allowed: a TCP port number from 1 to 65535 (default 8765)")
    return port


def cmd_fly(args: argparse.Namespace) -> int:
    import json
    import os

    from formation_tools import domains, fly, netns, results, shm

    base, sc = _load_flight(args)
    cuts = tuple(netns.parse_cut(c, sc.ids) for c in args.cut_link or ())
    fly.check_transport(args.layout, args.transport)  # before a domain is claimed
    if args.hosts == "netns":
        if (why := netns.unavailable()) is not None:
            print(f"error: {why}; nothing was started", file=sys.stderr)
            return 2
        if args.layout == "pods":
            raise ConfigError("--layout pods puts several UAVs in one process, and --hosts netns each UAV on a host "
                              "of its own; allowed with --hosts netns: --layout processes or uav")
        if args.foxglove is not None:
            raise ConfigError("--foxglove serves on 127.0.0.1 of the launcher, which is not on the flight's hosts; "
                              "it is not available with --hosts netns")
    elif cuts:
        raise ConfigError("--cut-link sets a UAV's network link down, so it needs the UAVs on hosts of their own: "
                          "add --hosts netns")
    for u, at in cuts:
        if at > sc.duration_s:
            raise ConfigError(f"--cut-link {u}@{at:g}: got {at!r}; allowed: a time within the flight, 0 to "
                              f"{sc.duration_s:g} s")
    if args.foxglove is not None:  # before anything starts: a taken port is named at once
        from formation_tools.foxglove_bridge import check_port_free

        check_port_free(args.foxglove)
    mode = "realtime" if args.realtime else "lockstep"
    run_dir = args.out or results.default_run_dir(sc.name, mode, tags=results.run_tags(base, sc))
    if (run_dir / "bag").exists():  # the recorder never overwrites a bag: it would exit, and the flight with it
        raise ConfigError(f"--out {run_dir}: it holds a flight already (its bag, {run_dir / 'bag'}); allowed: a "
                          "folder without a bag (remove that one, or give another --out); nothing was started")
    # the flight's own ROS domain, so that two flights, or a flight and a test run, never mix
    if args.domain is not None:
        domain, source = domains.check_domain(args.domain, "--domain"), "--domain"
    elif (domain := domains.user_domain()) is not None:
        source = "ROS_DOMAIN_ID"
    else:
        domain, source = domains.claim(), "claimed, free"
    localhost = not args.subnet and "ROS_AUTOMATIC_DISCOVERY_RANGE" not in os.environ and args.hosts == "local"
    participants = len(fly.pods(list(sc.ids), args.layout, os.cpu_count() or 1)) + 3 + (args.foxglove is not None)
    if localhost and participants > domains.LOCALHOST_MAX_PARTICIPANTS:
        localhost = False
        print(f"fly: {participants} DDS participants (the nodes' processes, the recorder, this launcher): more than "
              f"localhost discovery reaches here ({domains.LOCALHOST_MAX_PARTICIPANTS}); discovering over the subnet "
              f"on ROS domain {domain} (or give --layout uav or pods: fewer processes)", file=sys.stderr)
    domains.isolate_environment(domain, localhost=localhost)
    if args.hosts == "netns":
        os.environ.update(netns.environment())
    # Fast DDS leaves shared-memory files behind, and enough of them hang the creation of participants
    removed, left = shm.clean_stale()
    if removed:
        print(f"fly: removed {len(removed)} stale Fast DDS shared-memory files from /dev/shm (no process maps them; "
              f"{left} in use are left)", file=sys.stderr)

    def on_start() -> None:  # a second terminal's topic and bag commands find the flight through this
        run_dir.mkdir(parents=True, exist_ok=True)
        (run_dir / "summary.json").write_text(json.dumps({"status": "flying", "domain_id": domain,
                                                          "scenario": sc.name, "mode": mode}, indent=2) + "\n")
        if args.out is None:
            results.link_latest(run_dir, "fly")

    hosts = netns.Hosts(sc.ids) if args.hosts == "netns" else None
    try:
        if hosts is not None:
            hosts.create()
        flight, wall = fly.fly(sc, mode, run_dir, domain_id=domain, domain_source=source, on_start=on_start,
                               layout=args.layout, foxglove_port=args.foxglove, hosts=hosts, cut_links=cuts,
                               transport=args.transport)
    except fly.FlightError as exc:
        print(f"error: {exc}", file=sys.stderr)
        return 1
    finally:
        if hosts is not None:  # the nodes are stopped: the namespaces, veths and bridge go now
            hosts.destroy()
    try:
        return _fly_results(args, sc, mode, run_dir, flight, wall, domain, hosts)
    finally:
        fly.close_launcher(flight)  # after the results: a hang there costs no result


def _fly_results(args, sc, mode, run_dir, flight, wall, domain, hosts) -> int:
    """``fly``'s results from its bag, printed and written to the run folder; the exit code."""
    import json
    import time

    from formation_tools import flight_record, netns
    bag_dir = run_dir / "bag"
    if not (bag_dir / "metadata.yaml").is_file():
        print(f"error: no bag was written to {bag_dir}; see {run_dir / 'logs' / 'bag_recorder.log'}", file=sys.stderr)
        return 1
    t0 = time.monotonic()
    try:
        record = flight_record.from_bag(bag_dir, sc, mode, wall_time_s=wall)
    except ValueError as exc:
        print(f"error: {exc}; see the node logs in {run_dir / 'logs'}", file=sys.stderr)
        return 1
    record.interrupted, record.domain_id = flight.interrupted, domain
    record.shutdown = flight.shutdown_report()
    record.resources = {**record.resources, "cpu_s": round(flight.cpu_s, 3),
                        "processes": len(flight.processes) + 1 + (flight.bridge is not None), "layout": args.layout,
                        "transport": args.transport, **flight.phases}
    record.completed = not flight.interrupted and names.SIM_NODE not in flight.died \
        and len(record.times) == sc.n_steps + 1
    if flight.interrupted:
        record.stop_reason = "interrupted (Ctrl-C)"
    elif names.SIM_NODE in flight.died:
        record.stop_reason = f"{names.SIM_NODE} died (exit code {flight.died[names.SIM_NODE]})"
    elif not record.completed:
        record.stop_reason = f"the bag holds {len(record.times)} of the {sc.n_steps + 1} steps"
    _finish_run(run_dir, record, args, "fly")
    if hosts is not None:
        summary = json.loads((run_dir / "summary.json").read_text())
        summary["hosts"] = {"kind": "netns", "tag": hosts.tag, "subnet": hosts.subnet, "bridge": hosts.bridge,
                            "namespaces": [hosts.namespace(h) for h in (netns.SIM_HOST, *sc.ids)],
                            "transport": "UDPv4", "cut_links": flight.cuts}
        (run_dir / "summary.json").write_text(json.dumps(summary, indent=2, allow_nan=False) + "\n")
        for c in flight.cuts:
            print(f"link cut:     UAV {c['uav']} at t = {c['cut_at_s']:.2f} s (asked for {c['time_s']:g} s)")
    print(f"bag:          {bag_dir} (results computed from it in {time.monotonic() - t0:.1f} s)")
    if flight.hung:
        print(f"warning: node(s) hung at shutdown, after the flight, and were killed: "
              f"{', '.join(flight.hung)}; their logs end with their Python stacks", file=sys.stderr)
    if flight.forced:
        print(f"warning: node(s) whose teardown passed its time limit after the flight: "
              f"{', '.join(flight.forced)}; their logs end with their stacks", file=sys.stderr)
    if flight.died:
        print(f"error: node(s) died during the flight: "
              f"{', '.join(f'{n} (exit {c})' for n, c in flight.died.items())}", file=sys.stderr)
        return 1
    if flight.interrupted:
        return 130
    return 0


def cmd_calibrate(args: argparse.Namespace) -> int:
    import yaml

    from formation_tools import calibrate

    sc = S.load(args.scenario, require_thresholds=False)
    out = args.out or (sc.thresholds_path if sc.thresholds_path else Path(f"{sc.name}.thresholds.yaml"))
    table = calibrate.calibrate(sc, progress=lambda msg: print(msg, file=sys.stderr),
                                command=f"scripts/formation calibrate {args.scenario}")
    text = ("# Threshold table (the analogue of the paper's Table 2), written by\n"
            f"#   scripts/formation calibrate {args.scenario}\n"
            "# from failure-free flights of the scenario's manoeuvres on every graph the detector can lead to.\n"
            + yaml.safe_dump(table, sort_keys=False, default_flow_style=None, width=120))
    out.parent.mkdir(parents=True, exist_ok=True)
    out.write_text(text)
    print(f"calibrate: wrote {out}")
    print(f"{'UAV':>4}  {'residual straight/turn-max [m]':>31}  {'paper straight/turn-max [m]':>28}  "
          "Table 2 (paper model)")
    for u in sc.ids:
        cells = []
        for method in ("residual", "paper"):
            row = table[method]["scheduled"][u]
            turn = max([p[1] for p in row["turn"]] or [row["straight_m"]])
            cells.append(f"{row['straight_m']:.3g} / {turn:.3g}")
        t2 = table["paper"]["paper"][u]
        print(f"{u:>4}  {cells[0]:>31}  {cells[1]:>28}  T_min 0, T_max {t2['t_max']:.4g} over {t2['variable']}")
    return 0


def cmd_bench(args: argparse.Namespace) -> int:
    from formation_tools import bench

    layouts = tuple(args.layouts or LAYOUTS)
    progress = lambda m: print(m, file=sys.stderr, flush=True)  # noqa: E731
    for n in args.uavs or ():
        if not 2 <= n <= 255:
            raise ConfigError(f"--uavs: got {n}; allowed: integers from 2 to 255")
    try:
        if args.uavs:
            if args.layouts and len(args.layouts) > 1:
                raise ConfigError(f"--layouts: got {' '.join(args.layouts)}; allowed with --uavs: one layout "
                                  "(default: processes)")
            result = bench.run_scale(tuple(args.uavs), quick=args.quick, out=args.out, progress=progress,
                                     layout=(args.layouts or ["processes"])[0])
        else:
            result = bench.run(args.scenario or "paper", layouts, tuple(args.executors or bench.EXECUTORS),
                               quick=args.quick, out=args.out, progress=progress)
    except RuntimeError as exc:
        print(f"error: {exc}", file=sys.stderr)
        return 1
    print(bench.scale_table(result) if args.uavs else bench.table(result))
    print(f"\nbench.json: {Path(result['out']) / 'bench.json'}")
    if result.get("figure"):
        print(f"figure:     {result['figure']}")
    return 0


def cmd_gains(args: argparse.Namespace) -> int:
    from formation_core.fdi.reconnect import reachable_topologies
    from formation_core.graph import stability

    sc = S.load(args.scenario, require_thresholds=False)
    g = sc.gains
    print(f"gains alpha={g.alpha:g} beta={g.beta:g} gamma={g.gamma:g}; detection range {sc.fdi.detect_range_m:g} m")
    print(f"{'isolated':>10}  {'margin 1/s':>10}  {'spanning':>8}  {'stable':>6}  graph (i<-receive-from)")
    bad, any_without_tree = 0, False
    for seq, rows in reachable_topologies(sc.receive_from, sc.slot_positions(), sc.fdi.detect_range_m, depth=2):
        rep = stability(rows, sorted(rows), g.alpha, g.beta, g.gamma)
        bad += not rep.stable
        any_without_tree |= not rep.spanning_tree
        graph = " ".join(f"{i}<-{','.join(map(str, v)) or '-'}" for i, v in sorted(rows.items()))
        isolated = ",".join(map(str, seq)) or "none"
        print(f"{isolated:>10}  {rep.margin:10.4f}  {'yes' if rep.spanning_tree else 'NO':>8}  "
              f"{'yes' if rep.stable else 'NO':>6}  {graph}")
    print("isolated: the UAVs the detector took out, in order; "
          "graph: i<-j,k means UAV i receives from UAVs j and k (row i of the Laplacian); i<-- receives from none")
    print(gains_verdict(bad, beta=g.beta, any_without_tree=any_without_tree))
    return 1 if bad else 0


def gains_verdict(unstable: int, beta: float, any_without_tree: bool) -> str:
    """The last line(s) of ``gains``: the verdict, and why a graph with no spanning tree can still be stable."""
    if unstable:
        return f"{unstable} UNSTABLE topolog{'y' if unstable == 1 else 'ies'}: change the gains"
    text = "all stable"
    if any_without_tree:
        text += (f"; the rows with spanning NO (no spanning tree) are stable too:\n"
                 f"the beta = {beta:g} term of Eq. 13 pulls every agent to its own slot of the reference, so an agent "
                 "that receives from none (i<--)\nstill converges, to its slot rather than by consensus with others")
    return text


@contextlib.contextmanager
def readable_bag(bag: Path):
    """A bag the body reads that rosbags cannot (cut short, or a file that is no MCAP) is a ConfigError naming it,
    not rosbags' ``ReaderError`` traceback."""
    from rosbags.rosbag2 import ReaderError

    try:
        yield
    except ReaderError as exc:
        raise ConfigError(f"{bag}: cannot be read as a rosbag2 bag ({exc}); a bag cut short (its flight killed "
                          "before the recorder closed it) or a file that is no MCAP") from None


def check_run_folder(run: Path, what: str = "") -> None:
    """``run`` holds a run's ``summary.json`` that is a JSON object; else a ConfigError naming the file."""
    path = run / "summary.json"
    if not path.is_file():
        raise ConfigError(f"{what}{run}: not a run folder (no summary.json) nor a bag (no metadata.yaml)")
    try:
        ok = isinstance(json.loads(path.read_text(encoding="utf-8")), dict)
    except (ValueError, UnicodeDecodeError):
        ok = False
    if not ok:
        raise ConfigError(f"{what}{path}: not a run's summary (expected a JSON object, as sim and fly write)")


def cmd_plot(args: argparse.Namespace) -> int:
    with readable_bag(args.run):
        return _plot(args)


def _plot(args: argparse.Namespace) -> int:
    from formation_tools import figures

    run = args.run
    if not args.animate and (args.speed is not None or args.fps is not None):  # they would do nothing
        raise ConfigError(f"{'--speed' if args.speed is not None else '--fps'} is an option of --animate: add "
                          f"--animate for the animated replay, or leave it out for the figures")
    args.speed = ANIMATION_SPEED if args.speed is None else args.speed
    args.fps = ANIMATION_FPS if args.fps is None else args.fps
    if args.animate:  # its options checked before anything is read or rebuilt from a bag
        from formation_tools import animation

        animation.frame_times(0.0, args.speed, args.fps)
    if (run / "metadata.yaml").is_file():  # a bag: the run folder's tables again, from the bag
        run = _run_from_bag(run, args.out)
        args.out = None
    check_run_folder(run)
    if args.compare:
        check_run_folder(args.compare, "--compare ")
        if compare_same_run(run, args.compare):
            print(f"warning: --compare {args.compare} is the run being plotted ({run.resolve()}): "
                  "the two panels are the same run", file=sys.stderr)
        print(figures.compare(run, args.compare, compare_output(run, args.out)))
        return 0
    if args.animate:
        import time

        from formation_tools import animation

        t0 = time.monotonic()
        out = (args.out or run / "figures") / "formation.gif"
        made = animation.animate(run, out, speed=args.speed, fps=args.fps)
        print(f"plot: {made.path} ({made.frames} frames at {args.fps:g} fps, x{args.speed:g} sim time, "
              f"{made.path.stat().st_size / 1e6:.1f} MB) in {time.monotonic() - t0:.1f} s", file=sys.stderr)
        print(made.path)
        return 0
    for p in figures.write_figures(run, args.out):
        print(p)
    return 0


#: plot --animate's defaults: sim seconds per second of animation, frames per second
ANIMATION_SPEED, ANIMATION_FPS = 20.0, 10.0
IMAGE_SUFFIXES = (".png", ".pdf", ".svg", ".jpg", ".jpeg")


def compare_output(run: Path, out: Optional[Path]) -> Path:
    """Where ``plot --compare`` writes: ``--out`` as a file when it ends in an image suffix, else
    ``--out`` as a folder (``DIR/compare.png``); by default ``RUN/figures/compare.png``."""
    if out is None:
        return run / "figures" / "compare.png"
    return out if out.suffix.lower() in IMAGE_SUFFIXES else out / "compare.png"


def compare_same_run(run: Path, other: Path) -> bool:
    """Whether ``other`` is ``run`` itself (symlinks such as runs/latest resolved)."""
    return run.resolve() == other.resolve()


def _run_from_bag(bag_dir: Path, out: Optional[Path]) -> Path:
    """summary.json, states.csv and fdi.csv of a bag recorded by fly, next to it (or in ``out``)."""
    from formation_ros.params import monitor_sections, read_parameter_file
    from formation_tools import flight_record, results

    run = bag_dir.parent
    if not (run / "scenario.yaml").is_file() or not (run / "params.yaml").is_file():
        raise ConfigError(f"{bag_dir}: plotting a bag needs the scenario.yaml and params.yaml that fly writes "
                            f"beside it in {run}")
    params = read_parameter_file(run / "params.yaml")
    sim = params[names.parameter_section(names.SIM_NODE)]["ros__parameters"]
    mon = next(iter(monitor_sections(params).values()))
    sc = S.load(str(run / "scenario.yaml"), require_thresholds=False)
    sc = sc.with_overrides(fdi=mon["fdi"]["enabled"], noise_sigma_m=sim["noise"]["position_sigma_m"],
                           duration_s=sim["duration_s"], failures=[])
    if out is not None:
        results.refuse_a_run_in(out)
    out = out or (run if not (run / "summary.json").is_file() else run / "from_bag")
    results.write_run(out, flight_record.from_bag(bag_dir, sc, sim["mode"]))
    print(f"plot: run folder rebuilt from {bag_dir} in {out}", file=sys.stderr)
    return out


def _grid_progress(name: str, every_s: float = 10.0):
    """``evaluate: NAME: 12 / 79 flights flown (3 min)``, every ``every_s`` and at the end, on stderr."""
    import time

    start, last = time.monotonic(), [time.monotonic()]

    def show(done: int, total: int) -> None:
        now = time.monotonic()
        if done == total or now - last[0] >= every_s:
            last[0] = now
            print(f"evaluate: {name}: {done} / {total} flights flown ({(now - start) / 60:.1f} min)",
                  file=sys.stderr, flush=True)
    return show


def cmd_evaluate(args: argparse.Namespace) -> int:
    from formation_core.wind import parse_spec
    from formation_tools import evaluate

    sc = S.load(args.scenario)
    times = args.times or evaluate.default_times(sc)
    evaluate.check_times(sc, times)  # before anything is flown
    kinds = [k.strip() for k in args.kinds.split(",") if k.strip()]
    for k in kinds:
        if k not in evaluate.KIND_ROWS:
            raise ConfigError(f"--kinds: got {k!r}; allowed: a comma-separated list of {', '.join(evaluate.KIND_ROWS)}")
    if args.free < 0:
        raise ConfigError(f"--free: got {args.free}; allowed: a number of failure-free flights >= 0")
    winds = [parse_spec(w) for w in (args.wind or ["none"])]
    links = [(d, p) for d in (args.delay or [None]) for p in (args.loss or [None])]
    for d, p in links:  # a bad value is named before anything is flown
        sc.with_overrides(delay_steps=d, loss=p)
    only_stop = kinds == ["stop"] and args.wind is None and args.delay is None and args.loss is None
    rows = {}
    for config in args.configs:
        method, _, model = config.partition("/")
        for noise in args.noise:
            for wind, (delay, loss) in ((w, lk) for w in winds for lk in links):
                name = f"{method} index, {model} thresholds, noise {noise:g} m" + (
                    "" if args.wind is None else f", wind {wind.describe()}") + (
                    "" if delay is None else f", delay {delay} steps") + ("" if loss is None else f", loss {loss:g}")
                n = len(times) * len(sc.ids) * len(kinds)
                print(f"evaluate: {name}: {n} single failures + {args.free} failure-free flight(s)...", file=sys.stderr)
                cfg = sc.with_overrides(method=method, threshold_model=model, noise_sigma_m=noise, wind=wind,
                                        wind_compensation=args.wind_compensation, delay_steps=delay, loss=loss)
                if cfg.fdi.wind_compensation:
                    name += ", wind compensation"
                cases = evaluate.grid(cfg, times, workers=args.workers, kinds=kinds, free_flights=args.free,
                                      failure_free=args.free > 0, progress=_grid_progress(name))
                rows[name] = cases
                for c in cases:
                    o = c.outcome(sc.fdi.buffer_s)
                    if o != "correct":
                        what = "failure-free" if c.uav is None else f"UAV {c.uav} {c.kind} at {c.time_s:g} s"
                        print(f"  {name}: {what} -> {o} {list(c.isolated)}", file=sys.stderr)
    print(f"Single failures of every UAV at t = {', '.join(f'{t:g}' for t in times)} s; correct = that UAV "
          f"alone isolated within [{sc.fdi.buffer_s:g}, {sc.fdi.buffer_s:g} + slack] s (the kind's; "
          f"{evaluate.SLACK_S:g} s unless the table says otherwise).\n")
    if only_stop:  # the method comparison: one table, one row per configuration
        print(evaluate.table(rows, sc.fdi.buffer_s))
        return 0
    for name, cases in rows.items():
        print(f"### {name}\n\n{evaluate.kind_table(cases, sc.fdi.buffer_s)}\n")
    return 0


def _join_domain(args: argparse.Namespace, command: str) -> None:
    """A second terminal's command joins the running flight: ``--domain``, else ``ROS_DOMAIN_ID``, else
    the flight ``runs/latest`` names while it flies; with localhost discovery, as ``fly`` uses it."""
    import os

    from formation_tools import domains

    timeout = getattr(args, "timeout", None)  # topic's and the graph commands' (NaN too: echo waited for ever)
    if timeout is not None and not timeout > 0:
        raise ConfigError(f"--timeout: got {timeout}; allowed: a number of seconds > 0")

    domain, source = domains.domain_for_tools(args.domain)
    if domain is not None:
        domains.isolate_environment(domain, localhost="ROS_AUTOMATIC_DISCOVERY_RANGE" not in os.environ)
        if source != "ROS_DOMAIN_ID":
            print(f"{command}: ROS domain {domain} ({source})", file=sys.stderr)


def cmd_topic(args: argparse.Namespace) -> int:
    from formation_tools import topic

    if getattr(args, "window", 1) < 1:
        raise ConfigError(f"--window: got {args.window}; allowed: a number of messages >= 1")
    if getattr(args, "topic", None) is not None:
        from rclpy.exceptions import InvalidTopicNameException
        from rclpy.validate_topic_name import validate_topic_name

        try:
            validate_topic_name(args.topic)
        except InvalidTopicNameException as exc:
            why = str(exc).splitlines()[0].removeprefix("Invalid topic name: ").rstrip(":")
            raise ConfigError(f"topic {args.topic!r}: not a ROS topic name ({why}); e.g. /uav1/odom") from None
    _join_domain(args, "topic")
    if args.topic_command == "list":
        return topic.list_topics(args.show_types)
    if args.topic_command == "echo":
        return topic.echo(args.topic, once=args.once, field=args.field, csv=args.csv, timeout_s=args.timeout,
                          reliability=args.qos_reliability, durability=args.qos_durability)
    return topic.hz(args.topic, window=args.window, timeout_s=args.timeout)


def cmd_bag(args: argparse.Namespace) -> int:
    if args.bag_command == "record":
        from formation_tools.bags.record import record_main

        return record_main(args.rest)
    if not (args.bag / "metadata.yaml").is_file():
        raise ConfigError(f"{args.bag}: not a rosbag2 bag (no metadata.yaml)")
    if args.bag_command == "info":
        from formation_tools.bags.info import format_info, info

        with readable_bag(args.bag):
            print(format_info(info(args.bag)))
        return 0
    from formation_tools.bags.play import play

    if not (args.rate > 0 and math.isfinite(args.rate)):  # NaN played every message at once
        raise ConfigError(f"--rate: got {args.rate}; allowed: a finite number > 0")
    for flag, value in (("--start-offset", args.start_offset), ("--delay", args.delay)):
        if not (value >= 0 and math.isfinite(value)):
            raise ConfigError(f"{flag}: got {value}; allowed: a number of seconds >= 0")
    _join_domain(args, "bag play")
    if args.wait_for_all_acked is not None and args.wait_for_all_acked < 0:
        raise ConfigError(f"--wait-for-all-acked: got {args.wait_for_all_acked}; allowed: milliseconds >= 0 "
                          "(0 waits as long as it takes)")
    with readable_bag(args.bag):
        return play(args.bag, rate=args.rate, topics=args.topics, start_offset_s=args.start_offset, loop=args.loop,
                    clock=args.clock, delay_s=args.delay, wait_for_all_acked_ms=args.wait_for_all_acked)


def cmd_redetect(args: argparse.Namespace) -> int:
    import json

    from formation_tools.redetect import redetect

    run = args.run if (args.run / "params.yaml").is_file() else args.run.parent
    if not (run / "params.yaml").is_file() or not (run / "bag" / "metadata.yaml").is_file():
        raise ConfigError(f"{args.run}: give a run folder written by fly (with params.yaml and bag/) or its bag")
    if args.thresholds is not None:  # the monitors would only have logged it, and the replay ended "not ready"
        from formation_core.fdi.thresholds import read_file

        read_file(args.thresholds, "--thresholds")
    out = args.out or run / "redetect"
    with readable_bag(run / "bag"):
        result = redetect(run, args.thresholds, out)
    print(f"redetect: {result['steps']} steps replayed through the fdi_monitor nodes "
          f"in {result['wall_time_s']:.1f} s (thresholds: {result['thresholds']})")
    for d in result["detections"] or [{"uav": None}]:
        print("  isolated: " + (f"UAV {d['uav']} at {d['time_s']:.2f} s (indices of {d['by']})"
                                if d["uav"] is not None else "none"))
    summary = run / "summary.json"
    if summary.is_file():
        flown = [(d["uav"], round(d["time_s"], 6)) for d in json.loads(summary.read_text())["detections"]]
        again = [(d["uav"], round(d["time_s"], 6)) for d in result["detections"]]
        print(f"  as flown:  {flown or 'none'} -> {'same' if flown == again else 'DIFFERENT'}")
    print(f"  written:   {out / 'redetect.json'}")
    return 0


LAYOUTS = ("processes", "uav", "pods")


def build_parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(prog="scripts/formation",
                                     description="Decentralised UAV formation flight with failure detection (ROS 2).")
    sub = parser.add_subparsers(dest="command", required=True, metavar="COMMAND")
    p = sub.add_parser("sim", help="fly a scenario in one process (the reference run)")
    _flight_args(p)
    p.add_argument("--both", action="store_true",
                   help="fly it twice, without and with detection (two run folders; with --out DIR: DIR/nofdi and "
                        "DIR/fdi), and draw the trajectories side by side (Fig. 5 and 6)")
    p.set_defaults(func=cmd_sim)
    p = sub.add_parser("fly", help="fly a scenario as the distributed ROS 2 system (one process per node)")
    _flight_args(p)
    p.add_argument("--realtime", action="store_true",
                   help="wall-clock timing (default: lockstep, deterministic and as fast as the machine allows)")
    p.add_argument("--domain", type=int, metavar="N",
                   help="ROS domain of the flight (default: ROS_DOMAIN_ID if set, else a free one is claimed)")
    p.add_argument("--subnet", action="store_true",
                   help="discover over the network (default: localhost only, unless ROS_AUTOMATIC_DISCOVERY_RANGE "
                        "is set), for nodes on other hosts")
    p.add_argument("--layout", choices=LAYOUTS, default="processes",
                   help="how the nodes share processes: processes (one per node, the default), uav (a UAV's agent "
                        "and monitor together), pods (the agents and monitors in as many processes as cores); "
                        "every node keeps its own name, namespace, parameters and topics")
    p.add_argument("--transport", choices=names.TRANSPORTS, default="topics",
                   help="how the agents' commands and the monitors' index arrays travel: topics (each node's own "
                        "/uavN/cmd_vel and /uavN/fdi/index, the default) or pod (with --layout pods: one message "
                        "per pod and step, /pods/podN/answers and /pods/podN/fdi/index, and the agents read the "
                        "positioning broadcast; the way to fly 100 UAVs at real time)")
    p.add_argument("--hosts", choices=("local", "netns"), default="local",
                   help="where the nodes run: local (every process on this host, the default) or netns (the "
                        "simulator and the recorder in one Linux network namespace, each UAV's nodes in one of its "
                        "own, on a bridge, DDS over UDPv4 only; needs root)")
    p.add_argument("--cut-link", action="append", metavar="UAV@TIME",
                   help="with --hosts netns: set that UAV's network link down at that sim time (repeatable): a "
                        "radio failure, its messages cut both ways")
    p.add_argument("--foxglove", nargs="?", const=8765, type=_foxglove_port, metavar="PORT",
                   help="also serve the live topics (markers, odometry, states, FDI indices and failure reports, "
                        "diagnostics, clock) to Foxglove on ws://localhost:PORT (default 8765), from a bridge "
                        "process outside the flight; open docs/foxglove/formation-layout.json in Foxglove. Put "
                        "the scenario before it (fly paper --foxglove)")
    p.set_defaults(func=cmd_fly)
    p = sub.add_parser("bench", help="what a lockstep step costs per layout, against the raw rclpy round trip")
    p.add_argument("scenario", nargs="?", default=None, help="a scenario name or file (default: paper)")
    p.add_argument("--quick", action="store_true", help="2 s flights and 100 round trips (about a minute)")
    p.add_argument("--layouts", nargs="+", choices=LAYOUTS, metavar="LAYOUT",
                   help=f"the layouts to fly (default: all of {', '.join(LAYOUTS)}; with --uavs one, default "
                        "processes)")
    p.add_argument("--uavs", nargs="+", type=int, metavar="N",
                   help="instead: generated scenarios of N UAVs each (scenario new's defaults, no failure), the "
                        "in-process sim and a 10 s lockstep fly of each: ms a step, real-time factor, memory per UAV")
    p.add_argument("--executors", nargs="+", choices=("single", "lean", "events"), metavar="EXECUTOR",
                   help="the executors the nodes spin in (default: single lean; FORMATION_EXECUTOR)")
    p.add_argument("--out", type=Path, metavar="DIR",
                   help="the bench's run folder (default: runs/<stamp>-<scenario>-bench)")
    p.set_defaults(func=cmd_bench)
    p = sub.add_parser("calibrate", help="write the scenario's threshold table from failure-free flights")
    _scenario_arg(p)
    p.add_argument("--out", type=Path, metavar="FILE", help="default: the scenario's fdi.thresholds_file")
    p.set_defaults(func=cmd_calibrate)
    scenario_cli.add_parsers(sub)  # scenario new
    p = sub.add_parser("gains", help="check the gains on every topology single and double failures lead to")
    _scenario_arg(p)
    p.set_defaults(func=cmd_gains)
    p = sub.add_parser("evaluate", help="the detector over a grid of single failures, as a Markdown table")
    _scenario_arg(p)
    p.add_argument("--configs", nargs="+", metavar="METHOD/THRESHOLDS",
                   default=["residual/scheduled", "paper/scheduled", "paper/paper"],
                   choices=("residual/scheduled", "residual/paper", "paper/scheduled", "paper/paper",
                            "conformance/scheduled"),
                   help="index method / threshold model pairs (default: all but residual/paper)")
    p.add_argument("--noise", nargs="+", type=float, default=[0.0, 0.1], metavar="SIGMA_M")
    p.add_argument("--times", nargs="+", type=float, metavar="S", help="failure times [s]")
    p.add_argument("--kinds", default="stop", metavar="KIND,...",
                   help="failure kinds to fly, each at its default VALUE, comma-separated: stop, freeze, drift, "
                        "degraded, sensor_bias, radio_loss (default: stop); with more than stop, one table per "
                        "condition, a row per kind")
    p.add_argument("--wind", action="append", metavar="SPEED[,DIR[,GUST[,TAU]]]",
                   help="a wind condition (repeatable; as sim --wind, 'none' for still air): one table each")
    p.add_argument("--delay", nargs="+", type=int, metavar="D",
                   help="communication delays to fly, in control steps (as sim --delay; links.delay_steps): one "
                        "table each")
    p.add_argument("--loss", nargs="+", type=float, metavar="P",
                   help="message loss probabilities to fly (as sim --loss; links.loss): one table each (with "
                        "--delay: each pair)")
    p.add_argument("--free", type=int, default=1, metavar="N",
                   help="failure-free flights of the scenario's duration per condition, seeds seed .. seed+N-1 "
                        "(new noise and gusts each), counted as false alarms per flight hour (default 1)")
    p.add_argument("--wind-compensation", action="store_true", default=None,
                   help="the monitors predict in the wind they estimate and leave the formation's common "
                        "displacement out of the residuals (the scenario key fdi.wind_compensation; default: the "
                        "scenario's)")
    p.add_argument("--workers", type=int, default=2, help="parallel flights (default 2)")
    p.set_defaults(func=cmd_evaluate)
    domain = argparse.ArgumentParser(add_help=False)
    domain.add_argument("--domain", type=int, metavar="N",
                        help="ROS domain to join (default: ROS_DOMAIN_ID, else the flight runs/latest names "
                             "while it flies, else 0)")
    p = sub.add_parser("topic", help="topics of the running system: list [-t] | echo TOPIC | hz TOPIC")
    tsub = p.add_subparsers(dest="topic_command", required=True, metavar="TOPIC_COMMAND")
    t = tsub.add_parser("list", help="what ros2 topic list shows", parents=[domain])
    t.add_argument("-t", "--show-types", action="store_true", help="with each topic's type")
    t = tsub.add_parser("echo", help="what ros2 topic echo prints (YAML per message, --- between)", parents=[domain])
    t.add_argument("topic")
    t.add_argument("--once", action="store_true", help="exit after the first message")
    t.add_argument("--field", metavar="A.B", help="print only this field")
    t.add_argument("--csv", action="store_true", help="one line of flattened values per message")
    t.add_argument("--timeout", type=float, metavar="S", help="give up after S seconds without a message (exit 1)")
    t.add_argument("--qos-reliability", choices=("reliable", "best_effort"))
    t.add_argument("--qos-durability", choices=("volatile", "transient_local"))
    t = tsub.add_parser("hz", help="what ros2 topic hz prints", parents=[domain])
    t.add_argument("topic")
    t.add_argument("--window", type=int, default=100, help="messages averaged over (default 100)")
    t.add_argument("--timeout", type=float, metavar="S", help="give up after S seconds without a publisher")
    graph_cli.add_topic_pub(tsub, domain)  # topic pub: its own func
    p.set_defaults(func=cmd_topic)
    graph_cli.add_parsers(sub, domain)  # service, node, param, inject
    p = sub.add_parser("bag", help="rosbag2 bags: info BAG | play BAG | record TOPICS... [-a] -o DIR")
    bsub = p.add_subparsers(dest="bag_command", required=True, metavar="BAG_COMMAND")
    b = bsub.add_parser("info", help="what ros2 bag info shows")
    b.add_argument("bag", type=Path)
    b = bsub.add_parser("play", help="republish a bag with the recorded timing and QoS", parents=[domain])
    b.add_argument("bag", type=Path)
    b.add_argument("--rate", type=float, default=1.0, help="playback rate (default 1)")
    b.add_argument("--topics", nargs="+", metavar="TOPIC", help="only these topics")
    b.add_argument("--start-offset", type=float, default=0.0, metavar="S", help="skip the first S seconds")
    b.add_argument("--loop", action="store_true", help="play again and again")
    b.add_argument("--clock", action="store_true", help="publish /clock from the bag's time")
    b.add_argument("--delay", type=float, default=0.0, metavar="S", help="sleep S seconds before playing")
    b.add_argument("--wait-for-all-acked", type=int, metavar="MS",
                   help="before exiting, wait up to MS ms until every reliable subscriber acknowledged every "
                        "played message (0: no limit), as ros2 bag play")
    b = bsub.add_parser("record", help="record topics to a rosbag2 MCAP bag (what fly uses)", add_help=False)
    b.add_argument("rest", nargs=argparse.REMAINDER)
    p.set_defaults(func=cmd_bag)
    p = sub.add_parser("redetect", help="re-run the real fdi_monitor nodes on a recorded flight")
    p.add_argument("run", type=Path, metavar="RUN_DIR_OR_BAG")
    p.add_argument("--thresholds", type=Path, metavar="FILE", help="another threshold table (default: as flown)")
    p.add_argument("--out", type=Path, metavar="DIR", help="default: RUN_DIR/redetect")
    p.set_defaults(func=cmd_redetect)
    p = sub.add_parser("plot", help="the paper's figures from a run folder or a bag recorded by fly")
    p.add_argument("run", type=Path, metavar="RUN_DIR_OR_BAG")
    p.add_argument("--out", type=Path, metavar="DIR",
                   help="output folder (default RUN/figures); with --compare a folder for compare.png, or a file "
                        f"ending in {'/'.join(IMAGE_SUFFIXES)}")
    p.add_argument("--compare", type=Path, metavar="OTHER_RUN_DIR", help="trajectories of two runs side by side")
    p.add_argument("--animate", action="store_true",
                   help="an animated replay of the formation from above: DIR/formation.gif")
    p.add_argument("--speed", type=float, metavar="X",
                   help=f"with --animate: sim seconds per second of animation (default {ANIMATION_SPEED:g})")
    p.add_argument("--fps", type=float, help=f"with --animate: frames per second (default {ANIMATION_FPS:g})")
    p.set_defaults(func=cmd_plot)
    return parser


def hear_sigint() -> None:
    """Stop on SIGINT (``KeyboardInterrupt``, exit 130) even when it came ignored: a command started from a shell
    script's background job (``scripts/formation fly ... &``) inherits SIGINT ignored, and Python leaves it so; a
    ``kill -INT`` of a flight still starting its nodes was lost (the flight itself sets its own handler)."""
    import signal
    import threading

    if threading.current_thread() is threading.main_thread() and signal.getsignal(signal.SIGINT) == signal.SIG_IGN:
        signal.signal(signal.SIGINT, signal.default_int_handler)


def main(argv: Optional[Sequence[str]] = None) -> int:
    argv = list(sys.argv[1:] if argv is None else argv)
    hear_sigint()
    if argv[:2] == ["bag", "record"]:  # the recorder parses its own options (--help included)
        from formation_tools.bags.record import record_main

        return record_main(argv[2:], prog="scripts/formation bag record")
    args = build_parser().parse_args(argv)
    try:
        return args.func(args)
    except ConfigError as exc:
        print(f"error: {exc}", file=sys.stderr)
        return 2
    except KeyboardInterrupt:
        print("interrupted", file=sys.stderr)
        return 130


if __name__ == "__main__":
    from formation_tools import processes

    processes.COMMAND_IS_PROCESS = True  # a hung rclpy teardown may end it (topic._Session.close)
    sys.exit(main())
