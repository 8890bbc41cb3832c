"""An animated replay of a run folder: the formation from above, as a GIF (matplotlib's PillowWriter).

Every frame shows each UAV (green healthy, red failed, grey isolated, as ``/formation/markers``
draws them) with its id and the last seconds of its path, the links of the graph in force at that
time (blue: a link of the initial graph; green: renewed by Eq. 32; a receiver's arrowhead), and the
sim time with the events so far. The graph comes from ``summary.json``'s ``topology`` (the graph at
0 s and after every change), the positions from ``states.csv``. Frames are taken every
``speed / fps`` seconds of sim time, so the GIF lasts ``duration / speed`` seconds.
"""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402
import numpy as np  # noqa: E402
from matplotlib.animation import FuncAnimation, PillowWriter  # noqa: E402

from formation_core.errors import ConfigError  # noqa: E402
from formation_tools.figures import Run, load_run  # noqa: E402

HEALTHY, FAILED, ISOLATED = "tab:green", "tab:red", "0.55"
INITIAL_LINK, RENEWED_LINK = "tab:blue", "tab:green"
TRAIL_S = 15.0  #: seconds of path drawn behind each UAV
MAX_FRAMES = 600  #: the frames of one GIF at most (a longer run is taken at a coarser step)


@dataclass
class Animation:
    path: Path
    frames: int
    step_s: float  #: sim time between frames


def frame_times(t_end: float, speed: float, fps: float, max_frames: int = MAX_FRAMES) -> np.ndarray:
    """The sim times of the frames: every ``speed / fps`` s from 0 to ``t_end`` (the end included),
    coarser when that would pass ``max_frames``."""
    if not (speed > 0 and np.isfinite(speed)):
        raise ConfigError(f"--speed: got {speed}; allowed: a finite number > 0")
    if not (fps > 0 and np.isfinite(fps)):
        raise ConfigError(f"--fps: got {fps}; allowed: a finite number > 0")
    step = max(speed / fps, t_end / max(max_frames - 1, 1))
    times = np.arange(0.0, t_end, step) if t_end > 0 else np.zeros(1)
    return np.append(times, t_end) if times[-1] < t_end else times


def graph_at(summary: dict, t_s: float) -> dict[int, list[int]]:
    """The receive-from rows in force at sim time ``t_s`` (the last topology entry at or before it)."""
    rows = summary["topology"][0]["neighbors"]
    for entry in summary["topology"]:
        if entry["time_s"] <= t_s:
            rows = entry["neighbors"]
    return {int(i): list(js) for i, js in rows.items()}


def status_at(summary: dict, uav: int, t_s: float) -> str:
    """``healthy``, ``failed`` (failed, not yet isolated) or ``isolated`` (a false isolation included)."""
    isolated = [d["time_s"] for d in summary["detections"] + summary["false_alarms"] if d["uav"] == uav]
    if isolated and min(isolated) <= t_s:
        return "isolated"
    if any(f["uav"] == uav and f["time_s"] <= t_s for f in summary["failures"]):
        return "failed"
    return "healthy"


def events_until(summary: dict, t_s: float) -> list[str]:
    """The lines of the events at or before ``t_s``, in time order."""
    ev = [(f["time_s"], f"UAV {f['uav']} fails ({f['kind']}) at {f['time_s']:g} s") for f in summary["failures"]]
    ev += [(d["time_s"], f"UAV {d['uav']} isolated at {d['time_s']:.1f} s") for d in summary["detections"]]
    ev += [(a["time_s"], f"UAV {a['uav']} FALSELY isolated at {a['time_s']:.1f} s") for a in summary["false_alarms"]]
    return [text for t, text in sorted(ev) if t <= t_s]


