"""The experiments of ``heli-sil identify`` from bags: ``/heli/measurement`` and ``/heli/command`` only (a rig
has no ``/heli/plant_truth``), checked before anything is fitted.

Per bag: the measurements sorted by step (a step recorded twice keeps its last message), the sample time
from the header stamps (t_k = k·Ts, uniform to 1 µs), the input of sample k the PWM applied over
[t_k, t_{k+1}) — ``Measurement(k + 1)``'s ``u_*_pwm``, the command after the rig's saturation and slew
limit (docs/decisions.md#timing-convention) — and the rotor-lag state at the first sample the PWM applied
before it (rotors at steady state; exact for the plant's bags, which start at rest with 0 %PWM). A gap in
the steps (messages lost) cuts the bag into separate experiments; pieces shorter than ``min_duration_s``
are left out. ``/heli/command`` tells how often the rig's limits changed the command (reported); the
commanded PWM is never the input.
"""

from __future__ import annotations

import math
import os
from collections.abc import Mapping
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

from heli_common.bags import read_bag
from heli_common.topics import COMMAND, MEASUREMENT
from heli_sim.grey_box import Experiment, IdentificationError

REQUIRED_TOPICS = (MEASUREMENT, COMMAND)
MEASUREMENT_FIELDS = ("step", "header.stamp_s", "theta_rad", "psi_rad", "u_theta_pwm", "u_psi_pwm")
COMMAND_FIELDS = ("step", "u_theta_pwm", "u_psi_pwm")
STAMP_TOLERANCE_S = 1e-6
DEFAULT_MIN_DURATION_S = 2.0


@dataclass(frozen=True)
class BagExperiments:
    """What one bag gives: its experiments (one unless steps are missing), its Ts, and how the rig's limits
    acted on the commands (fraction of the samples whose applied PWM differs from the command)."""

    path: Path
    experiments: tuple[Experiment, ...]
    ts_s: float
    n_samples: int
    limited_fraction: float
    dropped: int  # samples in pieces too short to use


def _fail(path: Path, message: str) -> IdentificationError:
    return IdentificationError(f"bag {path}: {message}")


def sample_time(path: Path, steps: np.ndarray, stamps: np.ndarray) -> float:
    """Ts from the header stamps: t_k = k·Ts for every measurement, to :data:`STAMP_TOLERANCE_S`."""
    if steps.size < 2:
        raise _fail(path, f"{MEASUREMENT} has {steps.size} message(s); identification needs a run")
    span = float(steps[-1] - steps[0])
    ts = round((float(stamps[-1]) - float(stamps[0])) / span, 9)  # stamps are whole nanoseconds
    if not (math.isfinite(ts) and ts > 0.0):
        raise _fail(path, f"{MEASUREMENT}'s header stamps do not increase with the step")
    off = np.abs(stamps - stamps[0] - (steps - steps[0]) * ts)
    if float(off.max()) > STAMP_TOLERANCE_S:
        k = int(steps[int(np.argmax(off))])
        raise _fail(
            path, f"{MEASUREMENT}'s stamps are not k·Ts (step {k} is {float(off.max()):.3g} s off Ts = {ts:g} s)"
        )
    return ts


def read_bag_experiments(
    bag_dir: str | os.PathLike[str], min_duration_s: float = DEFAULT_MIN_DURATION_S
) -> BagExperiments:
    """The experiments of one bag (:class:`IdentificationError`, one line, when it cannot give any)."""
    path = Path(bag_dir)
    if not path.is_dir():
        raise _fail(path, "not a bag directory")
    from rosbags.highlevel import AnyReaderError
    from rosbags.rosbag2 import ReaderError

    try:
        data = read_bag(path, REQUIRED_TOPICS)
    except (AnyReaderError, ReaderError, OSError, ValueError, KeyError) as exc:
        raise _fail(path, f"cannot be read: {str(exc).splitlines()[0] if str(exc) else type(exc).__name__}") from exc
    missing = [t for t in REQUIRED_TOPICS if t not in data]
    if missing:
        raise _fail(
            path, f"topic(s) {missing} missing (identify reads {list(REQUIRED_TOPICS)}; a rig has no plant truth)"
        )
    meas, cmd = data[MEASUREMENT], data[COMMAND]
    for topic, table, fields in ((MEASUREMENT, meas, MEASUREMENT_FIELDS), (COMMAND, cmd, COMMAND_FIELDS)):
        absent = [f for f in fields if f not in table]
        if absent:
            raise _fail(path, f"{topic} lacks field(s) {absent}")
    experiments, ts, n_samples, limited, dropped = experiments_from_tables(path.name, meas, cmd, min_duration_s, path)
    return BagExperiments(path, tuple(experiments), ts, n_samples, limited, dropped)


