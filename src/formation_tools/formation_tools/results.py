"""A run folder: ``summary.json``, ``states.csv``, ``fdi.csv`` (and ``figures/``, from :mod:`figures`).

The same schema for every mode (``batch`` from ``sim``; ``lockstep`` and
``realtime`` from ``fly``), so runs compare column by column.
"""

from __future__ import annotations

import csv
import datetime as _dt
import json
import math
import os
from pathlib import Path
from typing import Optional

import numpy as np

from formation_core.batch import RunRecord
from formation_core.consensus import tracking_error
from formation_core.errors import ConfigError
from formation_core.fdi.indices import index_sets
from formation_core.fdi.isolation import DETECTION_SLACK_S
from formation_core.fdi.thresholds import wrap_angle

#: ``psi`` is wrapped to [-pi, pi) [rad]; ``v_c, omega_c`` are the command the agent sent at ``t``
STATES_COLUMNS = ("t", "uav", "x", "y", "psi", "v", "omega", "v_c", "omega_c")
FDI_COLUMNS = ("t", "owner", "members", "epoch", "value_m", "normalised_m", "threshold_m", "over", "seconds_over_s")


def run_tags(scenario, flown) -> list[str]:
    """What a flight changed of its scenario, as the words of its run folder's name.

    ``fdi`` or ``nofdi`` always (a run without detection never looks like one with it), then, only
    where ``flown`` differs from ``scenario``: ``method-<m>``, ``thresholds-<model>``,
    ``fail-<uav>@<t>[:<kind>]+...`` (or ``fail-none``), ``<duration>s``, ``noise<sigma>``, ``seed<n>``,
    ``delay<steps>``, ``loss<p>``, ``leave-<uav>@<t>+...`` (or ``leave-none``).
    """
    tags = ["fdi" if flown.fdi.enabled else "nofdi"]
    if flown.fdi.method != scenario.fdi.method:
        tags.append(f"method-{flown.fdi.method}")
    if flown.fdi.thresholds.model != scenario.fdi.thresholds.model:
        tags.append(f"thresholds-{flown.fdi.thresholds.model}")
    if tuple(flown.failures) != tuple(scenario.failures) and not flown.left_out:
        tags.append("fail-" + ("+".join(f"{f.uav}@{f.time_s:g}" + ("" if f.kind == "stop" else f":{f.kind}")
                                        + ("" if f.value in (None, f.spec.default) else f":{f.value:g}")
                                        for f in flown.failures) or "none"))
    if flown.wind != scenario.wind:
        w = flown.wind
        tags.append("wind-none" if not w.enabled else f"wind{w.speed_m_s:g}@{w.direction_deg:g}~{w.gust_sigma_m_s:g}")
    if flown.duration_s != scenario.duration_s:
        tags.append(f"{flown.duration_s:g}s")
    if flown.noise_sigma_m != scenario.noise_sigma_m:
        tags.append(f"noise{flown.noise_sigma_m:g}")
    if flown.seed != scenario.seed:
        tags.append(f"seed{flown.seed}")
    if flown.links.delay_steps != scenario.links.delay_steps:
        tags.append(f"delay{flown.links.delay_steps}")
    if flown.links.loss != scenario.links.loss:
        tags.append(f"loss{flown.links.loss:g}")
    if tuple(flown.leaves) != tuple(scenario.leaves):
        tags.append("leave-" + ("+".join(f"{lv.uav}@{lv.time_s:g}" for lv in flown.leaves) or "none"))
    return tags


def default_run_dir(scenario_name: str, mode: str, root: Path = Path("runs"), tags=()) -> Path:
    """``root/<stamp>-<scenario>-<mode>[-<tag>...]`` (see :func:`run_tags`), not an existing folder."""
    if any(sep in part for part in (scenario_name, mode, *tags) for sep in ("/", "\\", "\0")):
        raise ValueError(f"a run folder's name cannot hold a path: {scenario_name!r}, {mode!r}, {tags!r}")
    stamp = _dt.datetime.now().strftime("%Y%m%d-%H%M%S")
    base = "-".join([stamp, scenario_name, mode, *tags])
    path = root / base
    n = 1
    while path.exists():
        n += 1
        path = root / f"{base}-{n}"
    return path


