"""Your rig, not the paper's: the whole loop from a rig's bags to a twin of that rig (issue 24), shown on a rig
nobody here built (examples/your_rig/README.md).

    python examples/your_rig/your_rig.py --out runs/your-rig [--seed 1] [--short]
    python examples/your_rig/your_rig.py --out runs/your-rig-study --rigs 20 [--max-steps 1500]

a. **The hidden rig**: Table 4 with every identifiable parameter of eq. (6) times a factor drawn in
   [0.75, 1.25], its own encoders and rotor lags (:func:`heli_sim.identify_rigs.hidden_rig`, the draws of the
   coverage study), the ``realistic`` rotors' slew limit. Its true model file goes to
   ``OUT/hidden/true_model.yaml`` and nothing below reads it until the scoring at the end.
b. **Its bags**: the shipped identification experiment (``identification_steps``: PID + Kalman on Table 4, as
   a rig nobody has identified yet is flown) run in process with ``plant.model`` = the hidden rig, written as a
   rig records them — ``/heli/measurement`` and ``/heli/command`` only, a ``scenario.yaml`` with Ts and the
   encoders (what the rig's owner knows) — two to fit and one held out (``OUT/bags/``).
c. ``heli-sil identify`` of the two with ``--validate`` the third, from the owner's data sheet as start
   (``OUT/start_model.yaml``: Table 4, a 20 ms lag guess, the rotors' slew) → ``OUT/rig_model.yaml`` and its
   report ``OUT/rig_model.report/``.
d. ``heli-sil train --data`` the three bags ``--model-file OUT/rig_model.yaml`` → the CNN's checkpoints for
   these encoders in ``OUT/models/``.
e. **SIL**: the paper's scheme (feedforward (25) + GPI) fed by the truth oracle and by the rig-trained CNN
   (``model_dir: OUT/models``), LQR and PID (fed by the Kalman filter), each on the **twin** (``plant.model`` =
   ``nominal_model`` = ``OUT/rig_model.yaml``) and on the **rig** (``plant.model`` = the hidden truth,
   ``nominal_model`` = ``OUT/rig_model.yaml``), disturbance cases 1–3, 120 s, in the batched engine (twin and
   rig of one controller share a batch: one nominal model). Printed and written to ``OUT/summary.json``: per
   controller, case and axis the twin's IAE from 45 s, the rig's and their relative difference, and the rig
   CNN's IAE against the oracle's.

``--rigs N`` runs a–e for rigs ``--seed`` … ``--seed + N − 1`` into ``OUT/rig_<seed>/`` and writes the study
over every ``OUT/rig_*/summary.json`` (``OUT/study.json``, ``OUT/study.md``): each rig's worst twin-vs-rig
difference for the paper's scheme and LQR (≤ 5 %?), its worst CNN-vs-oracle ratio (≤ 10 %?), and the
identify report's warnings. ``--short`` is the test's tiny version (short bags, a few training steps, 12 s
loops with the window from 6 s): the same steps, numbers of no meaning.
"""

from __future__ import annotations

import argparse
import contextlib
import io
import json
import math
import os
import sys
import time
from collections.abc import Mapping, Sequence
from pathlib import Path
from typing import Any

import numpy as np

import heli_sil
from heli_bringup.record_bag import RIG_TOPICS, write_record_bag
from heli_common.model_file import RigModel, read_model, write_model
from heli_common.sensing import ACTUATOR_PRESETS, ActuatorConfig
from heli_sil.cli import main as heli_sil_command
from heli_sim.batched import run_batched
from heli_sim.batched_metrics import MetricOptions
from heli_sim.identify_experiment import SHIPPED_SEED, identification_steps
from heli_sim.identify_rigs import HiddenRig, hidden_rig

