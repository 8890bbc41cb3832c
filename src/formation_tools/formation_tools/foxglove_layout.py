"""The Foxglove layout shipped as ``docs/foxglove/formation-layout.json`` (Layouts > Import from file).

The file has the form Foxglove's "Export..." writes and "Import from file..." reads: ``configById``
(one panel config per ``Type!id``), ``layout`` (the split tree), ``globalVariables``, ``userNodes``,
``playbackConfig``. Each panel's config is built with the typed classes of ``foxglove.layouts``
(foxglove-sdk), so a key Foxglove does not know is an error here, not a silently ignored setting;
the split tree and the Tab panel's ``tabs`` are written by hand (that module builds a newer layout
form for notebooks, whose import from a file Foxglove's documentation does not describe).

The same layout opens a live flight (``fly --foxglove``) and its bag: both carry the same topics
with the same ros2msg schemas. Write the file again with::

    python -m formation_tools.foxglove_layout docs/foxglove/formation-layout.json
"""

from __future__ import annotations

import json
import sys
from pathlib import Path
from typing import Optional, Sequence

import foxglove.layouts as fl

from formation_ros import names

#: the paper scenario's UAVs and the area it flies over (x -16..140 m, y -29..125 m)
UAVS = (1, 2, 3, 4, 5, 6)
CENTRE = (62.0, 48.0, 0.0)


def _config(panel) -> dict:
    """The config of a ``foxglove.layouts`` panel as Foxglove stores it (camelCase, unset keys left out)."""
    return json.loads(fl.Layout(content=panel).to_json())["content"]["config"]


def _split(direction: str, first, second, percent: float) -> dict:
    return {"direction": direction, "first": first, "second": second, "splitPercentage": percent}


def _stack(direction: str, ids: list[str]):
    """Split panels evenly along ``direction``."""
    if len(ids) == 1:
        return ids[0]
    return _split(direction, ids[0], _stack(direction, ids[1:]), round(100.0 / len(ids), 1))


def layout(uavs: Sequence[int] = UAVS) -> dict:
    three_d = fl.ThreeDeePanel(config=fl.ThreeDeeConfig(
        follow_tf=names.WORLD_FRAME, follow_mode="follow-none",
        camera_state=fl.ThreeDeeCameraState(perspective=False, distance=220.0, phi=0.0, theta_offset=0.0,
                                            target=CENTRE, target_offset=(0.0, 0.0, 0.0)),
        topics={names.MARKERS: fl.BaseRendererRosMarkerTopicSettings(visible=True)},
        layers={"grid": fl.BaseRendererGridLayerSettings(layer_id="foxglove.Grid", instance_id="grid", visible=True,
                                                          frame_id=names.WORLD_FRAME, size=200.0, divisions=20.0,
                                                          position=CENTRE)}))
    config = {"3D!formation": _config(three_d)}
    plots = []
    for u in uavs:
        topic = names.fdi_index_topic(u)
        config[f"Plot!index{u}"] = _config(fl.PlotPanel(config=fl.PlotConfig(
            paths=[fl.PlotSeries(value=f"{topic}.indices[:].normalised_m", label=f"indices of monitor {u}",
                                 enabled=True, timestamp_method="receiveTime", array_expansion="byIndex"),
                   fl.PlotSeries(value=f"{topic}.indices[:].threshold_m", label="thresholds", enabled=True,
                                 timestamp_method="receiveTime", array_expansion="byIndex", line_style="dashed")],
            show_legend=True, legend_display="floating", is_synced=True, x_axis_val="timestamp",
            y_axis_label="[m]")))
        config[f"Plot!index{u}"]["foxglovePanelTitle"] = f"UAV {u}: index (Eq. 27) and threshold"
        plots.append(f"Plot!index{u}")
    tabs = []
    for u in uavs:
        config[f"RawMessages!failure{u}"] = _config(fl.RawMessagesPanel(config=fl.RawMessagesConfig(
            topic_path=names.failure_topic(u), expansion="all")))
        tabs.append({"title": f"failures, monitor {u}", "layout": f"RawMessages!failure{u}"})
    config["DiagnosticSummary!health"] = _config(fl.DiagnosticsSummaryPanel(config=fl.DiagnosticsSummaryConfig(
        topic_to_render=names.DIAGNOSTICS)))
    tabs.append({"title": "diagnostics", "layout": "DiagnosticSummary!health"})
    config["Tab!events"] = {"activeTabIdx": 0, "tabs": tabs}
    half = (len(plots) + 1) // 2
    grid = _split("row", _stack("column", plots[:half]), _stack("column", plots[half:]), 50.0)
    return {
        "configById": config,
        "globalVariables": {},
        "userNodes": {},
        "playbackConfig": {"speed": 1},
        "layout": _split("row", _split("column", "3D!formation", "Tab!events", 65.0), grid, 50.0),
    }


def render(uavs: Sequence[int] = UAVS) -> str:
    return json.dumps(layout(uavs), indent=2) + "\n"


def main(argv: Optional[Sequence[str]] = None) -> int:
    argv = list(sys.argv[1:] if argv is None else argv)
    if len(argv) != 1:
        print("usage: python -m formation_tools.foxglove_layout OUT.json", file=sys.stderr)
        return 2
    Path(argv[0]).parent.mkdir(parents=True, exist_ok=True)
    Path(argv[0]).write_text(render())
    return 0


if __name__ == "__main__":
    sys.exit(main())
