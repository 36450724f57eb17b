"""The "paper claims: agree / disagree" logic and the Table 2 section — pure, numbers in, text out.

Sánchez-Meza et al., IEEE Access 10 (2022); the paper's published values (Tables 2, 5–7 and the 0.5 s
convergence of Section V) are :mod:`heli_common.paper_tables`'. Every verdict here is computed from the
numbers it is given:

- (a) with disturbances (cases 2, 3) the CNN scheme has lower IAE and MSE than the integral-reconstructor
  scheme — one line per case × axis × metric × window;
- (b) in case 1 the reconstructor has the lower |IE| and IAE *where the paper's Tables 5–6 say so*: the
  direction (which scheme is lower) is read from the paper's table for each axis and metric, and ours is
  checked against it;
- (c) the CNN velocity estimate converges in about 0.5 s — agrees when our convergence time is at most
  ``max_s`` (default 1 s, i.e. "about 0.5 s" read as "within twice the paper's figure");
- (d) Table 2: the CNN has a lower test MSE than the DNN and the MLP — per axis and baseline, and the paper's
  whole ranking (CNN < DNN < MLP) — on every data set of the training summary (sensor preset × Ts).

Verdicts: ``agrees``, ``does not agree`` (ties included: "lower" means strictly lower), ``not measured``.
"""

from __future__ import annotations

import json
import math
import os
from collections.abc import Iterable, Mapping
from dataclasses import dataclass
from pathlib import Path
from typing import Any, TypeGuard

from heli_analysis import metrics as mt
from heli_common.paper_tables import PAPER_CONVERGENCE_S, PAPER_TABLE2, PAPER_TABLES
from heli_common.schemes import SCHEME_FEEDFORWARD_ESTIMATES, SCHEME_INTEGRAL_RECONSTRUCTOR
from heli_common.signals import AXES

AXIS_LABELS = {"theta": "pitch", "psi": "yaw"}
BETA_SYMBOLS = {"theta": "β̂θ", "psi": "β̂ψ"}
MISSING = "—"

AGREES = "agrees"
DISAGREES = "does not agree"
NOT_MEASURED = "not measured"

# Report groups (heli_analysis.runs.run_group) of the three schemes compared.
GROUP_CNN = f"{SCHEME_FEEDFORWARD_ESTIMATES}/cnn"
GROUP_ORACLE = f"{SCHEME_FEEDFORWARD_ESTIMATES}/truth"
GROUP_RECONSTRUCTOR = SCHEME_INTEGRAL_RECONSTRUCTOR
# Our scheme → its key in the paper's Tables 5–7.
PAPER_SCHEME_OF = {SCHEME_FEEDFORWARD_ESTIMATES: "cnn", SCHEME_INTEGRAL_RECONSTRUCTOR: "reconstructor"}
DISTURBED_CASES = (2, 3)
UNDISTURBED_CASE = 1
DEFAULT_CLAIM_CONVERGENCE_MAX_S = 1.0

TABLE2_MODELS = ("cnn", "dnn", "mlp")
TABLE2_BASELINES = ("dnn", "mlp")
FIG5_FILE = "fig5_friction_estimates.png"


@dataclass(frozen=True)
class Claim:
    """One line of the claims section."""

    key: str  # "a" … "d"
    claim: str
    ours: str
    verdict: str


def _finite(x: float | None) -> TypeGuard[float]:
    return x is not None and isinstance(x, (int, float)) and math.isfinite(x)


def _num(x: float | None) -> str:
    return f"{x:.4g}" if _finite(x) else MISSING


def lower_verdict(ours_lower: float | None, ours_higher: float | None) -> str:
    """``agrees`` when the first number is strictly lower than the second, ``not measured`` when either is
    missing or not finite, else ``does not agree``."""
    if not (_finite(ours_lower) and _finite(ours_higher)):
        return NOT_MEASURED
    return AGREES if ours_lower < ours_higher else DISAGREES


# ---------------------------------------------------------------- (a), (b): tracking metrics

TrackingCells = Mapping[tuple[int | None, str], Mapping[str, mt.TrackingMetrics]]  # (case, group) → axis → m


def metric_value(m: mt.TrackingMetrics | None, metric: str) -> float | None:
    """IE (signed), IAE or MSE of one cell; |IE| with metric "|IE|"."""
    if m is None:
        return None
    return abs(m.ie_rad_s) if metric == "|IE|" else m.value(metric)


def _cell(cells: TrackingCells, case: int, group: str, axis: str) -> mt.TrackingMetrics | None:
    return cells.get((case, group), {}).get(axis)


