"""The results block of docs/results.md: the numbers it is rendered from (``results.json``, written by the report)
and its Markdown (the table of Tables 5–7 numbers per case and the bullet points below it).

:func:`results_numbers` collects the numbers from the report's metrics; :func:`render_results_block` turns
them into the block; :func:`replace_results_block` puts a block between the page's markers. ``make demo``
writes under ``runs/`` only; ``make publish-results`` (``python -m heli_analysis.readme_results DEMO_DIR``,
:func:`publish`) copies a full demo's ``report/results.json`` to ``docs/results.json`` and rewrites the block of
``docs/results.md`` from it (the block lived in the README until issue 27 gave it its own page, hence the
module's name); a test checks that the committed block is the one rendered from ``docs/results.json``.
The paper's values come from :mod:`heli_common.paper_tables`; every verdict is the one of the report's claims
(:mod:`heli_analysis.paper`).

Rounding: "at most N % above" is rounded up; "up to N % higher" is rounded to the nearest percent. "Dominated
by the initial transient": more than half of a group's whole-run IAE, in every case and axis, accumulates
before the tracking window.
"""

from __future__ import annotations

import argparse
import json
import math
import sys
import textwrap
from collections.abc import Iterable, Mapping, Sequence
from pathlib import Path
from typing import Any

import numpy as np

from heli_analysis import metrics as mt
from heli_analysis import paper
from heli_analysis.run_metrics import (
    AXES,
    AXIS_SYMBOLS,
    MetricOptions,
    ReplayMetrics,
    RunMetrics,
    VelocityResult,
    is_cnn,
    mean_cells,
)
from heli_analysis.runs import run_group
from heli_common.command_line import parse_args, prog
from heli_common.paper_tables import PAPER_CONVERGENCE_S, PAPER_TABLE2, PAPER_TABLES
from heli_common.params import HeliParams
from heli_common.record import RunRecord
from heli_sim.velocity_reference import VelocityReference

RESULTS_FILE = "results.json"
RESULTS_PAGE = Path("docs") / "results.md"  # the page holding the block (relative to the repository root)
DEMO_FILE = "demo.json"  # what a demo ran (bringup/demo.py): {"full": bool, "cases": [...], "duration_s": ...}
BEGIN_MARKER = "<!-- results:begin -->"
END_MARKER = "<!-- results:end -->"
CLOSE_TO_ORACLE = 0.10  # "stays close to the truth oracle": whole-run IAE at most 10 % above the oracle's
MINUS = "−"
WRAP_COLUMNS = 110  # the docs' prose width
_GLUE = "\x00"  # a space the wrapping must not break at

Numbers = Mapping[str, Any]


# ---------------------------------------------------------------- numbers (results.json)


def _finite(value: float | None) -> float | None:
    """A JSON-safe number: None for missing or non-finite values."""
    return float(value) if value is not None and math.isfinite(value) else None


def _tracking(results: list[RunMetrics], windowed: bool) -> dict[str, dict[str, dict[str, dict[str, float | None]]]]:
    out: dict[str, dict[str, dict[str, dict[str, float | None]]]] = {}
    for (case, group), per_axis in sorted(
        mean_cells(results, windowed).items(), key=lambda kv: (kv[0][0] is None, kv[0][0] or 0, kv[0][1])
    ):
        if case is None:
            continue
        out.setdefault(str(case), {})[group] = {
            axis: {metric: _finite(paper.metric_value(m, metric)) for metric in mt.TRACKING_METRIC_NAMES}
            for axis, m in per_axis.items()
        }
    return out


def _velocity_entry(
    case: int | None, source: str, axis: str, v: VelocityResult, run: RunRecord, against: VelocityReference | None
) -> dict[str, Any]:
    """One CNN estimate's numbers; one measured against the offline reference (no plant truth) says so in
    ``against`` and its ``truth_min_rad_s`` is the reference's."""
    table = against.table if against is not None else run.truth
    truth = table[f"{axis}_dot_rad_s"] if table is not None else np.array([])
    finite = truth[np.isfinite(truth)]
    entry: dict[str, Any] = {
        "case": case,
        "source": source,
        "axis": axis,
        "convergence_s": _finite(v.convergence_s),
        "max_abs_error_rad_s": _finite(v.stats.max_abs_rad_s),
        "truth_min_rad_s": _finite(float(np.min(finite))) if finite.size else None,
    }
    if against is not None and not against.is_truth:
        entry["against"] = against.label
    return entry