AXES = ("theta", "psi")
EXPERIMENT = "identification_steps"
FIT_SEEDS = (SHIPPED_SEED, SHIPPED_SEED + 1)  # the shipped steps and a second draw: two bags to fit
HELD_OUT_SEED = SHIPPED_SEED + 2
SLEW_PWM_S = ACTUATOR_PRESETS["realistic"].slew_theta_pwm_s  # the rotors' data sheet: the rig's and the start's
LAG_GUESS_S = 0.02
CASES = (1, 2, 3)  # the paper's disturbance cases
# label -> (controller, estimator); "cnn" gets model_dir OUT/models
CONTROLLERS: dict[str, tuple[dict[str, Any], str]] = {
    "gpi_truth": ({"name": "feedforward_estimates"}, "truth"),
    "gpi_cnn": ({"name": "feedforward_estimates"}, "cnn"),
    "lqr": ({"name": "lqr", "options": {"q_theta": 1e3, "q_psi": 1e3}}, "kalman"),
    "pid": ({"name": "pid"}, "kalman"),
}
# LQR's default q = 1e7 was tuned on ideal rotors: with a 20 ms rotor lag its loop is unstable (on the twin and
# the rig alike); q = 1e3 is stable over the rigs' 10-40 ms lags (README: "the LQR's weights").
FAILED_JSON = "failed.json"
PAPER_SCHEME = ("gpi_cnn", "gpi_truth")  # "the paper's scheme": feedforward + GPI, with the CNN and the oracle
TWIN_TOLERANCE = 0.05
CNN_TOLERANCE = 0.10
HELD_OUT_FIT_MIN_PERCENT = 95.0
PWM_LIMIT = 100.0  # the rig's input limits (Table 4's ±100 %PWM, kept by its model file)
# eq. (10) orders θ r1 r2, ψ r1 r2: θ over 80 ms, not the paper's 40 ms, for encoders of 2048-8192 counts
# (docs/decisions.md#rig-training, the rig training study's); ψ the paper's.
ORDERS = (8, 8, 18, 10)


class Sizes:
    """Durations and budgets: the full loop, or ``--short``'s tiny one for the test."""

    def __init__(
        self,
        short: bool,
        max_steps: int | None = None,
        lrs: Sequence[float] | None = None,
        orders: Sequence[int] = (),
        reference_check_s: float | None = None,
    ) -> None:
        self.short = short
        self.bag_s = 10.0 if short else 120.0
        self.loop_s = 12.0 if short else 120.0
        self.window_start_s = 6.0 if short else MetricOptions().window_start_s
        self.max_steps = max_steps if max_steps is not None else (40 if short else None)
        self.lrs = list(lrs) if lrs else ([1e-2] if short else [])
        self.orders = list(orders) or list(ORDERS)
        if reference_check_s is None:  # 0: the reference's error not measured
            reference_check_s = 0.0 if short else 60.0
        self.reference_check_s = reference_check_s
        self.cases = (2,) if short else CASES
        self.segment_s = 2.0


def write_text(path: Path, text: str) -> None:
    """Written whole or not at all (a temporary file renamed): a study's processes read each other's summaries."""
    path.parent.mkdir(parents=True, exist_ok=True)
    tmp = path.with_name(f".{path.name}.{os.getpid()}.tmp")
    tmp.write_text(text, encoding="utf-8")
    os.replace(tmp, path)


def rig_model_file(rig: HiddenRig) -> RigModel:
    """The hidden rig as a model file: its eq. (6), its lags, the data sheet's slew (the encoders are sensors)."""
    return RigModel(
        params=rig.params,
        actuators=ActuatorConfig(rig.tau_s[0], rig.tau_s[1], SLEW_PWM_S, SLEW_PWM_S),
        name=f"hidden_rig_{rig.seed}",
        description=f"hidden rig {rig.seed}: Table 4 x U(0.75, 1.25) per identifiable parameter, own lags",
        source={"tool": "examples/your_rig/your_rig.py", "truth": "the simulated rig's own values"},
    )


def encoder_section(rig: HiddenRig) -> dict[str, Any]:
    """The rig's encoders as a scenario's ``sensors`` section: known to its owner (counts per revolution)."""
    return {"theta": {"counts_per_rev": rig.counts[0]}, "psi": {"counts_per_rev": rig.counts[1]}}


class StepFailed(Exception):
    """A ``heli-sil`` verb of the loop refused (exit code, its last line on stderr)."""

    def __init__(self, verb: str, code: int, line: str) -> None:
        super().__init__(f"heli-sil {verb} exited {code}: {line}")
        self.verb, self.code, self.line = verb, code, line


def excursions(record: heli_sil.RunRecord) -> dict[str, float]:
    """How far the experiment took the rig: max |θ|, |ψ| and the fraction of samples at a PWM limit per axis
    (what explains a refused fit: a loop that did not keep the rig in range)."""
    m = record.measurement.columns
    out = {f"max_abs_{a}_rad": float(np.max(np.abs(np.asarray(m[f"{a}_rad"])))) for a in AXES}
    for a in AXES:
        out[f"u_{a}_at_limit"] = float(np.mean(np.abs(np.asarray(m[f"u_{a}_pwm"])) >= PWM_LIMIT - 1e-6))
    return out