def claims_disturbed(cells_by_window: Mapping[str, TrackingCells]) -> list[Claim]:
    """(a): cases 2, 3 — CNN scheme IAE and MSE below the integral-reconstructor scheme's."""
    out = []
    for window, cells in cells_by_window.items():
        for case in DISTURBED_CASES:
            for axis in AXES:
                for metric in ("IAE", "MSE"):
                    cnn = metric_value(_cell(cells, case, GROUP_CNN, axis), metric)
                    rec = metric_value(_cell(cells, case, GROUP_RECONSTRUCTOR, axis), metric)
                    oracle = metric_value(_cell(cells, case, GROUP_ORACLE, axis), metric)
                    paper = PAPER_TABLES[metric][case]
                    i = AXES.index(axis)
                    claim = (
                        f"case {case}, {AXIS_LABELS[axis]} {metric}: CNN scheme < reconstructor scheme "
                        f"(paper {_num(paper['cnn'][i])} < {_num(paper['reconstructor'][i])})"
                    )
                    ours = f"{window}: CNN {_num(cnn)} vs reconstructor {_num(rec)}"
                    if _finite(oracle):
                        ours += f" (oracle truth {_num(oracle)})"
                    out.append(Claim("a", claim, ours, lower_verdict(cnn, rec)))
    return out


UNDISTURBED_METRICS = ("|IE|", "IAE")  # claim (b)


def paper_undisturbed_values(axis: str, metric: str) -> tuple[float, float]:
    """(CNN scheme, reconstructor scheme) of the paper's case 1 for claim (b): |IE| (Table 5) or IAE (Table 6)."""
    row = PAPER_TABLES["IE" if metric == "|IE|" else metric][UNDISTURBED_CASE]
    i = AXES.index(axis)
    cnn, rec = row["cnn"][i], row["reconstructor"][i]
    return (abs(cnn), abs(rec)) if metric == "|IE|" else (cnn, rec)


def claims_undisturbed(cells_by_window: Mapping[str, TrackingCells]) -> list[Claim]:
    """(b): case 1 — |IE| and IAE: the scheme the paper's Tables 5–6 give the lower value has ours lower too."""
    out = []
    case = UNDISTURBED_CASE
    for window, cells in cells_by_window.items():
        for axis in AXES:
            for metric in UNDISTURBED_METRICS:
                paper_cnn, paper_rec = paper_undisturbed_values(axis, metric)
                cnn = metric_value(_cell(cells, case, GROUP_CNN, axis), metric)
                rec = metric_value(_cell(cells, case, GROUP_RECONSTRUCTOR, axis), metric)
                if paper_rec < paper_cnn:
                    claim = (
                        f"case 1, {AXIS_LABELS[axis]} {metric}: reconstructor scheme < CNN scheme "
                        f"(paper {_num(paper_rec)} < {_num(paper_cnn)})"
                    )
                    verdict = lower_verdict(rec, cnn)
                else:
                    claim = (
                        f"case 1, {AXIS_LABELS[axis]} {metric}: CNN scheme < reconstructor scheme — the "
                        f"paper's own table has the CNN lower here ({_num(paper_cnn)} vs {_num(paper_rec)})"
                    )
                    verdict = lower_verdict(cnn, rec)
                out.append(Claim("b", claim, f"{window}: reconstructor {_num(rec)} vs CNN {_num(cnn)}", verdict))
    return out


# ---------------------------------------------------------------- (c): convergence


@dataclass(frozen=True)
class ConvergenceEntry:
    """Convergence time of one CNN velocity estimate (NaN = not converged by the end of the run)."""

    case: int | None
    source: str  # e.g. "feedforward_estimates/cnn run case1_cnn" or "replay of … (cnn)"
    axis: str
    convergence_s: float


def claims_convergence(
    entries: Iterable[ConvergenceEntry], tolerance_rad_s: float, max_s: float = DEFAULT_CLAIM_CONVERGENCE_MAX_S
) -> list[Claim]:
    """(c): one line per CNN estimate and axis; ``not measured`` when there is none."""
    entries = list(entries)
    claim_base = (
        f"CNN velocity estimate converges in about {PAPER_CONVERGENCE_S:g} s (ours: |θ̇̂ − θ̇| stays "
        f"below {tolerance_rad_s:g} rad/s from t_c on; agrees if t_c ≤ {max_s:g} s)"
    )
    if not entries:
        return [Claim("c", claim_base, "no CNN estimate with plant truth recorded", NOT_MEASURED)]
    out = []
    for e in sorted(entries, key=lambda e: (e.case is None, e.case or 0, e.source, AXES.index(e.axis))):
        sym = "θ̇" if e.axis == "theta" else "ψ̇"
        case = f"case {e.case}" if e.case is not None else "case ?"
        if math.isfinite(e.convergence_s):
            ours = f"{case}, {e.source}, {sym}: t_c = {e.convergence_s:.2f} s"
            verdict = AGREES if e.convergence_s <= max_s else DISAGREES
        else:
            ours = f"{case}, {e.source}, {sym}: not converged (error above the tolerance at the end of the run)"
            verdict = DISAGREES
        out.append(Claim("c", claim_base, ours, verdict))
    return out