def _cnn_velocity(results: list[RunMetrics], replays: Sequence[ReplayMetrics]) -> list[dict[str, Any]]:
    """Every CNN velocity estimate with plant truth (the entries of claim (c))."""
    out = []
    for r in results:
        for source, per_axis in r.velocity.items():
            if is_cnn(r.velocity_estimators.get(source)):
                out += [
                    _velocity_entry(r.run.case, f"run {r.run.name}, {source}", axis, v, r.run, r.against)
                    for axis, v in per_axis.items()
                ]
    for rp in replays:
        for name, per_axis in rp.estimators.items():
            if is_cnn(name):
                out += [
                    _velocity_entry(rp.run.case, f"replay {rp.label}, {name}", axis, v, rp.run, rp.against)
                    for axis, v in per_axis.items()
                ]
    return out


def _run_entry(r: RunMetrics) -> dict[str, Any]:
    run = r.run
    params = HeliParams()
    plant = run.scenario.get("plant")
    b_theta = (
        float(plant.get("b_theta_nms_rad", params.b_theta_nms_rad))
        if isinstance(plant, Mapping)
        else params.b_theta_nms_rad
    )
    return {
        "run": run.name,
        "case": run.case,
        "group": run_group(run),
        "theta0_rad": _finite(float(run.measurement["theta_rad"][0])),
        "theta_ref0_rad": _finite(float(run.tracking["theta_ref_rad"][0])) if run.tracking is not None else None,
        "b_theta_over_j_per_s": b_theta / params.pitch_inertia_kgm2(),
    }


def _table2(summary: Mapping[str, Any] | None) -> dict[str, dict[str, float | None]] | None:
    if summary is None:
        return None
    return {
        model: {axis: _finite(paper.table2_mse(summary, model, axis)) for axis in AXES} for model in paper.TABLE2_MODELS
    }


def _table2_test_data(summary: Mapping[str, Any] | None) -> list[str]:
    names: set[str] = set()
    for per_axis in (summary or {}).get("table2", {}).values():
        for entry in per_axis.values():
            if isinstance(entry, Mapping):
                names.update(entry.get("datasets", {}).get("test_names", []))
    return sorted(names)


def results_numbers(
    results: list[RunMetrics],
    replays: Sequence[ReplayMetrics],
    summary: Mapping[str, Any] | None,
    options: MetricOptions,
) -> dict[str, Any]:
    """The numbers of the results block (JSON-ready; None = not measured)."""
    return {
        "window_start_s": options.window_start_s,
        "velocity_warmup_s": options.velocity_warmup_s,
        "convergence_tolerance_rad_s": options.convergence_tolerance_rad_s,
        "tracking": {"whole": _tracking(results, False), "window": _tracking(results, True)},
        "cnn_velocity": _cnn_velocity(results, replays),
        "runs": [_run_entry(r) for r in results],
        "table2": _table2(summary),
        "table2_test_data": _table2_test_data(summary),
    }


# ---------------------------------------------------------------- rendering


def _cells(numbers: Numbers, window: str) -> dict[tuple[int | None, str], dict[str, mt.TrackingMetrics]]:
    """(case, group) → axis → tracking metrics, as :mod:`heli_analysis.paper` takes them (None → NaN)."""

    def value(x: float | None) -> float:
        return math.nan if x is None else float(x)

    return {
        (int(case), group): {
            axis: mt.TrackingMetrics(value(m["IE"]), value(m["IAE"]), value(m["MSE"])) for axis, m in per_axis.items()
        }
        for case, per_group in numbers["tracking"][window].items()
        for group, per_axis in per_group.items()
    }


