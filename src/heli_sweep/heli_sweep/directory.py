"""A sweep directory: its file names, what is written before any run (the resolved sweep file, the plan), what
each run leaves (its row, :func:`make_row`, in the results table of :mod:`heli_sweep.table`; its trajectory)
and the rows of the current plan read back (:func:`load_rows`) — the runner, the report and the comparison
report all reach the directory through this module.

    DIR/sweep.yaml          the resolved sweep file (base scenario inlined, seeds, backend)
    DIR/plan.jsonl          one line per run of the plan: run id, pair id, labels, repeat, seed, scenario
    DIR/results.parquet     one row per finished run (and DIR/results/part-*.parquet while running)
    DIR/results.csv         the same rows as CSV
    DIR/trajectories/<run_id>.parquet   full trajectories where asked (batched / in-process runs)
    DIR/runs/<run_id>/      graph runs: scenario, bringup log and, where asked, the bag
    DIR/report/             the report (heli_sweep.report): report.md, summary.json, the figures

A row holds the run's ids and labels (``axis.<name>`` per axis), what its scenario decides (case, scheme,
estimator, method, sensors, friction, ...), how it ran (backend, status, error, wall time, host, domain id,
exit code, artifact) and its metrics.
"""

from __future__ import annotations

import json
from collections.abc import Mapping, Sequence
from pathlib import Path
from typing import Any

import yaml

from heli_common.execution import STATUS_FAILED
from heli_common.params import B_PSI_NMS_RAD, B_THETA_NMS_RAD
from heli_common.schemes import SCHEME_FEEDFORWARD_ESTIMATES, SCHEME_INTEGRAL_RECONSTRUCTOR
from heli_sweep.spec import Point, SweepError, SweepSpec, resolved_document
from heli_sweep.table import AXIS_PREFIX, ResultsTable, now_utc, write_atomically, write_text_atomically

SWEEP_FILE = "sweep.yaml"
PLAN_FILE = "plan.jsonl"
TRAJECTORY_DIR = "trajectories"
GRAPH_RUNS_DIR = "runs"
REPORT_DIR = "report"
REPORT_FILE = "report.md"
SUMMARY_FILE = "summary.json"
METHOD_IR = SCHEME_INTEGRAL_RECONSTRUCTOR


def check_directory(out: Path, backend: str) -> None:
    """Refuse to run ``backend`` into a directory that holds another backend's sweep (two tables in one)."""
    stored = out / SWEEP_FILE
    if not stored.is_file():
        return
    try:
        doc = yaml.safe_load(stored.read_text(encoding="utf-8")) or {}
    except yaml.YAMLError:
        return
    earlier = (doc.get("_resolved") or {}).get("backend")
    if earlier and earlier != backend:
        raise SweepError(
            f"sweep directory {out} holds a {earlier!r} sweep; run the {backend!r} backend into "
            f"another directory (--out), so that the two tables stay apart"
        )


def write_plan(out: Path, spec: SweepSpec, points: Sequence[Point], backend: str) -> None:
    """``sweep.yaml`` and ``plan.jsonl``, each written beside its place and renamed into it."""
    out.mkdir(parents=True, exist_ok=True)
    doc = resolved_document(spec, len(points))
    doc["_resolved"]["backend"] = backend
    write_text_atomically(out / SWEEP_FILE, yaml.safe_dump(doc, sort_keys=False))
    lines = [
        json.dumps(
            {
                "run_id": p.run_id,
                "pair_id": p.pair_id,
                "point": p.index,
                "labels": p.labels,
                "repeat": p.repeat,
                "seed": p.seed,
                "scenario": p.scenario,
            },
            default=str,
        )
        + "\n"
        for p in points
    ]
    write_text_atomically(out / PLAN_FILE, "".join(lines))


def read_plan(out: Path) -> list[dict[str, Any]]:
    """The plan's lines (empty when the directory has none)."""
    path = out / PLAN_FILE
    if not path.is_file():
        return []
    return [json.loads(line) for line in path.read_text(encoding="utf-8").splitlines() if line.strip()]


