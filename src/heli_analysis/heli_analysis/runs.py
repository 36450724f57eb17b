"""Load one recorded run (a rosbag2 directory) into step-aligned arrays, with its scenario metadata.

Topics (:mod:`heli_common.topics`): measurement, plant truth, command, estimate, tracking and shadow
estimates ``/heli/shadow/<name>/estimate``; fields are the heli_msgs fields plus ``header.stamp_s``,
``step`` and ``log_time_ns`` (:func:`heli_common.bags.read_bag`).

Alignment: the run's steps are those present in all of measurement, command and tracking (a message of a
step seen twice keeps the last one). Optional topics (truth, estimate, shadows) are placed on those steps;
a step they lack is NaN (numeric fields) or '' (strings). Time is the measurement's header stamp (the
simulated t_k).

The bringup writes ``scenario.yaml`` next to ``metadata.yaml`` (keys include name, case, scheme, estimator,
ts_s, duration_s, seed). It is optional; without it the scheme is taken from Command.source and the
estimator from Estimate.estimator, and the case is unknown.
"""
from __future__ import annotations

import os
from collections import Counter
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np
import yaml

from heli_common import topics
from heli_common.bags import read_bag

SCENARIO_FILE = "scenario.yaml"
SCHEME_FEEDFORWARD_ESTIMATES = "feedforward_estimates"  # = heli_controller.core.controller names
SCHEME_INTEGRAL_RECONSTRUCTOR = "integral_reconstructor"
KNOWN_SCHEMES = (SCHEME_FEEDFORWARD_ESTIMATES, SCHEME_INTEGRAL_RECONSTRUCTOR)
SOURCE_PREFIX = "gpi_"
REQUIRED_TOPICS = (topics.MEASUREMENT, topics.COMMAND, topics.TRACKING)
SHADOW_SUFFIX = "/estimate"


class RunLoadError(ValueError):
    """A bag directory does not hold a usable run."""


@dataclass
class Run:
    """One run: aligned per-step arrays of every topic plus labels."""

    path: Path
    name: str
    case: int | None
    scheme: str | None
    estimator: str | None
    scenario: dict[str, Any]
    steps: np.ndarray
    t_s: np.ndarray
    measurement: dict[str, np.ndarray]
    command: dict[str, np.ndarray]
    tracking: dict[str, np.ndarray]
    truth: dict[str, np.ndarray] = field(default_factory=dict)
    estimate: dict[str, np.ndarray] = field(default_factory=dict)
    shadows: dict[str, dict[str, np.ndarray]] = field(default_factory=dict)

    @property
    def group(self) -> str:
        """Grouping label: ``scheme/estimator`` for the estimates scheme, ``scheme`` otherwise."""
        scheme = self.scheme or "unknown_scheme"
        if scheme == SCHEME_FEEDFORWARD_ESTIMATES:
            return f"{scheme}/{self.estimator or 'unknown_estimator'}"
        return scheme

    @property
    def ts_s(self) -> float:
        if "ts_s" in self.scenario:
            return float(self.scenario["ts_s"])
        return float(np.median(np.diff(self.t_s))) if self.t_s.size > 1 else float("nan")


def read_scenario(bag_dir: str | os.PathLike) -> dict[str, Any]:
    """The run's scenario.yaml as a dict ({} when absent)."""
    path = Path(bag_dir) / SCENARIO_FILE
    if not path.is_file():
        return {}
    data = yaml.safe_load(path.read_text(encoding="utf-8"))
    if data is None:
        return {}
    if not isinstance(data, dict):
        raise RunLoadError(f"{path}: expected a mapping at the top level")
    return data


def _lookup(scenario: dict[str, Any], key: str, nested: tuple[str, str]) -> Any:
    """scenario[key], else scenario[nested[0]][nested[1]]; a mapping value gives its 'name'."""
    value = scenario.get(key)
    if value is None and isinstance(scenario.get(nested[0]), dict):
        value = scenario[nested[0]].get(nested[1])
    if isinstance(value, dict):
        value = value.get("name")
    return value