# ---------------------------------------------------------------- Table 2 and (d)


def load_table2_summary(path: str | os.PathLike) -> dict[str, Any]:
    """``train_summary.json`` of ``python -m heli_estimator.train`` as a dict."""
    data = json.loads(Path(path).read_text(encoding="utf-8"))
    if not isinstance(data, dict):
        raise ValueError(f"{path}: expected a JSON object")
    return data


def table2_sets(summary: Mapping[str, Any]) -> list[tuple[str, dict[str, Any]]]:
    """(label, single-set summary) per data set of a training summary: its ``table2_sets`` entries (label such
    as "realistic sensors, Ts = 10 ms"), each as ``{"table2": rows, "paper_table2": ...}`` so that every
    function below reads it; a summary without ``table2_sets`` (one data set) is ``[("", summary)]``."""
    sets = summary.get("table2_sets")
    if not isinstance(sets, list) or not sets:
        return [("", dict(summary))]
    out = []
    for i, entry in enumerate(sets):
        if isinstance(entry, Mapping):
            label = str(entry.get("label") or entry.get("key") or f"data set {i + 1}")
            out.append((label, {"table2": entry.get("table2", {}), "paper_table2": summary.get("paper_table2", {})}))
    return out or [("", dict(summary))]


def table2_mse(summary: Mapping[str, Any], model: str, axis: str) -> float | None:
    """Our test MSE of one model and axis [N²·m²] (None when absent); ``summary['table2']``, i.e. the paper's
    data set (exact sensors, 10 ms) of a multi-set summary, or one entry of :func:`table2_sets`."""
    entry = summary.get("table2", {}).get(model, {}).get(axis, {})
    value = entry.get("test_mse_nm2") if isinstance(entry, dict) else None
    return float(value) if isinstance(value, (int, float)) else None


def _datasets(summary: Mapping[str, Any], model: str, which: str) -> str:
    """Names (and short hashes) of the data sets one model was trained / tested on, per axis when they differ."""
    per_axis = {}
    for axis in AXES:
        entry = summary.get("table2", {}).get(model, {}).get(axis, {})
        ds = entry.get("datasets", {}) if isinstance(entry, dict) else {}
        names, hashes = list(ds.get(f"{which}_names", [])), list(ds.get(which, []))
        if names or hashes:
            labels = [
                f"{n} ({h[:8]})" if h else n
                for n, h in zip(names or [""] * len(hashes), hashes or [""] * len(names), strict=False)
            ]
            per_axis[axis] = ", ".join(labels)
    if not per_axis:
        return MISSING
    if len(set(per_axis.values())) == 1:
        return next(iter(per_axis.values()))
    return "; ".join(f"{BETA_SYMBOLS[a]}: {v}" for a, v in per_axis.items())


def table2_models(summary: Mapping[str, Any]) -> list[str]:
    """The paper's models first (cnn, dnn, mlp), then any other model of the summary."""
    ours = list(summary.get("table2", {}))
    return [m for m in TABLE2_MODELS if m in ours or m in PAPER_TABLE2] + sorted(
        m for m in ours if m not in TABLE2_MODELS
    )


def _mse(x: float | None) -> str:
    return f"{x:.3e}" if _finite(x) else MISSING


def table2_markdown(summary: Mapping[str, Any]) -> str:
    """Markdown Table 2 of one data set: our test MSE beside the paper's, with the data each model was
    trained and tested on."""
    lines = [
        "| Model | test MSE β̂θ (ours) [N²·m²] | β̂θ (paper) | test MSE β̂ψ (ours) [N²·m²] | β̂ψ (paper) | "
        "epochs | trained on | tested on |",
        "|---|---|---|---|---|---|---|---|",
    ]
    for model in table2_models(summary):
        paper = PAPER_TABLE2.get(model, {})
        epochs = {summary.get("table2", {}).get(model, {}).get(a, {}).get("epochs") for a in AXES} - {None}
        lines.append(
            f"| {model.upper()} | {_mse(table2_mse(summary, model, 'theta'))} | {_mse(paper.get('theta'))} | "
            f"{_mse(table2_mse(summary, model, 'psi'))} | {_mse(paper.get('psi'))} | "
            f"{' / '.join(str(e) for e in sorted(epochs)) or MISSING} | "
            f"{_datasets(summary, model, 'train')} | {_datasets(summary, model, 'test')} |"
        )
    return "\n".join(lines)


