"""Identification data (Algorithm 1, step 1): the training set DTR and the test set DTE, 9250 samples each
(Section IV-A), generated from the plant core, plus closed-loop runs (recorded bags) as a second source.

Excitation — why not purely open loop
-------------------------------------
The paper records DTR/DTE "in open loop". On our plant (eq. 6) the pitch equilibria of a constant PWM,
k_pp U_θ = m g L cos θ, are stable only for θ < 0 (the helicopter hangs like a damped pendulum below the
horizontal); every θ > 0 equilibrium is unstable, so constant or dithered PWM around θ > 0 drifts off.
The closed loop, however, starts at θ(0) = 0.92 rad and tracks −0.7 → +0.2 rad, and a data set that never
visits θ > 0 would force the CNN to extrapolate. :class:`IdentificationExcitation` therefore uses

* a seeded piecewise target θ*(t) in [−1.0, 0.95] rad and ψ*(t) in [−0.35, 0.35] rad (levels held
  1.5–5 s / 2–8 s, reached by a step or by a smooth 0.5–3 s cosine ramp). The run starts like the closed
  loop, at θ(0) = 0.92 rad at rest, with a step to θ* in [−0.9, −0.5] rad (the closed loop's initial
  drop reaches θ̇ ≈ −5 rad/s and undershoots to θ ≈ −1.07 rad in our quick GPI check);
* hover feedforward U_θ = hover_pwm(θ*) (k_pp U_θ = m g L cos θ*) and the nominal decoupling
  U_ψ = −k_yp U_θ / k_yy of the main-rotor torque on yaw;
* a WEAK proportional feedback on the MEASURED angles only (no velocity): pitch gain drawn per segment in
  [3, 10] %PWM/rad (k_pp K ≥ 2.4 N·m/rad against the m g L sin θ ≤ 1.3 N·m/rad gravity destabilisation at
  θ = 0.92; the larger gains give the fast transients), yaw stiffness 0.8 N·m/rad. Segments whose start and
  end targets are below −0.25 rad are, with probability 1/2, run with the pitch feedback OFF (genuinely
  open loop; stable there);
* an additive seeded dither on both PWMs: a random-level staircase (levels U[−A, A], held 0.05–0.5 s) plus
  a three-tone multisine with random frequencies in [0.1, 3] Hz and random phases; A_θ = 0.6 %PWM,
  A_ψ = 0.4 %PWM (multisine 0.3 / 0.2 %PWM per tone).

Resulting ranges (committed DTR seed 1 / DTE seed 2): θ ∈ [−1.06, 1.05] / [−1.13, 0.98] rad, ψ ∈ ±0.43 /
±0.51 rad, |θ̇| up to 5.4 / 7.5 rad/s, |ψ̇| up to 1.0 / 0.8 rad/s (``meta['ranges']`` of each file).

The dither keeps the applied torque decorrelated from the angle, so the regressor → B θ̇ map the networks
learn is the plant's own (the feedback shapes which states are visited, not the relation between torque,
angle history and friction). Case 1 (φ ≡ 0) by default; ``disturbance_case`` 2 or 3 gives a disturbed
variant (there the nominal torque in the regressor differs from the true one, as on the rig).

Files: ``.npz`` (``numpy.load(path)`` works without pickle) holding float32 signals, int64 ``step``, and a
JSON ``meta`` string (dataset id = sha256 of the arrays, seed, Ts, excitation, parameters, sample count).
"""
from __future__ import annotations

import argparse
import bisect
import hashlib
import json
import math
import os
from dataclasses import asdict, dataclass, field
from pathlib import Path
from typing import Any, Mapping, Sequence

import numpy as np

from heli_common.params import HeliParams, hover_pwm
from heli_estimator.core.paths import package_resource_dir, source_resource_dir
from heli_estimator.core.narx import (ANGLE_FIELD, DEFAULT_ORDERS, TARGET_FIELD, TAU_FIELD, NarxOrder,
                                      build_regressors, contiguous_segments)