def record_bags(rig: HiddenRig, truth_file: Path, out: Path, sizes: Sizes) -> tuple[list[Path], Path]:
    """b. the identification experiment on the rig, recorded as a rig records it; (fitting bags, held-out bag).
    ``out/experiment.json``: each bag's :func:`excursions`."""
    base = heli_sil.load_scenario(EXPERIMENT).mapping()
    paths, reach = [], {}
    for seed in (*FIT_SEEDS, HELD_OUT_SEED):
        data = dict(base)
        data["name"] = f"{EXPERIMENT}_{seed}"
        data["duration_s"] = sizes.bag_s
        data["plant"] = dict(base["plant"], model={"file": str(truth_file)})
        data["actuators"] = {}  # the rotors are the rig's (its model file), not the preset's
        data["sensors"] = encoder_section(rig)
        if seed != SHIPPED_SEED:
            data["reference"] = identification_steps(seed=seed)
        run = heli_sil.run_inprocess(heli_sil.build_scenario(data))
        # What the rig's recorder knows: Ts, the encoders; not the plant's model (the run's scenario embeds it).
        recorded = {k: data[k] for k in ("name", "ts_s", "duration_s", "sensors")}
        paths.append(write_record_bag(run.record(), out / f"ident_{seed}", RIG_TOPICS, scenario=recorded))
        reach[f"ident_{seed}"] = excursions(run.record())
    write_text(out / "experiment.json", json.dumps(reach, indent=2) + "\n")
    return paths[:2], paths[2]


def heli_sil_verb(argv: list[str]) -> None:
    """One ``heli-sil`` command, in this process; a refusal raises :class:`StepFailed` with its line."""
    print("$ heli-sil " + " ".join(argv), flush=True)
    err = io.StringIO()
    with contextlib.redirect_stderr(err):
        code = heli_sil_command(argv)
    sys.stderr.write(err.getvalue())
    if code != 0:
        lines = err.getvalue().strip().splitlines()
        raise StepFailed(argv[0], code, lines[-1] if lines else "")


def identify(fit_bags: Sequence[Path], held_out: Path, out: Path, sizes: Sizes) -> Path:
    """c. ``heli-sil identify`` from the data sheet's start values."""
    start = write_model(
        RigModel(
            actuators=ActuatorConfig(LAG_GUESS_S, LAG_GUESS_S, SLEW_PWM_S, SLEW_PWM_S),
            name="datasheet",
            description="start values: Table 4, a 20 ms rotor lag guess, the rotors' slew limit from the data sheet",
        ),
        out / "start_model.yaml",
    )
    model = out / "rig_model.yaml"
    argv = ["identify", *map(str, fit_bags), "--validate", str(held_out), "--out", str(model)]
    heli_sil_verb([*argv, "--initial", str(start), "--segment", f"{sizes.segment_s:g}", "--quiet"])
    return model


def train(bags: Sequence[Path], model: Path, out: Path, sizes: Sizes) -> Path:
    """d. ``heli-sil train --data`` the rig's bags with its identified model."""
    models = out / "models"
    argv = ["train", "--data", *map(str, bags), "--model-file", str(model), "--model", "cnn", "--out", str(models)]
    argv += ["--no-progress", "--no-plot", "--reference-check-s", f"{sizes.reference_check_s:g}"]
    argv += ["--orders", *map(str, sizes.orders)]
    if sizes.max_steps is not None:
        argv += ["--max-steps", str(sizes.max_steps)]
    if sizes.lrs:
        argv += ["--lrs", *(f"{lr:g}" for lr in sizes.lrs)]
    heli_sil_verb(argv)
    return models


def loop_scenario(
    case: int, label: str, plant_file: Path, nominal_file: Path, rig: HiddenRig, models: Path, sizes: Sizes
) -> heli_sil.Scenario:
    """e. one SIL run: the shipped case-``case`` scenario with the controller and estimator of ``label``,
    the plant ``plant_file``, the nominal model ``nominal_file``, the rig's encoders."""
    controller, estimator = CONTROLLERS[label]
    data = heli_sil.load_scenario(f"case{case}_feedforward_truth").mapping()
    data["name"] = f"case{case}_{label}"
    data["duration_s"] = sizes.loop_s
    data["controller"] = dict(controller)
    data["estimator"] = {"name": estimator, "options": {"model_dir": str(models)}} if estimator == "cnn" else estimator
    data["plant"] = dict(data["plant"], model={"file": str(plant_file)})
    data["nominal_model"] = {"file": str(nominal_file)}
    data["sensors"] = encoder_section(rig)
    return heli_sil.build_scenario(data)


