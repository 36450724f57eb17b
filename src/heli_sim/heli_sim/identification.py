"""The identification experiment (Algorithm 1, step 1): the training set DTR and the test set DTE (Section
IV-A: 9250 samples each at Ts = 10 ms), simulated with the plant core and its sensor model and returned /
written as :class:`~heli_estimator.core.dataset.NarxDataset` files (closed-loop bags are the second source,
read by :func:`heli_estimator.core.dataset.dataset_from_bag`).

    python -m heli_sim.identification [--out DIR] [--n-samples N] [--ts TS] [--sensors PRESET] [--case C]
        [--train-seed S] [--test-seed S]

writes ``dtr_openloop_<suffix>.npz`` and ``dte_openloop_<suffix>.npz`` (default: the committed
``src/heli_estimator/data/dtr_openloop_case1.npz`` / ``dte_openloop_case1.npz``; ``<suffix>`` = ``case<C>``,
plus ``_<PRESET>`` for sensors other than ``exact`` and ``_ts<TS>`` at a non-default Ts). The default length
is 92.5 s at any Ts (9250 samples at 10 ms, 92500 at 1 ms: the same excitation, the same coverage of the
states). The committed sets (``make`` has no target for them; regenerate by hand):

    python -m heli_sim.identification                                  # exact, 10 ms (the paper's)
    python -m heli_sim.identification --sensors realistic              # Quanser encoders, 10 ms
    python -m heli_sim.identification --ts 0.001                       # exact, 1 ms
    python -m heli_sim.identification --sensors realistic --ts 0.001   # Quanser encoders, 1 ms

Sensors — as a rig records
--------------------------
The regressor angles (``theta_rad``, ``psi_rad``) are the MEASURED angles of the plant's sensor model
(:mod:`heli_plant.core.sensors`; ``realistic``: quantised by the 4096 / 8192 counts/rev encoders), and the
excitation's feedback reads them too; the targets ``friction_*_nm`` stay the TRUE friction B·γ̇ (plant
truth). The sensor draws (noise, bias of ``noisy``) come from the set's seed. ``meta['sensors']`` records
the preset and its fields; an exact set carries no such key, so that the committed exact 10 ms files
regenerate bit for bit.

Randomised sensors — a sensor model per segment
------------------------------------------------
``--sensors randomised`` (:func:`generate_randomised_dataset`) writes the data of the ``randomised`` checkpoint
family: DTR = :data:`RANDOMISED_SEGMENTS` segments (10; DTE 4), each a whole run of this experiment with its
own excitation seed (:func:`segment_seed`) and a sensor model drawn from
:data:`heli_sim.sensor_distribution.DEFAULT_SENSOR_DISTRIBUTION` (resolution, noise, bias, delay 0–2
samples), concatenated with a gap in ``step``. Targets: the true B·γ̇ (docs/decisions.md#randomised-sensor-training).

    python -m heli_sim.identification --sensors randomised             # 10 ms (committed)
    python -m heli_sim.identification --sensors randomised --ts 0.001  # 1 ms (committed, 34 MB)

Length at 1 ms — the same 92.5 s, not the same 9250 samples
-----------------------------------------------------------
The first 9.25 s of the excitation (9250 samples at 1 ms) hold the initial drop and a few pitch levels:
θ ∈ [−0.91, 0.92] rad, |θ̇| ≤ 4.3 rad/s, ψ ∈ [−0.36, 0.29] rad, |ψ̇| ≤ 0.49 rad/s, against [−1.06, 1.05] rad,
5.2 rad/s, ±0.43 rad and 1.0 rad/s in 92.5 s (DTR, seed 1) — a network trained on 9.25 s would extrapolate
in the closed loop. 92.5 s at 1 ms costs 10× the samples (2.3–2.8 MB per file) but not 10× the training:
the training budget counts optimiser steps (:mod:`heli_estimator.train`), and neighbouring 1 ms rows are
nearly redundant, so the 1 ms sets buy coverage, not time.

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

File format: :mod:`heli_estimator.core.dataset`.
"""

from __future__ import annotations

