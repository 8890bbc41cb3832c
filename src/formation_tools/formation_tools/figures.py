"""The paper's figures (Fig. 5 to 11) from a run folder, as PNG.

Reads only the run folder (``summary.json``, ``states.csv``, ``fdi.csv``), so
it draws any run: ``sim``, ``fly``, or a flight re-derived from a bag.
"""

from __future__ import annotations

import csv
import json
import math
from dataclasses import dataclass
from pathlib import Path
from typing import Optional

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402
import numpy as np  # noqa: E402

from formation_core.errors import ConfigError  # noqa: E402

FLOOR = 1e-3  #: values below this are drawn at it on the log axes [m]
LINEAR_BELOW_M = 1e-2  #: the index axes are linear under this (zero included) and logarithmic above [m]
COLOURS = plt.rcParams["axes.prop_cycle"].by_key()["color"]
#: the pairs of the distance figure, told apart by colour; no red, which marks the failures
PAIR_COLOURS = [c for n, c in enumerate(plt.get_cmap("tab10").colors) if n != 3] + list(plt.get_cmap("Dark2").colors)
FAIL_STYLE = dict(marker="X", ms=11, mfc="tab:red", mec="black", mew=0.8, ls="none")
ISOLATED_STYLE = dict(marker="o", ms=18, mfc="none", mec="black", mew=1.6, ls="none")
FALSE_STYLE = dict(marker="s", ms=15, mfc="none", mec="tab:orange", mew=2.0, ls="none")


@dataclass
class Run:
    """A run folder loaded for plotting."""

    path: Path
    summary: dict
    t: np.ndarray                 #: (K,) [s]
    ids: list[int]
    states: np.ndarray            #: (K, n, 5)
    #: (owner, members) -> t, normalised value, threshold, over threshold (0/1)
    fdi: dict[tuple[int, str], tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]]

    @property
    def label(self) -> str:
        s = self.summary
        return f"{s['scenario']}, {'with detection (' + s['method'] + ')' if s['fdi'] else 'without detection'}"


#: the columns load_run reads of each table (a run's tables hold these and may hold more)
STATES_COLUMNS = ("t", "uav", "x", "y", "psi", "v", "omega")
FDI_COLUMNS = ("t", "owner", "normalised_m", "threshold_m", "over")
#: the columns of the tables that hold a time [s] and those that hold a UAV's id: finite, and whole for an id
TIME_COLUMNS, ID_COLUMNS = ("t",), ("uav", "owner")
_FINITE_COLUMNS = frozenset(TIME_COLUMNS + ID_COLUMNS)


def _damaged(path: Path, why: str) -> ConfigError:
    run = path.parent
    bag = next((d / "bag" for d in (run, run.parent) if (d / "bag" / "metadata.yaml").is_file()), None)
    if bag is not None:  # the run's own bag, or the one a RUN/from_bag folder was rebuilt from
        way = (f"its bag holds the flight: scripts/formation plot {bag} rebuilds the tables and figures in "
               f"{bag.parent / 'from_bag'}")
    else:
        way = "no bag is beside it: fly the run again (same scenario and options, same numbers)"
    return ConfigError(f"{path}: {why}: the table is cut short or damaged, and nothing was plotted; {way}")


def _field(path: Path, line: int, column: str, text: str) -> float:
    """The number ``text`` of ``column`` at ``line``: any float, a finite one for a time, a whole one for an id."""
    try:
        x = float(text)
    except ValueError:
        raise _damaged(path, f"line {line}: {column} is {text!r}, not a number") from None
    if column in _FINITE_COLUMNS and not math.isfinite(x):
        raise _damaged(path, f"line {line}: {column} is {text!r}, not a finite number")
    if column in ID_COLUMNS and x != int(x):
        raise _damaged(path, f"line {line}: {column} is {text!r}, not a UAV's id")
    return x


