"""``python -m heli_sim.batched_bench``: the batched engine beside the scalar in-process loop.

    python -m heli_sim.batched_bench [--runs 1000] [--duration 120] [--estimator cnn] [--jobs 2]
                                     [--batch 500] [--scalar-runs 2] [--trials pid,lqr] [--json FILE]

Builds ``--runs`` CNN-scheme runs of case 2 (distinct seeds, friction scales in 0.7–1.3: a realistic sweep
batch), runs them with the batched engine in ``--jobs`` worker processes (batches of at most ``--batch``
runs, one BLAS thread each) and times it; runs ``--scalar-runs`` of the same runs with the scalar loop
(:func:`heli_sim.scenario_run.run_inprocess`) and extrapolates its time to ``--runs``. Prints run-steps per
second of both, the speed-up, and the peak resident memory of the workers (metrics only: no trajectories
are kept), the CPU time of each phase per run-step, and the arithmetic floor (:func:`arithmetic_floor`: each
operation priced as measured at the batch size the engine runs) with the engine's ratio to it. ``--trials
pid,lqr`` adds one tuning trial per controller (:func:`run_trial`: 20 plants × 120 s with the Kalman
estimator, one batch). ``--profile`` profiles one batch in this process instead (cProfile, top functions).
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


TRIAL_PLANTS = 20  # one tuning trial: this many plants (seeds, friction 0.7–1.3 of nominal) …
TRIAL_DURATION_S = 120.0  # … of this many simulated seconds, with the Kalman estimator and realistic encoders


def trial_configs(controller: str, plants: int = TRIAL_PLANTS, duration_s: float = TRIAL_DURATION_S) -> list[Any]:
    """The runs of one tuning trial of a baseline controller (``pid``, ``lqr``): ``plants`` case-2 plants
    (seeds 100 + i, pitch friction 0.7–1.3 of nominal) closed by ``controller`` with the Kalman estimator and
    realistic encoders — one batch of the batched engine."""
    from heli_common.params import B_THETA_NMS_RAD
    from heli_sim.scenario import parse_scenario

    return [
        parse_scenario(
            {
                "name": f"trial_{controller}_{i}",
                "duration_s": duration_s,
                "ts_s": 0.01,
                "dt_s": 0.001,
                "seed": 100 + i,
                "plant": {
                    "disturbance_case": 2,
                    "b_theta_nms_rad": B_THETA_NMS_RAD * (0.7 + 0.6 * i / max(plants - 1, 1)),
                },
                "loop": "controller",
                "controller": {"name": controller},
                "estimator": "kalman",
                "sensors": {"preset": "realistic"},
            }
        ).config
        for i in range(plants)
    ]


def run_trial(controller: str, plants: int = TRIAL_PLANTS, duration_s: float = TRIAL_DURATION_S) -> dict[str, Any]:
    """Wall and CPU seconds of one tuning trial (:func:`trial_configs`) through :func:`heli_sim.batched.run_batch`
    in this process, after a short warm-up batch (imports, compiled kernels)."""
    from heli_sim.batched import run_batch

    configs = trial_configs(controller, plants, duration_s)
    run_batch(trial_configs(controller, 2, 0.5))
    phases: dict[str, float] = {}
    t0, c0 = time.perf_counter(), time.process_time()
    results = run_batch(configs, phase_times=phases)
    wall, cpu = time.perf_counter() - t0, time.process_time() - c0
    out: dict[str, Any] = {
        f"trial_{controller}_runs": f"{plants} x {duration_s:g} s",
        f"trial_{controller}_wall_s": round(wall, 2),
        f"trial_{controller}_cpu_s": round(cpu, 2),
    }
    out |= {f"trial_{controller}_{k}_cpu_s": round(v, 2) for k, v in phases.items()}
    out[f"trial_{controller}_failed"] = sum(1 for r in results if not r.ok)
    return out


def _best_cpu(call: Any, repeat: int) -> float:
    """The least CPU seconds of one ``call()`` (``repeat`` calls per sample, best of 5 samples)."""
    call()
    best = float("inf")
    for _ in range(5):
        t0 = time.process_time()
        for _ in range(repeat):
            call()
        best = min(best, (time.process_time() - t0) / repeat)
    return best


def _floor_costs() -> tuple[float, float]:
    """(ns per sin or cos of a double, ns per multiply-add in a vectorised loop) on this machine, measured
    with compiled scalar loops (best of 5): the scalar prices of the first floor."""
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
    t_trig = _best_cpu(lambda: trig(x), 1) / (2 * x.size) * 1e9
    t_mac = _best_cpu(lambda: mac(a, b, out, 0.5), 1) / (2 * 100 * a.size) * 1e9
    return t_trig, t_mac


def network_layers(estimator: str) -> list[tuple[str, int, int, int]]:
    """The multiply-add layers of both axes' networks as matrix products over the runs of a batch:
    (name, rows per run, inner dimension, outputs) — a dense layer (1, n_in, n_out), a convolution im2col'd
    (l_out positions, c_in·k, c_out) — from the row kernel's program (every weight, zeros included)."""
    from heli_common.params import HeliParams
    from heli_estimator.core.forward_numpy import OP_CONV, OP_DENSE
    from heli_estimator.core.registry import make_estimator

    if estimator not in ("cnn", "mlp", "dnn"):
        return []
    est: Any = make_estimator(estimator, ts_s=0.01, params=HeliParams(), options={})
    layers = []
    for axis_name, axis in (("theta", est.theta), ("psi", est.psi)):
        program = axis.predict.__self__.program
        for i, op in enumerate(program):
            if op[0] == OP_DENSE:
                layers.append((f"{axis_name}{i}_dense", 1, int(op[1]), int(op[2])))
            elif op[0] == OP_CONV:
                c_in, l_in, c_out, k, pad = (int(v) for v in op[1:6])
                layers.append((f"{axis_name}{i}_conv", l_in + 2 * pad - k + 1, c_in * k, c_out))
    return layers


