"""Scenario files shipped by installed packages, found by name: what every verb and the Python API accept
where they take a scenario file (``heli-sil run case2_feedforward_cnn``).

A package ships scenarios by declaring an entry point of the group :data:`SCENARIOS_GROUP`
(``heli_sil.scenarios``) whose object is a function returning its scenario directory; heli_bringup declares
its ``bringup/scenarios`` (``heli_bringup.shipped:shipped_dir``), and a user's package may add its own. So the
layers that look scenarios up (the sweeps, the API) never import the package that holds them
(docs/decisions.md#the-sweeps-graph-backend-is-an-entry-point).
"""

from __future__ import annotations

import os
from collections.abc import Callable
from functools import cache
from importlib import metadata
from pathlib import Path

from heli_sim.scenario import ScenarioError

SCENARIOS_GROUP = "heli_sil.scenarios"  # entry points: a package name -> a function returning its scenario dir


@cache
def scenario_dirs() -> tuple[Path, ...]:
    """The scenario directories of the installed packages (entry points of :data:`SCENARIOS_GROUP`), in name
    order; a point that fails to load is an error naming it."""
    dirs = []
    for point in sorted(metadata.entry_points(group=SCENARIOS_GROUP), key=lambda p: p.name):
        try:
            provider: Callable[[], Path] = point.load()
        except (ImportError, AttributeError) as exc:
            raise ScenarioError(f"scenario entry point {point.name!r} ({point.value}) failed to load: {exc}") from exc
        dirs.append(Path(provider()))
    return tuple(dirs)


def shipped_scenario(name: str) -> Path:
    """A shipped scenario by name (``case2_feedforward_cnn``): the first package directory that has
    ``<name>.yaml`` (the first directory's path when none has it, so that reading it names the file)."""
    dirs = scenario_dirs()
    for directory in dirs:
        path = directory / f"{name}.yaml"
        if path.is_file():
            return path
    if not dirs:
        raise ScenarioError(f"no shipped scenarios: no entry point of group {SCENARIOS_GROUP!r} (make setup)")
    return dirs[0] / f"{name}.yaml"


def shipped_names() -> list[str]:
    """The names of the shipped scenarios, sorted."""
    return sorted({path.stem for directory in scenario_dirs() for path in directory.glob("*.yaml")})


def scenario_source(source: str | os.PathLike[str], base_dir: Path | None = None) -> Path:
    """The file a scenario argument stands for: the file itself if it exists (a relative path taken from
    ``base_dir`` when given, as a sweep file's ``base``); else, for a bare name without a directory
    (``case2_feedforward_cnn``, or with ``.yaml``), the shipped scenario of that name. A path with a directory
    part is returned as given (reading it names it); a bare name that is neither raises :class:`ScenarioError`
    in one line listing the shipped names."""
    given = Path(source)
    path = base_dir / given if base_dir is not None and not given.is_absolute() else given
    if path.exists() or given.parent != Path("."):
        return path
    shipped = shipped_scenario(given.stem if given.suffix == ".yaml" else given.name)
    if shipped.is_file():
        return shipped
    raise ScenarioError(
        f"scenario {source}: neither a file nor a shipped scenario; shipped: {', '.join(shipped_names())}"
    )