def write_trajectory(out: Path, run_id: str, columns: Mapping[str, Any]) -> str:
    """A run's trajectory columns as ``trajectories/<run_id>.parquet`` (atomically); returns its path."""
    import pyarrow as pa

    directory = out / TRAJECTORY_DIR
    directory.mkdir(parents=True, exist_ok=True)
    path = directory / f"{run_id}.parquet"
    write_atomically(
        pa.table(
            {
                k: list(v) if getattr(v, "dtype", None) is not None and v.dtype.kind in "OU" else v
                for k, v in columns.items()
            }
        ),
        path,
    )
    return str(path)


def load_rows(directory: Path) -> tuple[list[dict[str, Any]], dict[str, Any], int]:
    """The rows of the directory's current plan, the resolved sweep document, the number of planned runs."""
    plan = read_plan(directory)
    if not plan:
        raise FileNotFoundError(f"{directory}: no {PLAN_FILE} (not a sweep directory)")
    ids = {p["run_id"] for p in plan}
    rows = [r for r in ResultsTable(directory).rows() if r["run_id"] in ids]
    doc = (
        yaml.safe_load((directory / SWEEP_FILE).read_text(encoding="utf-8"))
        if (directory / SWEEP_FILE).is_file()
        else {}
    )
    return rows, doc or {}, len(plan)


def method_of(config: Any) -> str:
    """The control method of a run: the estimator in the paper's scheme, 'integral_reconstructor', or
    '<controller>+<estimator>' for any other controller (``pid+kalman``)."""
    control = config.controller_choice
    if control is None:
        return config.loop
    if control.name == SCHEME_FEEDFORWARD_ESTIMATES:
        return config.estimator.name if config.estimator is not None else "?"
    if control.name == METHOD_IR:
        return METHOD_IR
    return control.name + (f"+{config.estimator.name}" if config.estimator is not None else "")


def point_columns(spec: SweepSpec, point: Point) -> dict[str, Any]:
    """The columns a run's row has before it runs: ids, labels, and what its scenario decides."""
    s = point.parsed
    assert s is not None
    c = s.config
    params = c.plant.params
    cols: dict[str, Any] = {
        "run_id": point.run_id,
        "pair_id": point.pair_id,
        "sweep": spec.name,
        "point": point.index,
        "repeat": point.repeat,
        "seed": point.seed,
    }
    cols |= {AXIS_PREFIX + k: v for k, v in point.labels.items()}
    cols |= {
        "case": c.plant.disturbance_case,
        "scheme": c.controller_choice.name if c.controller_choice else "",
        "estimator": c.estimator.name if c.estimator else "",
        "method": method_of(c),
        "shadows": ",".join(x.name for x in c.shadows),
        "sensors": c.plant.config.sensors.preset,
        "actuators": c.plant.config.actuators.preset,
        "b_theta_nms_rad": params.b_theta_nms_rad,
        "b_psi_nms_rad": params.b_psi_nms_rad,
        "friction_scale_theta": params.b_theta_nms_rad / B_THETA_NMS_RAD,
        "friction_scale_psi": params.b_psi_nms_rad / B_PSI_NMS_RAD,
        "duration_s": s.duration_s,
        "ts_s": c.ts_s,
        "n_steps": c.n_steps,
    }
    return cols


def make_row(spec: SweepSpec, point: Point, result: Mapping[str, Any], backend: str) -> dict[str, Any]:
    """A run's row: its :func:`point_columns`, how it ran (``result`` of its task) and its metrics."""
    row = point_columns(spec, point)
    row |= {
        "backend": backend,
        "status": result.get("status", STATUS_FAILED),
        "error": result.get("error") or "",
        "failed_step": result.get("failed_step"),
        "steps_run": result.get("steps_run"),
        "wall_s": result.get("wall_s"),
        "batch_size": result.get("batch_size"),
        "host": result.get("host", ""),
        "domain_id": result.get("domain_id"),
        "exit_code": result.get("exit_code"),
        "artifact": result.get("artifact", ""),
        "finished_at": now_utc(),
    }
    if result.get("velocity_against"):  # a bag without plant truth: what its velocity errors are against
        row["velocity_against"] = str(result["velocity_against"])
    if result.get("excluded"):  # shadow estimators left out of a graph run (they could not start)
        row["excluded"] = json.dumps(result["excluded"], sort_keys=True)
    row |= dict(result.get("metrics") or {})
    return row
