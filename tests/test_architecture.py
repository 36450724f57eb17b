"""The package dependency rule, read from the code's own imports (every import statement, including those
inside functions and under ``TYPE_CHECKING``; relative imports resolved; ``importlib.import_module("...")`` and
any string that names a module of the project, such as the ``heli-sil`` dispatcher's verb table).

The layer order is :data:`LAYER` below, the one table; the README draws it in "The layers" and
:func:`test_the_readme_draws_the_layer_table` keeps the two equal. Arrows point one way: a package imports only
packages of lower layers (heli_msgs, the interfaces, from any layer); packages of one layer never import each
other (the three cores; the bringup and the sweeps, which meet only through the sweeps' graph-backend entry
point); the pure layers never import rclpy, so the in-process simulation and the analysis run without ROS.
No module imports itself back through others (:func:`test_no_module_imports_itself_back`). Each
``package.xml`` declares exactly the project packages its code imports. The scripts beside the packages
(``bringup/*.py``) sit at the top; the examples use what a third party would: a plug-in estimator the cores,
the external node only the interfaces, the rig emulator the shared layer and the plant core (not the plant node;
docs/decisions.md#examples-and-the-plant-core), the bringup script only the public API (``heli_sil``).
"""

from __future__ import annotations

import ast
import re
import subprocess
import sys
import xml.etree.ElementTree as ET
from collections.abc import Callable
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
    # Side by side: the ROS graph of a run, and the studies (the sweeps validate points with heli_sim.scenario,
    # report with heli_analysis, and run graphs through the entry point heli_bringup declares).
    "heli_bringup": 4,
    "heli_sweep": 4,
    # The `heli-sil` dispatcher and the public API: above every layer, so they may import everything.
    "heli_sil": 5,
}
PACKAGE_ROOTS = {name: ROOT / ("bringup" if name == "heli_bringup" else f"src/{name}") for name in LAYER}
PACKAGE_DIRS = {name: root / name for name, root in PACKAGE_ROOTS.items()}
INTERFACES = {"heli_msgs"}
PROJECT = set(LAYER) | INTERFACES
TOP = max(LAYER.values())
# Modules that are ROS shells by design (nodes and the rclpy helpers they share).
ROS_SHELLS = {"heli_common.ros"}
# Files outside the packages, with the project packages each may import (None: any, like the top layer); an
# entry with a dot allows that module and those below it only ("heli_plant.core": not the plant node).
SCRIPTS: dict[str, set[str] | None] = {
    "bringup/*.py": None,
    "examples/estimator_plugin/**/*.py": {"heli_common", "heli_estimator"},
    "examples/external_estimator/**/*.py": set(),
    "examples/rig_emulator/**/*.py": {"heli_common", "heli_plant.core"},
    "examples/*.py": {"heli_sil"},
}
MODULE_STRING = re.compile(r"^heli_[a-z]+(\.[A-Za-z_][A-Za-z0-9_]*)*$")


def module_name(package: str, path: Path) -> str:
    rel = path.relative_to(PACKAGE_DIRS[package].parent).with_suffix("")
    parts = list(rel.parts)
    if parts[-1] == "__init__":
        parts.pop()
    return ".".join(parts)


def is_project_module(name: str) -> bool:
    """``name`` is a module (file or package) of this repository's packages."""
    parts = name.split(".")
    if parts[0] not in PACKAGE_ROOTS:
        return False
    base = PACKAGE_ROOTS[parts[0]].joinpath(*parts)
    return base.with_suffix(".py").is_file() or (base / "__init__.py").is_file()


def _docstrings(tree: ast.AST) -> set[int]:
    out = set()
    for node in ast.walk(tree):
        if isinstance(node, (ast.Module, ast.ClassDef, ast.FunctionDef, ast.AsyncFunctionDef)) and node.body:
            first = node.body[0]
            if isinstance(first, ast.Expr) and isinstance(first.value, ast.Constant):
                out.add(id(first.value))
    return out


