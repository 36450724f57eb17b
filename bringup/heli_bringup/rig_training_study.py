"""``python -m heli_bringup.rig_training_study``: a rig that is not the paper's, its learned estimator trained on
its own bags, and the paper's scheme on it (docs/decisions.md#rig-training; run once, the result is quoted
there, not a test).

1. **The rig**: Table 4 with every parameter of eq. (6) (J_p, J_y, m_h, L_cm, the four K's, B_θ, B_ψ) moved by
   ±25 % (the sign drawn per parameter from ``--seed``), rotor lag and slew of the ``realistic`` actuators, the
   ``realistic`` encoders. Its model file is written to ``OUT/rig.yaml``: the rig's true values, standing in
   for what ``heli-sil identify`` will write.
2. **Its bags**: ``--bags`` runs of the identification experiment (:class:`heli_sim.identification.
   IdentificationExcitation`, 92.5 s each, seeds 501, 502, …) on the rig, simulated at the core level and
   written as a rig records them: ``/heli/measurement`` and ``/heli/command``, no plant truth.
3. **Training**: ``heli-sil train --data OUT/bags/* --model-file OUT/rig.yaml --model cnn --out OUT/models
   --orders 8 8 18 10`` with ``make train``'s 10 ms budget (or ``--max-steps``): the θ window over 80 ms, not
   the paper's 40 ms (:data:`STUDY_ORDERS`; ``--orders 4 4 18 10`` for the paper's).
4. **The loop**: the paper's scheme (feedforward of eq. (25) + GPI, Table 1 gains) with the rig's model as its
   nominal model, on the rig, 120 s of disturbance cases 1–3, fed by the truth oracle, by the rig-trained CNN
   (``model_dir: OUT/models``), by the shipped ``realistic`` CNN (trained on Table 4) and by the Kalman filter;
   IAE from 45 s per axis, and each one's ratio to the oracle's. Written to ``OUT/study.json`` and printed.

    python -m heli_bringup.rig_training_study --out runs/rig-study [--bags 4] [--max-steps N] [--seed 24]
        [--orders 8 8 18 10]
"""

from __future__ import annotations

import argparse
import dataclasses
import json
import math
import sys
import time
from collections.abc import Sequence
from pathlib import Path
from typing import Any

import numpy as np

from heli_common.model_file import RigModel, write_model
from heli_common.params import HeliParams
from heli_common.sensing import ACTUATOR_PRESETS, SENSOR_PRESETS
from heli_common.signals import AXES

PERTURBED = (
    "j_eq_p_kgm2",
    "j_eq_y_kgm2",
    "m_h_kg",
    "l_cm_m",
    "k_pp",
    "k_yp",
    "k_yy",
    "k_py",
    "b_theta_nms_rad",
    "b_psi_nms_rad",
)
SCALE = 0.25
TS_S = 0.01
BAG_SEED0 = 501
BAG_DURATION_S = 92.5
LOOP_DURATION_S = 120.0
LOOP_SEED = 2424
WINDOW_START_S = 45.0
SENSORS = "realistic"
ESTIMATORS = ("truth", "cnn_rig", "cnn_shipped", "kalman")
# θ over 80 ms instead of the paper's 40 ms: with 4096 counts/rev the velocity resolution of the angle window,
# q / (r₂ Ts), is 0.038 rad/s at r₂ = 4 and 0.019 at 8 (docs/decisions.md#rig-training); ψ keeps the paper's.
STUDY_ORDERS = (8, 8, 18, 10)


def rig_model(seed: int) -> RigModel:
    """Table 4 with each parameter of :data:`PERTURBED` × (1 ± :data:`SCALE`), the signs drawn from ``seed``;
    the realistic actuators."""
    signs = np.random.default_rng(seed).choice([-1.0, 1.0], size=len(PERTURBED))
    base = HeliParams()
    values = {name: getattr(base, name) * (1.0 + SCALE * s) for name, s in zip(PERTURBED, signs, strict=True)}
    return RigModel(
        params=dataclasses.replace(base, **values),
        actuators=ACTUATOR_PRESETS["realistic"],
        name=f"rig_pm25_seed{seed}",
        description=f"Table 4 with {', '.join(PERTURBED)} each x(1 ± {SCALE:g}) (signs from seed {seed})",
        source={"tool": "heli_bringup.rig_training_study", "truth": "the simulated rig's own values"},
    )


def write_bags(model: RigModel, out: Path, n_bags: int) -> list[Path]:
    from heli_bringup.record_bag import RIG_TOPICS, write_record_bag
    from heli_sim.reference_error import simulate_identification

    paths = []
    for i in range(n_bags):
        seed = BAG_SEED0 + i
        record = simulate_identification(model, SENSOR_PRESETS[SENSORS], TS_S, BAG_DURATION_S, seed)
        path = out / f"ident_{seed}" / "bag"
        scenario = {"name": f"ident_{seed}", "ts_s": TS_S, "duration_s": BAG_DURATION_S, "sensors": {"preset": SENSORS}}
        paths.append(write_record_bag(record, path, RIG_TOPICS, ts_s=TS_S, scenario=scenario))
    return paths


