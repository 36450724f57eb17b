"""The run record: everything one run produced, as one typed object with named per-topic column tables.

In the spirit of python-control's ``TimeResponseData``: a :class:`RunRecord` holds a :class:`Table` per
topic — ``measurement``, ``truth``, ``estimate``, ``command``, ``tracking`` and ``shadows`` (estimators run
in shadow, by name) — plus the run's scenario mapping. It is produced by the in-process simulation
(:mod:`heli_sim`) and by reading a bag (:meth:`RunRecord.from_bag`), and consumed by the metrics, the
report, replay and training, so nothing downstream knows where a run came from.

A :class:`Table` maps field names (those of :mod:`heli_common.signals` = the heli_msgs fields) to equally
long arrays. Tables read from a bag also carry ``header.stamp_s`` (simulated time) and ``log_time_ns``
(receive time); tables from the in-process loop carry ``t_s``. Time of a run: :attr:`RunRecord.t_s`.

Alignment (:meth:`RunRecord.aligned`): the run's steps are those present in all required tables (a step
seen twice keeps its last message); the other tables are placed on those steps, NaN (numbers) or ''
(strings) where they lack one.
"""

from __future__ import annotations

import dataclasses
import operator
import os
from collections import Counter
from collections.abc import Iterable, Iterator, Mapping, Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from heli_common import topics
from heli_common.schemes import SCHEMES

SCENARIO_FILE = "scenario.yaml"
REPLAY_KEY = "replay_of"
# Record field of RunRecord -> topic of the graph.
RECORD_TOPICS: dict[str, str] = {
    "measurement": topics.MEASUREMENT,
    "truth": topics.PLANT_TRUTH,
    "estimate": topics.ESTIMATE,
    "command": topics.COMMAND,
    "tracking": topics.TRACKING,
}
CLOSED_LOOP_REQUIRED = ("measurement", "command", "tracking")
REPLAY_REQUIRED = ("measurement", "truth")


class RunLoadError(ValueError):
    """A bag directory (or a set of tables) does not hold a usable run; the message names it."""


# Column types of the record fields by annotation (what ``np.asarray`` of a list of such values gives).
_COLUMN_DTYPES: dict[str, type] = {"float": np.float64, "int": np.int64, "bool": np.bool_}


@dataclass(frozen=True)
class Table:
    """Columns of one topic: ``field -> array``, all of one length (one row per message / step)."""

    columns: Mapping[str, np.ndarray]

    def __post_init__(self) -> None:
        lengths = {name: len(values) for name, values in self.columns.items()}
        if len(set(lengths.values())) > 1:
            raise ValueError(f"Table columns differ in length: {lengths}")

    @classmethod
    def from_records(cls, records: Sequence[Any], record_type: type | None = None) -> Table:
        """Columns of a list of :mod:`heli_common.signals` records (``record_type`` names the fields when
        the list may be empty)."""
        cls_ = record_type or (type(records[0]) if records else None)
        if cls_ is None:
            return cls({})
        if not records:  # empty columns, as np.asarray([]) gives them
            return cls({f.name: np.asarray([]) for f in dataclasses.fields(cls_)})
        columns = {}
        for f in dataclasses.fields(cls_):
            dtype = _COLUMN_DTYPES.get(f.type if isinstance(f.type, str) else getattr(f.type, "__name__", ""))
            fetch = operator.attrgetter(f.name)
            if dtype is None:  # strings and anything else: numpy infers the type, as for a list
                columns[f.name] = np.asarray([fetch(r) for r in records])
            else:  # one C-level pass over the records
                columns[f.name] = np.fromiter(map(fetch, records), dtype=dtype, count=len(records))
        return cls(columns)

    def __getitem__(self, name: str) -> np.ndarray:
        return self.columns[name]

    def __contains__(self, name: object) -> bool:
        return name in self.columns

    def __iter__(self) -> Iterator[str]:
        return iter(self.columns)

    def __len__(self) -> int:
        return len(next(iter(self.columns.values()))) if self.columns else 0

    def get(self, name: str, default: Any = None) -> Any:
        return self.columns.get(name, default)

    def keys(self) -> Iterable[str]:
        return self.columns.keys()

    def items(self) -> Iterable[tuple[str, np.ndarray]]:
        return self.columns.items()

    @property
    def steps(self) -> np.ndarray:
        return np.asarray(self.columns["step"], dtype=np.int64)

    def to_dict(self) -> dict[str, np.ndarray]:
        return dict(self.columns)

    def records(self, record_type: type, ts_s: float) -> Iterator[Any]:
        """The rows as ``record_type`` records (time k·Ts exactly, as the nodes compute it from the step)."""
        names = [f.name for f in dataclasses.fields(record_type) if f.name not in ("step", "t_s")]
        steps = self.steps
        for i in range(len(steps)):
            step = int(steps[i])
            yield record_type(step=step, t_s=step * ts_s, **{n: _scalar(self.columns[n][i]) for n in names})

    def on_steps(self, steps: np.ndarray) -> Table:
        """This table placed on ``steps`` (the last row of a repeated step wins; NaN / '' where missing)."""
        index = {int(s): i for i, s in enumerate(self.steps)}
        rows = np.array([index.get(int(s), -1) for s in steps], dtype=np.int64)
        present = rows >= 0
        out: dict[str, np.ndarray] = {}
        for name, values in self.columns.items():
            values = np.asarray(values)
            column = (
                np.full(steps.shape, np.nan) if values.dtype.kind in "fiub" else np.full(steps.shape, "", dtype=object)
            )
            column[present] = values[rows[present]]
            out[name] = column
        return Table(out)


