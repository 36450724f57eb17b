"""The batched in-process engine: N closed-loop runs stepped together, each equal to its scalar in-process
run (:func:`heli_sim.scenario_run.run_inprocess`, and so to the graph) to 1e-9.

    results = run_batched([scenario.config for scenario in scenarios], trajectories=[False, True, ...])

Each run is a :class:`~heli_sim.config.RunConfig`; its seeds are its own (the case-2 schedule from its
``disturbance_seed``, the sensor draws from its ``sensor_seed``, both set from the scenario's ``seed``), so run
i of a batch is the same run whatever else is in the batch. Runs that can share a batch — same Ts, dt,
length, scheme, estimator (and checkpoints), shadows, nominal model, with or without rotor lag — are stepped
together (:func:`batch_key`; the plant's model — inertias, torque constants, friction — is per run, the
nominal model per batch: docs/decisions.md#plant-and-nominal-model); :func:`run_batched` splits any list into
such batches. Per step the work is one compiled batch kernel per part (the plant in
:mod:`heli_sim.batched_plant`, the controller in :mod:`heli_sim.batched_control`, the estimators and one
network forward pass per axis in :mod:`heli_sim.batched_estimators`), so the Python cost per run falls with N.

What a run returns (:class:`BatchResult`): its metrics (streamed, :mod:`heli_sim.batched_metrics`), the
error of a run that failed (a non-finite estimate or command, a diverging plant — the exception the scalar
run raises), and its full :class:`~heli_common.record.RunRecord` only where asked (``trajectories``).

Equality with the scalar loop: the engines share their arithmetic — every equation and algorithm is one
compiled per-run function, called by the scalar objects for one run and by batch kernels looping over the runs
(docs/decisions.md#one-model-many-engines) — so the plant, sensors, actuators, disturbances, controller, the
classical estimators and the CNN/MLP forward passes agree bit for bit (the CNN/MLP batch pass is the row
kernel's program in slabs of runs, :func:`heli_estimator.core.forward_numpy.forward_columns`). The big DNNs'
forward pass is one (N, d) × (d, m) BLAS product instead of N (1, d) ones, whose sums are ordered differently
(≤ 3e-15 N·m on β̂; ``exact_learned`` runs them row by row, bitwise).
"""

from __future__ import annotations

import dataclasses
import time
from collections.abc import Callable, Sequence
from dataclasses import dataclass, field
from typing import Any

import numpy as np

from heli_common.record import RunRecord, Table
from heli_common.signals import Command, Estimate, Measurement, PlantTruth, Tracking
from heli_estimator.core.learned import LEARNED_KINDS
from heli_sim.batched_baselines import BATCHED_BASELINES, BatchedBaseline
from heli_sim.batched_checks import not_finite
from heli_sim.batched_control import BatchedController
from heli_sim.batched_estimators import EstimateArrays, StepSignals, learned_identity, make_batched_estimator
from heli_sim.batched_metrics import DEFAULT_METRIC_OPTIONS, LOOP_SOURCE, MetricOptions, MetricsAccumulator, nan_metrics
from heli_sim.batched_plant import BatchedPlant
from heli_sim.config import LOOP_CONTROLLER, EstimatorChoice, RunConfig

PHASES = ("plant", "controller", "estimator", "metrics")  # the phases of phase_times
__all__ = ["BatchResult", "batch_key", "unsupported_reason", "run_batch", "run_batched", "MetricOptions"]


@dataclass
class BatchResult:
    """One run of a batch: its metrics, the error that stopped it (None when it completed), the step it
    failed at, its record when kept, and the wall time of the batch it ran in."""

    metrics: dict[str, float]
    error: str | None = None
    failed_step: int | None = None
    record: RunRecord | None = None
    steps_run: int = 0
    batch_size: int = 1
    batch_wall_s: float = 0.0

    @property
    def ok(self) -> bool:
        return self.error is None


def unsupported_reason(config: RunConfig) -> str | None:
    """Why the batched engine cannot run this configuration (None: it can)."""
    if config.loop != LOOP_CONTROLLER:
        return f"loop {config.loop!r} (open loop) is not batched; only closed loops are"
    if config.external_plant is not None:
        return f"plant {config.external_plant.name!r} is an external node: it runs only in the graph"
    control = config.controller_choice
    if control is not None and control.external:
        return f"controller {control.name!r} is an external node: it runs only in the graph"
    if config.controller is None and (control is None or control.name not in BATCHED_BASELINES):
        name = control.name if control is not None else "?"
        return (
            f"controller {name!r} is not batched (batched: the paper's two schemes, "
            f"{', '.join(BATCHED_BASELINES)}); it runs in process"
        )
    if control is not None and control.reference.kind != "bezier":
        return f"reference kind {control.reference.kind!r} is not batched (only Table 3's Bezier segments are)"
    for choice, _ in config.estimators():
        if choice.external:
            return f"estimator {choice.name!r} is an external node: it runs only in the graph"
    return None