DATASET_FORMAT = "heli_estimator.narx_run"
DATASET_FORMAT_VERSION = 1
N_SAMPLES_PAPER = 9250  # Section IV-A
DEFAULT_TS_S = 0.010
TRAIN_SEED = 1  # DTR
TEST_SEED = 2  # DTE (≠ DTR)
TRAIN_FILE = "dtr_openloop_case1.npz"
TEST_FILE = "dte_openloop_case1.npz"

# Columns stored in a run (measurement + truth). ``step`` is int64; the rest float32 on disk.
MEASUREMENT_FIELDS = ("theta_rad", "psi_rad", "u_theta_pwm", "u_psi_pwm", "tau_theta_nominal_nm",
                      "tau_psi_nominal_nm")
# Velocities are not stored: θ̇ = friction_theta_nm / B_θ with the B of ``meta['params']``.
TRUTH_FIELDS = ("friction_theta_nm", "friction_psi_nm", "phi_rad")
# What a closed-loop source must provide at least (see :func:`run_from_arrays`).
REQUIRED_FIELDS = ("step", "theta_rad", "psi_rad", "tau_theta_nominal_nm", "tau_psi_nominal_nm",
                   "friction_theta_nm", "friction_psi_nm")
DATASET_ID_CHARS = 16


@dataclass(frozen=True)
class IdentificationExcitation:
    """Seeded PWM excitation of the data sets (see the module docstring for the design)."""

    seed: int
    duration_s: float
    theta_range_rad: tuple[float, float] = (-1.0, 0.95)
    theta_first_range_rad: tuple[float, float] = (-0.9, -0.5)
    psi_range_rad: tuple[float, float] = (-0.35, 0.35)
    theta_hold_range_s: tuple[float, float] = (1.5, 5.0)
    psi_hold_range_s: tuple[float, float] = (2.0, 8.0)
    ramp_range_s: tuple[float, float] = (0.5, 3.0)
    step_probability: float = 0.5
    theta_gain_range_pwm_per_rad: tuple[float, float] = (3.0, 10.0)
    psi_stiffness_nm_per_rad: float = 0.8
    open_loop_below_rad: float = -0.25
    open_loop_probability: float = 0.5
    theta_staircase_pwm: float = 0.6
    psi_staircase_pwm: float = 0.4
    staircase_hold_range_s: tuple[float, float] = (0.05, 0.5)
    theta_tone_pwm: float = 0.3
    psi_tone_pwm: float = 0.2
    tone_frequency_range_hz: tuple[float, float] = (0.1, 3.0)
    n_tones: int = 3
    _schedule: dict = field(init=False, repr=False, compare=False)

    def __post_init__(self) -> None:
        rng = np.random.default_rng(self.seed)
        sched = {
            "theta": self._targets(rng, self.theta_range_rad, self.theta_hold_range_s, open_loop=True,
                                   first_range=self.theta_first_range_rad),
            "psi": self._targets(rng, self.psi_range_rad, self.psi_hold_range_s, open_loop=False,
                                 first_range=self.psi_range_rad),
            "theta_stairs": self._staircase(rng, self.theta_staircase_pwm),
            "psi_stairs": self._staircase(rng, self.psi_staircase_pwm),
            "theta_tones": self._tones(rng), "psi_tones": self._tones(rng),
        }
        object.__setattr__(self, "_schedule", sched)

    # --- schedule construction -----------------------------------------------------------------------
    def _targets(self, rng, level_range, hold_range, open_loop: bool,
                 first_range) -> list[tuple[float, float, float, float, float]]:
        """Segments (t_start, ramp_s, level_from, level_to, pitch_gain_pwm_per_rad). The first segment steps
        from the initial state to a level in ``first_range`` (like the closed loop's initial drop)."""
        segs = []
        t, level = 0.0, float(rng.uniform(*first_range))
        prev = level
        while t < self.duration_s:
            ramp = 0.0 if (rng.random() < self.step_probability or not segs) else float(rng.uniform(*self.ramp_range_s))
            gain = float(rng.uniform(*self.theta_gain_range_pwm_per_rad))
            if open_loop and level < self.open_loop_below_rad and prev < self.open_loop_below_rad \
                    and segs and rng.random() < self.open_loop_probability:
                gain = 0.0
            segs.append((t, ramp, prev, level, gain))
            t += ramp + float(rng.uniform(*hold_range))
            prev, level = level, float(rng.uniform(*level_range))
        return segs

    def _staircase(self, rng, amplitude: float) -> tuple[np.ndarray, np.ndarray]:
        times, levels, t = [], [], 0.0
        while t < self.duration_s + 1.0:
            times.append(t)
            levels.append(float(rng.uniform(-amplitude, amplitude)))
            t += float(rng.uniform(*self.staircase_hold_range_s))
        return np.asarray(times), np.asarray(levels)

    def _tones(self, rng) -> tuple[np.ndarray, np.ndarray]:
        freqs = rng.uniform(*self.tone_frequency_range_hz, size=self.n_tones)
        phases = rng.uniform(0.0, 2.0 * math.pi, size=self.n_tones)
        return freqs, phases

    # --- evaluation -----------------------------------------------------------------------------------
    @staticmethod
    def _target_at(segs, t_s: float) -> tuple[float, float]:
        i = max(0, bisect.bisect_right([s[0] for s in segs], t_s) - 1)
        t0, ramp, a, b, gain = segs[i]
        if ramp <= 0.0 or t_s >= t0 + ramp:
            return b, gain
        blend = 0.5 - 0.5 * math.cos(math.pi * (t_s - t0) / ramp)
        return a + (b - a) * blend, gain

    @staticmethod
    def _stairs_at(stairs, t_s: float) -> float:
        times, levels = stairs
        return float(levels[max(0, int(np.searchsorted(times, t_s, side="right")) - 1)])

    @staticmethod
    def _tones_at(tones, amplitude: float, t_s: float) -> float:
        freqs, phases = tones
        return float(amplitude * np.sum(np.sin(2.0 * math.pi * freqs * t_s + phases)))

    def command(self, t_s: float, theta_meas_rad: float, psi_meas_rad: float,
                params: HeliParams) -> tuple[float, float]:
        """PWM (U_θ, U_ψ) for the period starting at t_s, from the measured angles at t_s."""
        s = self._schedule
        theta_ref, gain = self._target_at(s["theta"], t_s)
        psi_ref, _ = self._target_at(s["psi"], t_s)
        u_theta = hover_pwm(theta_ref, params) + self._stairs_at(s["theta_stairs"], t_s) \
            + self._tones_at(s["theta_tones"], self.theta_tone_pwm, t_s)
        u_theta += gain * (theta_ref - theta_meas_rad)
        yaw_torque_nm = self.psi_stiffness_nm_per_rad * (psi_ref - psi_meas_rad)
        u_psi = (yaw_torque_nm - params.k_yp * u_theta) / params.k_yy \
            + self._stairs_at(s["psi_stairs"], t_s) + self._tones_at(s["psi_tones"], self.psi_tone_pwm, t_s)
        return u_theta, u_psi

    def describe(self) -> dict[str, Any]:
        d = {k: v for k, v in asdict(self).items() if not k.startswith("_")}
        d["kind"] = "IdentificationExcitation: piecewise targets + hover feedforward + weak P feedback on " \
                    "measured angles (pitch feedback off in some θ*<-0.25 segments) + staircase/multisine dither"
        return d