def _read_table(path: Path, numeric: tuple[str, ...], text: tuple[str, ...] = ()) -> dict[str, list]:
    """The columns ``numeric`` (as floats) and ``text`` of the CSV table ``path``, every row checked: a missing
    file, a missing column, a row of the wrong length, a field that is no number (:func:`_field`) or that
    no CSV reader takes is a :class:`ConfigError` naming the file and the line (a table cut short by a full
    disk or a killed writer ends in a partial row, or in blocks of NUL bytes)."""
    if not path.is_file():
        raise ConfigError(f"{path}: missing; a run folder holds summary.json, states.csv and fdi.csv, as sim and "
                          f"fly write them")
    with open(path, newline="", encoding="utf-8", errors="replace") as fh:
        rows = csv.reader(fh)
        try:
            header = next(rows, None)
            if not header:
                raise _damaged(path, "empty")
            missing = [c for c in numeric + text if c not in header]
            if missing:
                raise _damaged(path, f"no column {', '.join(missing)} in its header")
            cols = {c: header.index(c) for c in numeric + text}
            out: dict[str, list] = {c: [] for c in cols}
            for row in rows:
                if len(row) != len(header):
                    raise _damaged(path, f"line {rows.line_num} has {len(row)} fields, not {len(header)}")
                for c in numeric:
                    out[c].append(_field(path, rows.line_num, c, row[cols[c]]))
                for c in text:
                    out[c].append(row[cols[c]])
        except csv.Error as exc:  # e.g. a field larger than the reader's limit: a tail of NUL bytes
            raise _damaged(path, f"line {rows.line_num}: {exc}") from None
    return out


def load_run(path: Path) -> Run:
    """A run folder's summary and tables (:class:`ConfigError` naming the file for a table that cannot be read
    whole: :func:`_read_table`, and one whose UAVs do not each have one row at every time, in time order)."""
    summary = json.loads((path / "summary.json").read_text())
    cols = _read_table(path / "states.csv", STATES_COLUMNS)
    rows = {c: np.array(v) for c, v in cols.items()}
    if not len(rows["t"]):
        raise _damaged(path / "states.csv", "no rows")
    ids = sorted({int(u) for u in rows["uav"]})
    t = np.unique(rows["t"])
    states = np.zeros((len(t), len(ids), 5))
    for r, u in enumerate(ids):
        sel = rows["uav"] == u
        if not np.array_equal(rows["t"][sel], t):
            why = (f"UAV {u} has {int(sel.sum())} rows for {len(t)} times" if sel.sum() != len(t) else
                   f"UAV {u}'s times are not the table's, one each in time order")
            raise _damaged(path / "states.csv", why)
        states[:, r] = np.column_stack([rows[c][sel] for c in ("x", "y", "psi", "v", "omega")])
    table = _read_table(path / "fdi.csv", FDI_COLUMNS, ("members",))
    fdi: dict[tuple[int, str], list] = {}
    for i, members in enumerate(table["members"]):
        key = (int(table["owner"][i]), members)
        fdi.setdefault(key, []).append(tuple(table[c][i] for c in ("t", "normalised_m", "threshold_m", "over")))
    fdi_arr = {k: tuple(np.array(col) for col in zip(*v)) for k, v in fdi.items()}
    return Run(path=path, summary=summary, t=t, ids=ids, states=states, fdi=fdi_arr)


def _mark_events(ax, run: Run) -> None:
    for f in run.summary["failures"]:
        ax.axvline(f["time_s"], color="tab:red", ls="--", lw=0.8)
    for d in run.summary["detections"]:
        ax.axvline(d["time_s"], color="black", ls=":", lw=0.8)
    for a in run.summary["false_alarms"]:
        ax.axvline(a["time_s"], color="tab:orange", ls=":", lw=1.2)


def _event_handles(run: Optional[Run] = None):
    from matplotlib.lines import Line2D

    handles = [Line2D([], [], color="tab:red", ls="--", lw=0.8), Line2D([], [], color="black", ls=":", lw=0.8)]
    labels = ["failure", "isolation"]
    if run is not None and run.summary["false_alarms"]:
        handles.append(Line2D([], [], color="tab:orange", ls=":", lw=1.2))
        labels.append("false isolation")
    return handles, labels


def _event_legend(ax, run: Optional[Run] = None, **kw) -> None:
    handles, labels = ax.get_legend_handles_labels()
    h, lab = _event_handles(run)
    ax.legend(handles + h, labels + lab, fontsize=7, ncol=kw.pop("ncol", 2), loc=kw.pop("loc", "best"), **kw)


def _k_at(run: Run, t_s: float) -> int:
    return int(min(np.searchsorted(run.t, t_s), len(run.t) - 1))