def refuse_a_run_in(run_dir: Path, flag: str = "--out") -> None:
    """Raise ConfigError when ``run_dir`` holds a run already (its ``summary.json``): writing there would replace
    that run's tables without a word.  Call it before anything is flown."""
    if (run_dir / "summary.json").exists():
        raise ConfigError(f"{flag} {run_dir}: it holds a run already ({run_dir / 'summary.json'}); allowed: a folder "
                          f"without one (remove that run, or give another {flag}); nothing was written")
    if run_dir.exists() and not run_dir.is_dir():
        raise ConfigError(f"{flag} {run_dir}: it is a file; allowed: a folder, new or without a run in it")


#: ``runs/latest`` is the last run of any command; these name the last of each kind
LATEST_OF = {"sim": "latest-sim", "fly": "latest-fly"}


def link_latest(run_dir: Path, kind: Optional[str] = None) -> None:
    """Point ``<parent>/latest`` (and ``<parent>/latest-<kind>``, ``kind`` being ``sim`` or ``fly``) at
    ``run_dir`` (relative symlinks)."""
    if kind is not None and kind not in LATEST_OF:
        raise ValueError(f"link_latest kind: got {kind!r}; allowed: one of {sorted(LATEST_OF)}")
    for name in ("latest", *([LATEST_OF[kind]] if kind else [])):
        link = run_dir.parent / name
        try:
            if link.is_symlink() or link.exists():
                link.unlink()
            link.symlink_to(run_dir.name)
        except OSError:
            pass


def _same_flight(a: dict, b: dict) -> bool:
    keys = ("scenario", "planned_duration_s", "noise_sigma_m", "seed", "leaves")
    links = [(s.get("links") or {}).get(k, d) for s in (a, b) for k, d in (("delay_steps", 0), ("loss", 0.0))]
    if links[:2] != links[2:]:
        return False
    fails = [(f["uav"], f["time_s"], f["kind"]) for f in a.get("failures", [])]
    return all(a.get(k) == b.get(k) for k in keys) and fails == [
        (f["uav"], f["time_s"], f["kind"]) for f in b.get("failures", [])]


def counterpart(run_dir: Path) -> Optional[Path]:
    """The newest other run folder beside ``run_dir`` that flew the same scenario, failures, duration,
    noise and seed with detection the other way (on when ``run_dir``'s was off, and the reverse),
    finished; a run of the same mode is preferred. None when there is none."""
    try:
        this = json.loads((run_dir / "summary.json").read_text())
    except (OSError, ValueError):
        return None
    if not isinstance(this, dict):
        return None
    found = []
    for other in run_dir.resolve().parent.iterdir():
        if other.is_symlink() or not other.is_dir() or other.resolve() == run_dir.resolve():
            continue
        try:
            s = json.loads((other / "summary.json").read_text())
        except (OSError, ValueError):
            continue
        if not isinstance(s, dict):  # not a run's summary: another folder's business, never this command's end
            continue
        if s.get("status") == "done" and s.get("fdi") is not this.get("fdi") and _same_flight(this, s):
            found.append((s.get("mode") == this.get("mode"), (other / "summary.json").stat().st_mtime, other))
    return max(found)[2] if found else None


