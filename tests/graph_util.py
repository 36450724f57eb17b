"""Helpers for graph tests: run a shipped scenario (with overrides) through the bringup into tmp_path."""
from __future__ import annotations

from pathlib import Path

import numpy as np

from heli_bringup.launch import RunResult, run_scenario
from heli_bringup.scenario import Scenario, load_scenario

SCENARIO_DIR = Path(__file__).resolve().parents[1] / "bringup" / "scenarios"


def scenario(name: str, **overrides) -> Scenario:
    return load_scenario(SCENARIO_DIR / f"{name}.yaml", overrides)


def run(s: Scenario, tmp_path: Path, label: str = "run") -> RunResult:
    return run_scenario(s, tmp_path / label, echo=False)


def max_abs_diff(a, b) -> float:
    a, b = np.asarray(a, dtype=float), np.asarray(b, dtype=float)
    assert a.shape == b.shape, (a.shape, b.shape)
    return float(np.max(np.abs(a - b))) if a.size else 0.0