def trajectories(ax, run: Run, legend: bool = True) -> None:
    """Fig. 5 / 6: the UAVs' paths from ^ to a square; a failure is a red X, its isolation a black ring
    around where the UAV was when isolated (larger than the X, so neither hides the other), a false
    isolation an orange square; each event labelled with its UAV and time."""
    fail_t = {f["uav"]: f["time_s"] for f in run.summary["failures"]}
    iso_t = {d["uav"]: d["time_s"] for d in run.summary["detections"]}
    for r, u in enumerate(run.ids):
        c = COLOURS[r % len(COLOURS)]
        xy = run.states[:, r, :2]
        ax.plot(xy[:, 0], xy[:, 1], color=c, lw=1.1, label=f"UAV {u}")
        ax.plot(*xy[0], "^", color=c, ms=6)
        ax.plot(*xy[-1], "s", color=c, ms=4)
        words = []
        if u in fail_t:
            ax.plot(*xy[_k_at(run, fail_t[u])], **FAIL_STYLE, zorder=5)
            words.append(f"fails {fail_t[u]:g} s")
        if u in iso_t:
            ax.plot(*xy[_k_at(run, iso_t[u])], **ISOLATED_STYLE, zorder=6)
            words.append(f"isolated {iso_t[u]:.1f} s")
        if words:
            ax.annotate(f"UAV {u} " + ", ".join(words), xy[_k_at(run, fail_t.get(u, iso_t.get(u, 0.0)))],
                        xytext=(10, -14), textcoords="offset points", fontsize=7,
                        bbox=dict(boxstyle="round,pad=0.2", fc="white", ec=c, alpha=0.85))
    for a in run.summary["false_alarms"]:
        r = run.ids.index(a["uav"])
        p = run.states[_k_at(run, a["time_s"]), r, :2]
        ax.plot(*p, **FALSE_STYLE, zorder=6)
        ax.annotate(f"UAV {a['uav']} FALSELY isolated {a['time_s']:.1f} s", p, xytext=(10, 8),
                    textcoords="offset points", fontsize=7, color="tab:orange",
                    bbox=dict(boxstyle="round,pad=0.2", fc="white", ec="tab:orange", alpha=0.85))
    ax.set_xlabel("x (east) [m]")
    ax.set_ylabel("y (north) [m]")
    ax.set_aspect("equal", adjustable="datalim")
    ax.grid(alpha=0.3)
    ax.set_title(f"Trajectories, {run.label}", fontsize=9)
    if legend:
        ax.legend(*_trajectory_legend(ax), fontsize=7, ncol=2, loc="best")


def _trajectory_legend(ax):
    from matplotlib.lines import Line2D

    handles, labels = ax.get_legend_handles_labels()
    handles += [Line2D([], [], marker="^", color="0.3", ls="none", ms=6),
                Line2D([], [], marker="s", color="0.3", ls="none", ms=4),
                Line2D([], [], **{**FAIL_STYLE, "ms": 8}), Line2D([], [], **{**ISOLATED_STYLE, "ms": 10}),
                Line2D([], [], **{**FALSE_STYLE, "ms": 9})]
    labels += ["start", "end", "failure", "isolation", "false isolation"]
    return handles, labels


def trajectory_pair(fig, left: Run, right: Run) -> list:
    """Fig. 5 beside Fig. 6 (the run with detection on the left, the one without on the right, as
    write_figures puts them), on the same axes: same limits and scale."""
    axes = fig.subplots(1, 2, sharex=True, sharey=True)
    for ax, run in zip(axes, (left, right)):
        trajectories(ax, run, legend=False)
        ax.set_aspect("equal", adjustable="box")
    xy = np.concatenate([left.states[:, :, :2].reshape(-1, 2), right.states[:, :, :2].reshape(-1, 2)])
    lo, hi = xy.min(axis=0), xy.max(axis=0)
    pad = 0.06 * float(max(hi - lo))
    axes[0].set_xlim(lo[0] - pad, hi[0] + pad)
    axes[0].set_ylim(lo[1] - pad, hi[1] + pad)
    axes[1].set_ylabel("")
    handles, labels = _trajectory_legend(axes[0])
    fig.legend(handles, labels, loc="lower center", ncol=len(labels), fontsize=8, frameon=False)
    return list(axes)


def _pairs(neighbours: dict) -> set[tuple[int, int]]:
    return {tuple(sorted((int(i), int(j)))) for i, js in neighbours.items() for j in js}


