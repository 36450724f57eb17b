"""The tuned controller study's verdict, ranking and table (``sweeps/controllers_tuned.yaml``), generated from its
results, never hand-copied: :func:`results_from_directory` reduces a finished study directory (and the reports
of the tunings that fed it) to the small JSON committed as ``sweeps/results/controllers_tuned.json``;
:func:`render_table` (the docs/studies.md block) and :func:`render_verdict` (the README block) are pure functions
of that JSON. ``python -m heli_sweep.readme runs/study-controllers-tuned`` writes both
(:mod:`heli_sweep.readme`).

Per method and condition: the median, P95 and CVaR of the worst 10 % of the IAE from 45 s of each axis and the
failure rate, each with its 95 % interval (:func:`heli_sweep.report_numbers.analyse_tails`,
docs/decisions.md#tails-and-failures), and the *win score*: the mean, over the other methods and the two IAE
metrics, of P(the method beats the other on the same plant) (:func:`heli_sweep.stats.paired_comparison`, both
orders, so ties count for neither). The ranking orders the methods by their win score pooled over every
condition; the pooled probabilities of beating each other method on all four metrics at once (IAE and MSE of
both axes) come with Clopper–Pearson 95 % intervals.
"""

from __future__ import annotations

import json
import math
from collections.abc import Mapping, Sequence
from pathlib import Path
from typing import Any

from heli_sweep import stats
from heli_sweep.directory import load_rows
from heli_sweep.report_numbers import analyse_tails
from heli_sweep.report_settings import ALL_METRICS, COMPARE_METRICS, analysis_settings
from heli_sweep.table import label

__all__ = [
    "KIND",
    "METHOD_NAMES",
    "ranking",
    "render_table",
    "render_verdict",
    "results_from_directory",
    "results_from_rows",
    "win_score",
]

KIND = "controllers"  # the "kind" of such a results JSON (the ratio studies' have none)
WIN_METRICS = ("iae_theta_window", "iae_psi_window")  # the win score's metrics
TAIL_METRICS = ("iae_theta_window", "iae_psi_window")
TABLE1_LABEL = "gpi_table1_cnn"
PAPER_LABEL = "ff_gpi_cnn"
METHOD_NAMES = {
    "ff_gpi_cnn": "feedforward-GPI + CNN (the paper's scheme), tuned",
    "ff_gpi_kalman": "feedforward-GPI + Kalman, tuned",
    "gpi_reconstructor": "GPI + integral reconstructor, tuned",
    "pid_kalman": "PID + Kalman, tuned",
    "lqr_kalman": "LQR + Kalman, tuned",
    TABLE1_LABEL: "GPI, Table 1 gains (+ CNN)",
}
CONDITION_NAMES = {"plant.disturbance_case": "case", "sensors.preset": "sensors"}


def _name(method: str) -> str:
    return METHOD_NAMES.get(method, method)


def _fmt(value: Any) -> str:
    """Three significant digits; ∞ for +inf; — for none or NaN."""
    if value is None or (isinstance(value, float) and math.isnan(value)):
        return "—"
    if isinstance(value, float) and math.isinf(value):
        return "∞"
    if isinstance(value, float):
        return f"{value:.3g}" if abs(value) >= 1e-3 or value == 0.0 else f"{value:.2e}"
    return str(value)


def _with_interval(entry: Mapping[str, Any]) -> str:
    lo, hi = entry["ci95"]
    return f"{_fmt(entry['value'])} [{_fmt(lo)}, {_fmt(hi)}]"


def _condition(group: Mapping[str, Any], keys: Sequence[str]) -> str:
    return ", ".join(f"{CONDITION_NAMES.get(k, k)} {group[k]}" for k in keys)


def _tuning_of(report: Path) -> dict[str, Any] | None:
    """What the study keeps of a tuning's report (``runs/tune-<method>/report/summary.json``)."""
    if not report.is_file():
        return None
    numbers = json.loads(report.read_text(encoding="utf-8"))
    best = numbers.get("best") or {}
    return {
        "budget": {k: numbers["budget"][k] for k in ("trials", "plants", "runs")},
        "trials_complete": numbers["trials"]["complete"],
        "objective": numbers["objective"],
        "best_trial": best.get("trial"),
        "best_value": best.get("value"),
        "params": best.get("params"),
        "options": best.get("options"),
        "edge_warnings": best.get("edge_warnings", []),
    }