def _value(numbers: Numbers, window: str, case: int, group: str, axis: str, metric: str) -> float | None:
    m = numbers["tracking"][window].get(str(case), {}).get(group, {}).get(axis)
    return None if m is None else m.get(metric)


def _e(value: float | None, digits: int) -> str:
    """Exponent form without padding: 4.31e-3."""
    if value is None or not math.isfinite(value):
        return paper.MISSING
    mantissa, exponent = f"{value:.{digits}e}".split("e")
    return f"{mantissa}e{int(exponent)}"


def _f3(value: float | None) -> str:
    return f"{value:.3f}" if value is not None and math.isfinite(value) else paper.MISSING


def _signed(text: str) -> str:
    return text.replace("-", MINUS)


def _pair(values: Iterable[str]) -> str:
    return " / ".join(values)


def _metric_text(value: float | None, metric: str) -> str:
    return _f3(value) if metric == "IAE" else _e(value, 2)


def _ours(numbers: Numbers, case: int, group: str, metric: str) -> str:
    return _pair(_metric_text(_value(numbers, "whole", case, group, axis, metric), metric) for axis in AXES)


def _published(case: int, metric: str) -> str:
    row = PAPER_TABLES[metric].get(case)
    if row is None:
        return paper.MISSING
    return " ; ".join(_pair(_metric_text(v, metric) for v in row[scheme]) for scheme in ("cnn", "reconstructor"))


def _table(numbers: Numbers) -> list[str]:
    cnn, rec, oracle = paper.GROUP_CNN, paper.GROUP_RECONSTRUCTOR, paper.GROUP_ORACLE
    lines = [
        "| case | CNN IAE | IR IAE | truth IAE | paper CNN / IR IAE | CNN MSE | IR MSE | paper CNN / IR MSE |",
        "|---|---|---|---|---|---|---|---|",
    ]
    for case in sorted(int(c) for c in numbers["tracking"]["whole"]):
        lines.append(
            f"| {case} | {_ours(numbers, case, cnn, 'IAE')} | {_ours(numbers, case, rec, 'IAE')} | "
            f"{_ours(numbers, case, oracle, 'IAE')} | {_published(case, 'IAE')} | "
            f"{_ours(numbers, case, cnn, 'MSE')} | {_ours(numbers, case, rec, 'MSE')} | "
            f"{_published(case, 'MSE')} |"
        )
    return lines


def _excess(numbers: Numbers, window: str, metric: str) -> tuple[float, int, str] | None:
    """Largest relative excess of the CNN scheme over the oracle in the disturbed cases: (excess, case, axis)."""
    found = []
    for case in paper.DISTURBED_CASES:
        for axis in AXES:
            ours = _value(numbers, window, case, paper.GROUP_CNN, axis, metric)
            oracle = _value(numbers, window, case, paper.GROUP_ORACLE, axis, metric)
            if ours is not None and oracle is not None and oracle > 0.0:
                found.append((ours / oracle - 1.0, case, axis))
    return max(found) if found else None


def _bullet_disturbed(numbers: Numbers) -> str:
    window_s = f"{numbers['window_start_s']:g}"
    claims = paper.claims_disturbed({"whole": _cells(numbers, "whole"), "window": _cells(numbers, "window")})
    agree = sum(c.verdict == paper.AGREES for c in claims)
    cases = ", ".join(str(c) for c in paper.DISTURBED_CASES)
    if agree == len(claims):
        text = (
            f"Agrees with the paper: with disturbances (cases {cases}) the CNN scheme has lower IAE and MSE than "
            f"the reconstructor scheme on both axes, over the whole run and from {window_s} s on"
        )
    else:
        text = (
            f"Does not fully agree with the paper: with disturbances (cases {cases}) the CNN scheme has lower IAE "
            f"and MSE than the reconstructor scheme in {agree} of {len(claims)} comparisons (axis × metric, whole "
            f"run and from {window_s} s on)"
        )
    iae, mse = _excess(numbers, "whole", "IAE"), _excess(numbers, "window", "MSE")
    if iae is None or mse is None:
        return text + "."
    close = "stays close to" if iae[0] <= CLOSE_TO_ORACLE else "is not close to"
    iae_text = (
        f"whole-run IAE at most {math.ceil(100.0 * iae[0] - 1e-9)} % above the oracle's"
        if iae[0] > 0.0
        else "whole-run IAE not above the oracle's"
    )
    mse_text = (
        f"from {window_s} s on its {paper.AXIS_LABELS[mse[2]]} MSE is up to {round(100.0 * mse[0])} % higher "
        f"in case {mse[1]}"
        if mse[0] > 0.0
        else f"from {window_s} s on its MSE is not higher"
    )
    return f"{text}; the CNN scheme {close} the truth oracle ({iae_text}; {mse_text})."


