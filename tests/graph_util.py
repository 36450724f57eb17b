"""Helpers for graph tests: run a shipped scenario (with overrides) through the bringup into tmp_path, and
check what it recorded."""

from __future__ import annotations

from pathlib import Path
from typing import Any

import numpy as np
from rosbags.highlevel import AnyReader

from heli_bringup.supervisor import Runner, RunResult, run_scenario
from heli_common import topics
from heli_sim.scenario import Scenario, load_scenario

SCENARIO_DIR = Path(__file__).resolve().parents[1] / "bringup" / "scenarios"
# Start-up waits for a run whose external node never comes, tried in turn: the wait can only name the missing
# node once the bringup's own nodes are up, which takes ~3-7 s here (more under load; 3 s was too short at load
# 2.9, 8 s at load 9 with two test workers).
EXTERNAL_MISSING_WAITS_S = (8.0, 30.0)
NODE_STILL_STARTING = "no ~/ready service yet"  # the supervisor's reason for a node it has not heard from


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


def run_without_the_external_node(path: Path, tmp_path: Path) -> RunResult:
    """The scenario file ``path`` (an external node's example, 2 s) run without that node, so that its start-up
    wait fails; with each of ``EXTERNAL_MISSING_WAITS_S`` in turn until no node of the bringup itself was still
    starting when the wait ended (a wait the machine's own start-up outlasted says nothing about the node)."""
    for wait_s in EXTERNAL_MISSING_WAITS_S:
        s = load_scenario(path, {"duration_s": 2.0, "timeouts": {"startup_s": wait_s}})
        result = Runner(s, tmp_path / f"run-{wait_s:g}s", echo=False).run()
        if NODE_STILL_STARTING not in result.failure:
            break
    return result