def _options_by_method(plan: Sequence[Mapping[str, Any]], methods: Sequence[str], key: str) -> dict[str, Any]:
    """The controller, options and estimator each method ran with (its first planned run)."""
    out: dict[str, Any] = {}
    for p in plan:
        m = str((p.get("labels") or {}).get(key))
        if m in methods and m not in out:
            scenario = p.get("scenario") or {}
            control = scenario.get("controller") or {}
            if isinstance(control, str):  # `controller: NAME` in the study file
                control = {"name": control}
            estimator = scenario.get("estimator")
            out[m] = {
                "controller": control.get("name"),
                "options": control.get("options") or {},
                "estimator": estimator.get("name") if isinstance(estimator, Mapping) else estimator,
            }
    return out


def results_from_rows(
    rows: Sequence[Mapping[str, Any]],
    doc: Mapping[str, Any],
    plan: Sequence[Mapping[str, Any]],
    tunings: Path | None = None,
) -> dict[str, Any]:
    """The committed results of a controller study from its rows, its sweep document and its plan: runs,
    methods, conditions, tails per method and condition, P(A beats B on the same plant) for every ordered pair
    on IAE θ and IAE ψ (per condition and pooled) and on all four metrics at once (pooled), what each method ran
    with, and each tuning's budget and best (``tunings``: the directory holding the ``tune-<method>/`` tuning
    directories; None: left out)."""
    settings = analysis_settings(rows, doc)
    method_column = settings.get("method_column", "method")
    methods = list(settings.get("pairwise") or ())
    if len(methods) < 2 or not settings.get("tails"):
        raise ValueError("the sweep's report has no pairwise list of methods or no tails")
    conditions = [c for c in settings["group_by"] if c != method_column]
    tails = analyse_tails(rows, settings["group_by"], {**settings["tails"], "metrics": list(TAIL_METRICS)})
    wins = []
    for a in methods:
        for b in methods:
            if a == b:
                continue
            for by in (conditions, []):
                for res in stats.paired_comparison(
                    rows, a, b, COMPARE_METRICS, by=by, method_column=method_column, all_metrics=ALL_METRICS
                ):
                    if res.metric not in WIN_METRICS and (res.metric != ALL_METRICS or by):
                        continue  # kept: what the win score and the pooled all-four matrix show
                    wins.append(
                        {
                            "a": a,
                            "b": b,
                            "metric": res.metric,
                            "condition": dict(zip([label(c) for c in by], res.key, strict=True)) or "pooled",
                            "wins": res.wins,
                            "pairs": res.pairs,
                            "ci95": [float(v) for v in res.interval],
                        }
                    )
    tuned = {}
    if tunings is not None:
        for m in methods:
            t = _tuning_of(tunings / f"tune-{m}" / "report" / "summary.json")
            if t is not None:
                tuned[m] = t
    return {
        "kind": KIND,
        "name": str(doc.get("name", "?")),
        "runs": {
            "planned": len(plan),
            "finished": len(rows),
            "failed": sum(1 for r in rows if r.get("status") != "ok"),
        },
        "method_column": label(method_column),
        "methods": methods,
        "conditions": [label(c) for c in conditions],
        "tails": tails,
        "wins": wins,
        "ran_with": _options_by_method(plan, methods, label(method_column)),
        "tuned": tuned,
    }


def results_from_directory(directory: Path, tunings: Path | None = None) -> dict[str, Any]:
    """:func:`results_from_rows` of a finished study directory (the rows of its current plan)."""
    from heli_sweep.directory import read_plan

    rows, doc, _ = load_rows(directory)
    return results_from_rows(rows, {"name": directory.name, **doc}, read_plan(directory), tunings)


def _probability(e: Mapping[str, Any]) -> float:
    return e["wins"] / e["pairs"] if e["pairs"] else math.nan


def win_score(results: Mapping[str, Any], method: str, condition: Mapping[str, Any] | str = "pooled") -> float:
    """The mean over the other methods and :data:`WIN_METRICS` of P(``method`` beats the other on the same
    plant) in ``condition`` (a condition mapping, or "pooled")."""
    ps = [
        _probability(e)
        for e in results["wins"]
        if e["a"] == method and e["metric"] in WIN_METRICS and e["condition"] == condition and e["pairs"]
    ]
    return sum(ps) / len(ps) if ps else math.nan


def ranking(results: Mapping[str, Any]) -> list[tuple[str, float]]:
    """The methods by pooled win score, best first (ties by name)."""
    scores = [(m, win_score(results, m)) for m in results["methods"]]
    return sorted(scores, key=lambda ms: (-ms[1] if math.isfinite(ms[1]) else math.inf, ms[0]))


def _win(results: Mapping[str, Any], a: str, b: str, metric: str = ALL_METRICS) -> Mapping[str, Any] | None:
    for e in results["wins"]:
        if e["a"] == a and e["b"] == b and e["metric"] == metric and e["condition"] == "pooled":
            return e
    return None