def formation_errors(record: RunRecord) -> np.ndarray:
    """``|e_i|`` (Eq. 18) of every UAV at every step, NaN for a UAV once it has failed or left (K, n)."""
    sc = record.scenario
    ref = sc.reference()
    onset = {f.uav: f.time_s for f in sc.failures}
    for lv in record.leaves:
        onset.setdefault(lv.uav, lv.time_s)
    out = np.full((len(record.times), len(sc.ids)), np.nan)
    for k, t in enumerate(record.times):
        sample = ref.sample(float(t))
        for r, u in enumerate(sc.ids):
            if u in onset and t >= onset[u]:
                continue
            out[k, r] = float(np.linalg.norm(tracking_error(u, record.states[k, r], sample, sc.vehicle.d_m)[0]))
    return out


def _neighbours_json(rows: dict[int, list[int]]) -> dict[str, list[int]]:
    return {str(u): list(v) for u, v in sorted(rows.items())}


def summarise(record: RunRecord) -> dict:
    """``summary.json``'s content."""
    sc = record.scenario
    failures = sorted(sc.failures, key=lambda f: (f.time_s, f.uav))
    onset = {f.uav: f.time_s for f in failures}
    detections, false_alarms = [], []
    for iso in record.isolations:
        # real time: the monitors whose entries were stale or missing when it was decided
        stale = {"stale": list(iso.stale)} if iso.stale else {}
        if iso.failed in onset and onset[iso.failed] <= iso.time_s:
            detections.append({"uav": iso.failed, "time_s": _r(iso.time_s),
                               "delay_s": _r(iso.time_s - onset[iso.failed]), "by": list(iso.reporters), **stale})
        else:
            false_alarms.append({"uav": iso.failed, "time_s": _r(iso.time_s), **stale})
    detected = {d["uav"] for d in detections}
    end = float(record.times[-1]) if len(record.times) else 0.0
    # A failure is missed once the window a detection is due in, [T_buffer, T_buffer + SLACK_S] after
    # its onset, has passed without one; before that (a flight that ends or is cut short soon after
    # the onset) it is undecided.
    # The slack is the kind's own where the failure table gives one (drift: the slow failure).
    def window(f) -> float:
        return sc.fdi.buffer_s + (DETECTION_SLACK_S if f.spec.detect_slack_s is None else f.spec.detect_slack_s)

    missed = [f.uav for f in failures if f.uav not in detected and end - f.time_s >= window(f)]
    undecided = [f.uav for f in failures if f.uav not in detected and 0 <= end - f.time_s < window(f)]
    errs = formation_errors(record)
    valid = errs[~np.isnan(errs)]
    last = errs[-1][~np.isnan(errs[-1])] if len(errs) else np.array([])

    return {
        "scenario": sc.name,
        "mode": record.mode,
        "fdi": sc.fdi.enabled,
        "method": sc.fdi.method,
        "threshold_model": sc.fdi.thresholds.model,
        "fdi_buffer_s": sc.fdi.buffer_s,
        "duration_s": _r(end),
        "planned_duration_s": sc.duration_s,
        "completed": record.completed,
        "interrupted": record.interrupted,
        "stop_reason": record.stop_reason,
        "dt_s": sc.dt_s,
        "noise_sigma_m": sc.noise_sigma_m,
        "seed": sc.seed,
        "failures": [{"uav": f.uav, "time_s": f.time_s, "kind": f.kind, "value": f.value} for f in failures],
        "failures_left_out": [{"uav": f.uav, "time_s": f.time_s, "kind": f.kind, "value": f.value}
                              for f in sc.left_out],
        "wind": {"speed_m_s": sc.wind.speed_m_s, "direction_deg": sc.wind.direction_deg,
                 "gust_sigma_m_s": sc.wind.gust_sigma_m_s, "gust_tau_s": sc.wind.gust_tau_s, "seed": sc.wind_seed}
        if sc.wind.enabled else None,
        "detections": detections,
        "false_alarms": false_alarms,
        # graceful leaves (formation_core.leave): removed from the graph, never an alarm
        "leaves": [{"uav": lv.uav, "time_s": _r(lv.time_s)} for lv in record.leaves],
        **({"links": {"delay_steps": sc.links.delay_steps, "loss": sc.links.loss,
                      "counts": {str(u): c for u, c in sorted(record.links.items())}}}
           if sc.links.active or record.links else {}),
        "missed": missed,
        "undecided": undecided,
        "index_sets": [{"time_s": _r(tc.time_s),
                        "sets": {str(u): list(m) for u, m in index_sets(tc.receive_from).items()}}
                       for tc in record.topology],
        "topology": [{"time_s": _r(tc.time_s), "neighbors": _neighbours_json(tc.receive_from),
                      "stable": tc.report.stable, "margin": _r(tc.report.margin),
                      "spanning_tree": tc.report.spanning_tree} for tc in record.topology],
        "formation_error_m": {"rms": _r(float(np.sqrt(np.mean(valid ** 2)))) if valid.size else None,
                              "max": _r(float(valid.max())) if valid.size else None,
                              "final": _r(float(last.max())) if last.size else None},
        "wall_time_s": _r(record.wall_time_s),
        "real_time_factor": _r(end / record.wall_time_s) if record.wall_time_s > 0 else None,
        "notes": list(record.notes),
        **({"noise": {k: (_r(v) if isinstance(v, float) else v) for k, v in record.noise.items()}}
           if record.noise else {}),
        "status": "done" if record.completed else "interrupted" if record.interrupted else "incomplete",
        **({"domain_id": record.domain_id} if record.domain_id is not None else {}),
        **({"shutdown": record.shutdown} if record.shutdown else {}),
        **({"integrity": record.integrity} if record.integrity else {}),
        **({"memory": record.memory} if record.memory else {}),
        **({"resources": record.resources} if record.resources else {}),
    }