@dataclass
class Run:
    """One contiguous (or gapped, for bags) record: per-step arrays + self-describing metadata."""

    arrays: dict[str, np.ndarray]
    meta: dict[str, Any]

    @property
    def dataset_id(self) -> str:
        return str(self.meta["dataset_id"])

    @property
    def n_samples(self) -> int:
        return int(self.arrays["step"].size)


def dataset_id(arrays: Mapping[str, np.ndarray]) -> str:
    """sha256 over the sorted field names and their float32/int64 bytes (stable across save/load)."""
    h = hashlib.sha256()
    for name in sorted(arrays):
        a = np.ascontiguousarray(arrays[name])
        h.update(name.encode())
        h.update(a.dtype.str.encode())
        h.update(a.tobytes())
    return h.hexdigest()[:DATASET_ID_CHARS]


def _canonical(arrays: Mapping[str, np.ndarray]) -> dict[str, np.ndarray]:
    out = {}
    for name, a in arrays.items():
        a = np.asarray(a)
        out[name] = a.astype(np.int64) if name == "step" else a.astype(np.float32)
    return out


def generate_openloop_run(seed: int, *, n_samples: int = N_SAMPLES_PAPER, ts_s: float = DEFAULT_TS_S,
                          params: HeliParams | None = None, disturbance_case: int = 1,
                          disturbance_seed: int | None = None, name: str = "") -> Run:
    """Simulate the identification experiment (module docstring) with the plant core; returns a Run.

    The plant starts as in Section IV-B (θ = 0.92 rad at rest) — PlantConfig defaults, 1 ms RK4.
    """
    from heli_plant.core.disturbance import make_disturbance
    from heli_plant.core.simulator import PlantConfig, PlantSimulator

    params = params if params is not None else HeliParams()
    duration_s = n_samples * ts_s
    config = PlantConfig(ts_s=ts_s)
    dist = make_disturbance(disturbance_case, seed=seed if disturbance_seed is None else disturbance_seed,
                            duration_s=duration_s, dt_s=config.dt_s)
    excitation = IdentificationExcitation(seed=seed, duration_s=duration_s)
    sim = PlantSimulator(params, config, dist)
    cols = {name_: np.empty(n_samples) for name_ in MEASUREMENT_FIELDS + TRUTH_FIELDS}
    step = np.arange(n_samples, dtype=np.int64)
    for k in range(n_samples):
        m, tr = sim.measurement(), sim.truth()
        for f in MEASUREMENT_FIELDS:
            cols[f][k] = getattr(m, f)
        for f in TRUTH_FIELDS:
            cols[f][k] = getattr(tr, f)
        sim.advance(*excitation.command(m.t_s, m.theta_rad, m.psi_rad, params))
    arrays = _canonical({"step": step, **cols})
    meta = {
        "format": DATASET_FORMAT, "format_version": DATASET_FORMAT_VERSION,
        "name": name or f"openloop_case{disturbance_case}_seed{seed}",
        "source": "openloop_simulation", "seed": int(seed), "ts_s": float(ts_s), "dt_s": config.dt_s,
        "n_samples": int(n_samples), "disturbance": dist.describe(), "excitation": excitation.describe(),
        "params": params.as_dict(),
        "initial_state": [config.theta0_rad, config.psi0_rad, config.theta_dot0_rad_s, config.psi_dot0_rad_s],
        "ranges": _ranges(arrays), "dataset_id": dataset_id(arrays),
    }
    return Run(arrays, meta)


