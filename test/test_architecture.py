"""The dependency rule of docs/design.md, checked on every import of every module under src/.

core <- ros <- node packages <- tools:

- ``formation_core`` imports the standard library, numpy, SciPy and PyYAML only (never rclpy, never a
  message package);
- ``formation_ros`` imports the core and ROS, never a node package or the tools;
- ``uav_agent``, ``fdi_monitor``, ``sim_world`` import the core, ``formation_ros`` and ROS, never
  another node package or the tools;
- every package declares in its package.xml each workspace package it imports.

Function-local imports count as imports.  The test also fails on a module that no rule covers.
"""

from __future__ import annotations

import ast
import sys
import xml.etree.ElementTree as ET
from pathlib import Path

import pytest

pytestmark = pytest.mark.unit

SRC = Path(__file__).resolve().parents[1] / "src"
NODE_PACKAGES = {"uav_agent", "fdi_monitor", "sim_world"}
WORKSPACE = {"formation_core", "formation_ros", "formation_tools", "formation_msgs", *NODE_PACKAGES}
CORE_THIRD_PARTY = {"numpy", "scipy", "yaml"}
#: what each package may import of the workspace (besides itself)
ALLOWED = {
    "formation_core": set(),
    "formation_ros": {"formation_core", "formation_msgs"},
    "uav_agent": {"formation_core", "formation_ros", "formation_msgs"},
    "fdi_monitor": {"formation_core", "formation_ros", "formation_msgs"},
    "sim_world": {"formation_core", "formation_ros", "formation_msgs"},
    "formation_tools": {"formation_core", "formation_ros", "formation_msgs", *NODE_PACKAGES},
}


def imports_of(path: Path) -> set[str]:
    """The top-level names of every module ``path`` imports, at any depth of the code."""
    out = set()
    for node in ast.walk(ast.parse(path.read_text(), str(path))):
        if isinstance(node, ast.Import):
            out.update(a.name.split(".")[0] for a in node.names)
        elif isinstance(node, ast.ImportFrom) and node.level == 0 and node.module:
            out.add(node.module.split(".")[0])
    return out


def python_packages() -> list[str]:
    return sorted(p.name for p in SRC.iterdir() if (p / p.name / "__init__.py").is_file())


def modules(package: str) -> list[Path]:
    return sorted((SRC / package / package).rglob("*.py"))


def test_every_package_of_src_has_a_rule():
    assert python_packages() == sorted(ALLOWED)


@pytest.mark.parametrize("package", sorted(ALLOWED))
def test_the_package_imports_only_what_the_dependency_rule_allows(package):
    bad = []
    for path in modules(package):
        for name in imports_of(path) - {package}:
            if name in WORKSPACE and name not in ALLOWED[package]:
                bad.append(f"{path.relative_to(SRC)} imports {name}")
            elif package == "formation_core" and name not in WORKSPACE and name not in CORE_THIRD_PARTY \
                    and name not in sys.stdlib_module_names:
                bad.append(f"{path.relative_to(SRC)} imports {name} (the core takes numpy, SciPy and PyYAML only)")
    assert not bad, "\n".join(bad)


@pytest.mark.parametrize("package", sorted(ALLOWED))
def test_the_package_declares_every_workspace_package_it_imports(package):
    xml = ET.parse(SRC / package / "package.xml").getroot()
    declared = {e.text for e in xml if e.tag in ("depend", "exec_depend")}
    used = {n for path in modules(package) for n in imports_of(path)} & WORKSPACE - {package}
    assert used <= declared, f"{package}/package.xml lacks exec_depend on {sorted(used - declared)}"


def test_the_rule_catches_a_core_module_importing_rclpy(tmp_path):
    # the check itself can fail: a module written like the ones above, importing rclpy in a function
    mod = tmp_path / "m.py"
    mod.write_text("def f():\n    import rclpy.node\n    from formation_ros import names\n")
    assert {"rclpy", "formation_ros"} <= imports_of(mod)