def link_pairs(summary: dict) -> tuple[list[tuple[int, int]], dict[tuple[int, int], float]]:
    """(the pairs linked in the initial graph, {pair: time_s} of the links renewed later by Eq. 32,
    each at the time it first appeared); a pair is (smaller id, larger id), in either direction."""
    topo = summary["topology"]
    initial = _pairs(topo[0]["neighbors"])
    renewed: dict[tuple[int, int], float] = {}
    for entry in topo[1:]:
        for pair in sorted(_pairs(entry["neighbors"]) - initial):
            renewed.setdefault(pair, float(entry["time_s"]))
    return sorted(initial), renewed


def dropped_at(summary: dict) -> dict[tuple[int, int], float]:
    """{pair: time_s} of the links the detector dropped (first graph without them), never renewed after."""
    out: dict[tuple[int, int], float] = {}
    topo = summary["topology"]
    for before, entry in zip(topo, topo[1:]):
        for pair in _pairs(before["neighbors"]) - _pairs(entry["neighbors"]):
            out.setdefault(pair, float(entry["time_s"]))
    return out


def distances(fig, run: Run) -> list:
    """Fig. 7: distances between neighbours, the initial links (solid) and those renewed by Eq. 32
    (dashed, from the time they were made). The pairs of UAVs that never fail are on the upper
    panel, on their own scale; the pairs with a failed UAV, whose distance runs away, on the lower
    panel (log scale)."""
    initial, renewed = link_pairs(run.summary)
    dropped = dropped_at(run.summary)
    failed = {f["uav"] for f in run.summary["failures"]}
    everything = initial + sorted(renewed)
    panels = [(g, title, scale) for g, title, scale in (
        ([p for p in everything if not failed & set(p)], "pairs of UAVs that never fail", "linear"),
        ([p for p in everything if failed & set(p)], "pairs with a failed UAV (log scale)", "log")) if g]
    axes = fig.subplots(len(panels), 1, sharex=True, squeeze=False,
                        gridspec_kw={"height_ratios": [2, 1.3][:len(panels)]})[:, 0]
    for ax, (group, title, scale) in zip(axes, panels):
        for a, b in group:
            n = everything.index((a, b))
            d = np.linalg.norm(run.states[:, run.ids.index(a), :2] - run.states[:, run.ids.index(b), :2], axis=1)
            colour = PAIR_COLOURS[n % len(PAIR_COLOURS)]
            if (a, b) in renewed:
                d = np.where(run.t >= renewed[(a, b)], d, np.nan)
                label, ls = f"d{a}{b} (renewed at {renewed[(a, b)]:.1f} s)", "--"
            else:
                label, ls = f"d{a}{b}", "-"
            if (a, b) in dropped:  # after the link is dropped: thin and dotted, no longer a link
                cut = run.t >= dropped[(a, b)]
                ax.plot(run.t, np.where(cut, d, np.nan), lw=0.9, ls=":", color=colour)
                d = np.where(cut & (run.t > dropped[(a, b)]), np.nan, d)
                label += f" (dropped at {dropped[(a, b)]:.1f} s)"
            ax.plot(run.t, d, lw=1.3, ls=ls, color=colour, label=label)
        _mark_events(ax, run)
        ax.set_yscale(scale)
        ax.set_ylabel("distance [m]")
        ax.set_title(title, fontsize=8)
        ax.grid(alpha=0.3, which="both" if scale == "log" else "major")
        _event_legend(ax, run, ncol=3, loc="upper left")
    axes[-1].set_xlabel("time [s]")
    fig.suptitle(f"Distances between neighbours, {run.label}\n(solid: initial links; dashed: renewed by Eq. 32; "
                 "dotted: after the link was dropped)", fontsize=9)
    return list(axes)


def headings(ax, run: Run) -> None:
    """Fig. 10 / 11: heading histories (unwrapped) [deg]."""
    for r, u in enumerate(run.ids):
        ax.plot(run.t, np.degrees(np.unwrap(run.states[:, r, 2])), lw=0.9, color=COLOURS[r % len(COLOURS)],
                label=f"UAV {u}")
    _mark_events(ax, run)
    ax.set_xlabel("time [s]")
    ax.set_ylabel("heading psi [deg]")
    ax.grid(alpha=0.3)
    ax.set_title(f"Heading, {run.label}", fontsize=9)
    _event_legend(ax, run)


def _key_series(run: Run, u: int):
    """The index of UAV ``u``: its own monitor's entry (paper: its index; residual: its own residual)."""
    method = run.summary.get("method", "residual")
    series = [(k, v) for k, v in run.fdi.items() if k[0] == u and (method == "paper" or k[1] == str(u))]
    return series