def _win_text(e: Mapping[str, Any] | None) -> str:
    if e is None or not e["pairs"]:
        return "—"
    lo, hi = e["ci95"]
    return f"{e['wins']}/{e['pairs']} = {_fmt(_probability(e))} [{_fmt(lo)}, {_fmt(hi)}]"


def _source(results: Mapping[str, Any]) -> str:
    runs = results["runs"]
    return (
        f"Generated by `python -m heli_sweep.readme` from `sweeps/results/{results['name']}.json` "
        f"({runs['finished']} of {runs['planned']} runs, {runs['failed']} failed)."
    )


def _budget_line(results: Mapping[str, Any]) -> str:
    budgets = {json.dumps(t["budget"], sort_keys=True) for t in results["tuned"].values()}
    if not budgets:
        return "Tuning budget: not recorded."
    text = "; ".join(
        f"{b['trials']} trials × {b['plants']} validation plants = {b['runs']} runs"
        for b in (json.loads(s) for s in sorted(budgets))
    )
    same = "the same for every tuned method" if len(budgets) == 1 else "NOT the same for every method"
    return f"Tuning budget: {text} ({same}; Optuna TPE, `sweeps/tune_<method>.yaml`)."


def render_verdict(results: Mapping[str, Any]) -> str:
    """The README block: the ranking by pooled win score and where the paper's scheme stands."""
    ranked = ranking(results)
    place = {m: i + 1 for i, (m, _) in enumerate(ranked)}
    n = len(ranked)
    lines = [
        _source(results),
        "",
        "Ranking of the controller study with every method tuned alike (`make study-controllers-tuned`: "
        "realistic actuators, plant J and K at 0.8–1.2 × the controllers' nominal) by the mean probability of "
        "beating each other method on the same test plant on IAE θ and on IAE ψ from 45 s, pooled over "
        f"{_conditions_text(results)}:",
        "",
    ]
    lines += [f"{i}. {_name(m)} — {_fmt(s)}" for i, (m, s) in enumerate(ranked, 1)]
    lines.append("")
    best = ranked[0][0]
    parts = []
    if PAPER_LABEL in place:
        parts.append(f"The paper's scheme, tuned, is {_ordinal(place[PAPER_LABEL])} of {n}")
        if TABLE1_LABEL in place:
            parts.append(f"with Table 1's gains {_ordinal(place[TABLE1_LABEL])}")
    verdict = ", ".join(parts) + "." if parts else ""
    if PAPER_LABEL in place and best != PAPER_LABEL:
        verdict += (
            f" Against the first ({_name(best)}) it wins on all four metrics at once (IAE and MSE of both axes) "
            f"on {_win_text(_win(results, PAPER_LABEL, best))} of the plants"
            f"; the first beats it so on {_win_text(_win(results, best, PAPER_LABEL))}."
        )
    if PAPER_LABEL in place and TABLE1_LABEL in place:
        verdict += (
            " Tuned against Table 1's gains (both fed by the CNN), the paper's scheme has the lower IAE θ on "
            f"{_win_text(_win(results, PAPER_LABEL, TABLE1_LABEL, 'iae_theta_window'))} of the plants and the lower "
            f"IAE ψ on {_win_text(_win(results, PAPER_LABEL, TABLE1_LABEL, 'iae_psi_window'))}."
        )
    failing = [f"{_name(m)} {f} of {k}" for m in results["methods"] for f, k in [_failures(results, m)] if f]
    verdict += " Failed runs (diverged, saturated or stopped): " + ("; ".join(failing) if failing else "none") + "."
    edges = [f"{_name(m)}: {w.split(' lies ')[0]}" for m, tu in results["tuned"].items() for w in tu["edge_warnings"]]
    budget = _budget_line(results)
    if edges:
        budget += " Optima within 2 % of a range's edge (the tuning report's warning): " + "; ".join(edges) + "."
    lines += [verdict.strip(), "", budget + " Details: [docs/studies.md](docs/studies.md)."]
    return "\n".join(lines)


def _conditions_text(results: Mapping[str, Any]) -> str:
    """The conditions pooled, from the groups: ``case 2, 3 × sensors exact, realistic``."""
    values: dict[str, list[str]] = {c: [] for c in results["conditions"]}
    for g in results["tails"]["groups"]:
        for c in values:
            if str(g["group"][c]) not in values[c]:
                values[c].append(str(g["group"][c]))
    return " × ".join(f"{CONDITION_NAMES.get(c, c)} {', '.join(sorted(v))}" for c, v in values.items()) or "—"


