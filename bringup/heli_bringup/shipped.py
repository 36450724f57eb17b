"""The scenario files shipped with heli_bringup (``bringup/scenarios/*.yaml``), found by name."""

from __future__ import annotations

from pathlib import Path

from heli_common.resources import share_or_source


def shipped_scenario(name: str) -> Path:
    """A scenario shipped with heli_bringup by name (``case2_feedforward_cnn``): ``share/heli_bringup/scenarios``
    when installed, else the source tree's ``bringup/scenarios``."""
    return (
        share_or_source("heli_bringup", "scenarios", Path(__file__).resolve().parents[1] / "scenarios") / f"{name}.yaml"
    )
