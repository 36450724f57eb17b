"""Load one recorded run (a rosbag2 directory) into step-aligned arrays, with its scenario metadata.

Topics (:mod:`heli_common.topics`): measurement, plant truth, command, estimate, tracking and shadow
estimates ``/heli/shadow/<name>/estimate``; fields are the heli_msgs fields plus ``header.stamp_s``,
``step`` and ``log_time_ns`` (:func:`heli_common.bags.read_bag`).

Alignment: the run's steps are those present in all of measurement, command and tracking (a message of a
step seen twice keeps the last one). Optional topics (truth, estimate, shadows) are placed on those steps;
a step they lack is NaN (numeric fields) or '' (strings). Time is the measurement's header stamp (the
simulated t_k).

The bringup writes ``scenario.yaml`` next to ``metadata.yaml`` (keys include name, plant.disturbance_case,
controller.scheme, estimator.name, shadow_estimators, ts_s; flat ``case`` / ``scheme`` / ``estimator`` keys
are accepted too). It is optional; without it the scheme is taken from Command.source and the estimator from
Estimate.estimator, and the case is unknown.

Replay bags (``heli_bringup.replay``: scenario key ``replay_of``) hold only measurement, plant truth and
estimates — no command or tracking — and are read with :func:`load_replay`.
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
REPLAY_REQUIRED_TOPICS = (topics.MEASUREMENT, topics.PLANT_TRUTH)
REPLAY_KEY = "replay_of"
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
    def replay_of(self) -> str | None:
        """Source bag of a replay bag (scenario key ``replay_of``), None for a closed-loop run."""
        value = self.scenario.get(REPLAY_KEY)
        return str(value) if value else None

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


def is_replay_scenario(scenario: dict[str, Any]) -> bool:
    """True for the scenario of a replay bag (key ``replay_of``)."""
    return bool(scenario.get(REPLAY_KEY))


def _lookup(scenario: dict[str, Any], key: str, *nested: tuple[str, str]) -> Any:
    """scenario[key], else the first scenario[a][b] present of ``nested``; a mapping value gives its 'name'."""
    value = scenario.get(key)
    for outer, inner in nested:
        if value is not None:
            break
        if isinstance(scenario.get(outer), dict):
            value = scenario[outer].get(inner)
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


def _common_steps(data: dict[str, dict[str, np.ndarray]], bag_dir: Path,
                  required: tuple[str, ...] = REQUIRED_TOPICS) -> np.ndarray:
    missing = [t for t in required if t not in data or "step" not in data[t]]
    if missing:
        raise RunLoadError(f"{bag_dir}: topic(s) {missing} missing (need {list(required)})")
    common = set(int(s) for s in data[required[0]]["step"])
    for topic in required[1:]:
        common &= set(int(s) for s in data[topic]["step"])
    if not common:
        raise RunLoadError(f"{bag_dir}: no step is present in all of {list(required)}")
    return np.array(sorted(common), dtype=np.int64)


def _shadow_name(topic: str) -> str | None:
    prefix = topics.SHADOW_PREFIX + "/"
    if topic.startswith(prefix) and topic.endswith(SHADOW_SUFFIX):
        return topic[len(prefix):-len(SHADOW_SUFFIX)]
    return None


def _load(bag_dir: str | os.PathLike, required: tuple[str, ...]) -> Run:
    path = Path(bag_dir)
    if not path.is_dir():
        raise RunLoadError(f"{path}: not a bag directory")
    scenario = read_scenario(path)
    data = read_bag(path)
    steps = _common_steps(data, path, required)
    placed = {topic: _place(fields, steps) for topic, fields in data.items() if "step" in fields}
    measurement = placed[topics.MEASUREMENT]
    command = placed.get(topics.COMMAND, {})
    estimate = placed.get(topics.ESTIMATE, {})
    t_s = np.asarray(measurement.get("header.stamp_s", steps * float(scenario.get("ts_s", np.nan))), dtype=float)
    case = _lookup(scenario, "case", ("plant", "disturbance_case"), ("disturbance", "case"))
    return Run(
        path=path,
        name=str(scenario.get("name") or path.name),
        case=int(case) if case is not None else None,
        scheme=_lookup(scenario, "scheme", ("controller", "scheme")) or _scheme_from_source(command),
        estimator=_lookup(scenario, "estimator", ("estimator", "name")) or _most_common(estimate.get("estimator")),
        scenario=scenario,
        steps=steps,
        t_s=t_s,
        measurement=measurement,
        command=command,
        tracking=placed.get(topics.TRACKING, {}),
        truth=placed.get(topics.PLANT_TRUTH, {}),
        estimate=estimate,
        shadows={name: placed[t] for t in placed if (name := _shadow_name(t)) is not None},
    )


def load_run(bag_dir: str | os.PathLike) -> Run:
    """Read one closed-loop bag directory into a :class:`Run` (see the module docstring for alignment and
    labels)."""
    return _load(bag_dir, REQUIRED_TOPICS)


def load_replay(bag_dir: str | os.PathLike) -> Run:
    """Read one replay bag (measurement + plant truth + estimates, no command or tracking) into a :class:`Run`
    on the steps present in both measurement and plant truth; ``command`` and ``tracking`` are empty. Case,
    scheme and name are those of the replayed run (its scenario is copied into the replay's); ``estimator``
    is the estimator on /heli/estimate."""
    return _load(bag_dir, REPLAY_REQUIRED_TOPICS)