import argparse
import bisect
import math
from collections.abc import Sequence
from dataclasses import asdict, dataclass, field, replace
from pathlib import Path
from typing import Any

import numpy as np

from heli_common.command_line import parse_args, prog
from heli_common.params import HeliParams, hover_pwm
from heli_common.sensing import (
    ACTUATOR_PRESET_IDEAL,
    PRESET_CUSTOM,
    SENSOR_FAMILY_RANDOMISED,
    SENSOR_PRESETS,
    TRAINING_SENSOR_SETS,
    ActuatorConfig,
    SensorConfig,
)
from heli_common.timing import DEFAULT_TS_S
from heli_estimator.core.dataset import (
    MEASUREMENT_FIELDS,
    OPENLOOP_CASE,
    TEST,
    TEST_SEED,
    TRAIN,
    TRAIN_SEED,
    TRUTH_FIELDS,
    NarxDataset,
    default_n_samples,
    make_dataset,
    openloop_file_name,
    openloop_set_name,
    save_dataset,
    sensors_meta,
)
from heli_estimator.core.paths import DATA_DIR_NAME, source_resource_dir
from heli_plant.core.disturbance import make_disturbance
from heli_plant.core.simulator import PlantConfig, PlantSimulator
from heli_sim.sensor_distribution import DEFAULT_SENSOR_DISTRIBUTION, SensorDistribution

# One target segment: (t_start_s, ramp_s, level_from, level_to, pitch_gain_pwm_per_rad).
Segment = tuple[float, float, float, float, float]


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
    _schedule: dict[str, Any] = field(init=False, repr=False, compare=False)

    def __post_init__(self) -> None:
        rng = np.random.default_rng(self.seed)
        sched = {
            "theta": self._targets(
                rng,
                self.theta_range_rad,
                self.theta_hold_range_s,
                open_loop=True,
                first_range=self.theta_first_range_rad,
            ),
            "psi": self._targets(
                rng, self.psi_range_rad, self.psi_hold_range_s, open_loop=False, first_range=self.psi_range_rad
            ),
            "theta_stairs": self._staircase(rng, self.theta_staircase_pwm),
            "psi_stairs": self._staircase(rng, self.psi_staircase_pwm),
            "theta_tones": self._tones(rng),
            "psi_tones": self._tones(rng),
        }
        object.__setattr__(self, "_schedule", sched)

    # --- schedule construction -----------------------------------------------------------------------
    def _targets(
        self,
        rng: np.random.Generator,
        level_range: tuple[float, float],
        hold_range: tuple[float, float],
        open_loop: bool,
        first_range: tuple[float, float],
    ) -> list[Segment]:
        """Segments (t_start, ramp_s, level_from, level_to, pitch_gain_pwm_per_rad). The first segment steps
        from the initial state to a level in ``first_range`` (like the closed loop's initial drop)."""
        segs: list[Segment] = []
        t, level = 0.0, float(rng.uniform(*first_range))
        prev = level
        while t < self.duration_s:
            ramp = 0.0 if (rng.random() < self.step_probability or not segs) else float(rng.uniform(*self.ramp_range_s))
            gain = float(rng.uniform(*self.theta_gain_range_pwm_per_rad))
            if (
                open_loop
                and level < self.open_loop_below_rad
                and prev < self.open_loop_below_rad
                and segs
                and rng.random() < self.open_loop_probability
            ):
                gain = 0.0
            segs.append((t, ramp, prev, level, gain))
            t += ramp + float(rng.uniform(*hold_range))
            prev, level = level, float(rng.uniform(*level_range))
        return segs

    def _staircase(self, rng: np.random.Generator, amplitude: float) -> tuple[np.ndarray, np.ndarray]:
        times, levels, t = [], [], 0.0
        while t < self.duration_s + 1.0:
            times.append(t)
            levels.append(float(rng.uniform(-amplitude, amplitude)))
            t += float(rng.uniform(*self.staircase_hold_range_s))
        return np.asarray(times), np.asarray(levels)

    def _tones(self, rng: np.random.Generator) -> tuple[np.ndarray, np.ndarray]:
        freqs = rng.uniform(*self.tone_frequency_range_hz, size=self.n_tones)
        phases = rng.uniform(0.0, 2.0 * math.pi, size=self.n_tones)
        return freqs, phases

    # --- evaluation -----------------------------------------------------------------------------------
    @staticmethod
    def _target_at(segs: Sequence[Segment], t_s: float) -> tuple[float, float]:
        i = max(0, bisect.bisect_right([s[0] for s in segs], t_s) - 1)
        t0, ramp, a, b, gain = segs[i]
        if ramp <= 0.0 or t_s >= t0 + ramp:
            return b, gain
        blend = 0.5 - 0.5 * math.cos(math.pi * (t_s - t0) / ramp)
        return a + (b - a) * blend, gain

    @staticmethod
    def _stairs_at(stairs: tuple[np.ndarray, np.ndarray], t_s: float) -> float:
        times, levels = stairs
        return float(levels[max(0, int(np.searchsorted(times, t_s, side="right")) - 1)])

    @staticmethod
    def _tones_at(tones: tuple[np.ndarray, np.ndarray], amplitude: float, t_s: float) -> float:
        freqs, phases = tones
        return float(amplitude * np.sum(np.sin(2.0 * math.pi * freqs * t_s + phases)))

    def command(
        self, t_s: float, theta_meas_rad: float, psi_meas_rad: float, params: HeliParams
    ) -> tuple[float, float]:
        """PWM (U_θ, U_ψ) for the period starting at t_s, from the measured angles at t_s."""
        s = self._schedule
        theta_ref, gain = self._target_at(s["theta"], t_s)
        psi_ref, _ = self._target_at(s["psi"], t_s)
        u_theta = (
            hover_pwm(theta_ref, params)
            + self._stairs_at(s["theta_stairs"], t_s)
            + self._tones_at(s["theta_tones"], self.theta_tone_pwm, t_s)
        )
        u_theta += gain * (theta_ref - theta_meas_rad)
        yaw_torque_nm = self.psi_stiffness_nm_per_rad * (psi_ref - psi_meas_rad)
        u_psi = (
            (yaw_torque_nm - params.k_yp * u_theta) / params.k_yy
            + self._stairs_at(s["psi_stairs"], t_s)
            + self._tones_at(s["psi_tones"], self.psi_tone_pwm, t_s)
        )
        return u_theta, u_psi

    def describe(self) -> dict[str, Any]:
        d = {k: v for k, v in asdict(self).items() if not k.startswith("_")}
        d["kind"] = (
            "IdentificationExcitation: piecewise targets + hover feedforward + weak P feedback on "
            "measured angles (pitch feedback off in some θ*<-0.25 segments) + staircase/multisine dither"
        )
        return d