def _join(items: Sequence[str]) -> str:
    return " and ".join(items)


def _axis_metrics(items: Sequence[tuple[str, str]]) -> str:
    """[(axis, metric)] as "pitch IE/IAE and yaw IE" (|IE| written IE)."""
    per_axis = {axis: [m.replace("|IE|", "IE") for a, m in items if a == axis] for axis in AXES}
    return _join([f"{paper.AXIS_LABELS[a]} {'/'.join(ms)}" for a, ms in per_axis.items() if ms])


def _dominated(numbers: Numbers, group: str) -> bool:
    shares = []
    for case in numbers["tracking"]["whole"]:
        for axis in AXES:
            whole = _value(numbers, "whole", int(case), group, axis, "IAE")
            window = _value(numbers, "window", int(case), group, axis, "IAE")
            if whole is None or window is None or whole <= 0.0:
                return False
            shares.append((whole - window) / whole)
    return bool(shares) and min(shares) > 0.5


def _unique(values: Iterable[float | None], fmt: str) -> str:
    texts = list(dict.fromkeys(_signed(format(v, fmt)) for v in values if v is not None))
    return ", ".join(texts) if texts else paper.MISSING


def _bullet_undisturbed(numbers: Numbers) -> str:
    cells = {"whole": _cells(numbers, "whole"), "window": _cells(numbers, "window")}
    case = paper.UNDISTURBED_CASE
    items = [
        (axis, metric)
        for axis in AXES
        for metric in paper.UNDISTURBED_METRICS
        if paper.paper_undisturbed_values(axis, metric)[1] < paper.paper_undisturbed_values(axis, metric)[0]
    ]

    def ours_worse(axis: str, metric: str) -> bool:  # the reconstructor not lower than the CNN in some window
        values = [
            [
                paper.metric_value(c.get((case, group), {}).get(axis), metric)
                for group in (paper.GROUP_RECONSTRUCTOR, paper.GROUP_CNN)
            ]
            for c in cells.values()
        ]
        return any(paper.lower_verdict(rec, cnn) == paper.DISAGREES for rec, cnn in values)

    worse = [(axis, metric) for axis, metric in items if ours_worse(axis, metric)]
    runs = numbers["runs"]
    b_over_j = _unique((r["b_theta_over_j_per_s"] for r in runs), ".2g")
    if worse and len(worse) == len(items):
        text = (
            f"Does not agree: in case {case} the paper has the reconstructor better in {_axis_metrics(items)}; "
            f"ours is worse (no friction term in its feedforward, B_θ/J ≈ {b_over_j} s⁻¹)."
        )
    elif worse:
        text = (
            f"Partly agrees: in case {case} the paper has the reconstructor better in {_axis_metrics(items)}; "
            f"ours is worse in {_axis_metrics(worse)} (no friction term in its feedforward, B_θ/J ≈ {b_over_j} "
            "s⁻¹)."
        )
    else:
        text = f"Agrees: in case {case} our reconstructor scheme is better in {_axis_metrics(items)}, as in the paper."
    theta0 = _unique((r["theta0_rad"] for r in runs), "g")
    ref0 = _unique((r["theta_ref0_rad"] for r in runs), "g")
    names = {paper.GROUP_CNN: "CNN", paper.GROUP_ORACLE: "oracle", paper.GROUP_RECONSTRUCTOR: "reconstructor"}
    dominated = [name for group, name in names.items() if _dominated(numbers, group)]
    if len(dominated) == len(names):
        subject, verb = "Our whole-run IAE/MSE", "are dominated by"
    elif dominated:
        subject, verb = f"The whole-run IAE/MSE of the {_join(dominated)} runs", "are dominated by"
    else:
        subject, verb = "Our whole-run IAE/MSE", "include"
    return (
        f"{text} {subject} {verb} the initial transient from θ(0) = {theta0} rad to θ* = {ref0} rad, which "
        "the paper's numbers cannot contain."
    )