def _scalar(value: Any) -> Any:
    if isinstance(value, np.generic):
        return value.item()
    return value


def shadow_name(topic: str) -> str | None:
    """``name`` of a shadow estimate topic ``/heli/shadow/<name>/estimate``, else None."""
    prefix, suffix = topics.SHADOW_PREFIX + "/", "/estimate"
    if topic.startswith(prefix) and topic.endswith(suffix):
        return topic[len(prefix) : -len(suffix)]
    return None


def _lookup(scenario: Mapping[str, Any], key: str, *nested: tuple[str, str]) -> Any:
    """scenario[key], else the first scenario[a][b] present of ``nested``; a mapping value gives its 'name'."""
    value = scenario.get(key)
    for outer, inner in nested:
        if value is not None:
            break
        if isinstance(scenario.get(outer), Mapping):
            value = scenario[outer].get(inner)
    if isinstance(value, Mapping):
        value = value.get("name")
    return value


def _most_common(values: np.ndarray | None) -> str | None:
    if values is None or len(values) == 0:
        return None
    return Counter(str(v) for v in values).most_common(1)[0][0] or None


@dataclass
class RunRecord:
    """Everything one run produced (module docstring)."""

    measurement: Table
    truth: Table | None = None
    estimate: Table | None = None
    command: Table | None = None
    tracking: Table | None = None
    shadows: dict[str, Table] = field(default_factory=dict)
    scenario: dict[str, Any] = field(default_factory=dict)
    path: Path | None = None

    # ------------------------------------------------------------------------------------ building
    @classmethod
    def from_topics(
        cls,
        data: Mapping[str, Mapping[str, np.ndarray]],
        scenario: Mapping[str, Any] | None = None,
        path: Path | None = None,
    ) -> RunRecord:
        """From ``{topic: {field: array}}`` (e.g. :func:`heli_common.bags.read_bag`); unknown topics such as
        ``/clock`` are not part of the record."""
        if topics.MEASUREMENT not in data:
            raise RunLoadError(f"{path or 'run'}: topic {topics.MEASUREMENT} missing")
        tables = {name: Table(dict(data[topic])) for name, topic in RECORD_TOPICS.items() if topic in data}
        shadows = {name: Table(dict(cols)) for topic, cols in data.items() if (name := shadow_name(topic))}
        return cls(shadows=shadows, scenario=dict(scenario or {}), path=path, **tables)

    @classmethod
    def from_bag(cls, bag_dir: str | os.PathLike, topic_names: Iterable[str] | None = None) -> RunRecord:
        """Read a bag directory (all of its messages, unaligned); the scenario comes from the bag's
        ``scenario.yaml``. Needs nothing but the bag."""
        from heli_common.bags import read_bag

        path = Path(bag_dir)
        if not path.is_dir():
            raise RunLoadError(f"{path}: not a bag directory")
        return cls.from_topics(read_bag(path, topic_names), read_scenario(path), path)

    def to_topics(self) -> dict[str, dict[str, np.ndarray]]:
        """``{topic: {field: array}}``, the inverse of :meth:`from_topics` (e.g. to compare with a bag)."""
        return {topic: table.to_dict() for topic, table in self.tables().items()}

    def tables(self) -> dict[str, Table]:
        """Every table present, by the topic it is published on (shadows included)."""
        out = {topic: getattr(self, name) for name, topic in RECORD_TOPICS.items() if getattr(self, name) is not None}
        out.update({topics.shadow_estimate_topic(name): table for name, table in self.shadows.items()})
        return out

    def aligned(self, required: Sequence[str] = CLOSED_LOOP_REQUIRED) -> RunRecord:
        """The record on the steps present in every ``required`` table (module docstring)."""
        where = self.path or self.name
        missing = [name for name in required if getattr(self, name) is None or "step" not in getattr(self, name)]
        if missing:
            raise RunLoadError(
                f"{where}: topic(s) {[RECORD_TOPICS[n] for n in missing]} missing "
                f"(need {[RECORD_TOPICS[n] for n in required]})"
            )
        common = {int(s) for s in getattr(self, required[0]).steps}
        for name in required[1:]:
            common &= {int(s) for s in getattr(self, name).steps}
        if not common:
            raise RunLoadError(f"{where}: no step is present in all of {[RECORD_TOPICS[n] for n in required]}")
        steps = np.array(sorted(common), dtype=np.int64)

        def place(table: Table | None) -> Table | None:
            return None if table is None or "step" not in table else table.on_steps(steps)

        return dataclasses.replace(
            self,
            measurement=self.measurement.on_steps(steps),
            truth=place(self.truth),
            estimate=place(self.estimate),
            command=place(self.command),
            tracking=place(self.tracking),
            shadows={n: t.on_steps(steps) for n, t in self.shadows.items() if "step" in t},
        )

    # ------------------------------------------------------------------------------------ labels
    @property
    def steps(self) -> np.ndarray:
        return self.measurement.steps

    @property
    def t_s(self) -> np.ndarray:
        """Simulated time t_k of each measurement: its header stamp (bag) or ``t_s`` (in-process)."""
        for name in ("t_s", "header.stamp_s"):
            if name in self.measurement:
                return np.asarray(self.measurement[name], dtype=float)
        return self.steps * float(self.scenario.get("ts_s", np.nan))

    @property
    def name(self) -> str:
        return str(self.scenario.get("name") or (self.path.name if self.path is not None else "run"))

    @property
    def case(self) -> int | None:
        case = _lookup(self.scenario, "case", ("plant", "disturbance_case"), ("disturbance", "case"))
        return int(case) if case is not None else None

    @property
    def scheme(self) -> str | None:
        scheme = _lookup(self.scenario, "scheme", ("controller", "scheme"))  # the legacy controller form
        if scheme:
            return str(scheme)
        named = _lookup(self.scenario, "controller")  # controller: {name: ...} or controller: NAME
        if named in SCHEMES:
            return str(named)
        source = _most_common(self.command.get("source")) if self.command is not None else None
        return source if source in SCHEMES else None

    @property
    def estimator(self) -> str | None:
        name = _lookup(self.scenario, "estimator", ("estimator", "name"))
        if name:
            return str(name)
        return _most_common(self.estimate.get("estimator")) if self.estimate is not None else None

    @property
    def replay_of(self) -> str | None:
        """Source bag of a replay bag (scenario key ``replay_of``), None for a closed-loop run."""
        value = self.scenario.get(REPLAY_KEY)
        return str(value) if value else None

    @property
    def ts_s(self) -> float:
        if "ts_s" in self.scenario:
            return float(self.scenario["ts_s"])
        t = self.t_s
        return float(np.median(np.diff(t))) if t.size > 1 else float("nan")


def read_scenario(bag_dir: str | os.PathLike) -> dict[str, Any]:
    """A bag's ``scenario.yaml`` as a mapping ({} when absent)."""
    import yaml

    path = Path(bag_dir) / SCENARIO_FILE
    if not path.is_file():
        return {}
    data = yaml.safe_load(path.read_text(encoding="utf-8"))
    if data is None:
        return {}
    if not isinstance(data, dict):
        raise RunLoadError(f"{path}: expected a mapping at the top level")
    return data
