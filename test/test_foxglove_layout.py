"""The shipped Foxglove layout: generated from the code (no drift), every panel placed, every topic it
shows bridged by ``fly --foxglove`` and recorded in the bag, every message path a field of its type."""

from __future__ import annotations

import json
import re
from pathlib import Path

import pytest

from formation_tools import foxglove_layout
from formation_tools.foxglove_bridge import watched

pytestmark = pytest.mark.unit
SHIPPED = Path(__file__).resolve().parents[1] / "docs" / "foxglove" / "formation-layout.json"
TYPES = {"/uavN/fdi/index": ("formation_msgs.msg", "FdiIndexArray"),
         "/uavN/fdi/failure": ("formation_msgs.msg", "FailureReport"),
         "/formation/markers": ("visualization_msgs.msg", "MarkerArray"),
         "/diagnostics": ("diagnostic_msgs.msg", "DiagnosticArray")}


def test_the_shipped_layout_is_the_generated_one():
    assert SHIPPED.read_text() == foxglove_layout.render(), \
        "regenerate: python -m formation_tools.foxglove_layout docs/foxglove/formation-layout.json"


def _leaves(tree):
    return [tree] if isinstance(tree, str) else _leaves(tree["first"]) + _leaves(tree["second"])


def test_every_panel_is_placed_once_and_of_a_known_kind():
    data = json.loads(SHIPPED.read_text())
    assert set(data) == {"configById", "globalVariables", "userNodes", "playbackConfig", "layout"}
    placed = _leaves(data["layout"])
    for tab in data["configById"]["Tab!events"]["tabs"]:
        placed += _leaves(tab["layout"])
    assert sorted(placed) == sorted(data["configById"])
    kinds = {pid.split("!")[0] for pid in placed}
    assert kinds == {"3D", "Plot", "RawMessages", "Tab", "DiagnosticSummary"}


def _paths(data) -> list[str]:
    out = []
    for cfg in data["configById"].values():
        out += [p["value"] for p in cfg.get("paths", [])]
        out += list(cfg.get("topics", {}))
        out += [cfg[k] for k in ("topicPath", "topicToRender") if k in cfg]
    return out


def _field_types(module: str, name: str) -> dict[str, str]:
    import importlib

    return getattr(importlib.import_module(module), name).get_fields_and_field_types()


def test_every_topic_is_bridged_and_every_path_a_field_of_its_type():
    data = json.loads(SHIPPED.read_text())
    paths = _paths(data)
    assert len(paths) == 1 + 12 + 6 + 1  # markers; index and threshold of 6 monitors; 6 failure topics; diagnostics
    for path in paths:
        topic, _, fields = re.match(r"^(/[a-z0-9_/]+?)(\.|$)(.*)$", path).groups()
        assert watched(topic), f"{topic} is not bridged by fly --foxglove"
        module, name = TYPES[re.sub(r"/uav\d+/", "/uavN/", topic)]
        for field in filter(None, fields.split(".")):
            field = field.split("[")[0]
            types = _field_types(module, name)
            assert field in types, f"{path}: {name} has no field {field!r}"
            inner = types[field].removeprefix("sequence<").removesuffix(">")
            if "/" in inner:  # a nested message: descend
                pkg, msg = inner.split("/")
                module, name = f"{pkg}.msg", msg