def _most_common(values: np.ndarray | None) -> str | None:
    if values is None or len(values) == 0:
        return None
    value = Counter(str(v) for v in values).most_common(1)[0][0]
    return value or None


def _scheme_from_source(command: dict[str, np.ndarray]) -> str | None:
    source = _most_common(command.get("source"))
    if source is None:
        return None
    source = source[len(SOURCE_PREFIX):] if source.startswith(SOURCE_PREFIX) else source
    return source if source in KNOWN_SCHEMES else None


def _last_index_by_step(fields: dict[str, np.ndarray]) -> dict[int, int]:
    return {int(s): i for i, s in enumerate(fields["step"])}


def _place(fields: dict[str, np.ndarray], steps: np.ndarray) -> dict[str, np.ndarray]:
    """Fields of one topic placed on ``steps`` (NaN / '' where the topic lacks a step)."""
    index = _last_index_by_step(fields)
    rows = np.array([index.get(int(s), -1) for s in steps])
    present = rows >= 0
    out: dict[str, np.ndarray] = {}
    for name, values in fields.items():
        values = np.asarray(values)
        if values.dtype.kind in "fiub":
            column = np.full(steps.shape, np.nan)
        else:
            column = np.full(steps.shape, "", dtype=object)
        column[present] = values[rows[present]]
        out[name] = column
    return out


def _common_steps(data: dict[str, dict[str, np.ndarray]], bag_dir: Path) -> np.ndarray:
    missing = [t for t in REQUIRED_TOPICS if t not in data or "step" not in data[t]]
    if missing:
        raise RunLoadError(f"{bag_dir}: topic(s) {missing} missing (need {list(REQUIRED_TOPICS)})")
    common = set(int(s) for s in data[REQUIRED_TOPICS[0]]["step"])
    for topic in REQUIRED_TOPICS[1:]:
        common &= set(int(s) for s in data[topic]["step"])
    if not common:
        raise RunLoadError(f"{bag_dir}: no step is present in all of {list(REQUIRED_TOPICS)}")
    return np.array(sorted(common), dtype=np.int64)


def _shadow_name(topic: str) -> str | None:
    prefix = topics.SHADOW_PREFIX + "/"
    if topic.startswith(prefix) and topic.endswith(SHADOW_SUFFIX):
        return topic[len(prefix):-len(SHADOW_SUFFIX)]
    return None


def load_run(bag_dir: str | os.PathLike) -> Run:
    """Read one bag directory into a :class:`Run` (see the module docstring for alignment and labels)."""
    path = Path(bag_dir)
    if not path.is_dir():
        raise RunLoadError(f"{path}: not a bag directory")
    scenario = read_scenario(path)
    data = read_bag(path)
    steps = _common_steps(data, path)
    placed = {topic: _place(fields, steps) for topic, fields in data.items() if "step" in fields}
    measurement = placed[topics.MEASUREMENT]
    command = placed[topics.COMMAND]
    estimate = placed.get(topics.ESTIMATE, {})
    t_s = np.asarray(measurement.get("header.stamp_s", steps * float(scenario.get("ts_s", np.nan))), dtype=float)
    case = _lookup(scenario, "case", ("disturbance", "case"))
    return Run(
        path=path,
        name=str(scenario.get("name") or path.name),
        case=int(case) if case is not None else None,
        scheme=_lookup(scenario, "scheme", ("controller", "scheme")) or _scheme_from_source(data[topics.COMMAND]),
        estimator=_lookup(scenario, "estimator", ("estimator", "name")) or _most_common(estimate.get("estimator")),
        scenario=scenario,
        steps=steps,
        t_s=t_s,
        measurement=measurement,
        command=command,
        tracking=placed[topics.TRACKING],
        truth=placed.get(topics.PLANT_TRUTH, {}),
        estimate=estimate,
        shadows={name: placed[t] for t in placed if (name := _shadow_name(t)) is not None},
    )
