"""Recorded runs for the analysis: bags read into step-aligned :class:`heli_common.record.RunRecord` objects,
and the labels the report groups and names them by.

Reading, alignment and the run's labels (name, case, scheme, estimator, replay source) are
:mod:`heli_common.record`'s. A closed-loop bag is aligned on the steps present in measurement, command and
tracking; a replay bag (``heli_bringup.replay``: scenario key ``replay_of``; measurement, plant truth and
estimates, no command or tracking) on the steps present in measurement and plant truth.
"""

from __future__ import annotations

import os
from collections.abc import Sequence
from pathlib import Path

from heli_common.record import CLOSED_LOOP_REQUIRED, REPLAY_KEY, REPLAY_REQUIRED, RunRecord, read_scenario
from heli_common.schemes import SCHEME_FEEDFORWARD_ESTIMATES


def load_run(bag_dir: str | os.PathLike) -> RunRecord:
    """One closed-loop bag directory, on the steps present in measurement, command and tracking."""
    return RunRecord.from_bag(bag_dir).aligned(CLOSED_LOOP_REQUIRED)


def load_replay(bag_dir: str | os.PathLike) -> RunRecord:
    """One replay bag, on the steps present in measurement and plant truth (``command`` and ``tracking`` are
    None); the replay of a rig's bag, which holds no plant truth (docs/plant.md), on the measurement's. Case,
    scheme and name are those of the replayed run (its scenario is copied into the replay's); ``estimator``
    is the estimator on /heli/estimate."""
    record = RunRecord.from_bag(bag_dir)
    return record.aligned(REPLAY_REQUIRED if record.truth is not None else REPLAY_REQUIRED[:1])


def run_group(record: RunRecord) -> str:
    """Grouping label of the report: ``scheme/estimator`` for the feedforward-with-estimates scheme, ``scheme``
    otherwise."""
    scheme = record.scheme or "unknown_scheme"
    if scheme == SCHEME_FEEDFORWARD_ESTIMATES:
        return f"{scheme}/{record.estimator or 'unknown_estimator'}"
    return scheme


def bag_label(path: str | os.PathLike) -> str:
    """Short name of a bag directory: its own name, or its parent's for the bringup layout ``<run>/bag``."""
    path = Path(path)
    return path.parent.name if path.name == "bag" and path.parent.name else path.name


def split_replays(bag_dirs: Sequence[str | os.PathLike]) -> tuple[list[Path], list[Path]]:
    """(closed-loop bags, replay bags): a bag whose scenario has ``replay_of`` is a replay."""
    runs: list[Path] = []
    replays: list[Path] = []
    for d in bag_dirs:
        (replays if read_scenario(d).get(REPLAY_KEY) else runs).append(Path(d))
    return runs, replays