def imported_modules(path: Path, module: str = "", is_module: Callable[[str], bool] = is_project_module) -> set[str]:
    """Absolute module names a file imports anywhere: import statements (relative ones resolved against
    ``module``, the file's own dotted name; ``from package import module`` names the module too),
    ``import_module("x")`` / ``__import__("x")`` calls, and string constants naming a module of the project
    (outside docstrings); ``is_module`` says which dotted names are modules (the project's)."""
    tree = ast.parse(path.read_text(encoding="utf-8"), filename=str(path))
    is_package = path.name == "__init__.py"
    out: set[str] = set()
    docstrings = _docstrings(tree)
    for node in ast.walk(tree):
        if isinstance(node, ast.Import):
            out.update(alias.name for alias in node.names)
        elif isinstance(node, ast.ImportFrom):
            if node.level == 0:
                out.add(node.module or "")
                out.update(
                    f"{node.module}.{alias.name}" for alias in node.names if is_module(f"{node.module}.{alias.name}")
                )
                continue
            parts = module.split(".") if module else []
            keep = len(parts) - node.level + (1 if is_package else 0)
            if keep < 1:
                out.add(f"<relative import outside a package: {path.name}>")
                continue
            base = ".".join(parts[:keep] + ([node.module] if node.module else []))
            out.add(base)
            out.update(
                f"{base}.{alias.name}" for alias in node.names if not node.module or is_module(f"{base}.{alias.name}")
            )
        elif isinstance(node, ast.Call) and node.args and isinstance(node.args[0], ast.Constant):
            func = node.func
            name = func.attr if isinstance(func, ast.Attribute) else func.id if isinstance(func, ast.Name) else ""
            if name in ("import_module", "__import__") and isinstance(node.args[0].value, str):
                out.add(node.args[0].value)
        elif isinstance(node, ast.Constant) and isinstance(node.value, str) and id(node) not in docstrings:
            if MODULE_STRING.match(node.value) and "." in node.value and is_module(node.value):
                out.add(node.value)
    return out


def all_modules() -> list[tuple[str, str, Path]]:
    found = []
    for package, directory in PACKAGE_DIRS.items():
        for path in sorted(directory.rglob("*.py")):
            found.append((package, module_name(package, path), path))
    return found


def layer_violations(package: str, module: str, path: Path) -> list[str]:
    """The imports of one module of ``package`` that break the layer rule."""
    out = []
    for imported in sorted(imported_modules(path, module)):
        top = imported.split(".")[0]
        if imported.startswith("<relative"):
            out.append(f"{module}: {imported}")
            continue
        if top in INTERFACES or top not in LAYER or top == package:
            continue
        if LAYER[top] >= LAYER[package]:
            out.append(f"{module} imports {imported} ({package} layer {LAYER[package]} -> {top} layer {LAYER[top]})")
    return out


def script_violations(path: Path, allowed: set[str] | None) -> list[str]:
    """The project imports of a script or example outside what it may use (``None``: anything)."""
    out = []
    name = path.relative_to(ROOT) if path.is_relative_to(ROOT) else path.name
    for imported in sorted(imported_modules(path)):
        top = imported.split(".")[0]
        if top not in PROJECT or allowed is None or top in INTERFACES:
            continue
        if not any(imported == a or imported.startswith(f"{a}.") for a in allowed):
            out.append(f"{name} imports {imported} (allowed: {sorted(allowed) or 'none'})")
    return out


def script_files() -> list[tuple[Path, set[str] | None]]:
    seen: dict[Path, set[str] | None] = {}
    for pattern, allowed in SCRIPTS.items():
        for path in sorted(ROOT.glob(pattern)):
            seen.setdefault(path, allowed)
    return sorted(seen.items())


def test_every_package_is_found():
    assert all(d.is_dir() for d in PACKAGE_DIRS.values()), PACKAGE_DIRS
    assert len(all_modules()) > 40
    names = {p.relative_to(ROOT).as_posix() for p, _ in script_files()}
    assert {"bringup/demo.py", "examples/external_estimator/external_estimator_node.py"} <= names, names


