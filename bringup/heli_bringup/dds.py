"""The DDS settings a run's node processes (and the supervisor's own participant) get: heli-sil's Fast DDS
profile (``config/fastdds_profiles.xml``, two protocol timings — the reliable writers' heartbeat period,
docs/decisions.md#dds-heartbeat, and the participants' announcement period, docs/decisions.md#start-up — see
the file), passed as ``FASTRTPS_DEFAULT_PROFILES_FILE`` unless the user set that variable (then theirs is used
unchanged)."""

from __future__ import annotations

from collections.abc import Mapping
from pathlib import Path

from heli_common.resources import share_or_source

PROFILES_ENV = "FASTRTPS_DEFAULT_PROFILES_FILE"
PROFILES_FILE = "fastdds_profiles.xml"


def profiles_path() -> Path:
    """The installed profile (``share/heli_bringup/config``), else the source tree's."""
    return share_or_source("heli_bringup", "config", Path(__file__).resolve().parents[1] / "config") / PROFILES_FILE


def dds_environment(env: Mapping[str, str]) -> dict[str, str]:
    """``env`` plus heli-sil's Fast DDS profile, unless ``env`` names a profiles file already."""
    out = dict(env)
    if not out.get(PROFILES_ENV):
        out[PROFILES_ENV] = str(profiles_path())
    return out