def _ranges(arrays: Mapping[str, np.ndarray]) -> dict[str, list[float]]:
    return {k: [float(np.min(v)), float(np.max(v))] for k, v in arrays.items() if k != "step" and v.size}


def save_run(run: Run, path: str | os.PathLike) -> Path:
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    np.savez_compressed(path, meta=np.asarray(json.dumps(run.meta, sort_keys=True)), **run.arrays)
    return path


def load_run(path: str | os.PathLike) -> Run:
    """Load a run written by :func:`save_run`; a missing/corrupt file or a wrong id is a ValueError naming it."""
    path = Path(path)
    if not path.is_file():
        raise FileNotFoundError(f"data set {path} not found")
    try:
        with np.load(path, allow_pickle=False) as z:
            meta = json.loads(str(z["meta"]))
            arrays = {k: z[k] for k in z.files if k != "meta"}
    except (OSError, ValueError, KeyError, json.JSONDecodeError) as exc:
        raise ValueError(f"data set {path} is not a readable heli_estimator run: {exc}") from exc
    if meta.get("format") != DATASET_FORMAT:
        raise ValueError(f"data set {path}: format {meta.get('format')!r} is not {DATASET_FORMAT!r}")
    if dataset_id(arrays) != meta.get("dataset_id"):
        raise ValueError(f"data set {path}: content does not match its dataset_id {meta.get('dataset_id')}")
    return Run(arrays, meta)


