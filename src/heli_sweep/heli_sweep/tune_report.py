"""The report of a tuning directory (``heli-sil tune``): ``DIR/report/report.md`` with ``history.png`` and
``importances.png`` beside it and ``summary.json`` (every number):

* the budget (trials × validation plants, the reference's runs), the objective, the sampler, the search space;
* the best trial: its values with their place in their ranges, the fragment it wrote, and a warning for every
  value within 2 % of an edge of its range (:func:`heli_sweep.tune_spec.edge_warnings`: widen and go on);
* the optimisation history (every complete trial's objective, and the best so far);
* the parameter importances: Optuna's PED-ANOVA (``optuna.importance.PedAnovaImportanceEvaluator``, its
  default settings; no scikit-learn needed), normalised to sum to 1, over the complete trials;
* the best trial on every plant: the plant, its runs' metrics, the reference's, the ratio, the score.
"""

from __future__ import annotations

import json
import math
from collections.abc import Mapping, Sequence
from pathlib import Path
from typing import Any

from heli_common.execution import STATUS_OK
from heli_sweep.table import AXIS_PREFIX, ResultsTable
from heli_sweep.tune_objective import plant_score
from heli_sweep.tune_spec import TuneSpec, edge_warnings, tunable_table
from heli_sweep.tune_study import ATTR_FAILED_RUNS, ATTR_OPTIONS, ATTR_RUNS, REFERENCE_LABEL, TRIAL_LABEL, fragment_text

REPORT_DIR = "report"
REPORT_FILE = "report.md"
SUMMARY_FILE = "summary.json"
IMPORTANCE_EVALUATOR = "PED-ANOVA: optuna.importance.PedAnovaImportanceEvaluator, default settings"
EDGE_MARGIN = 0.02


def _fmt(value: Any) -> str:
    if value is None:
        return "—"
    if isinstance(value, bool) or isinstance(value, str):
        return str(value)
    if isinstance(value, int):
        return str(value)
    if not math.isfinite(value):
        return "—"
    return f"{value:.4g}" if abs(value) >= 1e-3 or value == 0.0 else f"{value:.3e}"


def importances(study: Any) -> tuple[dict[str, float], str]:
    """PED-ANOVA importances of the complete trials, and a note when they cannot be computed."""
    import optuna

    try:
        values = optuna.importance.get_param_importances(
            study, evaluator=optuna.importance.PedAnovaImportanceEvaluator()
        )
    except (ValueError, RuntimeError) as exc:
        return {}, f"not computed: {exc}"
    return {k: float(v) for k, v in values.items()}, ""


def _plant_label(row: Mapping[str, Any]) -> str:
    """A plant by the labels of the plants' axes."""
    return ", ".join(
        f"{k.removeprefix(AXIS_PREFIX)}={_fmt(v)}"
        for k, v in row.items()
        if k.startswith(AXIS_PREFIX) and k != AXIS_PREFIX + TRIAL_LABEL
    )


def per_plant(spec: TuneSpec, trial: Any, rows: Mapping[str, Mapping[str, Any]]) -> list[dict[str, Any]]:
    """The best trial on every plant: the plant, status, each metric of the trial and of the reference, the
    score."""
    reference: dict[str, Mapping[str, Any]] = {}
    method = spec.reference_method()
    if method is not None:
        for p in spec.points(method):
            if p.run_id in rows:
                reference[p.pair_id] = rows[p.run_id]
    out = []
    for i, run_id in enumerate(trial.user_attrs.get(ATTR_RUNS, [])):
        row = rows.get(run_id)
        if row is None:
            continue
        ref = reference.get(str(row.get("pair_id")))
        entry: dict[str, Any] = {
            "plant": i,
            "label": _plant_label(row),
            "status": row.get("status"),
            "error": row.get("error") or "",
            "score": plant_score(row, ref, spec.objective),
        }
        for m in spec.objective.metrics:
            entry[m] = row.get(m)
            entry[f"{REFERENCE_LABEL}.{m}"] = None if ref is None else ref.get(m)
        out.append(entry)
    return out