def _r(x: Optional[float], nd: int = 6) -> Optional[float]:
    """``x`` rounded to ``nd`` digits; a non-finite value is None (null: summary.json stays valid JSON)."""
    if x is None or not math.isfinite(x):
        return None
    return round(float(x), nd)


def write_run(run_dir: Path, record: RunRecord) -> dict:
    """Write ``summary.json``, ``states.csv`` and ``fdi.csv``; returns the summary."""
    run_dir.mkdir(parents=True, exist_ok=True)
    sc = record.scenario
    with open(run_dir / "states.csv", "w", newline="") as fh:
        w = csv.writer(fh)
        w.writerow(STATES_COLUMNS)
        for k, t in enumerate(record.times):
            for r, u in enumerate(sc.ids):
                s, c = record.states[k, r].copy(), record.commands[k, r]
                s[2] = wrap_angle(float(s[2]))  # psi in [-pi, pi), as an Odometry quaternion gives it
                w.writerow([repr(float(t)), u, *(repr(float(x)) for x in s), *(repr(float(x)) for x in c)])
    with open(run_dir / "fdi.csv", "w", newline="") as fh:
        w = csv.writer(fh)
        w.writerow(FDI_COLUMNS)
        for t, epoch, e in record.fdi:
            w.writerow([repr(float(t)), e.owner, " ".join(str(m) for m in e.members), epoch, repr(e.value_m),
                        repr(e.normalised_m), repr(e.threshold_m), int(e.over), repr(e.seconds_over_s)])
    summary = summarise(record)
    tmp = run_dir / "summary.json.tmp"
    tmp.write_text(json.dumps(summary, indent=2, allow_nan=False) + "\n")
    os.replace(tmp, run_dir / "summary.json")
    return summary