def _range(values: Sequence[float], fmt: str) -> str:
    lo, hi = format(min(values), fmt), format(max(values), fmt)
    return lo if lo == hi else f"{lo}–{hi}"


def _convergence(entries: Sequence[Mapping[str, Any]]) -> str:
    times = [e["convergence_s"] for e in entries]
    converged = [t for t in times if t is not None]
    if not converged:
        return "does not converge"
    text = f"after {_range(converged, '.2g')} s"
    missing = len(times) - len(converged)
    return text + (f" (not in {missing} of {len(times)})" if missing else "")


def _bullet_velocity(numbers: Numbers) -> str:
    entries = numbers["cnn_velocity"]
    tol = f"{numbers['convergence_tolerance_rad_s']:g}"
    if not entries:
        return f"CNN velocity estimates: none with plant truth recorded; the paper says ≈ {PAPER_CONVERGENCE_S:g} s."
    yaw = [e for e in entries if e["axis"] == "psi"]
    pitch = [e for e in entries if e["axis"] == "theta"]
    peak = [e["max_abs_error_rad_s"] for e in pitch if e["max_abs_error_rad_s"] is not None]
    drop = [e["truth_min_rad_s"] for e in pitch if e["truth_min_rad_s"] is not None]
    detail = []
    if drop:
        detail.append(f"the initial drop reaches {_signed(format(min(drop), '.1g'))} rad/s")
    if peak:
        detail.append(f"after the {numbers['velocity_warmup_s']:g} s warm-up the error peaks at {max(peak):.1g} rad/s")
    detail_text = f" ({'; '.join(detail)})" if detail else ""
    return (
        f"CNN velocity estimates: yaw converges (|error| < {tol} rad/s for good) {_convergence(yaw)}, pitch "
        f"{_convergence(pitch)}{detail_text}; the paper says ≈ {PAPER_CONVERGENCE_S:g} s."
    )


def _bullet_table2(numbers: Numbers) -> str:
    table2 = numbers["table2"]
    if table2 is None:
        return "Table 2: no training summary given."
    names = numbers["table2_test_data"]
    data = "open-loop DTE" if names and all(n.startswith("DTE_openloop") for n in names) else ", ".join(names)
    values = ", ".join(f"{m.upper()} {_pair(_e(table2[m][a], 1) for a in AXES)}" for m in paper.TABLE2_MODELS)
    ours = [(table2[m][a], PAPER_TABLE2[m][a]) for m in paper.TABLE2_MODELS for a in AXES]
    below = sum(paper.lower_verdict(o, p) == paper.AGREES for o, p in ours)
    below_text = (
        "all below the paper's values"
        if below == len(ours)
        else "none below the paper's values"
        if below == 0
        else f"{below} of {len(ours)} below the paper's values"
    )
    beaten = {
        b: [a for a in AXES if paper.lower_verdict(table2["cnn"][a], table2[b][a]) == paper.DISAGREES]
        for b in paper.TABLE2_BASELINES
    }
    beaten = {b: axes for b, axes in beaten.items() if axes}
    if beaten:
        who = _join([f"{b.upper()} ({', '.join(AXIS_SYMBOLS[a] for a in axes)})" for b, axes in beaten.items()])
        ranking = (
            f"but our {who} {'beats' if len(beaten) == 1 else 'beat'} our CNN, so the paper's ranking is not reproduced"
        )
    else:
        ranking = (
            "and our CNN beats our "
            + _join([b.upper() for b in paper.TABLE2_BASELINES])
            + " on both axes, as in the paper"
        )
    return f"Table 2 (test MSE, {data}): {values} (θ / ψ), {below_text}, {ranking}."