def _options_key(choice: EstimatorChoice) -> tuple[Any, ...]:
    return (choice.name, tuple(sorted((k, repr(v)) for k, v in choice.options.items())))


def _estimator_key(choice: EstimatorChoice | None, config: RunConfig) -> tuple[Any, ...] | None:
    if choice is None:
        return None
    if choice.name in LEARNED_KINDS:  # the checkpoints depend on the run's sensors and Ts
        return ("learned", learned_identity(choice, config.ts_s, config.nominal.params, config.plant.config.sensors))
    return _options_key(choice)


def nominal_key(config: RunConfig) -> tuple[tuple[str, float], ...]:
    """The nominal model's values: runs of one batch share it (the controller and estimators are built from it
    once per batch, an LQR gain schedule included; docs/decisions.md#plant-and-nominal-model)."""
    return tuple(config.nominal.values().items())


def batch_key(config: RunConfig) -> tuple[Any, ...]:
    """Runs with equal keys can be stepped in one batch."""
    reason = unsupported_reason(config)
    if reason is not None:
        raise ValueError(reason)
    control = config.controller_choice
    assert control is not None
    if config.controller is not None:
        controller_key: tuple[Any, ...] = (config.controller.scheme,)
    else:  # a baseline: its options and limits are shared by the batch
        controller_key = (
            control.name,
            tuple(sorted((k, repr(v)) for k, v in control.options.items())),
            control.pwm_limits,
        )
    plant = config.plant
    return (
        config.ts_s,
        plant.config.dt_s,
        config.n_steps,
        nominal_key(config),
        controller_key,
        _estimator_key(config.estimator, config),
        tuple(_estimator_key(c, config) for c in config.shadows),
        plant.config.actuators.lagged,
    )


class _Trajectories:
    """Every field of every topic, per step, for the runs kept (``index``)."""

    def __init__(self, index: np.ndarray, n_steps: int, estimator: str | None, shadows: Sequence[str]) -> None:
        self.index = index
        self.estimator = estimator
        self.shadows = list(shadows)
        self.data: dict[str, dict[str, np.ndarray]] = {}
        m = len(index)

        def table(record_type: type, skip: tuple[str, ...] = ()) -> dict[str, np.ndarray]:
            return {
                f.name: np.zeros((n_steps, m))
                for f in dataclasses.fields(record_type)
                if f.name not in ("step", "t_s") + skip
            }

        self.data["measurement"] = table(Measurement)
        self.data["truth"] = table(PlantTruth)
        self.data["command"] = table(Command)
        self.data["tracking"] = table(Tracking)
        for name in ([estimator] if estimator else []) + self.shadows:
            self.data[f"estimate:{name}"] = table(Estimate, ("estimator",))

    def add(self, k: int, tables: dict[str, dict[str, np.ndarray]]) -> None:
        idx = self.index
        for topic, fields_ in tables.items():
            target = self.data[topic]
            for name, values in fields_.items():
                target[name][k] = values[idx]

    def _table(self, topic: str, j: int, n: int, ts_s: float, name: str | None = None) -> Table:
        steps = np.arange(n, dtype=np.int64)
        cols: dict[str, np.ndarray] = {"step": steps, "t_s": steps * ts_s}
        for field_name, values in self.data[topic].items():
            col = values[:n, j]
            cols[field_name] = col.astype(bool) if field_name == "warmed_up" else col.copy()
        if name is not None:
            cols["estimator"] = np.full(n, name)
            cols = {k: cols[k] for k in (f.name for f in dataclasses.fields(Estimate))}
        return Table(cols)

    def records(self, n_run: Sequence[int], ts_s: float) -> list[RunRecord]:
        out = []
        for j, n in enumerate(n_run):
            est = self.estimator
            out.append(
                RunRecord(
                    measurement=self._table("measurement", j, n, ts_s),
                    truth=self._table("truth", j, n, ts_s),
                    estimate=self._table(f"estimate:{est}", j, n, ts_s, est) if est else None,
                    command=self._table("command", j, n, ts_s),
                    tracking=self._table("tracking", j, n, ts_s),
                    shadows={s: self._table(f"estimate:{s}", j, n, ts_s, s) for s in self.shadows},
                )
            )
        return out