def test_imports_follow_the_layers():
    violations = [v for package, module, path in all_modules() for v in layer_violations(package, module, path)]
    assert not violations, "imports against the dependency rule:\n" + "\n".join(violations)


def test_scripts_and_examples_import_what_they_may():
    violations = [v for path, allowed in script_files() for v in script_violations(path, allowed)]
    assert not violations, "\n".join(violations)


def test_pure_modules_never_import_rclpy():
    violations = []
    for package, module, path in all_modules():
        shell = module in ROS_SHELLS or module.endswith("_node") or package in ("heli_bringup", "heli_sil")
        pure = not shell and (package in ("heli_common", "heli_sim", "heli_analysis") or ".core" in module)
        if pure:
            bad = sorted(m for m in imported_modules(path, module) if m.split(".")[0] in ("rclpy", "rcl_interfaces"))
            if bad:
                violations.append(f"{module} imports {bad}")
    assert not violations, "\n".join(violations)


def declared_dependencies(package: str, manifest: Path | None = None) -> set[str]:
    """The project packages a ``package.xml`` (the package's own unless ``manifest``) declares."""
    root = ET.parse(manifest or PACKAGE_ROOTS[package] / "package.xml").getroot()
    tags = ("depend", "exec_depend", "build_depend", "build_export_depend")
    return {e.text.strip() for tag in tags for e in root.iter(tag) if e.text and e.text.strip() in PROJECT}


def resource_packages(path: Path) -> set[str]:
    """Project packages whose installed files a module reads (``share_or_source("heli_msgs", ...)``)."""
    out = set()
    for node in ast.walk(ast.parse(path.read_text(encoding="utf-8"))):
        if isinstance(node, ast.Call) and node.args and isinstance(node.args[0], ast.Constant):
            func = node.func
            name = func.attr if isinstance(func, ast.Attribute) else func.id if isinstance(func, ast.Name) else ""
            if name in ("share_or_source", "get_package_share_directory") and node.args[0].value in PROJECT:
                out.add(str(node.args[0].value))
    return out


def imported_packages(package: str) -> set[str]:
    """The other project packages a package's code imports or reads the installed files of."""
    used: set[str] = set()
    for p, module, path in all_modules():
        if p == package:
            used |= {m.split(".")[0] for m in imported_modules(path, module)} | resource_packages(path)
    return used & PROJECT - {package}


def manifest_problem(package: str, manifest: Path | None = None) -> str:
    """What a package's manifest gets wrong against its code's imports ('' when they agree)."""
    declared, imported = declared_dependencies(package, manifest), imported_packages(package)
    if declared == imported:
        return ""
    return (
        f"{package}/package.xml: missing {sorted(imported - declared)}, declared but not imported "
        f"{sorted(declared - imported)}"
    )


@pytest.mark.parametrize("package", sorted(LAYER))
def test_package_xml_declares_the_project_packages_it_imports(package):
    assert manifest_problem(package) == ""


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


# What `heli-sil run` does before it starts a node: the CLI, the run module, the scenario, the plan with its
# checkpoint choices. None of it needs torch (1.7-2.7 s to import here; docs/decisions.md#start-up).
_NO_TORCH_PROBE = """
import sys
from pathlib import Path
import heli_bringup.run
import heli_sil.cli
from heli_bringup.graph import scenario_plan
from heli_sim.scenario import load_scenario
assert heli_sil.cli.main(["run", "bringup/scenarios/case2_feedforward_cnn.yaml", "--print-scenario"]) == 0
plan = scenario_plan(load_scenario(Path("bringup/scenarios/case2_feedforward_cnn.yaml")), Path("unused/bag"))
assert any("cnn: checkpoints cnn_theta.pt" in note for note in plan.notes), plan.notes
print(sorted(m for m in sys.modules if m.split(".")[0] == "torch"))
"""