def closed_loops(
    rig: HiddenRig, truth_file: Path, model: Path, models: Path, sizes: Sizes
) -> dict[str, dict[str, dict[str, dict[str, float]]]]:
    """IAE from the window start per controller, case, plant ("twin", "rig") and axis."""
    runs = [
        (label, case, plant, loop_scenario(case, label, f, model, rig, models, sizes))
        for label in CONTROLLERS
        for case in sizes.cases
        for plant, f in (("twin", model), ("rig", truth_file))
    ]
    # One call: the engine batches the runs of one controller (one nominal model), the cases and both plants.
    results = run_batched([s.config for *_, s in runs], settings=MetricOptions(window_start_s=sizes.window_start_s))
    out: dict[str, dict[str, dict[str, dict[str, float]]]] = {}
    for (label, case, plant, _), result in zip(runs, results, strict=True):
        if result.error is not None:
            raise SystemExit(f"case {case} {label} on the {plant}: {result.error}")
        iae = {a: float(result.metrics[f"iae_{a}_window"]) for a in AXES}
        out.setdefault(label, {}).setdefault(str(case), {})[plant] = iae
    return out


def report_warnings(model_file: Path) -> tuple[list[str], dict[str, Any]]:
    """The identify report's warnings (what would make the twin a poor predictor) and its held-out fit %."""
    results = json.loads((model_file.with_suffix(".report") / "results.json").read_text(encoding="utf-8"))
    warnings = [f"not identified: {n}" for n in results["not_identified"]]
    if results["singular"]:
        warnings.append("singular fit")
    held = results["fit_percent"]["held_out"]
    for bag, fits in held.items():
        for axis, value in fits.items():
            if value < HELD_OUT_FIT_MIN_PERCENT:
                warnings.append(f"held-out fit {axis} {value:.1f} % < {HELD_OUT_FIT_MIN_PERCENT:g} % ({bag})")
    for row in results["parameters"]:
        width = row.get("relative_halfwidth_percent")
        if width is None or width > 10.0:
            warnings.append(f"{row['name']}: 95 % interval ±{'∞' if width is None else f'{width:.3g}'} %")
    return warnings, held


def relative(a: float, b: float) -> float:
    return a / b - 1.0 if b > 0 else math.nan


def summarise(
    rig: HiddenRig,
    model_file: Path,
    truth_file: Path,
    loops: Mapping[str, Any],
    sizes: Sizes,
    times: Mapping[str, float],
) -> dict[str, Any]:
    """The rig's summary: the twin's prediction against the rig, the CNN against the oracle, the identified
    values against the truth (read only now, to score)."""
    identified, truth = read_model(model_file), read_model(truth_file)
    parameters = {}
    for name, (lo, hi) in identified.intervals95.items():
        true, value = truth.values()[name], identified.values()[name]
        parameters[name] = {
            "true": true,
            "identified": value,
            "interval95": [lo, hi],
            "covered": bool(lo <= true <= hi),
            "relative_error": value / true - 1.0,
        }
    twin_vs_rig: dict[str, Any] = {}
    for label, cases in loops.items():
        twin_vs_rig[label] = {
            case: {
                a: {"twin": row["twin"][a], "rig": row["rig"][a], "relative": relative(row["twin"][a], row["rig"][a])}
                for a in AXES
            }
            for case, row in cases.items()
        }
    cnn_vs_oracle = {
        case: {
            a: {
                "cnn": loops["gpi_cnn"][case]["rig"][a],
                "oracle": loops["gpi_truth"][case]["rig"][a],
                "relative": relative(loops["gpi_cnn"][case]["rig"][a], loops["gpi_truth"][case]["rig"][a]),
            }
            for a in AXES
        }
        for case in loops["gpi_truth"]
    }
    warnings, held = report_warnings(model_file)

    def worst(labels: Sequence[str]) -> float:
        return max(abs(twin_vs_rig[lb][c][a]["relative"]) for lb in labels for c in twin_vs_rig[lb] for a in AXES)

    worst_cnn = max(cnn_vs_oracle[c][a]["relative"] for c in cnn_vs_oracle for a in AXES)
    return {
        "rig": {"seed": rig.seed, "encoders_counts_per_rev": list(rig.counts), "tau_s": list(rig.tau_s)},
        "sizes": {
            "bag_s": sizes.bag_s,
            "loop_s": sizes.loop_s,
            "window_start_s": sizes.window_start_s,
            "max_steps": sizes.max_steps,
            "lrs": sizes.lrs or "make train's grid",
            "orders": sizes.orders,
            "reference_check_s": sizes.reference_check_s,
            "cases": list(sizes.cases),
            "short": sizes.short,
        },
        "identified": parameters,
        "held_out_fit_percent": held,
        "warnings": warnings,
        "twin_vs_rig": twin_vs_rig,
        "cnn_vs_oracle": cnn_vs_oracle,
        "worst": {
            "paper_scheme_twin_vs_rig": worst(PAPER_SCHEME),
            "lqr_twin_vs_rig": worst(("lqr",)),
            "pid_twin_vs_rig": worst(("pid",)),
            "cnn_vs_oracle": worst_cnn,
        },
        "pass": {
            "paper_scheme_within_5_percent": worst(PAPER_SCHEME) <= TWIN_TOLERANCE,
            "lqr_within_5_percent": worst(("lqr",)) <= TWIN_TOLERANCE,
            "cnn_within_10_percent_of_oracle": worst_cnn <= CNN_TOLERANCE,
        },
        "wall_time_s": dict(times),
    }