def animate(run_dir: Path, out: Path, speed: float = 20.0, fps: float = 10.0, dpi: int = 80) -> Animation:
    """Write the replay of ``run_dir`` to ``out`` (a ``.gif``)."""
    run: Run = load_run(Path(run_dir))
    s = run.summary
    times = frame_times(float(run.t[-1]), speed, fps)
    initial = {(int(i), int(j)) for i, js in s["topology"][0]["neighbors"].items() for j in js}

    fig, ax = plt.subplots(figsize=(6, 6), dpi=dpi)
    xy_all = run.states[:, :, :2].reshape(-1, 2)
    lo, hi = xy_all.min(axis=0), xy_all.max(axis=0)
    pad = 0.08 * float(max(hi - lo)) + 5.0
    ax.set_xlim(lo[0] - pad, hi[0] + pad)
    ax.set_ylim(lo[1] - pad, hi[1] + pad)
    ax.set_aspect("equal")
    ax.grid(alpha=0.3)
    ax.set_xlabel("x (east) [m]")
    ax.set_ylabel("y (north) [m]")
    ax.set_title(f"{s['scenario']}, {'with detection (' + s['method'] + ')' if s['fdi'] else 'without detection'}"
                 f", x{speed:g}", fontsize=10)
    for r in range(len(run.ids)):  # the whole paths, faint, as the ground the replay runs over
        ax.plot(run.states[:, r, 0], run.states[:, r, 1], color="0.88", lw=0.8, zorder=1)
    trails = [ax.plot([], [], color="0.35", lw=1.0, zorder=2)[0] for _ in run.ids]
    dots = ax.scatter(np.zeros(len(run.ids)), np.zeros(len(run.ids)), s=70, zorder=5, edgecolors="black")
    labels = [ax.text(0, 0, str(u), fontsize=8, zorder=6, ha="left", va="bottom") for u in run.ids]
    clock = ax.text(0.02, 0.98, "", transform=ax.transAxes, va="top", fontsize=11, family="monospace",
                    bbox=dict(fc="white", ec="0.7", alpha=0.9))
    # the middle of the square the paper's formation flies around stays empty: the legend and the events go there
    log = ax.text(0.5, 0.36, "", transform=ax.transAxes, va="top", ha="center", fontsize=8,
                  bbox=dict(fc="white", ec="0.7", alpha=0.9))
    from matplotlib.lines import Line2D

    ax.legend([Line2D([], [], marker="o", ls="none", mfc=c, mec="black") for c in (HEALTHY, FAILED, ISOLATED)]
              + [Line2D([], [], color=INITIAL_LINK), Line2D([], [], color=RENEWED_LINK)],
              ["healthy", "failed", "isolated", "link (initial)", "link (renewed, Eq. 32)"],
              loc="lower center", bbox_to_anchor=(0.5, 0.42), fontsize=7, framealpha=0.9)
    fig.tight_layout()
    arrows: list = []
    colour_of = {"healthy": HEALTHY, "failed": FAILED, "isolated": ISOLATED}

    def draw(n: int):
        t = float(times[n])
        k = int(min(np.searchsorted(run.t, t - 1e-9), len(run.t) - 1))
        k0 = int(np.searchsorted(run.t, t - TRAIL_S))
        pos = run.states[k, :, :2]
        for a in arrows:
            a.remove()
        arrows.clear()
        for i, js in graph_at(s, t).items():
            for j in js:  # i receives from j: an arrow from j to i
                p, q = pos[run.ids.index(j)], pos[run.ids.index(i)]
                arrows.append(ax.annotate("", q, p, zorder=3, arrowprops=dict(
                    arrowstyle="-|>", lw=1.1, shrinkA=5, shrinkB=5, mutation_scale=9,
                    color=INITIAL_LINK if (i, j) in initial else RENEWED_LINK)))
        for r in range(len(run.ids)):
            trails[r].set_data(run.states[k0:k + 1, r, 0], run.states[k0:k + 1, r, 1])
            labels[r].set_position((pos[r, 0] + 2.0, pos[r, 1] + 2.0))
        dots.set_offsets(pos)
        dots.set_facecolors([colour_of[status_at(s, u, t)] for u in run.ids])
        clock.set_text(f"t = {t:6.1f} s")
        log.set_text("\n".join(events_until(s, t)) or "no failure yet")
        return []

    out.parent.mkdir(parents=True, exist_ok=True)
    anim = FuncAnimation(fig, draw, frames=len(times), blit=False)
    anim.save(str(out), writer=PillowWriter(fps=fps))
    plt.close(fig)
    return Animation(path=out, frames=len(times), step_s=float(times[1] - times[0]) if len(times) > 1 else 0.0)