def test_the_cli_and_the_run_module_load_no_torch():
    done = subprocess.run(
        [sys.executable, "-c", _NO_TORCH_PROBE], capture_output=True, text=True, timeout=300, cwd=ROOT
    )
    assert done.returncode == 0, done.stdout + done.stderr
    assert done.stdout.splitlines()[-1] == "[]", done.stdout


def test_a_violation_is_detected(tmp_path):
    """The rule itself: an upward import in a core module, a module named in a string for import_module, a
    relative import that climbs out of its package and an example reaching past the public API are each
    reported; a downward import, a string that is no module and a docstring are not."""
    core = tmp_path / "core.py"
    core.write_text(
        '"""Mentions heli_sim.closed_loop in its docstring."""\n'
        "import importlib\n\n"
        "from heli_common.params import HeliParams\n\n"
        "GROUP = 'heli_sil.estimators'  # an entry-point group, no module\n\n"
        "def f():\n    from heli_sim.closed_loop import run_closed_loop\n"
        "    return importlib.import_module('heli_sweep.cli'), 'heli_bringup.run'\n",
        encoding="utf-8",
    )
    found = layer_violations("heli_plant", "heli_plant.core.fake", core)
    assert [v.split(" (")[0] for v in found] == [
        "heli_plant.core.fake imports heli_bringup.run",
        "heli_plant.core.fake imports heli_sim.closed_loop",
        "heli_plant.core.fake imports heli_sweep.cli",
    ], found
    rel = tmp_path / "rel.py"
    rel.write_text("from . import dynamics\nfrom ..plant_config import PLANT_PARAMS\n", encoding="utf-8")
    assert imported_modules(rel, "heli_plant.core.rel") == {
        "heli_plant.core",
        "heli_plant.core.dynamics",
        "heli_plant.plant_config",
    }
    up = tmp_path / "up.py"
    up.write_text("from ..heli_sim import closed_loop\n", encoding="utf-8")  # heli_plant.heli_sim: no such module
    assert imported_modules(up, "heli_plant.up") == {"<relative import outside a package: up.py>"}
    assert layer_violations("heli_plant", "heli_plant.up", up)
    example = tmp_path / "example.py"
    example.write_text("from heli_sil import api\nfrom heli_bringup.supervisor import run_scenario\n", encoding="utf-8")
    assert [v.split(" (")[0] for v in script_violations(example, {"heli_sil"})] == [
        "example.py imports heli_bringup.supervisor"
    ]
    assert script_violations(example, None) == []
    emulator = tmp_path / "emulator.py"
    emulator.write_text("from heli_plant.core.safety import CommandSafety\nfrom heli_plant import plant_node\n")
    assert [v.split(" (")[0] for v in script_violations(emulator, {"heli_common", "heli_plant.core"})] == [
        "emulator.py imports heli_plant",
        "emulator.py imports heli_plant.plant_node",
    ]


def test_a_wrong_manifest_is_detected(tmp_path):
    """A heli_sim manifest with one project dependency its code imports taken out and one it does not import
    put in: the manifest check names both."""
    imported = imported_packages("heli_sim")
    assert imported == {"heli_common", "heli_plant", "heli_estimator", "heli_controller"}
    text = (PACKAGE_ROOTS["heli_sim"] / "package.xml").read_text(encoding="utf-8")
    dropped = "<exec_depend>heli_plant</exec_depend>"
    assert dropped in text
    wrong = tmp_path / "package.xml"
    wrong.write_text(text.replace(dropped, "<exec_depend>heli_analysis</exec_depend>"), encoding="utf-8")
    assert manifest_problem("heli_sim", wrong) == (
        "heli_sim/package.xml: missing ['heli_plant'], declared but not imported ['heli_analysis']"
    )
    assert manifest_problem("heli_sim") == ""


def test_the_readme_draws_the_layer_table():
    """The README's layer picture (the line ``heli_common <- ... <- heli_sil`` of "The layers") is :data:`LAYER`."""
    text = (ROOT / "README.md").read_text(encoding="utf-8")
    lines = [line for line in text.splitlines() if line.startswith("heli_common <- ")]
    assert len(lines) == 1, f"README.md: expected one layer line starting 'heli_common <- ', found {lines}"
    drawn = {name.strip(): i for i, group in enumerate(lines[0].split("<-")) for name in group.split(",")}
    assert drawn == LAYER, f"README.md draws {drawn}, tests/test_architecture.py has {LAYER}"


