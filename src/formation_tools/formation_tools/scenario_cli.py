"""``scripts/formation scenario new NAME --uavs N ...``: write a generated scenario and its threshold table.

The generation itself (slots, graph, gain search, the file's text) is ROS-free, in
``formation_core.generate``; this module parses the options, refuses to overwrite, writes the file
and runs ``calibrate`` on it.
"""

from __future__ import annotations

import argparse
import sys
import time
from pathlib import Path

from formation_core import generate as G
from formation_core import scenario as S
from formation_core.consensus import Gains
from formation_core.errors import ConfigError
from formation_core.validation import integer, value


def _gains(text: str) -> Gains:
    try:
        a, b, g = (float(v) for v in text.split(","))
        return Gains(a, b, g)
    except ValueError:
        raise ConfigError(f"--gains: got {text!r}; allowed: ALPHA,BETA,GAMMA, three finite numbers > 0, "
                          "for example 2,1,1") from None


def cmd_scenario_new(args: argparse.Namespace) -> int:
    folder = args.dir or S.scenarios_dir()
    if folder.exists() and not folder.is_dir():  # before anything is generated: it ended in FileExistsError
        raise ConfigError(f"--dir {folder}: it is a file; allowed: a folder (made if it does not exist)")
    path = folder / f"{args.name}.yaml"
    if path.exists() and not args.force:
        raise ConfigError(f"{path} exists; nothing was written. Give --force to overwrite it (and its threshold "
                          "table), or another NAME")
    turns = () if args.turns == ["none"] else tuple(G.parse_turn(t) for t in (args.turns or ()))
    if args.turns is None:
        turns = G.DEFAULT_TURNS
    duration = G.DEFAULT_DURATION_S if args.duration is None else value(args.duration, "--duration", **S.DURATION)
    integer(args.seed, "--seed", 0, S.SEED_MAX)
    ids = list(range(1, args.uavs + 1)) if isinstance(args.uavs, int) and 2 <= args.uavs <= G.MAX_UAVS else []
    G.slots(args.uavs, args.shape, args.spacing)  # the count, shape and spacing named before the failures
    failures = None
    if args.fail == ["none"]:
        failures = []
    elif args.fail:
        failures = [S.parse_fail_option(f, ids) for f in args.fail]
    command = "scripts/formation scenario new " + " ".join(sys.argv[3:] if args.command_line is None
                                                           else args.command_line)
    gen = G.generate(args.name, args.uavs, args.shape, args.neighbours, args.spacing, turns, args.seed, failures,
                     duration, _gains(args.gains) if args.gains else None, command=command.strip())
    folder.mkdir(parents=True, exist_ok=True)
    tmp = path.with_suffix(".yaml.tmp")
    tmp.write_text(gen.text)
    try:
        S.load(str(tmp), require_thresholds=False)  # the file reads back under the scenario rules
    except ConfigError:
        tmp.unlink()
        raise
    tmp.replace(path)
    c = gen.choice
    print(f"scenario new: wrote {path}: {args.uavs} UAVs ({args.shape}, {args.spacing:g} m), each receiving from "
          f"{args.neighbours} (spanning tree from UAV {gen.root}); gains alpha={c.gains.alpha:g} beta={c.gains.beta:g} "
          f"gamma={c.gains.gamma:g} stable on all {c.topologies} single-failure topologies (worst margin "
          f"{c.worst_margin:.4f} 1/s); failures: "
          + (", ".join(S.format_fail_option(f) for f in gen.failures) or "none"))
    if args.no_calibrate:
        print(f"scenario new: not calibrated; run `scripts/formation calibrate {path}` before flying it")
        return 0
    if not args.calibrate:
        import yaml

        from formation_tools.calibrate import floor_table

        sc = S.load(str(path), require_thresholds=False)
        assert sc.thresholds_path is not None
        table = floor_table(sc, command)
        sc.thresholds_path.write_text(
            "# The floor only: the conformance index (the default) needs no threshold table, only the noise it was\n"
            f"# set for. `scripts/formation calibrate {path}` flies the calibration the residual and paper\n"
            "# methods need.\n"
            + yaml.safe_dump(table, sort_keys=False, default_flow_style=None, width=120))
        print(f"scenario new: wrote {sc.thresholds_path} (the floor, {table['floor_m']:g} m; "
              "`--calibrate` flies the calibration the residual and paper methods need)")
        return 0
    from formation_tools import cli

    t0 = time.monotonic()
    code = cli.cmd_calibrate(argparse.Namespace(scenario=str(path), out=None))
    print(f"scenario new: calibrated in {time.monotonic() - t0:.1f} s")
    return code


TURNS_HELP = ("turns (s, deg positive clockwise, deg/s); 'none' for none (default: 40:90). Without RATE: the "
              "paper's 12 deg/s, or slower for a formation so wide that its outer slots would go faster than "
              "4.7 m/s (the 5 m/s command limit less 10 %% of its margin)")


def add_parsers(sub) -> None:
    """``scenario new`` under the top-level subparsers."""
    p = sub.add_parser("scenario", help="scenario files: new NAME --uavs N (a generated scenario)")
    s = p.add_subparsers(dest="scenario_command", required=True, metavar="SCENARIO_COMMAND")
    c = s.add_parser("new", help="write scenarios/NAME.yaml: slots, a receive-from graph, gains stable on every "
                                 "single-failure topology, failures, and its threshold table (calibrate)")
    c.add_argument("name", metavar="NAME", help="the scenario's name: scenarios/NAME.yaml")
    c.add_argument("--uavs", type=int, required=True, metavar="N", help=f"number of UAVs (2 to {G.MAX_UAVS})")
    c.add_argument("--shape", default="wedge", metavar="SHAPE",
                   help=f"slot layout: {' | '.join(G.SHAPES)} (default wedge: the paper's triangles, row by row)")
    c.add_argument("--neighbours", type=int, default=2, metavar="K",
                   help="each UAV receives from its K nearest slots (default 2, as in the paper)")
    c.add_argument("--spacing", type=float, default=14.0, metavar="M", help="metres between neighbours (default 14)")
    c.add_argument("--turns", nargs="+", metavar="START:ANGLE[:RATE]",
                   help=TURNS_HELP)
    c.add_argument("--fail", action="append", metavar="UAV@TIME[:KIND]",
                   help="failures (repeatable); 'none' for none (default: one stop failure at 0.6 x the "
                        "duration, at most 75 s, of a UAV drawn from --seed)")
    c.add_argument("--duration", type=float, metavar="S", help=f"flight duration (default {G.DEFAULT_DURATION_S:g})")
    c.add_argument("--seed", type=int, default=1, metavar="S", help="the noise seed, and the draw of the failed UAV")
    c.add_argument("--gains", metavar="ALPHA,BETA,GAMMA", help="check these gains instead of searching")
    c.add_argument("--dir", type=Path, metavar="DIR", help="write into DIR instead of scenarios/")
    c.add_argument("--force", action="store_true", help="overwrite an existing NAME.yaml")
    c.add_argument("--calibrate", action="store_true",
                   help="fly the threshold calibration (2 (N + 1) flights) the residual and paper methods need; "
                        "without it the threshold file holds the floor only, all the default conformance method uses")
    c.add_argument("--no-calibrate", action="store_true", help="write the scenario only, no threshold file")
    c.set_defaults(func=cmd_scenario_new, command_line=None)
