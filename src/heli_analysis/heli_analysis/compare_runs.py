"""The runs of a comparison (:mod:`heli_analysis.compare`): its sensor and actuator conditions, the estimator
roles (the oracle, the CNN, the integral-reconstructor scheme), one :class:`RunEntry` per run directory and their
loading from a comparison directory (``plan.json``, ``<run>/status.json``, ``<run>/bag``)."""

from __future__ import annotations

import json
from collections.abc import Mapping, Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from heli_common.execution import STATUS_OK
from heli_common.record import CLOSED_LOOP_REQUIRED, RunLoadError, RunRecord, read_scenario
from heli_common.schemes import SCHEME_INTEGRAL_RECONSTRUCTOR
from heli_common.sensing import actuator_config, sensor_config

PLAN_FILE = "plan.json"
STATUS_FILE = "status.json"
BAG_DIR = "bag"

ORACLE = "truth"
CNN = "cnn"
IR_SCHEME = SCHEME_INTEGRAL_RECONSTRUCTOR  # row key of the comparison scheme in the closed-loop cells
IR_LABEL = "integral-reconstructor scheme"
# Catalogue order (heli_estimator.core.registry) for a run directory without plan.json.
ESTIMATOR_ORDER = ("truth", "reconstructor", "cnn", "mlp", "dnn", "backward_difference", "levant", "kalman")

STATUS_INTERRUPTED = "interrupted"


# ---------------------------------------------------------------- conditions


@dataclass(frozen=True)
class Condition:
    """A sensor and actuator condition of the comparison, by preset (heli_common.sensing)."""

    name: str
    sensors: str
    actuators: str
    title: str

    def overrides(self) -> dict[str, Any]:
        """Scenario overrides that put a run in this condition."""
        return {"sensors": {"preset": self.sensors}, "actuators": {"preset": self.actuators}}


CONDITIONS: dict[str, Condition] = {
    c.name: c
    for c in (
        Condition("noise_free", "exact", "ideal", "noise-free (exact angles, ideal rotors: the paper's plant)"),
        Condition("realistic_sensors", "realistic", "ideal", "`realistic` sensors (Quanser encoders), ideal rotors"),
        Condition(
            "realistic_sensors_actuators",
            "realistic",
            "realistic",
            "`realistic` sensors and `realistic` actuators (20 ms rotor lag, 1000 %PWM/s slew limit)",
        ),
    )
}


def condition_of(scenario: Mapping[str, Any]) -> str:
    """The condition a run's scenario mapping is in: a name of :data:`CONDITIONS`, else
    ``sensors=<preset>,actuators=<preset>`` (``custom`` when fields override a preset)."""
    sensors = sensor_config(dict(scenario.get("sensors") or {}), where="sensors").preset
    actuators = actuator_config(dict(scenario.get("actuators") or {}), where="actuators").preset
    for c in CONDITIONS.values():
        if (c.sensors, c.actuators) == (sensors, actuators):
            return c.name
    return f"sensors={sensors},actuators={actuators}"


def condition_title(name: str) -> str:
    return CONDITIONS[name].title if name in CONDITIONS else name


def lag_pairs(conditions: Sequence[str]) -> list[tuple[str, str]]:
    """(without lag, with lag) pairs among ``conditions``: same sensor preset, ideal vs non-ideal actuators."""
    known = [CONDITIONS[c] for c in conditions if c in CONDITIONS]
    return [
        (a.name, b.name)
        for b in known
        if b.actuators != "ideal"
        for a in known
        if a.actuators == "ideal" and a.sensors == b.sensors
    ]


# ---------------------------------------------------------------- runs


