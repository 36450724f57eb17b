"""The results table of a sweep directory: one row per finished run, crash-safe and without duplicates.

Rows arrive in parts: every finished task (a batch of runs, one graph run) is written as its own Parquet
file ``results/part-<time>-<pid>-<n>.parquet``, atomically (written beside, then renamed), before the sweep
moves on; a crash or Ctrl-C loses at most the tasks still running. :meth:`ResultsTable.compact` merges the
parts into ``results.parquet`` (atomically, then deletes the merged parts) at the end of a sweep.
:meth:`ResultsTable.rows` reads ``results.parquet`` and every part and keeps ONE row per ``run_id``, the
latest by ``finished_at`` (a row of a part that was merged but not yet deleted, or a failed run that was
re-run, appears once). ``results.csv`` is an export of the same rows. A sweep axis is the column
``axis.<name>`` (:func:`column`, :func:`label`).
"""

from __future__ import annotations

import os
from collections.abc import Callable, Iterable, Mapping, Sequence
from datetime import UTC, datetime
from itertools import count
from pathlib import Path
from typing import Any

import pyarrow as pa
import pyarrow.csv as pacsv
import pyarrow.parquet as pq

from heli_common.execution import STATUS_OK

RESULTS_FILE = "results.parquet"
CSV_FILE = "results.csv"
PARTS_DIR = "results"
KEY = "run_id"
STAMP = "finished_at"
AXIS_PREFIX = "axis."  # the column of a sweep axis: axis.<name>

_sequence = count()


def now_utc() -> str:
    return datetime.now(UTC).isoformat(timespec="microseconds")


def _column_type(values: Sequence[Any]) -> pa.DataType:
    present = [v for v in values if v is not None]
    if not present:
        return pa.string()
    if all(isinstance(v, bool) for v in present):
        return pa.bool_()
    if all(isinstance(v, int) and not isinstance(v, bool) for v in present):
        return pa.int64()
    if all(isinstance(v, (int, float)) and not isinstance(v, bool) for v in present):
        return pa.float64()
    return pa.string()


def to_arrow(rows: Sequence[Mapping[str, Any]]) -> pa.Table:
    """Rows (dicts) as an Arrow table; a column's type is inferred from its values (mixed labels: strings)."""
    names: list[str] = []
    for row in rows:
        names += [k for k in row if k not in names]
    columns = {}
    for name in names:
        values = [row.get(name) for row in rows]
        kind = _column_type(values)
        if kind == pa.string():
            values = [None if v is None else (v if isinstance(v, str) else str(v)) for v in values]
        elif kind == pa.float64():
            values = [None if v is None else float(v) for v in values]
        columns[name] = pa.array(values, type=kind)
    return pa.table(columns)


def _replace_atomically(path: Path, write: Callable[[Path], object]) -> None:
    """``write(tmp)`` of a file beside ``path`` (``<name>.tmp``), then renamed into it: a reader sees the whole
    file or none; a failed write (a full disk) leaves nothing behind."""
    tmp = path.with_name(path.name + ".tmp")
    try:
        write(tmp)
        os.replace(tmp, path)
    except BaseException:
        tmp.unlink(missing_ok=True)
        raise


def write_atomically(table: pa.Table, path: Path) -> None:
    """A Parquet file, whole or not at all (:func:`_replace_atomically`)."""
    _replace_atomically(path, lambda tmp: pq.write_table(table, tmp))


def write_text_atomically(path: Path, text: str) -> None:
    """A text file (UTF-8), whole or not at all (:func:`_replace_atomically`): a sweep's or a tuning's files."""
    _replace_atomically(path, lambda tmp: tmp.write_text(text, encoding="utf-8"))


def column(name: str, rows: Sequence[Mapping[str, Any]]) -> str:
    """A report name as a table column: an axis (``axis.<name>``) or a derived column."""
    if rows and AXIS_PREFIX + name in rows[0]:
        return AXIS_PREFIX + name
    return name


def label(column: str) -> str:
    """A column's name as the report shows it (an axis without its prefix)."""
    return column.removeprefix(AXIS_PREFIX)


class ResultsTable:
    """The results of one sweep directory."""

    def __init__(self, directory: str | os.PathLike) -> None:
        self.directory = Path(directory)
        self.parts_dir = self.directory / PARTS_DIR
        self.path = self.directory / RESULTS_FILE

    def append(self, rows: Sequence[Mapping[str, Any]]) -> Path | None:
        """Write finished rows as one new part (atomically); returns its path."""
        if not rows:
            return None
        self.parts_dir.mkdir(parents=True, exist_ok=True)
        stamp = datetime.now(UTC).strftime("%Y%m%dT%H%M%S%f")
        path = self.parts_dir / f"part-{stamp}-{os.getpid()}-{next(_sequence)}.parquet"
        write_atomically(to_arrow([dict(r) for r in rows]), path)
        return path

    def part_files(self) -> list[Path]:
        return sorted(self.parts_dir.glob("part-*.parquet")) if self.parts_dir.is_dir() else []

    def _tables(self) -> list[pa.Table]:
        files = ([self.path] if self.path.is_file() else []) + self.part_files()
        return [pq.read_table(f) for f in files]

    def rows(self) -> list[dict[str, Any]]:
        """Every run once (the latest row of each ``run_id``), in the order of first appearance."""
        latest: dict[str, dict[str, Any]] = {}
        order: list[str] = []
        for table in self._tables():
            for row in table.to_pylist():
                key = row[KEY]
                if key not in latest:
                    order.append(key)
                    latest[key] = row
                elif str(row.get(STAMP) or "") >= str(latest[key].get(STAMP) or ""):
                    latest[key] = row
        return [latest[k] for k in order]

    def finished(self, retry_failed: bool = False) -> set[str]:
        """Run ids with a row (``retry_failed``: with an ``ok`` row only)."""
        return {r[KEY] for r in self.rows() if not retry_failed or r.get("status") == STATUS_OK}

    def compact(self) -> int:
        """Merge ``results.parquet`` and the parts into ``results.parquet`` (one row per run), delete the
        merged parts; returns the number of rows."""
        parts = self.part_files()
        rows = self.rows()
        if not parts and self.path.is_file():
            return len(rows)
        if rows:
            write_atomically(to_arrow(rows), self.path)
        for part in parts:
            part.unlink(missing_ok=True)
        return len(rows)

    def export_csv(self, rows: Iterable[Mapping[str, Any]] | None = None, path: Path | None = None) -> Path:
        rows = list(self.rows() if rows is None else rows)
        target = path or self.directory / CSV_FILE
        tmp = target.with_suffix(".csv.tmp")
        if rows:
            pacsv.write_csv(to_arrow(rows), tmp)
        else:
            tmp.write_text("", encoding="utf-8")
        os.replace(tmp, target)
        return target
