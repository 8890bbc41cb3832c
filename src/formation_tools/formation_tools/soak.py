"""``scripts/shutdown-soak``: many short flights in a row, and how every node stopped.

Each flight is ``scripts/formation fly --duration D --fail none`` in a run folder of its own; the
launcher sends every node SIGINT once the flight is over and notes how long each took to exit
(``summary.json``, ``shutdown``).  The figure the README quotes is this script's last line.
"""

from __future__ import annotations

import argparse
import datetime
import json
import os
import subprocess
import sys
import tempfile
import time
from pathlib import Path

from formation_tools.processes import formation_script

LIMIT_S = 2.0


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(prog="scripts/shutdown-soak", description=__doc__.splitlines()[0])
    parser.add_argument("--flights", type=int, default=20, help="how many flights (default 20)")
    parser.add_argument("--duration", type=float, default=2.0, help="simulated seconds of each flight (default 2)")
    parser.add_argument("--keep", type=Path, default=None, help="keep the run folders here")
    args = parser.parse_args(argv)
    flights, duration = args.flights, args.duration
    if flights < 1:
        parser.error(f"--flights: got {flights}; allowed: an integer of at least 1")
    if not 0.1 <= duration <= 60:  # also refuses nan
        parser.error(f"--duration: got {duration:g}; allowed: 0.1 to 60 simulated seconds")
    root = args.keep or Path(tempfile.mkdtemp(prefix="shutdown-soak-"))
    formation = formation_script()
    print(f"shutdown-soak: {flights} flights of {duration:g} s, run folders in {root}; nproc {os.cpu_count()}, "
          f"{datetime.date.today()}", flush=True)
    worst, late, forced, killed, failed, nodes = 0.0, 0, 0, 0, 0, 0
    started = time.monotonic()
    for i in range(1, flights + 1):
        out = root / f"flight{i:02d}"
        proc = subprocess.run([str(formation), "fly", "--duration", f"{duration:g}", "--fail", "none",
                               "--out", str(out)], stdout=subprocess.DEVNULL, stderr=subprocess.PIPE, text=True)
        try:
            report = json.loads((out / "summary.json").read_text())["shutdown"]
        except (OSError, KeyError, ValueError):
            failed += 1
            print(f"  flight {i:2d}: exit {proc.returncode}, no shutdown report; {proc.stderr.strip()[-300:]}")
            continue
        failed += proc.returncode != 0
        nodes += report["processes"]
        worst = max(worst, report["slowest_s"] or 0.0)
        late += len(report["over_2s"])
        forced += len(report["forced"])
        killed += len(report["killed"])
        extra = "".join(f"; {k}: {', '.join(report[k])}" for k in ("over_2s", "forced", "killed") if report[k])
        print(f"  flight {i:2d}: exit {proc.returncode}, {report['processes']} processes, slowest {report['slowest']} "
              f"{report['slowest_s']:.2f} s{extra}", flush=True)
    print(f"shutdown-soak: {flights} flights ({nodes} process stops) in {time.monotonic() - started:.0f} s: slowest "
          f"exit {worst:.2f} s after SIGINT; {late} over {LIMIT_S:g} s, {forced} forced by the teardown limit, "
          f"{killed} killed, {failed} flights failed")
    # a forced exit is within the limit (its stacks are in its log), so it is reported, not a failure
    return 0 if not (late or killed or failed) else 1


if __name__ == "__main__":
    sys.exit(main())