def human_summary(summary: dict, run_dir: Optional[Path] = None) -> str:
    """The few lines a person reads at the end of a run."""
    fdi = f"FDI on, {summary['method']} method" if summary["fdi"] else "FDI off"
    head = f"{summary['scenario']} ({summary['mode']}, {fdi}): {summary['duration_s']:.0f} s simulated"
    if summary.get("real_time_factor"):
        rtf = summary["real_time_factor"]
        head += f" in {summary['wall_time_s']:.1f} s (x{rtf:.{0 if rtf >= 10 else 1}f} real time)"
        res = summary.get("resources", {})
        if res.get("flying_real_time_factor"):  # a distributed flight: its start and stop apart
            fly_rtf = res["flying_real_time_factor"]
            head += (f": {res['start_s']:.1f} s to start, {res['flying_s']:.1f} s flying "
                     f"(x{fly_rtf:.{0 if fly_rtf >= 10 else 2}f} real time), {res['stop_s']:.1f} s to stop")
    fails = [f"UAV {f['uav']} at {f['time_s']:g} s ({f['kind']}"
             + ("" if f.get("value") is None else f" {f['value']:g}") + ")" for f in summary["failures"]]
    dets = [f"UAV {d['uav']} at {d['time_s']:.2f} s (+{d['delay_s']:.2f} s)" for d in summary["detections"]]
    alarms = [f"UAV {a['uav']} at {a['time_s']:.2f} s" for a in summary["false_alarms"]]
    missed = [f"UAV {m}" for m in summary["missed"]]
    lines = [head]
    if not summary.get("completed", True):
        lines.append(f"NOT COMPLETE: stopped at t = {summary['duration_s']:g} s of "
                     f"{summary['planned_duration_s']:g} s: {summary['stop_reason']}")
    lines += [f"failures:     {', '.join(fails) or 'none'}",
             f"isolated:     {', '.join(dets) or 'none'}",
             f"false alarms: {', '.join(alarms) or 'none'};  missed: {', '.join(missed) or 'none'}"
             + (f";  undecided (the flight ended too soon after the onset): "
                f"{', '.join(f'UAV {u}' for u in summary['undecided'])}" if summary.get("undecided") else "")]
    fe = summary["formation_error_m"]
    if fe["rms"] is not None and fe["final"] is not None:
        lines.append(f"formation error |e_i| of the UAVs still healthy: rms {fe['rms']:.3f} m, "
                     f"max {fe['max']:.2f} m, final {fe['final']:.3g} m")
    last = summary["topology"][-1]
    graph = " ".join(f"{k}<-{','.join(map(str, v)) or '-'}" for k, v in last["neighbors"].items())
    margin = "unknown" if last["margin"] is None else f"{last['margin']:.3f} 1/s"
    if not last["neighbors"]:
        lines.append("final graph:  no UAV left (not a formation)")
    else:
        lines.append(f"final graph:  {graph}  ({'stable' if last['stable'] else 'UNSTABLE'}, margin {margin})")
    noise = summary.get("noise") or {}
    if noise.get("exceeded"):
        lines.append(f"WARNING: the monitors measured {noise['estimated_sigma_m']:.3f} m of position noise, over the "
                     f"{noise['calibrated_sigma_m']:.3f} m the thresholds were calibrated for; floor raised to "
                     f"{noise['floor_m']:.3f} m")
    left = [f"UAV {f['uav']} at {f['time_s']:g} s" for f in summary.get("failures_left_out", [])]
    if left:
        lines.append(f"left out:     {', '.join(left)} (after the end of the flight)")
    integ = summary.get("integrity") or {}
    for topic, writers in integ.get("foreign_writers", {}).items():
        n = integ.get("foreign_samples_recorded", {}).get(topic, 0)
        lines.append(f"FOREIGN WRITER on {topic}: {', '.join(writers)}; its {n} samples were not used "
                     f"(in the bag under /_foreign{topic})")
    dropped = {node: sum(c.values()) for node, c in integ.get("dropped_by_nodes", {}).items()}
    if dropped:
        lines.append(f"dropped:      {sum(dropped.values())} samples by {len(dropped)} nodes (summary.json, "
                     f"integrity.dropped_by_nodes)")
    lines.extend(f"note: {n}" for n in summary.get("notes", []))
    if run_dir is not None:
        lines.append(f"run folder:   {run_dir}")
    return "\n".join(lines)