def print_summary(s: Mapping[str, Any]) -> None:
    print(f"rig {s['rig']['seed']}: IAE from {s['sizes']['window_start_s']:g} s [rad·s], twin / rig (twin ÷ rig − 1)")
    for label, cases in s["twin_vs_rig"].items():
        for case, axes in cases.items():
            cells = "  ".join(
                f"{a} {v['twin']:.4f} / {v['rig']:.4f} ({100 * v['relative']:+.2f} %)" for a, v in axes.items()
            )
            print(f"  {label:9s} case {case}: {cells}")
    for case, axes in s["cnn_vs_oracle"].items():
        cells = "  ".join(
            f"{a} {v['cnn']:.4f} / {v['oracle']:.4f} ({100 * v['relative']:+.2f} %)" for a, v in axes.items()
        )
        print(f"  rig CNN vs oracle case {case}: {cells}")
    print("  worst: " + ", ".join(f"{k} {100 * v:.2f} %" for k, v in s["worst"].items()))
    if s["warnings"]:
        print("  identify report warnings: " + "; ".join(s["warnings"]))


def one_rig(seed: int, out: Path, sizes: Sizes) -> dict[str, Any]:
    """a–e for rig ``seed`` in ``out``; its summary (also ``out/summary.json``)."""
    times: dict[str, float] = {}
    t0 = time.perf_counter()
    rig = hidden_rig(seed)  # a.
    truth_file = write_model(rig_model_file(rig), out / "hidden" / "true_model.yaml")
    (out / FAILED_JSON).unlink(missing_ok=True)
    fit_bags, held_out = record_bags(rig, truth_file, out / "bags", sizes)  # b.
    times["bags"], t0 = time.perf_counter() - t0, time.perf_counter()
    model = identify(fit_bags, held_out, out, sizes)  # c.
    times["identify"], t0 = time.perf_counter() - t0, time.perf_counter()
    models = train([*fit_bags, held_out], model, out, sizes)  # d.
    times["train"], t0 = time.perf_counter() - t0, time.perf_counter()
    loops = closed_loops(rig, truth_file, model, models, sizes)  # e.
    times["sil"] = time.perf_counter() - t0
    summary = summarise(rig, model, truth_file, loops, sizes, times)
    summary["experiment"] = json.loads((out / "bags" / "experiment.json").read_text(encoding="utf-8"))
    write_text(out / "summary.json", json.dumps(summary, indent=2) + "\n")
    print_summary(summary)
    print(f"-> {out / 'summary.json'}", flush=True)
    return summary