def table2_ranking(summary: Mapping[str, Any], axis: str) -> list[str]:
    """The paper's models of one data set ordered by our test MSE on ``axis`` (only those measured)."""
    measured = [(value, m) for m in TABLE2_MODELS if _finite(value := table2_mse(summary, m, axis))]
    return [m for _, m in sorted(measured)]


def paper_ranking(axis: str) -> list[str]:
    """The paper's Table 2 order on ``axis`` (CNN < DNN < MLP on both)."""
    return [m for _, m in sorted((PAPER_TABLE2[m][axis], m) for m in TABLE2_MODELS)]


def table2_ranking_markdown(summary: Mapping[str, Any]) -> str:
    """One line: the ranking by test MSE on each axis, ours beside the paper's."""
    parts = []
    for axis in AXES:
        ours = " < ".join(m.upper() for m in table2_ranking(summary, axis)) or MISSING
        parts.append(f"{BETA_SYMBOLS[axis]}: {ours} (paper: {' < '.join(m.upper() for m in paper_ranking(axis))})")
    return "Ranking by test MSE — " + "; ".join(parts) + "."


def table2_paper_mismatches(summary: Mapping[str, Any]) -> list[str]:
    """Where the summary's own copy of the paper's Table 2 (``paper_table2``) differs from ours."""
    notes = []
    for model, per_axis in summary.get("paper_table2", {}).items():
        for axis, value in per_axis.items():
            ref = PAPER_TABLE2.get(model, {}).get(axis)
            if ref is not None and isinstance(value, (int, float)) and not math.isclose(value, ref, rel_tol=1e-6):
                notes.append(f"{model} {axis}: summary says {value:g}, the paper's Table 2 {ref:g}")
    return notes


def claims_table2(summary: Mapping[str, Any] | None) -> list[Claim]:
    """(d): the CNN's test MSE below the DNN's and the MLP's, per axis — on every data set of the summary
    (:func:`table2_sets`); a multi-set summary also gets the paper's whole ranking per data set and axis."""
    sets = table2_sets(summary) if summary is not None else [("", None)]
    out = []
    for label, sub in sets:
        where = f" [{label}]" if label else ""
        for axis in AXES:
            for base in TABLE2_BASELINES:
                paper = PAPER_TABLE2
                claim = (
                    f"Table 2{where}, {BETA_SYMBOLS[axis]}: CNN test MSE < {base.upper()} "
                    f"(paper {_mse(paper['cnn'][axis])} < {_mse(paper[base][axis])})"
                )
                if sub is None:
                    out.append(Claim("d", claim, "no training summary given", NOT_MEASURED))
                    continue
                cnn, other = table2_mse(sub, "cnn", axis), table2_mse(sub, base, axis)
                out.append(
                    Claim("d", claim, f"CNN {_mse(cnn)} vs {base.upper()} {_mse(other)}", lower_verdict(cnn, other))
                )
            if sub is None or not label:
                continue
            expected = paper_ranking(axis)
            ours = table2_ranking(sub, axis)
            verdict = NOT_MEASURED if len(ours) < len(expected) else AGREES if ours == expected else DISAGREES
            out.append(
                Claim(
                    "d",
                    f"Table 2{where}, {BETA_SYMBOLS[axis]}: ranking {' < '.join(m.upper() for m in expected)}",
                    " < ".join(f"{m.upper()} {_mse(table2_mse(sub, m, axis))}" for m in ours) or MISSING,
                    verdict,
                )
            )
    return out


def _cell_text(text: str) -> str:
    return text.replace("|", "\\|")


def claims_markdown(claims: Iterable[Claim]) -> str:
    """The claims as a Markdown table (key, claim, ours, verdict)."""
    lines = ["| | Claim (paper) | Ours | Verdict |", "|---|---|---|---|"]
    for c in claims:
        lines.append(f"| ({c.key}) | {_cell_text(c.claim)} | {_cell_text(c.ours)} | **{c.verdict}** |")
    return "\n".join(lines)


def verdict_counts(claims: Iterable[Claim]) -> dict[str, int]:
    """Number of claims per verdict (all three verdicts present)."""
    counts = {AGREES: 0, DISAGREES: 0, NOT_MEASURED: 0}
    for c in claims:
        counts[c.verdict] = counts.get(c.verdict, 0) + 1
    return counts