def experiments_from_tables(
    name: str,
    meas: Mapping[str, Any],
    cmd: Mapping[str, Any] | None,
    min_duration_s: float = DEFAULT_MIN_DURATION_S,
    path: Path | None = None,
) -> tuple[list[Experiment], float, int, float, int]:
    """The experiments of one recording's measurement (and command) columns — a bag's, or a run record's
    (``t_s`` in place of ``header.stamp_s``): (experiments, Ts, samples, fraction of commands the rig's
    limits changed, samples dropped in pieces too short)."""
    where = path if path is not None else Path(name)
    stamp_key = "header.stamp_s" if "header.stamp_s" in meas else "t_s"
    steps = np.asarray(meas["step"], dtype=np.int64)
    order = np.argsort(steps, kind="stable")
    steps_sorted = steps[order]
    keep = np.append(steps_sorted[1:] != steps_sorted[:-1], True)  # the last message of a repeated step
    idx = order[keep]
    steps = steps[idx]
    stamps = np.asarray(meas[stamp_key], dtype=float)[idx]
    theta = np.asarray(meas["theta_rad"], dtype=float)[idx]
    psi = np.asarray(meas["psi_rad"], dtype=float)[idx]
    applied = np.column_stack(
        [np.asarray(meas["u_theta_pwm"], dtype=float), np.asarray(meas["u_psi_pwm"], dtype=float)]
    )[idx]
    if not (np.all(np.isfinite(theta)) and np.all(np.isfinite(psi)) and np.all(np.isfinite(applied))):
        raise _fail(where, f"{MEASUREMENT} holds non-finite angles or PWM")
    ts = sample_time(where, steps, stamps)
    # Commands by step, against the PWM applied over the same period (the next measurement's).
    limited = float("nan")
    if cmd is not None:
        cmd_steps = np.asarray(cmd["step"], dtype=np.int64)
        cmd_u = np.column_stack(
            [np.asarray(cmd["u_theta_pwm"], dtype=float), np.asarray(cmd["u_psi_pwm"], dtype=float)]
        )
        pos = {int(s): i for i, s in enumerate(steps)}
        pairs = np.array([(i, pos[int(s) + 1]) for i, s in enumerate(cmd_steps) if int(s) + 1 in pos]).reshape(-1, 2)
        if pairs.size:
            diff = np.abs(cmd_u[pairs[:, 0]] - applied[pairs[:, 1]])
            limited = float(np.mean(np.any(diff > 1e-9, axis=1)))
    # Contiguous pieces of steps.
    cuts = np.flatnonzero(np.diff(steps) != 1) + 1
    experiments, dropped = [], 0
    min_samples = max(2, int(round(min_duration_s / ts)) + 1)
    for n, (a, b) in enumerate(zip(np.append(0, cuts), np.append(cuts, steps.size), strict=True)):
        if b - a < min_samples:
            dropped += int(b - a)
            continue
        u = np.vstack([applied[a + 1 : b], applied[b - 1 : b]])  # u[k]: applied over [t_k, t_{k+1})
        label = name if cuts.size == 0 else f"{name}#{n}"
        lag0 = (float(applied[a, 0]), float(applied[a, 1]))
        experiments.append(Experiment(label, theta[a:b].copy(), psi[a:b].copy(), u, ts, lag0))
    if not experiments:
        raise _fail(where, f"no run of consecutive steps is {min_duration_s:g} s long")
    return experiments, ts, int(steps.size), limited, dropped


def read_experiments(
    bags: list[str | os.PathLike[str]], ts_s: float | None = None, min_duration_s: float = DEFAULT_MIN_DURATION_S
) -> list[BagExperiments]:
    """Every bag's experiments; all of one Ts (``ts_s``, else the first bag's): a bag of another rig's sample
    time is an error naming it."""
    out: list[BagExperiments] = []
    for bag in bags:
        got = read_bag_experiments(bag, min_duration_s)
        ref = ts_s if ts_s is not None else (out[0].ts_s if out else None)
        if ref is not None and abs(got.ts_s - ref) > 1e-9 * ref:
            where = "--ts" if ts_s is not None else f"bag {out[0].path}"
            raise _fail(
                got.path,
                f"Ts = {got.ts_s:g} s, but {where} has {ref:g} s: the bags of one fit come from one rig at one Ts",
            )
        out.append(got)
    return out