def over_spans(t: np.ndarray, over: np.ndarray) -> list[tuple[float, float]]:
    """The (start, end) times of each run of consecutive samples over threshold."""
    spans, start = [], None
    for ti, o in zip(t, over):
        if o and start is None:
            start = float(ti)
        elif not o and start is not None:
            spans.append((start, float(ti)))
            start = None
    if start is not None:
        spans.append((start, float(t[-1])))
    return spans


#: at most this many panels in ``indices.png``; a larger formation shows those that matter (:func:`index_uavs`)
INDEX_PANELS = 12


def index_uavs(run: Run) -> list[int]:
    """The UAVs ``indices.png`` shows: all of them up to :data:`INDEX_PANELS`; of a larger formation, the UAVs
    that failed or were isolated (truly or falsely), then the monitors that convicted them, then those whose
    index came closest to its threshold (the largest ``normalised / threshold``), :data:`INDEX_PANELS` in all, in
    id order.  One panel per UAV of a 100-UAV flight took 35 s to draw and could not be read; ``fdi.csv`` holds
    every index."""
    if len(run.ids) <= INDEX_PANELS:
        return list(run.ids)
    s = run.summary
    events = {e["uav"] for key in ("failures", "detections", "false_alarms") for e in s.get(key, ())}
    judges = {u for key in ("detections", "false_alarms") for e in s.get(key, ()) for u in e.get("by", ())}

    def peak(u: int) -> float:
        ratios = [float(np.nanmax(v / np.maximum(thr, 1e-12))) for _k, (_t, v, thr, _o) in _key_series(run, u)
                  if len(v)]
        return max(ratios, default=0.0)
    ranked = sorted(run.ids, key=lambda u: (u not in events, u not in judges, -peak(u), u))
    return sorted(ranked[:INDEX_PANELS])


def indices(fig, run: Run) -> list:
    """Fig. 9: index (normalised, Eq. 27) and threshold of every UAV over time (of a large formation, those of
    :func:`index_uavs`); the time an index is over its threshold is shaded (an isolation follows after
    T_buffer of it). The y axis is linear under 1 cm (zero included) and logarithmic above, so a 0.3 m
    threshold and 100 m both read.  Returns one axes per UAV shown, in :func:`index_uavs`' order."""
    shown = index_uavs(run)
    n = len(shown)
    cols = 2 if n > 3 else 1
    rows = int(np.ceil(n / cols))
    axes = fig.subplots(rows, cols, sharex=True, sharey=True, squeeze=False).ravel()
    buffer_s = run.summary.get("fdi_buffer_s", 5.0)
    top = FLOOR
    for ax, u in zip(axes, shown):
        for (_owner, members), (t, v, thr, over) in _key_series(run, u):
            ax.plot(t, v, lw=1.0, label=f"index {{{members.replace(' ', ',')}}}")
            ax.plot(t, thr, lw=0.9, ls="--", color="gray", label="threshold")
            for a, b in over_spans(t, over):
                ax.axvspan(a, b, color="tab:red", alpha=0.18, lw=0, label="over threshold")
            top = max(top, float(np.nanmax(v)) if len(v) else top, float(np.nanmax(thr)) if len(thr) else top)
        _mark_events(ax, run)
        ax.set_yscale("symlog", linthresh=LINEAR_BELOW_M, linscale=0.5)
        ax.set_title(f"UAV {u}", fontsize=8)
        ax.set_ylabel("[m]", fontsize=8)
        ax.grid(alpha=0.3)
        ax.tick_params(labelsize=7)
        handles, labels = ax.get_legend_handles_labels()
        uniq = dict(zip(labels, handles))
        ax.legend(uniq.values(), uniq.keys(), fontsize=6, loc="upper left")
    axes[0].set_ylim(0, top * 3)
    for ax in axes[n:]:
        ax.set_visible(False)
    for ax in axes[-cols:]:
        ax.set_xlabel("time [s]")
    which = "" if n == len(run.ids) else (f"\n{n} of {len(run.ids)} UAVs: the failed, the isolated, their judges "
                                          "and those nearest their thresholds (fdi.csv has every index)")
    fig.suptitle(f"Index and threshold per UAV (Eq. 27), {run.label}{which}\n"
                 f"(shaded: over threshold, isolated after T_buffer = {buffer_s:g} s of it; red dashed failure, "
                 f"black dotted isolation; linear under {LINEAR_BELOW_M:g} m, log above)", fontsize=9)
    return list(axes[:n])


