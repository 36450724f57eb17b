"""The in-process work of a sweep, as plain functions of plain payloads (picklable; what a local process pool or a
Dask worker runs): a batch of runs on the batched engine (:func:`run_batch_task`), one run with the scalar
in-process loop (:func:`run_inprocess_task`). Each returns result dicts (metrics, status, error, …); the runner
turns them into table rows (:func:`heli_sweep.directory.make_row`). Also what every task kind shares: a
point's scenario parsed (:func:`parse_point`) and a run record's metrics (:func:`record_metrics`, which the
graph runs of :mod:`heli_sweep.graph_tasks` use on their bags).
"""

from __future__ import annotations

import os
import socket
import time
import traceback
from collections.abc import Mapping
from typing import Any

THREAD_VARIABLES = ("OPENBLAS_NUM_THREADS", "OMP_NUM_THREADS", "MKL_NUM_THREADS")


def limit_threads() -> None:
    """One BLAS thread per worker process (set before numpy is imported in a fresh process)."""
    for name in THREAD_VARIABLES:
        os.environ.setdefault(name, "1")


def host() -> str:
    """This machine's name (a row's ``host``)."""
    return socket.gethostname()


def error_text(exc: BaseException) -> str:
    """An exception as a row's error text: its type and message."""
    return f"{type(exc).__name__}: {exc}"


def parse_point(scenario: Mapping[str, Any]) -> Any:
    """A point's resolved scenario (a task payload's), validated into a :class:`heli_sim.scenario.Scenario`."""
    import copy

    from heli_sim.scenario import parse_scenario
    from heli_sweep.spec import canonical

    return parse_scenario(
        copy.deepcopy(dict(scenario)), where=str(scenario.get("name", "point")), source_text=canonical(scenario)
    )


def record_metrics(record: Any, config: Any, settings: Any, truth: Any = None) -> dict[str, float]:
    """The metrics of a whole run record (in-process or from a bag), by the batched engine's accumulator. The
    loop's velocities: the estimate (paper's scheme) or the integral reconstructor's, replayed on the
    measurements exactly as the controller computed them (comparison scheme). The velocity errors are against
    ``truth`` when given (the offline reference of a bag without plant truth), else the record's truth."""
    from heli_common.schemes import SCHEME_INTEGRAL_RECONSTRUCTOR
    from heli_estimator.core.registry import make_estimator
    from heli_sim.batched_metrics import LOOP_SOURCE, metrics_from_arrays
    from heli_sim.closed_loop import replay_estimator

    loop: Mapping[str, Any] | None = record.estimate
    if config.controller is not None and config.controller.scheme == SCHEME_INTEGRAL_RECONSTRUCTOR:
        rec = make_estimator(
            "reconstructor",
            ts_s=config.ts_s,
            params=config.nominal.params,
            options={
                "theta_dot0_rad_s": config.controller.theta_dot0_rad_s,
                "psi_dot0_rad_s": config.controller.psi_dot0_rad_s,
            },
        )
        table = replay_estimator(rec, record, config.ts_s)
        loop = {k: table[k] for k in ("theta_dot_rad_s", "psi_dot_rad_s")}
    estimates: dict[str, Any] = {LOOP_SOURCE: loop}
    estimates.update(dict(record.shadows))
    against = record.truth if truth is None else truth
    return metrics_from_arrays(config.ts_s, record.tracking, record.command, against, estimates, settings)


def trajectory_columns(record: Any) -> dict[str, Any]:
    """A run record as one wide table: ``<table>.<field>`` columns (``shadow.<name>.<field>`` for shadows)."""
    out: dict[str, Any] = {}
    for name in ("measurement", "truth", "estimate", "command", "tracking"):
        table = getattr(record, name)
        if table is not None:
            out.update({f"{name}.{k}": v for k, v in table.items()})
    for shadow, table in record.shadows.items():
        out.update({f"shadow.{shadow}.{k}": v for k, v in table.items()})
    return out


def run_batch_task(payload: Mapping[str, Any]) -> list[dict[str, Any]]:
    """A batch of runs on the batched engine (one :func:`heli_sim.batched.run_batch`); a batch that cannot be
    built (or crashes) gives every run an error result."""
    limit_threads()
    from heli_sim.batched import run_batch
    from heli_sim.batched_metrics import MetricOptions

    points = payload["points"]
    settings = MetricOptions(**payload.get("metrics", {}))
    t0 = time.perf_counter()
    try:
        configs = [parse_point(p["scenario"]).config for p in points]
        results = run_batch(
            configs,
            trajectories=[bool(p.get("trajectory")) for p in points],
            settings=settings,
            exact_learned=bool(payload.get("exact_learned", False)),
        )
    except Exception as exc:  # a task reports every failure as rows, never crashes the sweep
        message = error_text(exc)
        wall = time.perf_counter() - t0
        return [
            {
                "run_id": p["run_id"],
                "status": "failed",
                "error": message,
                "wall_s": wall / len(points),
                "batch_size": len(points),
                "host": host(),
                "traceback": traceback.format_exc(limit=6),
            }
            for p in points
        ]
    out = []
    for p, r in zip(points, results, strict=True):
        out.append(
            {
                "run_id": p["run_id"],
                "status": "ok" if r.ok else "failed",
                "error": r.error or "",
                "failed_step": r.failed_step,
                "steps_run": r.steps_run,
                "metrics": r.metrics,
                "wall_s": r.batch_wall_s / r.batch_size,
                "batch_size": r.batch_size,
                "host": host(),
                "trajectory": trajectory_columns(r.record) if r.record is not None else None,
            }
        )
    return out


def run_inprocess_task(payload: Mapping[str, Any]) -> list[dict[str, Any]]:
    """One run with the scalar in-process loop (what the batched engine does not support)."""
    limit_threads()
    from heli_sim.batched_metrics import MetricOptions
    from heli_sim.scenario_run import run_inprocess

    point = payload["point"]
    t0 = time.perf_counter()
    try:
        scenario = parse_point(point["scenario"])
        record = run_inprocess(scenario.config, scenario.mapping())
        metrics = record_metrics(record, scenario.config, MetricOptions(**payload.get("metrics", {})))
    except Exception as exc:
        return [
            {
                "run_id": point["run_id"],
                "status": "failed",
                "error": error_text(exc),
                "wall_s": time.perf_counter() - t0,
                "batch_size": 1,
                "host": host(),
            }
        ]
    return [
        {
            "run_id": point["run_id"],
            "status": "ok",
            "error": "",
            "steps_run": len(record.measurement),
            "metrics": metrics,
            "wall_s": time.perf_counter() - t0,
            "batch_size": 1,
            "host": host(),
            "trajectory": trajectory_columns(record) if point.get("trajectory") else None,
        }
    ]