def failed_rig(seed: int, out: Path, failure: StepFailed) -> None:
    """A rig whose loop a verb refused: what refused, its line, how far the experiment took the rig."""
    rig = hidden_rig(seed)
    record = {
        "rig": {"seed": seed, "encoders_counts_per_rev": list(rig.counts), "tau_s": list(rig.tau_s)},
        "verb": failure.verb,
        "code": failure.code,
        "line": failure.line,
        "experiment": json.loads((out / "bags" / "experiment.json").read_text(encoding="utf-8")),
    }
    write_text(out / FAILED_JSON, json.dumps(record, indent=2) + "\n")
    print(f"rig {seed}: {failure} -> {out / FAILED_JSON}", flush=True)


def study(out: Path) -> dict[str, Any]:
    """Every ``out/rig_*/summary.json`` (and ``failed.json``): per rig its worst figures and warnings, or what
    refused it; the counts that pass."""
    rows, summaries, failed = [], [], []
    for rig_dir in sorted(out.glob("rig_*"), key=lambda p: int(p.name.split("_")[1])):
        if (rig_dir / FAILED_JSON).is_file():
            f = json.loads((rig_dir / FAILED_JSON).read_text(encoding="utf-8"))
            failed.append({"seed": f["rig"]["seed"], "encoders": f["rig"]["encoders_counts_per_rev"]} | f)
            continue
        if not (rig_dir / "summary.json").is_file():
            continue  # still running
        s = json.loads((rig_dir / "summary.json").read_text(encoding="utf-8"))
        summaries.append(s)
        rows.append(
            {
                "seed": s["rig"]["seed"],
                "encoders": s["rig"]["encoders_counts_per_rev"],
                "worst": s["worst"],
                "pass": s["pass"],
                "warnings": s["warnings"],
                "coverage": [sum(p["covered"] for p in s["identified"].values()), len(s["identified"])],
                "held_out_fit_min": [min(f[a] for f in s["held_out_fit_percent"].values()) for a in AXES],
                "wall_time_s": s["wall_time_s"],
                "sizes": s["sizes"],
            }
        )
    counts = {k: sum(r["pass"][k] for r in rows) for k in (rows[0]["pass"] if rows else {})}
    covered = [sum(r["coverage"][0] for r in rows), sum(r["coverage"][1] for r in rows)]
    result = {
        "rigs": len(rows),
        "passed": counts,
        "covered": covered,
        "by_case": by_case(summaries),
        "rows": rows,
        "failed": failed,
    }
    write_text(out / "study.json", json.dumps(result, indent=2) + "\n")
    write_text(out / "study.md", study_markdown(result) + "\n")
    return result


def by_case(summaries: Sequence[Mapping[str, Any]]) -> dict[str, dict[str, dict[str, float]]]:
    """Per controller (and the CNN against the oracle), case and axis over the rigs: the median and the worst
    |relative difference|."""
    values: dict[str, dict[str, list[float]]] = {}
    for s in summaries:
        for label, cases in s["twin_vs_rig"].items():
            for case, axes in cases.items():
                for a, v in axes.items():
                    values.setdefault(label, {}).setdefault(f"{case}/{a}", []).append(abs(v["relative"]))
        for case, axes in s["cnn_vs_oracle"].items():
            for a, v in axes.items():
                values.setdefault("cnn_vs_oracle", {}).setdefault(f"{case}/{a}", []).append(v["relative"])
    return {
        label: {k: {"median": float(np.median(v)), "worst": float(max(v))} for k, v in cells.items()}
        for label, cells in values.items()
    }