def closed_loop(model: RigModel, case: int, estimator: str, model_dir: Path) -> dict[str, Any]:
    """One 120 s run of the paper's scheme on the rig (nominal model = the rig's model) with ``estimator``."""
    from heli_common.schemes import SCHEME_FEEDFORWARD_ESTIMATES
    from heli_controller.core.catalogue import make_controller
    from heli_controller.core.contract import ControllerSetup
    from heli_controller.core.references import ReferenceSpec
    from heli_estimator.core.registry import make_estimator
    from heli_plant.core.disturbance import make_disturbance
    from heli_plant.core.simulator import PlantConfig, PlantSimulator
    from heli_sim.batched_metrics import kept_tracking
    from heli_sim.closed_loop import run_closed_loop

    sensors = SENSOR_PRESETS[SENSORS]
    config = PlantConfig(
        ts_s=TS_S, sensors=sensors, actuators=model.actuators, saturation=model.limits, sensor_seed=LOOP_SEED
    )
    n = int(round(LOOP_DURATION_S / TS_S))
    plant = PlantSimulator(
        model.params, config, make_disturbance(case, seed=LOOP_SEED, duration_s=LOOP_DURATION_S, dt_s=config.dt_s)
    )
    name, options = {
        "truth": ("truth", {}),
        "cnn_rig": ("cnn", {"model_dir": str(model_dir)}),
        "cnn_shipped": ("cnn", {}),
        "kalman": ("kalman", {}),
    }[estimator]
    est = make_estimator(name, ts_s=TS_S, params=model.params, options=options, sensors=sensors)
    controller = make_controller(SCHEME_FEEDFORWARD_ESTIMATES, ControllerSetup(TS_S, model.params, model.limits))
    record = run_closed_loop(plant, est, controller, n, ReferenceSpec())
    t = np.asarray(record.measurement["t_s"])
    keep = t >= WINDOW_START_S - 1e-9
    out: dict[str, Any] = {"choice": getattr(getattr(est, "checkpoint_choice", None), "describe", lambda: "")()}
    truth, estimate, tracking = record.truth, record.estimate, record.tracking
    assert truth is not None and estimate is not None and tracking is not None
    for axis in AXES:
        e = np.asarray(tracking[f"e_{axis}_rad"], dtype=float)
        _, iae, mse = kept_tracking(e, keep, TS_S)
        err = np.asarray(estimate[f"{axis}_dot_rad_s"]) - np.asarray(truth[f"{axis}_dot_rad_s"])
        out[axis] = {
            "iae_from_45s_rad_s": iae,
            "mse_from_45s_rad2": mse,
            "velocity_rmse_from_1s_rad_s": float(np.sqrt(np.mean(err[t >= 1.0] ** 2))),
        }
    return out


def main(argv: Sequence[str] | None = None) -> int:
    ap = argparse.ArgumentParser(prog="python -m heli_bringup.rig_training_study", description=__doc__.split("\n\n")[0])
    ap.add_argument("--out", required=True, type=Path)
    ap.add_argument("--bags", type=int, default=4, help="identification bags (the last is DTE)")
    ap.add_argument("--seed", type=int, default=24, help="the signs of the ±25 %% perturbations")
    ap.add_argument("--max-steps", type=int, default=None, help="training budget (default make train's)")
    ap.add_argument(
        "--orders",
        nargs=4,
        type=int,
        default=list(STUDY_ORDERS),
        help="eq. (10) orders θ r1 r2, ψ r1 r2 (default: θ 8, 8 — an 80 ms window for the encoders — and ψ's 18, 10)",
    )
    ap.add_argument("--cases", default="1,2,3")
    ap.add_argument("--skip-training", action="store_true", help="reuse OUT/models")
    args = ap.parse_args(argv)
    out: Path = args.out
    out.mkdir(parents=True, exist_ok=True)
    model = rig_model(args.seed)
    model_file = write_model(model, out / "rig.yaml")
    models = out / "models"
    t0 = time.perf_counter()
    if not args.skip_training:
        bags = write_bags(model, out / "bags", args.bags)
        from heli_sim.rig_training import main as train_main

        train_args = ["--data", *map(str, bags), "--model-file", str(model_file), "--model", "cnn"]
        train_args += ["--out", str(models), "--no-progress", "--orders", *map(str, args.orders)]
        if args.max_steps:
            train_args += ["--max-steps", str(args.max_steps)]
        code = train_main(train_args)
        if code != 0:
            return int(code) if isinstance(code, int) else 1
    t_train = time.perf_counter() - t0
    results: dict[str, Any] = {
        "rig": {"name": model.name, "values": model.values(), "description": model.description},
        "orders": list(args.orders),
        "training_s": t_train,
        "cases": {},
    }
    for case in (int(c) for c in args.cases.split(",")):
        rows = {name: closed_loop(model, case, name, models) for name in ESTIMATORS}
        for row in rows.values():
            for axis in AXES:
                oracle = rows["truth"][axis]["iae_from_45s_rad_s"]
                row[axis]["iae_ratio_to_truth"] = row[axis]["iae_from_45s_rad_s"] / oracle if oracle else math.nan
        results["cases"][case] = rows
        print(f"case {case}: IAE from 45 s θ / ψ [rad·s] (÷ truth)")
        for name, row in rows.items():
            th, ps = row["theta"], row["psi"]
            print(
                f"  {name:12s} {th['iae_from_45s_rad_s']:.4f} / {ps['iae_from_45s_rad_s']:.4f} "
                f"({th['iae_ratio_to_truth']:.3f} / {ps['iae_ratio_to_truth']:.3f}), velocity RMSE "
                f"{th['velocity_rmse_from_1s_rad_s']:.4f} / {ps['velocity_rmse_from_1s_rad_s']:.4f} rad/s"
            )
    (out / "study.json").write_text(json.dumps(results, indent=2) + "\n", encoding="utf-8")
    print(f"-> {out / 'study.json'}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