def run_from_arrays(arrays: Mapping[str, Any], *, ts_s: float, source: str,
                    extra_meta: Mapping[str, Any] | None = None) -> Run:
    """A Run from per-step closed-loop arrays (e.g. a recorded bag: measurement fields joined with truth
    fields by ``step``). Required fields: :data:`REQUIRED_FIELDS`. Rows are sorted by step and duplicates
    dropped; gaps in ``step`` are kept (regressors never span them, see :func:`axis_dataset`)."""
    missing = [f for f in REQUIRED_FIELDS if f not in arrays]
    if missing:
        raise ValueError(f"{source}: missing field(s) {missing}; need {list(REQUIRED_FIELDS)}")
    step = np.asarray(arrays["step"], dtype=np.int64).ravel()
    n = step.size
    cols = {}
    for f in set(REQUIRED_FIELDS) | (set(arrays) & set(MEASUREMENT_FIELDS + TRUTH_FIELDS)):
        a = np.asarray(arrays[f]).ravel()
        if a.size != n:
            raise ValueError(f"{source}: field {f!r} has {a.size} samples, 'step' has {n}")
        cols[f] = a
    order = np.argsort(step, kind="stable")
    step_sorted = step[order]
    keep = np.concatenate([[True], np.diff(step_sorted) != 0]) if n else np.zeros(0, bool)
    sel = order[keep]
    cols = {f: a[sel] for f, a in cols.items()}
    finite = np.all([np.isfinite(cols[f].astype(float)) for f in cols if f != "step"], axis=0) if n else keep
    if not np.all(finite):
        raise ValueError(f"{source}: {int(np.sum(~finite))} row(s) hold non-finite values")
    arrays_c = _canonical(cols)
    meta = {"format": DATASET_FORMAT, "format_version": DATASET_FORMAT_VERSION, "name": source,
            "source": "closed_loop_arrays", "ts_s": float(ts_s), "n_samples": int(arrays_c["step"].size),
            "n_segments": len(contiguous_segments(arrays_c["step"])), "ranges": _ranges(arrays_c),
            "dataset_id": dataset_id(arrays_c), **dict(extra_meta or {})}
    return Run(arrays_c, meta)


def run_from_bag(bag_dir: str | os.PathLike, *, ts_s: float | None = None) -> Run:
    """Read a recorded bag (measurement + plant-truth topics) and join them by ``step``."""
    from heli_common import topics
    from heli_common.bags import read_bag

    data = read_bag(bag_dir, topics=[topics.MEASUREMENT, topics.PLANT_TRUTH])
    if topics.MEASUREMENT not in data or topics.PLANT_TRUTH not in data:
        raise ValueError(f"bag {bag_dir}: needs both {topics.MEASUREMENT} and {topics.PLANT_TRUTH}")
    meas, truth = data[topics.MEASUREMENT], data[topics.PLANT_TRUTH]
    m_step = np.asarray(meas["step"], dtype=np.int64)
    t_step = np.asarray(truth["step"], dtype=np.int64)
    common, mi, ti = np.intersect1d(m_step, t_step, return_indices=True)
    joined: dict[str, np.ndarray] = {"step": common}
    for f in MEASUREMENT_FIELDS:
        if f in meas:
            joined[f] = np.asarray(meas[f], dtype=float)[mi]
    for f in TRUTH_FIELDS:
        if f in truth:
            joined[f] = np.asarray(truth[f], dtype=float)[ti]
    if ts_s is None:
        stamps = np.asarray(meas.get("header.stamp_s", []), dtype=float)[mi] if "header.stamp_s" in meas else None
        if stamps is not None and stamps.size > 1 and np.all(np.diff(common) > 0):
            ts_s = float(np.median(np.diff(stamps) / np.diff(common)))
        else:
            ts_s = DEFAULT_TS_S
    bag = Path(bag_dir).resolve()
    label = bag.parent.name if bag.name == "bag" else bag.name  # runs/<run>/bag -> <run>
    return run_from_arrays(joined, ts_s=ts_s, source=f"bag:{label}",
                           extra_meta={"bag_dir": str(bag_dir)})


