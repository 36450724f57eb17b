"""The scenario files shipped with heli_bringup (``bringup/scenarios/*.yaml``), found by name: what every verb
and the Python API accept where they take a scenario file (``heli-sil run case2_feedforward_cnn``)."""

from __future__ import annotations

import os
from pathlib import Path

from heli_common.resources import share_or_source
from heli_sim.scenario import ScenarioError


def shipped_dir() -> Path:
    """``share/heli_bringup/scenarios`` when installed, else the source tree's ``bringup/scenarios``."""
    return share_or_source("heli_bringup", "scenarios", Path(__file__).resolve().parents[1] / "scenarios")


def shipped_scenario(name: str) -> Path:
    """A scenario shipped with heli_bringup by name (``case2_feedforward_cnn``)."""
    return shipped_dir() / f"{name}.yaml"


def shipped_names() -> list[str]:
    """The names of the shipped scenarios, sorted."""
    return sorted(path.stem for path in shipped_dir().glob("*.yaml"))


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