def _fail(
    failed: np.ndarray,
    errors: list[str | None],
    failed_step: list[int | None],
    bad: np.ndarray | None,
    step: int,
    message: str,
) -> None:
    if bad is None:
        return
    new = bad & ~failed
    if new.any():
        for i in np.flatnonzero(new):
            errors[int(i)] = message
            failed_step[int(i)] = step
        failed |= new


def _no_clock() -> float:
    return 0.0


def run_batch(
    configs: Sequence[RunConfig],
    *,
    trajectories: Sequence[bool] | bool = False,
    settings: MetricOptions = DEFAULT_METRIC_OPTIONS,
    vectorised: bool = True,
    exact_learned: bool = False,
    progress: Callable[[int, int], None] | None = None,
    phase_times: dict[str, float] | None = None,
) -> list[BatchResult]:
    """Step runs that share one :func:`batch_key` together; one :class:`BatchResult` per run, in order.
    ``vectorised=False`` steps the estimators as N scalar objects (a check of the vectorised ones);
    ``exact_learned=True`` runs the BLAS forward passes (the big DNNs, the torch backends) row by row with the
    scalar path's arithmetic, so that they are bitwise the scalar ones (needed for 1e-9 over long runs with
    quantising sensors, where the last bits of a batched product grow between encoder counts); the CNNs, MLPs
    and small DNNs are the scalar row kernel's arithmetic either way
    (:func:`heli_estimator.core.forward_numpy.forward_columns`);
    ``progress(step, n_steps)`` is called every 500 steps; ``phase_times`` (a dict) accumulates the CPU seconds
    of the phases ``plant`` (measurement signals, integration), ``controller``, ``estimator`` (loop and
    shadows) and ``metrics`` (streamed metrics and kept trajectories)."""
    if not configs:
        return []
    keys = {batch_key(c) for c in configs}
    if len(keys) != 1:
        raise ValueError(f"run_batch: the runs need one batch key, got {len(keys)} (use run_batched)")
    t_wall = time.perf_counter()
    c0 = configs[0]
    n = len(configs)
    keep = np.array([trajectories] * n if isinstance(trajectories, bool) else list(trajectories), dtype=bool)
    nominal = c0.nominal.params  # one per batch (batch_key)
    plant = BatchedPlant([c.plant for c in configs])
    sensors = [c.plant.config.sensors for c in configs]
    controller: BatchedController | BatchedBaseline
    if c0.controller is not None:
        controller = BatchedController([c.controller for c in configs], nominal)  # type: ignore[misc]
    else:
        control = c0.controller_choice
        assert control is not None
        controller = BatchedBaseline(
            control.name,
            control.options,
            control.pwm_limits,
            c0.ts_s,
            [c.controller_choice.reference.bezier for c in configs],  # type: ignore[union-attr]
            nominal,
        )
    estimator = (
        make_batched_estimator(
            [c.estimator for c in configs if c.estimator is not None],
            c0.ts_s,
            nominal,
            sensors,
            vectorised,
            exact_learned,
        )
        if c0.estimator is not None
        else None
    )
    shadow_names = [s.name for s in c0.shadows]
    shadows = [
        make_batched_estimator([c.shadows[j] for c in configs], c0.ts_s, nominal, sensors, vectorised, exact_learned)
        for j in range(len(c0.shadows))
    ]
    sources = [LOOP_SOURCE] + shadow_names
    metrics = MetricsAccumulator(n, c0.ts_s, sources, settings)
    traj = (
        _Trajectories(np.flatnonzero(keep), c0.n_steps, c0.estimator.name if c0.estimator else None, shadow_names)
        if keep.any()
        else None
    )
    failed = np.zeros(n, dtype=bool)
    errors: list[str | None] = [None] * n
    failed_step: list[int | None] = [None] * n
    ts = c0.ts_s
    n_steps = c0.n_steps
    steps_done = 0
    with np.errstate(all="ignore"):  # a failed run's lane may go non-finite; it is masked, not reported twice
        # CPU seconds of this process: what a phase costs, whatever the load (a system call: only when asked)
        clock = time.process_time if phase_times is not None else _no_clock
        spent = dict.fromkeys(PHASES, 0.0)
        for k in range(n_steps):
            t0_step = clock()
            t = k * ts
            th_m, ps_m = plant.measured
            tau_th, tau_ps = plant.nominal_torques()
            friction_th = plant.b_theta * plant.theta_dot
            friction_ps = plant.b_psi * plant.psi_dot
            signals = StepSignals(
                k,
                t,
                th_m,
                ps_m,
                plant.u_applied[0],
                plant.u_applied[1],
                tau_th,
                tau_ps,
                plant.theta,
                plant.psi,
                plant.theta_dot,
                plant.psi_dot,
                friction_th,
                friction_ps,
                plant.phi_now,
                plant.truth_torques,
            )
            t1_step = clock()
            est: EstimateArrays | None = None
            if estimator is not None:
                est = estimator.step(signals)
                _fail(failed, errors, failed_step, est.bad, k, est.message)
            t2_step = clock()
            cs = controller.step(
                t,
                th_m,
                ps_m,
                tau_th,
                tau_ps,
                (est.beta_theta, est.beta_psi, est.theta_dot, est.psi_dot) if est is not None else None,
            )
            bad_cmd, any_bad = not_finite(
                (cs.u_theta, cs.u_psi, cs.v_theta, cs.v_psi, cs.u_theta_unsat, cs.u_psi_unsat)
            )
            if any_bad:
                _fail(failed, errors, failed_step, bad_cmd, k, f"NonFiniteSignal: command for step {k} is not finite")
            t3_step = clock()
            shadow_est = [s.step(signals) for s in shadows]
            for name, se in zip(shadow_names, shadow_est, strict=True):
                if se.bad is not None:
                    _fail(failed, errors, failed_step, se.bad, k, f"shadow {name}: {se.message}")
            t4_step = clock()
            loop_beta = (est.beta_theta, est.beta_psi) if est is not None else (None, None)
            sources_now = {LOOP_SOURCE: (cs.velocity_theta, cs.velocity_psi, *loop_beta)}
            for name, se in zip(shadow_names, shadow_est, strict=True):
                sources_now[name] = (se.theta_dot, se.psi_dot, se.beta_theta, se.beta_psi)
            metrics.add(
                cs.e_theta,
                cs.e_psi,
                cs.u_theta,
                cs.u_psi,
                plant.theta_dot,
                plant.psi_dot,
                friction_th,
                friction_ps,
                sources_now,
            )
            if traj is not None:
                tables = _step_tables(plant, signals, est, cs, shadow_names, shadow_est, c0.estimator)
                traj.add(k, tables)
            t5_step = clock()
            diverged = plant.advance(cs.u_theta, cs.u_psi)
            t6_step = clock()
            spent["plant"] += (t1_step - t0_step) + (t6_step - t5_step)
            spent["estimator"] += (t2_step - t1_step) + (t4_step - t3_step)
            spent["controller"] += t3_step - t2_step
            spent["metrics"] += t5_step - t4_step
            if diverged.any():
                _fail(
                    failed,
                    errors,
                    failed_step,
                    diverged,
                    k,
                    f"FloatingPointError: plant state diverged to a non-finite value at step {k + 1}",
                )
            steps_done = k + 1
            if progress is not None and steps_done % 500 == 0:
                progress(steps_done, n_steps)
            if failed.all():
                break
    t_finish = time.perf_counter()
    values = metrics.finish()
    spent["metrics"] += time.perf_counter() - t_finish
    if phase_times is not None:
        for name, value in spent.items():
            phase_times[name] = phase_times.get(name, 0.0) + value
    wall = time.perf_counter() - t_wall
    n_run: list[int] = [steps_done if (f := failed_step[i]) is None else f for i in range(n)]
    records = traj.records([n_run[int(i)] for i in traj.index], ts) if traj is not None else []
    by_run = dict(zip((int(i) for i in (traj.index if traj is not None else [])), records, strict=True))
    out = []
    for i in range(n):
        m = values[i] if not failed[i] else nan_metrics(sources)
        out.append(BatchResult(m, errors[i], failed_step[i], by_run.get(i), int(n_run[i]), n, wall))
    return out


