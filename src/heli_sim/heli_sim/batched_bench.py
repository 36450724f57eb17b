"""``python -m heli_sim.batched_bench``: the batched engine beside the scalar in-process loop.

    python -m heli_sim.batched_bench [--runs 1000] [--duration 120] [--estimator cnn] [--jobs 2]
                                     [--batch 500] [--scalar-runs 2] [--json FILE]

Builds ``--runs`` CNN-scheme runs of case 2 (distinct seeds, friction scales in 0.7–1.3: a realistic sweep
batch), runs them with the batched engine in ``--jobs`` worker processes (batches of at most ``--batch``
runs, one BLAS thread each) and times it; runs ``--scalar-runs`` of the same runs with the scalar loop
(:func:`heli_sim.scenario_run.run_inprocess`) and extrapolates its time to ``--runs``. Prints run-steps per
second of both, the speed-up, and the peak resident memory of the workers (metrics only: no trajectories
are kept). ``--profile`` profiles one batch in this process instead (cProfile, top functions).
"""

from __future__ import annotations

import argparse
import cProfile
import json
import os
import pstats
import resource
import sys
import time
from concurrent.futures import ProcessPoolExecutor
from pathlib import Path
from typing import Any

THREAD_VARIABLES = ("OPENBLAS_NUM_THREADS", "OMP_NUM_THREADS", "MKL_NUM_THREADS")


def bench_configs(runs: int, duration_s: float, estimator: str) -> list[Any]:
    """``runs`` typed run configurations of case 2: seeds 1000 + i, friction scales 0.7 … 1.3 (7 levels), the
    paper's scheme with ``estimator`` (``none``: the integral-reconstructor scheme). Built like a scenario
    file's (the plant node's parameter defaults, the controller's defaults), without the scenario parser."""
    from heli_common.params import B_PSI_NMS_RAD, B_THETA_NMS_RAD
    from heli_common.paramspec import spec_defaults
    from heli_controller.core.controller import ControllerConfig
    from heli_estimator.core.registry import estimator_entry
    from heli_plant.plant_config import PLANT_PARAMS, PlantSetup
    from heli_sim.config import LOOP_CONTROLLER, EstimatorChoice, RunConfig

    ts = 0.01
    n_steps = int(round(duration_s / ts))
    choice = None if estimator == "none" else EstimatorChoice(estimator, estimator_entry(estimator).resolve_options({}))
    scheme = "integral_reconstructor" if choice is None else "feedforward_estimates"
    out = []
    for i in range(runs):
        scale = 0.7 + 0.6 * (i % 7) / 6.0
        params = spec_defaults(PLANT_PARAMS) | {
            "n_steps": n_steps,
            "ts_s": ts,
            "disturbance_case": 2,
            "disturbance_seed": 1000 + i,
            "sensor_seed": 1000 + i,
            "b_theta_nms_rad": B_THETA_NMS_RAD * scale,
            "b_psi_nms_rad": B_PSI_NMS_RAD * scale,
        }
        out.append(
            RunConfig(
                ts_s=ts,
                n_steps=n_steps,
                plant=PlantSetup.from_parameters(params),
                plant_parameters=params,
                loop=LOOP_CONTROLLER,
                controller=ControllerConfig(scheme=scheme, ts_s=ts),
                estimator=choice,
            )
        )
    return out


def _floor_costs() -> tuple[float, float]:
    """(ns per sin or cos of a double, ns per multiply-add in a vectorised loop) on this machine, measured
    with compiled loops (best of 5)."""
    import numpy as np
    from numba import njit

    @njit(cache=False)
    def trig(x: np.ndarray) -> float:  # 2 transcendentals per element, as eq. (6) takes them
        acc = 0.0
        for v in x:
            acc += np.sin(v) + np.cos(v)
        return acc

    @njit(cache=False)
    def mac(a: np.ndarray, b: np.ndarray, out: np.ndarray, w: float) -> None:
        for _ in range(100):
            for i in range(a.shape[0]):
                out[i] += w * a[i] + b[i] * w

    x = np.linspace(-1.0, 1.0, 200_000)
    a, b, out = np.ones(4096), np.ones(4096), np.zeros(4096)
    trig(x[:10])
    mac(a, b, out, 0.5)
    t_trig = t_mac = float("inf")
    for _ in range(5):
        t0 = time.process_time()
        trig(x)
        t_trig = min(t_trig, (time.process_time() - t0) / (2 * x.size) * 1e9)
        t0 = time.process_time()
        mac(a, b, out, 0.5)
        t_mac = min(t_mac, (time.process_time() - t0) / (2 * 100 * a.size) * 1e9)
    return t_trig, t_mac


def arithmetic_floor(estimator: str, substeps: int = 10) -> dict[str, float]:
    """The arithmetic of one control period of one run: ``substeps`` RK4 steps × 4 right-hand sides × 4
    sines/cosines (θ and φ), and the networks' multiply-adds (their nonzero weights), priced at this machine's
    measured cost of a sine and of a vectorised multiply-add: the floor a run-step cannot go below."""
    from heli_common.params import HeliParams
    from heli_estimator.core.registry import make_estimator

    macs = 0
    if estimator in ("cnn", "mlp", "dnn"):
        est: Any = make_estimator(estimator, ts_s=0.01, params=HeliParams(), options={})
        for axis in (est.theta, est.psi):
            forward = getattr(axis.predict, "__self__", None)
            macs += int(getattr(forward, "nonzeros", 0))
    trig_ns, mac_ns = _floor_costs()
    n_trig = substeps * 4 * 4
    return {
        "floor_sin_cos_ns": round(trig_ns, 2),
        "floor_mac_ns": round(mac_ns, 3),
        "floor_trig_per_run_step": n_trig,
        "floor_network_macs_per_run_step": macs,
        "floor_us_per_run_step": round((n_trig * trig_ns + macs * mac_ns) / 1000.0, 3),
    }