def _wrap_bullet(text: str) -> str:
    """A bullet point wrapped at ``WRAP_COLUMNS``, never between "≈" or "%" and their number."""
    glued = text.replace("≈ ", "≈" + _GLUE).replace(" %", _GLUE + "%")
    wrapped = textwrap.fill(
        glued, WRAP_COLUMNS, initial_indent="- ", subsequent_indent="  ", break_long_words=False, break_on_hyphens=False
    )
    return wrapped.replace(_GLUE, " ")


def render_results_block(numbers: Numbers) -> str:
    """The results block (without the markers): the table, a blank line, the bullet points (wrapped at
    ``WRAP_COLUMNS``)."""
    bullets = [
        _bullet_disturbed(numbers),
        _bullet_undisturbed(numbers),
        _bullet_velocity(numbers),
        _bullet_table2(numbers),
    ]
    wrapped = [_wrap_bullet(b) for b in bullets]
    return "\n".join(_table(numbers) + [""] + wrapped) + "\n"


def readme_block(readme: str) -> str:
    """The text between the page's markers (the lines in between, each ending with a newline)."""
    start, end = readme.index(BEGIN_MARKER), readme.index(END_MARKER)
    return readme[start + len(BEGIN_MARKER) : end].removeprefix("\n")


def replace_results_block(readme: str, block: str) -> str:
    """``readme`` with the text between its markers replaced by ``block``."""
    start, end = readme.index(BEGIN_MARKER), readme.index(END_MARKER)
    return readme[: start + len(BEGIN_MARKER)] + "\n" + block + readme[end:]


def publish(report_dir: Path, page_path: Path, results_path: Path) -> None:
    """Copy ``report_dir/results.json`` to ``results_path`` and rewrite the block of the page ``page_path``
    (docs/results.md) from it."""
    text = (report_dir / RESULTS_FILE).read_text(encoding="utf-8")
    block = render_results_block(json.loads(text))
    page = page_path.read_text(encoding="utf-8")
    results_path.parent.mkdir(parents=True, exist_ok=True)
    results_path.write_text(text, encoding="utf-8")
    page_path.write_text(replace_results_block(page, block), encoding="utf-8")


def main(argv: Sequence[str] | None = None) -> int:
    """``make publish-results``: publish a full demo's numbers (the block of docs/results.md and
    docs/results.json)."""
    ap = argparse.ArgumentParser(
        prog=prog("python -m heli_analysis.readme_results"),
        description="Rewrite the results block of docs/results.md and docs/results.json from a full `make demo` run.",
    )
    ap.add_argument("demo", type=Path, help="a demo directory (runs/demo-<time>, holding report/results.json)")
    ap.add_argument("--page", type=Path, default=RESULTS_PAGE, help="the page whose block is rewritten")
    ap.add_argument("--json", type=Path, default=Path("docs") / RESULTS_FILE, help="where results.json goes")
    ap.add_argument("--partial", action="store_true", help="accept a partial demo (--duration / --cases given)")
    args = parse_args(ap, argv)
    report = args.demo / "report"
    try:
        ran = json.loads((args.demo / DEMO_FILE).read_text(encoding="utf-8"))
        (report / RESULTS_FILE).stat()
    except (OSError, ValueError) as exc:
        print(f"error: {args.demo} is not a finished demo run ({exc.__class__.__name__}: {exc})", file=sys.stderr)
        return 3
    if not ran.get("full") and not args.partial:
        print(f"error: {args.demo} is a partial demo ({ran}); publish a full one, or give --partial", file=sys.stderr)
        return 3
    publish(report, args.page, args.json)
    print(f"published {report / RESULTS_FILE} to {args.json} and the results block of {args.page}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