def _step_tables(
    plant: BatchedPlant,
    s: StepSignals,
    est: EstimateArrays | None,
    cs: Any,
    shadow_names: Sequence[str],
    shadow_est: Sequence[EstimateArrays],
    choice: EstimatorChoice | None,
) -> dict[str, dict[str, np.ndarray]]:
    tau_true = plant.truth_torques()
    tables: dict[str, dict[str, np.ndarray]] = {
        "measurement": {
            "theta_rad": s.theta,
            "psi_rad": s.psi,
            "u_theta_pwm": s.u_theta,
            "u_psi_pwm": s.u_psi,
            "tau_theta_nominal_nm": s.tau_theta_nom,
            "tau_psi_nominal_nm": s.tau_psi_nom,
        },
        "truth": {
            "theta_rad": s.true_theta,
            "psi_rad": s.true_psi,
            "theta_dot_rad_s": s.true_theta_dot,
            "psi_dot_rad_s": s.true_psi_dot,
            "friction_theta_nm": s.friction_theta,
            "friction_psi_nm": s.friction_psi,
            "phi_rad": s.phi(),
            "tau_theta_nm": tau_true[0],
            "tau_psi_nm": tau_true[1],
        },
        "command": {
            "u_theta_pwm": cs.u_theta,
            "u_psi_pwm": cs.u_psi,
            "v_theta_rad_s2": cs.v_theta,
            "v_psi_rad_s2": cs.v_psi,
            "u_theta_unsat_pwm": cs.u_theta_unsat,
            "u_psi_unsat_pwm": cs.u_psi_unsat,
        },
        "tracking": dict(
            zip(
                (
                    "theta_ref_rad",
                    "theta_ref_dot_rad_s",
                    "theta_ref_ddot_rad_s2",
                    "psi_ref_rad",
                    "psi_ref_dot_rad_s",
                    "psi_ref_ddot_rad_s2",
                ),
                (np.broadcast_to(np.asarray(v, dtype=float), s.theta.shape) for v in cs.ref),
                strict=True,
            )
        )
        | {"e_theta_rad": cs.e_theta, "e_psi_rad": cs.e_psi},
    }

    def est_fields(e: EstimateArrays) -> dict[str, np.ndarray]:
        return {
            "beta_theta_nm": e.beta_theta,
            "beta_psi_nm": e.beta_psi,
            "theta_dot_rad_s": e.theta_dot,
            "psi_dot_rad_s": e.psi_dot,
            "warmed_up": e.warmed_up.astype(float),
        }

    if est is not None and choice is not None:
        tables[f"estimate:{choice.name}"] = est_fields(est)
    for name, e in zip(shadow_names, shadow_est, strict=True):
        tables[f"estimate:{name}"] = est_fields(e)
    return tables