def study_markdown(result: Mapping[str, Any]) -> str:
    rows = result["rows"]
    lines = [
        "| rig | encoders θ/ψ | covered | held-out fit θ/ψ [%] | paper's scheme twin vs rig | LQR | PID | "
        "rig CNN vs oracle | identify warnings |",
        "|---:|---|---:|---|---:|---:|---:|---:|---|",
    ]
    for r in rows:
        w = r["worst"]
        lines.append(
            f"| {r['seed']} | {r['encoders'][0]}/{r['encoders'][1]} | {r['coverage'][0]}/{r['coverage'][1]} | "
            f"{r['held_out_fit_min'][0]:.2f}/{r['held_out_fit_min'][1]:.2f} | "
            f"{100 * w['paper_scheme_twin_vs_rig']:.2f} % | {100 * w['lqr_twin_vs_rig']:.2f} % | "
            f"{100 * w['pid_twin_vs_rig']:.2f} % | {100 * w['cnn_vs_oracle']:+.2f} % | "
            f"{'; '.join(r['warnings']) or '—'} |"
        )
    for f in result.get("failed", []):
        reach = max(f["experiment"].values(), key=lambda e: e["max_abs_psi_rad"])
        why = f["line"].split("error: ", 1)[-1]
        excursion = (
            f"|θ| up to {reach['max_abs_theta_rad']:.1f} rad, |ψ| up to {reach['max_abs_psi_rad']:.1f} rad, "
            f"u_ψ at its limit {100 * reach['u_psi_at_limit']:.0f} % of the time"
        )
        encoders = f"{f['encoders'][0]}/{f['encoders'][1]}"
        lines.append(
            f"| {f['seed']} | {encoders} | — | — | — | — | — | — | heli-sil {f['verb']} refused: {why}; "
            f"its experiment: {excursion} |"
        )
    n, p = result["rigs"], result["passed"]
    if n:
        refused = f" ({len(result['failed'])} more refused by a verb: above)" if result.get("failed") else ""
        lines += [
            "",
            f"{n} rigs{refused}: the paper's scheme's twin within {100 * TWIN_TOLERANCE:g} % of the rig in "
            f"{p['paper_scheme_within_5_percent']}, LQR's in {p['lqr_within_5_percent']}; the rig-trained CNN within "
            f"{100 * CNN_TOLERANCE:g} % of the oracle in {p['cnn_within_10_percent_of_oracle']} "
            "(worst |twin ÷ rig − 1| over the cases and both axes; CNN ÷ oracle − 1 likewise). The identified "
            f"parameters' 95 % intervals contain the truth in {result['covered'][0]} of {result['covered'][1]} "
            "(rig, parameter) pairs.",
            "",
            "Over the rigs, per case / axis: median (worst) |twin ÷ rig − 1| per controller, and the rig CNN's "
            "IAE ÷ the oracle's − 1 on the rig:",
            "",
        ]
        cells = list(next(iter(result["by_case"].values())))
        lines += ["| | " + " | ".join(cells) + " |", "|---|" + "---:|" * len(cells)]
        for label, row in result["by_case"].items():
            fmt = "{:+.1f}" if label == "cnn_vs_oracle" else "{:.2f}"
            lines.append(
                f"| {label} | "
                + " | ".join(
                    f"{fmt.format(100 * row[c]['median'])} ({fmt.format(100 * row[c]['worst'])}) %" for c in cells
                )
                + " |"
            )
    return "\n".join(lines)


def main(argv: Sequence[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=(__doc__ or "").split("\n\n")[0])
    ap.add_argument("--out", required=True, type=Path, help="output directory")
    ap.add_argument("--seed", type=int, default=1, help="the hidden rig's seed (the first one's with --rigs)")
    ap.add_argument("--rigs", type=int, default=None, help="a study: this many rigs into OUT/rig_<seed>/")
    ap.add_argument("--short", action="store_true", help="tiny durations and budgets (the test's)")
    ap.add_argument("--max-steps", type=int, default=None, help="training steps (default make train's)")
    ap.add_argument("--lrs", type=float, nargs="+", default=None, help="training learning rates (default its grid)")
    ap.add_argument(
        "--orders",
        type=int,
        nargs=4,
        default=list(ORDERS),
        help="eq. (10) orders θ r1 r2, ψ r1 r2 (default %(default)s)",
    )
    ap.add_argument(
        "--reference-check-s", type=float, default=None, help="train's check runs of the reference [s] (default 60)"
    )
    ap.add_argument("--tabulate", action="store_true", help="only (re)write OUT/study.* from OUT/rig_*/summary.json")
    args = ap.parse_args(argv)
    if args.tabulate:
        print(study_markdown(study(args.out)))
        return 0
    sizes = Sizes(args.short, args.max_steps, args.lrs, args.orders, args.reference_check_s)
    if args.rigs is None:
        try:
            one_rig(args.seed, args.out, sizes)
        except StepFailed as exc:
            print(f"{exc}", file=sys.stderr)
            return exc.code
        return 0
    for seed in range(args.seed, args.seed + args.rigs):
        try:
            one_rig(seed, args.out / f"rig_{seed}", sizes)
        except StepFailed as exc:  # a study goes on: the refusal is one of its results
            failed_rig(seed, args.out / f"rig_{seed}", exc)
        study(args.out)  # after every rig: a study stopped early keeps what it ran
    print(study_markdown(study(args.out)))
    return 0


if __name__ == "__main__":
    sys.exit(main())