def arithmetic_floor(estimator: str, substeps: int = 10, batch: int = 500) -> dict[str, float]:
    """The arithmetic of one control period of one run, each operation priced as this machine does it at the
    batch size the engine runs (docs/decisions.md#one-model-many-engines):

    * the plant's sines and cosines — ``substeps`` RK4 steps × 4 stages × (sin θ, cos θ); φ's only change at
      case-2 edges — at the cheaper of numpy's ``np.sin``/``np.cos`` over (batch,) arrays (vectorised where
      numpy has a SIMD path; on this AVX2 machine it calls libm, measured) and numba's loop (no SVML here:
      libm's sincos per element);
    * the networks' multiply-adds, every layer a BLAS GEMM of its shape over the batch (:func:`network_layers`,
      one thread), each at its own measured cost per multiply-add.

    Also the first floor (every sine at the scalar libm cost, four per right-hand side, and the nonzero
    weights at a scalar loop's cost per multiply-add) for comparison."""
    import numpy as np
    from numba import njit

    from heli_common.params import HeliParams
    from heli_estimator.core.registry import make_estimator

    @njit(cache=False)
    def sin_cos(x: np.ndarray, s: np.ndarray, c: np.ndarray) -> None:  # numba's loop (a sincos per element)
        for i in range(x.shape[0]):
            s[i] = np.sin(x[i])
            c[i] = np.cos(x[i])

    rng = np.random.default_rng(0)
    angles = rng.uniform(-1.0, 1.0, batch)
    s_out, c_out = np.empty(batch), np.empty(batch)
    np_ns = (_best_cpu(lambda: np.sin(angles), 2000) + _best_cpu(lambda: np.cos(angles), 2000)) / (2 * batch) * 1e9
    nb_ns = _best_cpu(lambda: sin_cos(angles, s_out, c_out), 2000) / (2 * batch) * 1e9
    trig_ns = min(np_ns, nb_ns)
    n_trig = substeps * 4 * 2
    trig_us = n_trig * trig_ns / 1000.0
    out: dict[str, float] = {
        "floor_batch": batch,
        "floor_np_sin_cos_ns_at_batch": round(np_ns, 2),
        "floor_numba_sin_cos_ns_at_batch": round(nb_ns, 2),
        "floor_trig_per_run_step": n_trig,
        "floor_trig_us_per_run_step": round(trig_us, 3),
    }
    net_us = 0.0
    macs = 0
    for name, rows, inner, cols in network_layers(estimator):
        a = rng.normal(size=(batch * rows, inner))
        w = rng.normal(size=(inner, cols))
        c = np.empty((batch * rows, cols))
        ns = _best_cpu(lambda a=a, w=w, c=c: np.matmul(a, w, out=c), 50) / (batch * rows * inner * cols) * 1e9
        out[f"floor_gemm_ns_per_mac_{name}"] = round(ns, 4)
        macs += rows * inner * cols
        net_us += rows * inner * cols * ns / 1000.0
    out["floor_network_macs_per_run_step"] = macs
    out["floor_network_us_per_run_step"] = round(net_us, 3)
    out["floor_us_per_run_step"] = round(trig_us + net_us, 3)
    # the first floor: scalar prices
    nonzeros = 0
    if estimator in ("cnn", "mlp", "dnn"):
        est: Any = make_estimator(estimator, ts_s=0.01, params=HeliParams(), options={})
        for axis in (est.theta, est.psi):
            nonzeros += int(getattr(getattr(axis.predict, "__self__", None), "nonzeros", 0))
    trig_scalar_ns, mac_scalar_ns = _floor_costs()
    out["floor_scalar_sin_cos_ns"] = round(trig_scalar_ns, 2)
    out["floor_scalar_mac_ns"] = round(mac_scalar_ns, 3)
    out["floor_scalar_us_per_run_step"] = round(
        (substeps * 4 * 4 * trig_scalar_ns + nonzeros * mac_scalar_ns) / 1000.0, 3
    )
    return out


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
    floor = arithmetic_floor(estimator, batch=min(batch, runs))
    out.update(floor)
    phases_total = sum(v for k, v in per_step.items())
    out["batched_phases_over_floor"] = round(phases_total / floor["floor_us_per_run_step"], 2)
    out["batched_phases_over_scalar_floor"] = round(phases_total / floor["floor_scalar_us_per_run_step"], 2)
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
    ap.add_argument(
        "--trials",
        default="",
        help="also time one tuning trial of these baseline controllers (comma-separated, e.g. pid,lqr: "
        f"{TRIAL_PLANTS} plants x {TRIAL_DURATION_S:g} s, Kalman; one batch in this process)",
    )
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
    for name in (c.strip() for c in args.trials.split(",") if c.strip()):
        for variable in THREAD_VARIABLES:
            os.environ[variable] = "1"
        result.update(run_trial(name))
    width = max(len(k) for k in result)
    for key, value in result.items():
        print(f"{key:<{width}}  {value}")
    if args.json:
        args.json.write_text(json.dumps(result, indent=2) + "\n", encoding="utf-8")
    return 0


if __name__ == "__main__":
    sys.exit(main())