def generate_openloop_dataset(
    seed: int,
    *,
    n_samples: int | None = None,
    ts_s: float = DEFAULT_TS_S,
    params: HeliParams | None = None,
    disturbance_case: int = OPENLOOP_CASE,
    disturbance_seed: int | None = None,
    name: str = "",
    sensors: SensorConfig | None = None,
    actuators: ActuatorConfig | None = None,
) -> NarxDataset:
    """Simulate the identification experiment (module docstring) with the plant core; returns the data set.

    The plant starts as in Section IV-B (θ = 0.92 rad at rest) — PlantConfig defaults, 1 ms RK4. ``n_samples``
    None: 92.5 s (:func:`~heli_estimator.core.dataset.default_n_samples`). ``sensors`` (default exact): the
    sensor model of the recorded angles, its draws seeded by ``seed``; ``actuators`` (default ideal): the rotor
    model.
    """
    params = params if params is not None else HeliParams()
    sensors = sensors if sensors is not None else SensorConfig()
    actuators = actuators if actuators is not None else ActuatorConfig()
    n_samples = default_n_samples(ts_s) if n_samples is None else int(n_samples)
    duration_s = n_samples * ts_s
    config = PlantConfig(ts_s=ts_s, sensors=sensors, actuators=actuators, sensor_seed=int(seed))
    dist = make_disturbance(
        disturbance_case,
        seed=seed if disturbance_seed is None else disturbance_seed,
        duration_s=duration_s,
        dt_s=config.dt_s,
    )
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
    # Exact sensors add no 'sensors' entry: the committed exact sets keep their metadata byte for byte.
    sensor_meta = {} if sensors.exact and sensors.preset == "exact" else {"sensors": sensors_meta(sensors)}
    return make_dataset(
        {"step": step, **cols},
        name=name or f"openloop_case{disturbance_case}_seed{seed}",
        source="openloop_simulation",
        seed=int(seed),
        ts_s=float(ts_s),
        dt_s=config.dt_s,
        n_samples=int(n_samples),
        disturbance=dist.describe(),
        excitation=excitation.describe(),
        params=params.as_dict(),
        initial_state=[config.theta0_rad, config.psi0_rad, config.theta_dot0_rad_s, config.psi_dot0_rad_s],
        **sensor_meta,
    )