def detection(ax, run: Run) -> None:
    """Fig. 8: failure-detection history: per UAV, failed (truth) and isolated (decision) over time."""
    end = float(run.t[-1])
    for r in range(len(run.ids)):
        ax.broken_barh([(0, end)], (r - 0.3, 0.6), color="tab:green", alpha=0.25)
    fails = {f["uav"]: f["time_s"] for f in run.summary["failures"]}
    for u, t in fails.items():
        r = run.ids.index(u)
        ax.broken_barh([(t, end - t)], (r - 0.3, 0.6), color="tab:red", alpha=0.5)
    for d in run.summary["detections"]:
        r = run.ids.index(d["uav"])
        ax.plot([d["time_s"]], [r], "kD", ms=6)
        ax.annotate(f"+{d['delay_s']:.2f} s", (d["time_s"], r), xytext=(5, 6), textcoords="offset points",
                    fontsize=7)
    for a in run.summary["false_alarms"]:
        r = run.ids.index(a["uav"])
        ax.plot([a["time_s"]], [r], "D", color="tab:orange", mec="black", ms=7)
        ax.annotate("false", (a["time_s"], r), xytext=(5, 6), textcoords="offset points", fontsize=7,
                    color="tab:orange")
    ax.set_yticks(range(len(run.ids)), [f"UAV {u}" for u in run.ids])
    ax.set_xlabel("time [s]")
    ax.set_xlim(0, end)
    ax.set_title(f"Failure detection history, {run.label}\n(green healthy, red failed, diamond isolated, "
                 "orange diamond falsely isolated)", fontsize=9)
    ax.grid(alpha=0.3, axis="x")


#: the default of write_figures' ``partner``: look for the run with detection the other way
AUTO = "auto"


def write_figures(run_dir: Path, out_dir: Optional[Path] = None, partner=AUTO) -> list[Path]:
    """Every figure of one run into ``run_dir/figures`` (or ``out_dir``). ``trajectories.png`` puts the
    run with detection beside the one without when ``partner`` (by default
    :func:`formation_tools.results.counterpart`: the same flight with detection the other way, beside
    ``run_dir``) is a run folder; ``partner=None`` draws this run alone."""
    from formation_tools.results import counterpart

    run = load_run(run_dir)
    if partner == AUTO:
        partner = counterpart(run_dir)
    other = load_run(Path(partner)) if partner is not None else None
    out_dir = out_dir or run_dir / "figures"
    out_dir.mkdir(parents=True, exist_ok=True)
    made = []

    def save(fig, name: str) -> None:
        fig.savefig(out_dir / name)
        plt.close(fig)
        made.append(out_dir / name)

    if other is not None:
        fig = plt.figure(figsize=(12, 6.4), dpi=110)
        pair = (run, other) if run.summary["fdi"] else (other, run)
        trajectory_pair(fig, *pair)
        fig.tight_layout(rect=(0, 0.05, 1, 1))
    else:
        fig, ax = plt.subplots(figsize=(6.5, 6.5), dpi=110)
        trajectories(ax, run)
        fig.tight_layout()
    save(fig, "trajectories.png")
    for name, fn, size in (("headings.png", headings, (8, 4)), ("detection.png", detection, (8, 3.5))):
        fig, ax = plt.subplots(figsize=size, dpi=110)
        fn(ax, run)
        fig.tight_layout()
        save(fig, name)
    for name, fn, size in (("distances.png", distances, (9, 6)), ("indices.png", indices, (9, 7))):
        fig = plt.figure(figsize=size, dpi=110)
        fn(fig, run)
        fig.tight_layout()
        save(fig, name)
    return made


def compare(run_a: Path, run_b: Path, out: Path) -> Path:
    """Two runs' trajectories side by side, on the same axes (Fig. 5 next to Fig. 6)."""
    a, b = load_run(run_a), load_run(run_b)
    fig = plt.figure(figsize=(12, 6.4), dpi=110)
    trajectory_pair(fig, a, b)
    fig.tight_layout(rect=(0, 0.05, 1, 1))
    out.parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(out)
    plt.close(fig)
    return out


