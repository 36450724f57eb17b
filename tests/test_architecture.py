"""The package dependency rule, read from the code's own imports (every import statement, including those
inside functions):

    heli_common  ←  heli_plant, heli_estimator, heli_controller  ←  heli_sim  ←  heli_analysis, heli_bringup

Arrows point one way: a package imports only packages of lower layers (heli_msgs, the interfaces, from any
layer); the three cores never import each other; the pure layers never import rclpy, so the in-process
simulation and the analysis run without ROS.
"""

from __future__ import annotations

import ast
import subprocess
import sys
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]
LAYER = {
    "heli_common": 0,
    "heli_plant": 1,
    "heli_estimator": 1,
    "heli_controller": 1,
    "heli_sim": 2,
    "heli_analysis": 3,
    "heli_bringup": 3,
    # The sweeps sit on top of everything: they validate points with heli_sim.scenario and run graphs.
    "heli_sweep": 4,
    # The `heli-sil` dispatcher and the public API: above every layer, so they may import everything.
    "heli_sil": 5,
}
PACKAGE_DIRS = {name: ROOT / ("bringup" if name == "heli_bringup" else f"src/{name}") / name for name in LAYER}
INTERFACES = {"heli_msgs"}
# Modules that are ROS shells by design (nodes and the rclpy helpers they share).
ROS_SHELLS = {"heli_common.ros"}


def module_name(package: str, path: Path) -> str:
    rel = path.relative_to(PACKAGE_DIRS[package].parent).with_suffix("")
    parts = list(rel.parts)
    if parts[-1] == "__init__":
        parts.pop()
    return ".".join(parts)


def imported_modules(path: Path) -> set[str]:
    """Absolute module names imported anywhere in a file."""
    tree = ast.parse(path.read_text(encoding="utf-8"), filename=str(path))
    out: set[str] = set()
    for node in ast.walk(tree):
        if isinstance(node, ast.Import):
            out.update(alias.name for alias in node.names)
        elif isinstance(node, ast.ImportFrom) and node.module and node.level == 0:
            out.add(node.module)
    return out


def all_modules() -> list[tuple[str, str, Path]]:
    found = []
    for package, directory in PACKAGE_DIRS.items():
        for path in sorted(directory.rglob("*.py")):
            found.append((package, module_name(package, path), path))
    return found


def test_every_package_is_found():
    assert all(d.is_dir() for d in PACKAGE_DIRS.values()), PACKAGE_DIRS
    assert len(all_modules()) > 40


def test_imports_follow_the_layers():
    violations = []
    for package, module, path in all_modules():
        for imported in imported_modules(path):
            top = imported.split(".")[0]
            if top in INTERFACES or top not in LAYER or top == package:
                continue
            if LAYER[top] >= LAYER[package]:
                violations.append(
                    f"{module} imports {imported} ({package} layer {LAYER[package]} -> {top} layer {LAYER[top]})"
                )
    assert not violations, "imports against the dependency rule:\n" + "\n".join(violations)


def test_pure_modules_never_import_rclpy():
    violations = []
    for package, module, path in all_modules():
        shell = module in ROS_SHELLS or module.endswith("_node") or package == "heli_bringup"
        pure = not shell and (package in ("heli_common", "heli_sim", "heli_analysis") or ".core" in module)
        if pure:
            bad = sorted(m for m in imported_modules(path) if m.split(".")[0] in ("rclpy", "rcl_interfaces"))
            if bad:
                violations.append(f"{module} imports {bad}")
    assert not violations, "\n".join(violations)


@pytest.mark.parametrize(
    "module", ["heli_sim.scenario_run", "heli_sim.scenario", "heli_analysis.report", "heli_common.record"]
)
def test_importing_a_pure_entry_point_loads_no_rclpy(module):
    code = (
        f"import sys, {module}; bad = [m for m in sys.modules if m.split('.')[0] == 'rclpy']; "
        "print(bad); sys.exit(1 if bad else 0)"
    )
    done = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, timeout=120)
    assert done.returncode == 0, done.stdout + done.stderr


def test_a_violation_is_detected(tmp_path):
    """The walker itself: an upward import in a core module is reported."""
    fake = tmp_path / "mod.py"
    fake.write_text("def f():\n    from heli_sim.closed_loop import run_closed_loop\n", encoding="utf-8")
    assert "heli_sim.closed_loop" in imported_modules(fake)