# The randomised family (docs/decisions.md#randomised-sensor-training): DTR and DTE seeds of their own (the
# presets' sets use 1 and 2), so no segment repeats an excitation of another set.
RANDOMISED_TRAIN_SEED = 11
RANDOMISED_TEST_SEED = 12
RANDOMISED_SEGMENTS = {TRAIN: 10, TEST: 4}
_DRAW_STREAM = 0xD15E  # the SeedSequence word of the per-segment sensor draws


def segment_seed(seed: int, segment: int) -> int:
    """The excitation / sensor seed of segment ``segment`` of a randomised set of seed ``seed``."""
    return 1000 * int(seed) + int(segment)


def generate_randomised_dataset(
    seed: int,
    *,
    n_segments: int,
    n_samples: int | None = None,
    ts_s: float = DEFAULT_TS_S,
    distribution: SensorDistribution = DEFAULT_SENSOR_DISTRIBUTION,
    disturbance_case: int = OPENLOOP_CASE,
    name: str = "",
) -> NarxDataset:
    """The ``randomised`` identification data: ``n_segments`` runs of the identification experiment, each
    with its own excitation seed (:func:`segment_seed`) and a sensor model drawn from ``distribution``
    (optionally a true-friction scale and a rotor lag), concatenated with a gap in ``step`` between
    segments (no eq. (10) window spans two). Regressor angles as measured, targets the true B·γ̇ of the
    segment's plant. ``n_samples``: per segment (default 92.5 s)."""
    if n_segments < 1:
        raise ValueError(f"n_segments must be >= 1, got {n_segments}")
    rng = np.random.default_rng(np.random.SeedSequence([int(seed), _DRAW_STREAM]))
    nominal = HeliParams()
    parts: list[NarxDataset] = []
    draws = []
    for i in range(n_segments):
        draw = distribution.draw(rng)
        params = replace(
            nominal,
            b_theta_nms_rad=nominal.b_theta_nms_rad * draw.friction_scale,
            b_psi_nms_rad=nominal.b_psi_nms_rad * draw.friction_scale,
        )
        lag = draw.rotor_lag_s
        actuators = ActuatorConfig(lag, lag, preset=PRESET_CUSTOM) if lag > 0.0 else ActuatorConfig()
        parts.append(
            generate_openloop_dataset(
                segment_seed(seed, i),
                n_samples=n_samples,
                ts_s=ts_s,
                params=params,
                disturbance_case=disturbance_case,
                sensors=draw.sensors,
                actuators=actuators,
            )
        )
        draws.append({**draw.describe(), "excitation_seed": segment_seed(seed, i)})
    offset = 0
    cols: dict[str, list[np.ndarray]] = {}
    for part in parts:
        for key, values in part.arrays.items():
            cols.setdefault(key, []).append(values + offset if key == "step" else values)
        offset += part.n_samples + 1  # one missing step: a gap between segments
    first = parts[0].meta
    return make_dataset(
        {key: np.concatenate(values) for key, values in cols.items()},
        name=name or f"openloop_case{disturbance_case}_randomised_seed{seed}",
        source="openloop_simulation_randomised",
        seed=int(seed),
        ts_s=float(ts_s),
        dt_s=first["dt_s"],
        n_samples=int(sum(p.n_samples for p in parts)),
        n_segments=int(n_segments),
        segments=draws,
        disturbance=first["disturbance"],
        excitation={**first["excitation"], "seed": "per segment (segments[i].excitation_seed)"},
        params=nominal.as_dict(),
        actuators=ACTUATOR_PRESET_IDEAL if distribution.rotor_lag_range_s is None else "per segment",
        initial_state=first["initial_state"],
        sensors={"preset": SENSOR_FAMILY_RANDOMISED, "distribution": distribution.describe()},
    )