# ------------------------------------------------------------------------------------------------ cycles


def module_graph(modules: list[tuple[str, Path]]) -> dict[str, set[str]]:
    """Module -> the modules of ``modules`` it imports (:func:`imported_modules`: statements anywhere, type-only
    ones too, ``import_module`` and module-name strings), each name taken to the module it is in."""
    names = {name for name, _ in modules}
    graph: dict[str, set[str]] = {}
    for name, path in modules:
        edges = set()
        for imported in imported_modules(path, name, names.__contains__):
            parts = imported.split(".")
            while parts and ".".join(parts) not in names:
                parts.pop()
            if parts and ".".join(parts) != name:
                edges.add(".".join(parts))
        graph[name] = edges
    return graph


def import_cycles(graph: dict[str, set[str]]) -> list[list[str]]:
    """Every set of modules that import one another round a cycle (the strongly connected components of more
    than one module, Tarjan's algorithm without recursion), each sorted, in sorted order."""
    index: dict[str, int] = {}
    low: dict[str, int] = {}
    stack: list[str] = []
    on_stack: set[str] = set()
    cycles = []
    for root in sorted(graph):
        if root in index:
            continue
        work = [(root, iter(sorted(graph[root])))]
        index[root] = low[root] = len(index)
        stack.append(root)
        on_stack.add(root)
        while work:
            node, edges = work[-1]
            step = next(edges, None)
            if step is not None:
                if step not in graph:
                    continue
                if step not in index:
                    index[step] = low[step] = len(index)
                    stack.append(step)
                    on_stack.add(step)
                    work.append((step, iter(sorted(graph[step]))))
                elif step in on_stack:
                    low[node] = min(low[node], index[step])
                continue
            work.pop()
            if work:
                low[work[-1][0]] = min(low[work[-1][0]], low[node])
            if low[node] == index[node]:
                component = []
                while True:
                    member = stack.pop()
                    on_stack.discard(member)
                    component.append(member)
                    if member == node:
                        break
                if len(component) > 1:
                    cycles.append(sorted(component))
    return sorted(cycles)


def project_graph() -> dict[str, set[str]]:
    return module_graph([(module, path) for _, module, path in all_modules()])


def test_no_module_imports_itself_back():
    cycles = import_cycles(project_graph())
    assert not cycles, "import cycles (each: modules that import one another round a loop):\n" + "\n".join(
        " <-> ".join(c) for c in cycles
    )


def test_a_planted_cycle_is_detected(tmp_path):
    """Cycles of two and three modules, one through a type-only import, one through a function-level import
    and one through ``import_module``, are found; a chain and a self-import are not cycles; a real module of the
    project made to import its importer closes a cycle the test then finds."""
    files = {
        "p.a": "from p import b\n",
        "p.b": "from typing import TYPE_CHECKING\nif TYPE_CHECKING:\n    from p.a import X\n",
        "p.c": "def f():\n    from p.d import y\n",
        "p.d": "import importlib\nM = importlib.import_module('p.e')\n",
        "p.e": "import p.c\n",
        "p.f": "import p.a\nimport p.f\n",
    }
    modules = []
    for name, text in files.items():
        path = tmp_path / f"{name.replace('.', '_')}.py"
        path.write_text(text, encoding="utf-8")
        modules.append((name, path))
    assert import_cycles(module_graph(modules)) == [["p.a", "p.b"], ["p.c", "p.d", "p.e"]]
    graph = project_graph()
    assert "heli_common.domains" in graph["heli_sweep.graph_tasks"]
    graph["heli_common.domains"] = graph["heli_common.domains"] | {"heli_sweep.graph_tasks"}
    assert ["heli_common.domains", "heli_sweep.graph_tasks"] in import_cycles(graph)