#: how a ``bench --uavs`` curve names the layout its flights flew in (``fly --layout``)
LAYOUT_WORDS = {"processes": ("one process per node", "per UAV (agent + monitor processes)"),
                "uav": ("one process per UAV", "per UAV (its process)"),
                "pods": ("pods: one process per core", "per UAV (its share of its pod)")}


def scale_labels(layout: str) -> tuple[str, str]:
    """The curve's labels for flights flown in ``layout``: the step's and the memory per UAV's."""
    words, memory = LAYOUT_WORDS.get(layout, (f"layout {layout}", "per UAV"))
    return f"fly, lockstep, {words} (median, bar to p95)", memory


def scale_curve(result: dict, out: Path) -> Path:
    """``bench --uavs``: the curve of its cases (``result["scale"]``), drawn into ``out``.

    Left, ms a step against the number of UAVs, log-log: the lockstep ``fly`` (median, with its p95 as a
    bar), the lockstep skeleton (the framework's part, where the cases have it; and with one message per pod and
    step, where they have it), the lockstep ``fly`` with one message per pod and step (``--transport pod``,
    where they have it) and the in-process ``sim``,
    with the real-time line (one control period) and a line of slope 2
    through the smallest ``fly`` case (deliveries growing as ``N^2``).  Right, the resident memory per
    UAV (its agent's and monitor's processes, or its share of its pod) and of ``sim_world``; the labels
    name the layout the flights flew in (:func:`scale_labels`)."""
    cases = sorted(result["scale"], key=lambda c: c["uavs"])
    if not cases:
        raise ValueError("bench --uavs drew no curve: the result has no cases")
    n = np.array([c["uavs"] for c in cases], dtype=float)
    fly = np.array([c["fly_ms_per_step"]["median"] for c in cases])
    p95 = np.array([c["fly_ms_per_step"]["p95"] for c in cases])
    sim = np.array([c["sim_ms_per_step"] for c in cases])
    from matplotlib.ticker import NullFormatter

    period_ms = 1e3 * cases[0]["dt_s"]  # one control period [ms]: real time
    fly_label, memory_label = scale_labels(cases[0].get("layout", "processes"))
    fig, (left, right) = plt.subplots(1, 2, figsize=(11, 4.2), dpi=110)
    left.errorbar(n, fly, yerr=[np.zeros_like(p95), p95 - fly], fmt="o-", color="tab:blue", capsize=3,
                  label=fly_label)
    frame = [c.get("skeleton_ms_per_step", {}).get("median") for c in cases]
    if all(f is not None for f in frame):
        left.plot(n, frame, "^-", color="tab:purple", label="skeleton: the same topics, no computation")
    podded = [c.get("pod_transport_fly_ms_per_step", {}).get("median") for c in cases]
    if all(f is not None for f in podded):
        left.plot(n, podded, "D--", color="tab:blue", label="fly, one message per pod and step (--transport pod)")
    batched = [c.get("pod_transport_skeleton_ms_per_step", {}).get("median") for c in cases]
    if all(f is not None for f in batched):
        left.plot(n, batched, "v--", color="tab:purple", label="skeleton, one message per pod and step")
    left.plot(n, sim, "s-", color="tab:green", label="sim, in-process")
    left.axhline(period_ms, color="tab:red", ls="--", lw=1, label=f"real time ({period_ms:g} ms a step)")
    left.plot(n, fly[0] * (n / n[0]) ** 2, ":", color="grey", label="slope 2 (N²) from the smallest fly")
    left.set(xscale="log", yscale="log", xlabel="UAVs", ylabel="ms a step",
             title=f"a lockstep step, {result['date']}, nproc {result['nproc']}")
    left.set_xticks(n, [f"{int(v)}" for v in n])
    left.xaxis.set_minor_formatter(NullFormatter())
    left.legend(fontsize=7, loc="upper left")
    per_uav = [c["rss_mb_per_uav"] for c in cases]
    world = [c["rss_mb_sim_world"] for c in cases]
    right.plot(n, per_uav, "o-", color="tab:blue", label=memory_label)
    right.plot(n, world, "s-", color="tab:orange", label="sim_world")
    right.set(xscale="log", xlabel="UAVs", ylabel="resident memory [MB]", title="memory", ylim=(0, None))
    right.set_xticks(n, [f"{int(v)}" for v in n])
    right.xaxis.set_minor_formatter(NullFormatter())
    right.legend(fontsize=7, loc="upper left")
    fig.tight_layout()
    out.parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(out)
    plt.close(fig)
    return out