def main(argv: Sequence[str] | None = None) -> None:
    """``python -m heli_sim.identification``: generate and write DTR and DTE (module docstring)."""
    ap = argparse.ArgumentParser(
        prog=prog("python -m heli_sim.identification"),
        description="Generate the open-loop identification data sets DTR/DTE.",
    )
    ap.add_argument("--out", default=None, help="output directory (default: src/heli_estimator/data)")
    ap.add_argument("--n-samples", type=int, default=None, help="samples per set (default: 92.5 s at --ts)")
    ap.add_argument("--ts", type=float, default=DEFAULT_TS_S, help="sample period Ts [s]")
    ap.add_argument(
        "--sensors",
        choices=sorted(TRAINING_SENSOR_SETS),
        default="exact",
        help="sensor preset of the measured angles (heli_common.sensing), or 'randomised': a sensor model "
        "drawn per segment (heli_sim.sensor_distribution)",
    )
    ap.add_argument(
        "--segments",
        type=int,
        nargs=2,
        default=None,
        metavar=("DTR", "DTE"),
        help=f"randomised: segments of DTR and DTE (default {RANDOMISED_SEGMENTS[TRAIN]} "
        f"{RANDOMISED_SEGMENTS[TEST]}), each --n-samples long",
    )
    ap.add_argument("--case", type=int, default=OPENLOOP_CASE, help="disturbance case (1: φ ≡ 0)")
    ap.add_argument(
        "--train-seed", type=int, default=None, help=f"default {TRAIN_SEED} ({RANDOMISED_TRAIN_SEED} randomised)"
    )
    ap.add_argument(
        "--test-seed", type=int, default=None, help=f"default {TEST_SEED} ({RANDOMISED_TEST_SEED} randomised)"
    )
    args = parse_args(ap, argv)
    randomised = args.sensors == SENSOR_FAMILY_RANDOMISED
    train_seed = (
        args.train_seed if args.train_seed is not None else (RANDOMISED_TRAIN_SEED if randomised else TRAIN_SEED)
    )
    test_seed = args.test_seed if args.test_seed is not None else (RANDOMISED_TEST_SEED if randomised else TEST_SEED)
    if train_seed == test_seed:
        raise SystemExit("DTR and DTE must use different seeds (Algorithm 1: DTR ≠ DTE)")
    if args.segments is not None and not randomised:
        raise SystemExit("--segments is for --sensors randomised")
    segments = dict(zip((TRAIN, TEST), args.segments, strict=True)) if args.segments else RANDOMISED_SEGMENTS
    out = Path(args.out) if args.out else source_resource_dir(DATA_DIR_NAME)
    for which, seed in ((TRAIN, train_seed), (TEST, test_seed)):
        set_name = openloop_set_name(which, args.case, args.ts, args.sensors)
        if randomised:
            dataset = generate_randomised_dataset(
                seed,
                n_segments=segments[which],
                n_samples=args.n_samples,
                ts_s=args.ts,
                disturbance_case=args.case,
                name=set_name,
            )
        else:
            dataset = generate_openloop_dataset(
                seed,
                n_samples=args.n_samples,
                ts_s=args.ts,
                disturbance_case=args.case,
                sensors=SENSOR_PRESETS[args.sensors],
                name=set_name,
            )
        path = save_dataset(dataset, out / openloop_file_name(which, args.case, args.ts, args.sensors))
        r = dataset.meta["ranges"]
        print(
            f"{path}: id {dataset.dataset_id}, {dataset.n_samples} samples, sensors {args.sensors}, "
            f"θ {r['theta_rad']}, ψ {r['psi_rad']}, βθ {r['friction_theta_nm']}, βψ {r['friction_psi_nm']} N·m"
        )


if __name__ == "__main__":
    main()