def axis_dataset(runs: Sequence[Run], axis: str, order: NarxOrder | None = None) -> tuple[np.ndarray, np.ndarray]:
    """Stack eq. (10) regressors X (n, r₁+r₂+2) and targets y = β(k) (n,) of ``axis`` over runs, only full
    rows (k ≥ max(r₁, r₂)) of contiguous segments. float64."""
    order = order if order is not None else DEFAULT_ORDERS[axis]
    xs, ys = [], []
    for run in runs:
        a = run.arrays
        for seg in contiguous_segments(a["step"]):
            x = build_regressors(a[TAU_FIELD[axis]][seg], a[ANGLE_FIELD[axis]][seg], order)
            if x.shape[0]:
                xs.append(x)
                ys.append(np.asarray(a[TARGET_FIELD[axis]][seg], dtype=np.float64)[order.warmup_steps:])
    if not xs:
        raise ValueError(f"no full {axis} regressor rows in the given runs (too short?)")
    return np.concatenate(xs), np.concatenate(ys)


def default_data_dir() -> Path:
    """``share/heli_estimator/data`` when installed (ament index), else ``src/heli_estimator/data``."""
    return package_resource_dir("data")


def load_or_generate_openloop(which: str, *, data_dir: str | os.PathLike | None = None,
                              generate_if_missing: bool = True) -> Run:
    """DTR (``which='train'``) or DTE (``'test'``) from ``data_dir``; generated (and saved) if absent."""
    if which not in ("train", "test"):
        raise ValueError(f"which must be 'train' or 'test', got {which!r}")
    data_dir = Path(data_dir) if data_dir is not None else default_data_dir()
    path = data_dir / (TRAIN_FILE if which == "train" else TEST_FILE)
    if path.is_file():
        return load_run(path)
    if not generate_if_missing:
        raise FileNotFoundError(f"data set {path} not found")
    seed = TRAIN_SEED if which == "train" else TEST_SEED
    run = generate_openloop_run(seed, name=f"{'DTR' if which == 'train' else 'DTE'}_openloop_case1")
    save_run(run, path)
    return run


def main(argv: Sequence[str] | None = None) -> None:
    ap = argparse.ArgumentParser(description="Generate the open-loop identification data sets DTR/DTE.")
    ap.add_argument("--out", default=None, help="output directory (default: src/heli_estimator/data)")
    ap.add_argument("--n-samples", type=int, default=N_SAMPLES_PAPER)
    ap.add_argument("--ts", type=float, default=DEFAULT_TS_S, help="sample period Ts [s]")
    ap.add_argument("--case", type=int, default=1, help="disturbance case (1: φ ≡ 0)")
    ap.add_argument("--train-seed", type=int, default=TRAIN_SEED)
    ap.add_argument("--test-seed", type=int, default=TEST_SEED)
    args = ap.parse_args(argv)
    if args.train_seed == args.test_seed:
        raise SystemExit("DTR and DTE must use different seeds (Algorithm 1: DTR ≠ DTE)")
    out = Path(args.out) if args.out else source_resource_dir("data")
    suffix = f"case{args.case}" + ("" if abs(args.ts - DEFAULT_TS_S) < 1e-12 else f"_ts{args.ts:g}")
    for tag, seed in (("dtr", args.train_seed), ("dte", args.test_seed)):
        run = generate_openloop_run(seed, n_samples=args.n_samples, ts_s=args.ts, disturbance_case=args.case,
                                    name=f"{tag.upper()}_openloop_{suffix}")
        path = save_run(run, out / f"{tag}_openloop_{suffix}.npz")
        r = run.meta["ranges"]
        print(f"{path}: id {run.dataset_id}, θ {r['theta_rad']}, ψ {r['psi_rad']}, "
              f"βθ {r['friction_theta_nm']}, βψ {r['friction_psi_nm']} N·m")


if __name__ == "__main__":
    main()