def _figures(study: Any, values: Mapping[str, float], out_dir: Path) -> list[Path]:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    from optuna.trial import TrialState

    done = sorted(study.get_trials(deepcopy=False, states=(TrialState.COMPLETE,)), key=lambda t: t.number)
    paths = []
    if done:
        fig, ax = plt.subplots(figsize=(7.0, 3.6))
        x = [t.number for t in done]
        y = [float(t.value) for t in done]
        best = [min(y[: i + 1]) for i in range(len(y))]
        ax.plot(x, y, "o", markersize=3, alpha=0.6, label="trial")
        ax.step(x, best, where="post", color="k", linewidth=1.2, label="best so far")
        if all(v > 0 for v in y):
            ax.set_yscale("log")
        ax.set_xlabel("trial")
        ax.set_ylabel("objective (lower is better)")
        ax.set_title("Optimisation history", fontsize=10)
        ax.grid(True, alpha=0.3)
        ax.legend(fontsize=8)
        fig.tight_layout()
        path = out_dir / "history.png"
        fig.savefig(path, dpi=110)
        plt.close(fig)
        paths.append(path)
    if values:
        names = list(values)[::-1]
        fig, ax = plt.subplots(figsize=(6.0, 0.6 + 0.35 * len(names)))
        ax.barh(names, [values[n] for n in names])
        ax.set_xlabel("importance (PED-ANOVA, normalised)")
        ax.set_title("Parameter importances", fontsize=10)
        ax.grid(True, axis="x", alpha=0.3)
        fig.tight_layout()
        path = out_dir / "importances.png"
        fig.savefig(path, dpi=110)
        plt.close(fig)
        paths.append(path)
    return paths


def analyse(spec: TuneSpec, out: Path, study: Any) -> dict[str, Any]:
    """Every number of the report."""
    from optuna.trial import TrialState

    rows = {r["run_id"]: r for r in ResultsTable(out).rows()}
    trials = study.get_trials(deepcopy=False)
    done = [t for t in trials if t.state == TrialState.COMPLETE]
    failed = [t for t in trials if t.state == TrialState.FAIL]
    retries = [t for t in trials if "failed_trial" in t.system_attrs]
    best = min(done, key=lambda t: (t.value, t.number)) if done else None
    n_plants = len(spec.points(spec.method(spec.defaults())))
    imp, note = importances(study) if len(done) >= 2 else ({}, "not computed: fewer than 2 complete trials")
    numbers: dict[str, Any] = {
        "name": spec.name,
        "tune_file": spec.where,
        "controller": spec.controller,
        "estimator": spec.estimator,
        "parametrisation": spec.parametrisation.name if spec.parametrisation else None,
        "fixed_options": spec.options,
        "search_space": tunable_table(spec.tunables),
        "objective": spec.objective.describe(),
        "budget": {
            "trials": spec.trials,
            "parallel": spec.parallel,
            "plants": n_plants,
            "runs": spec.trials * n_plants,
        },
        "sampler": {
            "kind": "TPE (multivariate, constant liar)",
            "seed": spec.sampler_seed,
            "startup_trials": spec.startup_trials,
        },
        "trials": {
            "complete": len(done),
            "failed": len(failed),
            "retried": len(retries),
            "running": sum(1 for t in trials if t.state == TrialState.RUNNING),
            "waiting": sum(1 for t in trials if t.state == TrialState.WAITING),
        },
        "runs_in_table": len(rows),
        "compute_s": sum(float(r.get("wall_s") or 0.0) for r in rows.values()),
        "history": [{"trial": t.number, "value": t.value} for t in sorted(done, key=lambda t: t.number)],
        "importances": imp,
        "importance_evaluator": IMPORTANCE_EVALUATOR,
        "importance_note": note,
    }
    if best is not None:
        warnings = edge_warnings(spec, best.params, EDGE_MARGIN)
        numbers["best"] = {
            "trial": best.number,
            "value": best.value,
            "params": dict(best.params),
            "positions": {t.name: t.position(best.params[t.name]) for t in spec.tunables if t.name in best.params},
            "options": best.user_attrs.get(ATTR_OPTIONS),
            "failed_runs": best.user_attrs.get(ATTR_FAILED_RUNS),
            "per_plant": per_plant(spec, best, rows),
            "edge_warnings": warnings,
            "fragment": fragment_text(spec, best, n_plants),
        }
    return numbers


