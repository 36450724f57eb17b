"""Where the scenario files shipped with heli_bringup are (``bringup/scenarios/*.yaml``): the entry point
``heli_bringup`` of the group ``heli_sil.scenarios`` (``bringup/setup.py``), through which
:mod:`heli_sim.shipped` finds them by name."""

from __future__ import annotations

from pathlib import Path

from heli_common.resources import share_or_source


def shipped_dir() -> Path:
    """``share/heli_bringup/scenarios`` when installed, else the source tree's ``bringup/scenarios``."""
    return share_or_source("heli_bringup", "scenarios", Path(__file__).resolve().parents[1] / "scenarios")