def _worker_batch(args: tuple[int, int, float, str]) -> dict[str, float]:
    start, count, duration_s, estimator = args
    from heli_sim.batched import run_batch

    configs = bench_configs(start + count, duration_s, estimator)[start:]
    phases: dict[str, float] = {}
    t0, c0 = time.perf_counter(), time.process_time()
    results = run_batch(configs, phase_times=phases)
    wall, cpu = time.perf_counter() - t0, time.process_time() - c0
    failed = sum(1 for r in results if not r.ok)
    return {
        "runs": count,
        "wall_s": wall,
        "cpu_s": cpu,
        **{f"phase_{k}_s": v for k, v in phases.items()},
        "failed": failed,
        "max_rss_mib": resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024.0,
    }


def run_bench(runs: int, duration_s: float, estimator: str, jobs: int, batch: int, scalar_runs: int) -> dict[str, Any]:
    for name in THREAD_VARIABLES:
        os.environ[name] = "1"
    n_steps = int(round(duration_s / 0.01))
    chunks = []
    n_batches = max(jobs, -(-runs // batch))
    size = -(-runs // n_batches)
    for start in range(0, runs, size):
        chunks.append((start, min(size, runs - start), duration_s, estimator))
    t0 = time.perf_counter()
    with ProcessPoolExecutor(max_workers=jobs) as pool:
        parts = list(pool.map(_worker_batch, chunks))
    batched_wall = time.perf_counter() - t0
    scalar_wall = 0.0
    if scalar_runs > 0:
        from heli_sim.scenario_run import run_inprocess

        configs = bench_configs(scalar_runs, duration_s, estimator)
        run_inprocess(configs[0])  # warm: imports, checkpoint loading, compiled kernels
        t1 = time.perf_counter()
        for c in configs:
            run_inprocess(c)
        scalar_wall = (time.perf_counter() - t1) / scalar_runs
    run_steps = runs * n_steps
    phase_names = [k for k in parts[0] if k.startswith("phase_")]
    # CPU seconds of each phase (summed over the workers) per run-step: where the engine's time goes (CPU
    # time, so that a shared, loaded machine does not inflate it).
    per_step = {
        f"batched_us_per_run_step_{k[len('phase_') : -len('_s')]}": round(sum(p[k] for p in parts) / run_steps * 1e6, 3)
        for k in phase_names
    }
    out = {
        "runs": runs,
        "duration_s": duration_s,
        "steps_per_run": n_steps,
        "estimator": estimator,
        "jobs": jobs,
        "batches": [p["runs"] for p in parts],
        "failed": sum(p["failed"] for p in parts),
        "batched_wall_s": round(batched_wall, 2),
        "batched_run_steps_per_s": round(run_steps / batched_wall),
        "batched_worker_max_rss_mib": round(max(p["max_rss_mib"] for p in parts), 1),
        **per_step,
        "batched_us_per_run_step_total_cpu": round(sum(p["cpu_s"] for p in parts) / run_steps * 1e6, 3),
        "scalar_s_per_run": round(scalar_wall, 3),
    }
    floor = arithmetic_floor(estimator)
    out.update(floor)
    phases_total = sum(v for k, v in per_step.items())
    out["batched_phases_over_floor"] = round(phases_total / floor["floor_us_per_run_step"], 1)
    if scalar_wall > 0:
        out["scalar_run_steps_per_s"] = round(n_steps / scalar_wall)
        out["scalar_estimated_wall_s_for_runs_on_jobs"] = round(scalar_wall * runs / jobs, 1)
        out["speedup_vs_scalar_on_same_cores"] = round(scalar_wall * runs / jobs / batched_wall, 1)
    return out


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(prog="python -m heli_sim.batched_bench", description=__doc__.split("\n\n")[0])
    ap.add_argument("--runs", type=int, default=1000)
    ap.add_argument("--duration", type=float, default=120.0, help="simulated seconds per run")
    ap.add_argument(
        "--estimator", default="cnn", help="estimator of the paper's scheme; 'none': the integral-reconstructor scheme"
    )
    ap.add_argument("--jobs", type=int, default=os.cpu_count() or 1, help="worker processes")
    ap.add_argument("--batch", type=int, default=500, help="largest batch per worker task")
    ap.add_argument("--scalar-runs", type=int, default=2, help="runs of the scalar loop to time (0: none)")
    ap.add_argument("--json", type=Path, help="also write the figures to this file")
    ap.add_argument("--profile", action="store_true", help="profile one batch of --runs in this process")
    args = ap.parse_args(argv)
    if args.profile:
        for name in THREAD_VARIABLES:
            os.environ.setdefault(name, "1")
        from heli_sim.batched import run_batch

        configs = bench_configs(args.runs, args.duration, args.estimator)
        profiler = cProfile.Profile()
        profiler.enable()
        run_batch(configs)
        profiler.disable()
        pstats.Stats(profiler, stream=sys.stdout).sort_stats("tottime").print_stats(25)
        return 0
    result = run_bench(args.runs, args.duration, args.estimator, args.jobs, args.batch, args.scalar_runs)
    width = max(len(k) for k in result)
    for key, value in result.items():
        print(f"{key:<{width}}  {value}")
    if args.json:
        args.json.write_text(json.dumps(result, indent=2) + "\n", encoding="utf-8")
    return 0


if __name__ == "__main__":
    sys.exit(main())