@dataclass
class RunEntry:
    """One run directory of a comparison: its record (None when it is not usable), its status file and why it
    is not usable."""

    name: str
    path: Path | None = None
    record: RunRecord | None = None
    status: Mapping[str, Any] = field(default_factory=dict)
    problem: str = ""
    scenario: Mapping[str, Any] = field(default_factory=dict)

    @property
    def usable(self) -> bool:
        return self.record is not None and not self.problem

    @property
    def case(self) -> int | None:
        if self.record is not None and self.record.case is not None:
            return self.record.case
        case = self.status.get("case")
        if case is None:
            plant = self.scenario.get("plant")
            case = plant.get("disturbance_case") if isinstance(plant, Mapping) else None
        return int(case) if case is not None else None

    @property
    def steps_recorded(self) -> int:
        """Steps the run recorded: > 0 means its loop ran (a failure then happened during the run)."""
        if self.record is not None:
            return int(self.record.steps.size)
        value = self.status.get("steps_recorded", 0)
        return int(value) if isinstance(value, (int, float)) else 0

    @property
    def condition(self) -> str:
        if self.status.get("condition"):
            return str(self.status["condition"])
        return condition_of(self.scenario)


def expected_steps(scenario: Mapping[str, Any]) -> int | None:
    """N of a run from its scenario (duration_s / ts_s), None when the scenario does not say."""
    try:
        return int(round(float(scenario["duration_s"]) / float(scenario["ts_s"])))
    except (KeyError, TypeError, ValueError, ZeroDivisionError):
        return None


def entry_from_record(name: str, record: RunRecord, status: Mapping[str, Any] | None = None) -> RunEntry:
    """A run entry from a record already in memory (aligned here; incomplete when it holds fewer steps than its
    scenario's duration)."""
    status = dict(status or {})
    entry = RunEntry(name, record.path, None, status, "", dict(record.scenario))
    try:
        aligned = record.aligned(CLOSED_LOOP_REQUIRED)
    except RunLoadError as exc:
        entry.problem = str(exc)
        return entry
    entry.record = aligned
    n = expected_steps(record.scenario)
    if n is not None and aligned.steps.size < n:
        entry.problem = f"incomplete bag: {aligned.steps.size} of {n} steps"
    if status.get("status") not in (None, STATUS_OK):
        entry.problem = str(status.get("message") or status.get("status"))
    return entry


def load_run_dir(run_dir: Path) -> RunEntry:
    """One run directory: ``bag/`` (read only if its run did not fail) and ``status.json``."""
    status = _read_json(run_dir / STATUS_FILE)
    bag = run_dir / BAG_DIR
    scenario = read_scenario(bag) if bag.is_dir() else {}
    if not scenario and (run_dir / "scenario.yaml").is_file():
        scenario = read_scenario(run_dir)
    entry = RunEntry(run_dir.name, bag if bag.is_dir() else None, None, status, "", scenario)
    if status.get("status") not in (None, STATUS_OK):
        entry.problem = str(status.get("message") or status.get("status"))
        return entry
    if not (bag / "metadata.yaml").is_file():
        entry.problem = "no readable bag"
        return entry
    try:
        record = RunRecord.from_bag(bag)
    except (RunLoadError, OSError, ValueError, KeyError) as exc:
        entry.problem = f"bag not readable: {exc}"
        return entry
    return entry_from_record(run_dir.name, record, status)


def _read_json(path: Path) -> dict[str, Any]:
    if not path.is_file():
        return {}
    try:
        data = json.loads(path.read_text(encoding="utf-8"))
    except (OSError, ValueError):
        return {}
    return data if isinstance(data, dict) else {}


def load_compare_dir(runs_dir: str | Path) -> tuple[dict[str, Any], list[RunEntry]]:
    """``plan.json`` ({} when absent) and every run directory (a directory with ``bag/`` or ``status.json``)."""
    root = Path(runs_dir)
    if not root.is_dir():
        raise FileNotFoundError(f"{root}: not a directory")
    plan = _read_json(root / PLAN_FILE)
    entries = [
        load_run_dir(d)
        for d in sorted(root.iterdir())
        if d.is_dir() and ((d / BAG_DIR).is_dir() or (d / STATUS_FILE).is_file())
    ]
    return plan, entries
