"""Helpers for graph tests: run a shipped scenario (with overrides) through the bringup into tmp_path, and
check what it recorded."""

from __future__ import annotations

from pathlib import Path
from typing import Any

import numpy as np
from rosbags.highlevel import AnyReader

from heli_bringup.supervisor import RunResult, run_scenario
from heli_common import topics
from heli_sim.scenario import Scenario, load_scenario

SCENARIO_DIR = Path(__file__).resolve().parents[1] / "bringup" / "scenarios"


def scenario(name: str, **overrides: Any) -> Scenario:
    return load_scenario(SCENARIO_DIR / f"{name}.yaml", overrides)


def run(s: Scenario, tmp_path: Path, label: str = "run") -> RunResult:
    return run_scenario(s, tmp_path / label, echo=False)


def max_abs_diff(a: Any, b: Any) -> float:
    a, b = np.asarray(a, dtype=float), np.asarray(b, dtype=float)
    assert a.shape == b.shape, (a.shape, b.shape)
    return float(np.max(np.abs(a - b))) if a.size else 0.0


def assert_readable(bag: Path) -> dict[str, int]:
    """Open the bag with rosbags alone, deserialize every message; return the message count per per-step topic
    (the event topics, ``/parameter_events`` and the safety topics, are deserialized too but not counted: they
    have no fixed number per run)."""
    with AnyReader([bag]) as reader:
        counts = {c.topic: c.msgcount for c in reader.connections if c.topic not in topics.EVENT_TOPICS}
        for conn, _, raw in reader.messages():
            reader.deserialize(raw, conn.msgtype)
    return counts