def _ordinal(k: int) -> str:
    return {1: "first", 2: "second", 3: "third", 4: "fourth", 5: "fifth", 6: "sixth"}.get(k, f"#{k}")


def _failures(results: Mapping[str, Any], method: str) -> tuple[int, int]:
    key = results["method_column"]
    groups = [g for g in results["tails"]["groups"] if str(g["group"].get(key)) == method]
    return sum(sum(g["failures"].values()) for g in groups), sum(g["n"] for g in groups)


def render_table(results: Mapping[str, Any]) -> str:
    """The docs/studies.md block: per method and condition the tails, failure rate and win score; the pooled
    win matrix on all four metrics; each method's tuned values and budget."""
    key = results["method_column"]
    conds = results["conditions"]
    tails = results["tails"]
    pct = f"{tails['cvar_fraction']:.0%}"
    ranked = ranking(results)
    lines = [
        _source(results),
        "",
        f"Per method and condition (IAE from 45 s [rad·s], θ then ψ): median, P95 and CVaR of the worst {pct}, "
        f"each with a bootstrap 95 % interval ({tails['resamples']} resamples); the failure rate (diverged: "
        f"max |e| > {tails['diverged_rad']:g} rad; saturated: PWM at a limit > "
        f"{tails['saturated_fraction']:.0%} of the samples; stopped) with its Clopper–Pearson 95 % interval; "
        "the win score (mean P of beating each other method on the same plant on IAE θ and IAE ψ). Methods in "
        "the order of their pooled win score: " + "; ".join(f"`{m}` {_name(m)}" for m, _ in ranked) + ".",
        "",
        "| method | condition | runs | failure rate | IAE θ median | IAE θ P95 | IAE θ CVaR | IAE ψ median "
        "| IAE ψ P95 | IAE ψ CVaR | win score |",
        "|---|---|---|---|---|---|---|---|---|---|---|",
    ]
    by_method: dict[str, list[Mapping[str, Any]]] = {}
    for g in tails["groups"]:
        by_method.setdefault(str(g["group"][key]), []).append(g)
    for m, _ in ranked:
        for g in sorted(by_method.get(m, []), key=lambda g: [str(g["group"][c]) for c in conds]):
            cond = {c: g["group"][c] for c in conds}
            th, ps = g["metrics"]["iae_theta_window"], g["metrics"]["iae_psi_window"]
            cells = [_with_interval(th[k]) for k in ("median", "p95", "cvar")]
            cells += [_with_interval(ps[k]) for k in ("median", "p95", "cvar")]
            lines.append(
                f"| {m} | {_condition(cond, conds)} | {g['n']} | {_with_interval(th['failure_rate'])} | "
                + " | ".join(cells)
                + f" | {_fmt(win_score(results, m, cond))} |"
            )
    order = [m for m, _ in ranked]
    lines += [
        "",
        "P(row beats column on the same plant on all four metrics at once — IAE and MSE of both axes from 45 s), "
        "pooled over the conditions, wins / pairs = P [Clopper–Pearson 95 %]:",
        "",
        "| A \\ B | " + " | ".join(order) + " | win score |",
        "|---|" + "---|" * (len(order) + 1),
    ]
    for a in order:
        cells = ["—" if a == b else _win_text(_win(results, a, b)) for b in order]
        lines.append(f"| {a} | " + " | ".join(cells) + f" | {_fmt(win_score(results, a))} |")
    lines += ["", _budget_line(results), ""]
    lines += [
        "| method | ran with | tuned values (best trial, objective) | at a range's edge |",
        "|---|---|---|---|",
    ]
    for m in order:
        ran = results["ran_with"].get(m, {})
        opts = ", ".join(f"{k} = {_fmt(float(v)) if isinstance(v, int | float) else v}" for k, v in
                         sorted((ran.get("options") or {}).items()))  # fmt: skip
        what = (
            f"{ran['controller']} + {ran.get('estimator') or 'no estimator'}" + (f": {opts}" if opts else "")
            if ran
            else "—"
        )
        t = results["tuned"].get(m)
        if t is None:
            tuned, edge = "not tuned: the controller's defaults (for the GPI, Table 1's gains)", "—"
        else:
            params = ", ".join(f"{k} = {_fmt(float(v))}" for k, v in sorted((t["params"] or {}).items()))
            tuned = f"{params} (trial {t['best_trial']}, {_fmt(t['best_value'])})"
            edge = "; ".join(t["edge_warnings"]) or "none"
        lines.append(f"| {m} | {what} | {tuned} | {edge} |")
    return "\n".join(lines)