def markdown(numbers: Mapping[str, Any], figures: Sequence[Path]) -> str:
    b, tr = numbers["budget"], numbers["trials"]
    lines = [f"# Tuning `{numbers['name']}`", ""]
    est = numbers["estimator"]
    est_name = est if isinstance(est, str) or est is None else est.get("name")
    lines += [
        f"- tune file `{numbers['tune_file']}`: controller `{numbers['controller']}`"
        + (f" fed by `{est_name}`" if est_name else "")
        + (f", tuned by its parametrisation `{numbers['parametrisation']}`" if numbers["parametrisation"] else "")
        + (f"; fixed options {numbers['fixed_options']}" if numbers["fixed_options"] else ""),
        f"- budget: {b['trials']} trials × {b['plants']} validation plants = {b['runs']} runs "
        f"({b['parallel']} trials per round); complete {tr['complete']}, failed {tr['failed']} "
        f"(of them retried with the same values: {tr['retried']}), running {tr['running']}, waiting {tr['waiting']}",
        f"- sampler: {numbers['sampler']['kind']}, seed {numbers['sampler']['seed']}, "
        f"{numbers['sampler']['startup_trials']} random start-up trials",
        f"- objective: {numbers['objective']}",
        f"- runs in the table {numbers['runs_in_table']} (trials and reference), compute {numbers['compute_s']:.0f} s "
        "(sum over runs)",
        "",
    ]
    best = numbers.get("best")
    if best:
        lines += [f"## Best: trial {best['trial']}, objective {_fmt(best['value'])}", ""]
        for w in best["edge_warnings"]:
            lines.append(f"> **Warning:** {w}")
        if best["edge_warnings"]:
            lines.append("")
        lines += ["| parameter | value | range | scale | place in the range |", "|---|---|---|---|---|"]
        space = {s["name"]: s for s in numbers["search_space"]}
        for name, value in best["params"].items():
            s = space.get(name, {})
            pos = best["positions"].get(name)
            rng = (
                f"{s.get('choices')}"
                if s.get("kind") == "categorical"
                else f"[{_fmt(s.get('low'))}, {_fmt(s.get('high'))}]"
            )
            scale = "—" if s.get("kind") == "categorical" else ("log" if s.get("log") else "linear")
            lines.append(f"| `{name}` | {_fmt(value)} | {rng} | {scale} | {'—' if pos is None else f'{pos:.1%}'} |")
        lines += ["", "The fragment (`best.yaml`):", "", "```yaml", best["fragment"].rstrip(), "```", ""]
    lines += ["## Optimisation history", ""]
    lines += [f"![{f.stem}]({f.name})" for f in figures if f.stem == "history"] + [""]
    lines += [f"## Parameter importances ({numbers['importance_evaluator']})", ""]
    if numbers["importances"]:
        lines += ["| parameter | importance |", "|---|---|"]
        lines += [f"| `{k}` | {v:.3f} |" for k, v in numbers["importances"].items()]
        lines += [""] + [f"![{f.stem}]({f.name})" for f in figures if f.stem == "importances"]
    else:
        lines.append(numbers["importance_note"])
    lines.append("")
    if best:
        metrics = (
            [k for k in best["per_plant"][0] if k not in ("plant", "label", "status", "error", "score")]
            if best["per_plant"]
            else []
        )
        lines += [
            f"## The best trial on every plant (trial {best['trial']}; failed runs: {best['failed_runs']})",
            "",
            "| plant | status | " + " | ".join(metrics) + " | score |",
            "|" + "---|" * (3 + len(metrics)),
        ]
        for e in best["per_plant"]:
            status = e["status"] if e["status"] == STATUS_OK else f"{e['status']}: {str(e['error'])[:80]}"
            lines.append(
                f"| {e['plant']}: {e['label']} | {status} | "
                + " | ".join(_fmt(e[m]) for m in metrics)
                + f" | {_fmt(e['score'])} |"
            )
        lines.append("")
    return "\n".join(lines)


def write_report(spec: TuneSpec, out: Path, study: Any) -> tuple[Path, list[str]]:
    """Write the report of a tuning directory; returns the Markdown file and the edge warnings."""
    out_dir = Path(out) / REPORT_DIR
    out_dir.mkdir(parents=True, exist_ok=True)
    numbers = analyse(spec, Path(out), study)
    figures = _figures(study, numbers["importances"], out_dir)
    (out_dir / SUMMARY_FILE).write_text(json.dumps(numbers, indent=1, default=str) + "\n", encoding="utf-8")
    path = out_dir / REPORT_FILE
    path.write_text(markdown(numbers, figures), encoding="utf-8")
    return path, list((numbers.get("best") or {}).get("edge_warnings", []))