@dataclass
class BatchPlan:
    """Indices of the runs of one batch (into the list given to :func:`plan_batches`)."""

    key: tuple[Any, ...]
    index: list[int] = field(default_factory=list)


def plan_batches(configs: Sequence[RunConfig], max_batch: int = 500) -> list[BatchPlan]:
    """Group runs by :func:`batch_key` (first appearance order), each group cut into batches of at most
    ``max_batch`` runs of near-equal size."""
    groups: dict[tuple[Any, ...], list[int]] = {}
    for i, c in enumerate(configs):
        groups.setdefault(batch_key(c), []).append(i)
    out = []
    for key, idx in groups.items():
        n_batches = -(-len(idx) // max_batch)
        size = -(-len(idx) // n_batches)
        out += [BatchPlan(key, idx[j : j + size]) for j in range(0, len(idx), size)]
    return out


def run_batched(
    configs: Sequence[RunConfig],
    *,
    trajectories: Sequence[bool] | bool = False,
    settings: MetricOptions = DEFAULT_METRIC_OPTIONS,
    max_batch: int = 500,
    vectorised: bool = True,
    exact_learned: bool = False,
) -> list[BatchResult]:
    """Any list of supported runs: grouped into batches (:func:`plan_batches`), stepped batch by batch in this
    process; one result per run, in order."""
    keep = [trajectories] * len(configs) if isinstance(trajectories, bool) else list(trajectories)
    out: list[BatchResult | None] = [None] * len(configs)
    for plan in plan_batches(configs, max_batch):
        results = run_batch(
            [configs[i] for i in plan.index],
            trajectories=[keep[i] for i in plan.index],
            settings=settings,
            vectorised=vectorised,
            exact_learned=exact_learned,
        )
        for i, r in zip(plan.index, results, strict=True):
            out[i] = r
    assert all(r is not None for r in out)
    return out  # type: ignore[return-value]
