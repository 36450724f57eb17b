"""``compare.md``, the Markdown report of a comparison (:mod:`heli_analysis.compare`): the summary, one table and
its statements per condition, the actuator-lag section, the failed cells with their messages and the runs."""

from __future__ import annotations

from collections.abc import Sequence
from pathlib import Path

from heli_analysis.compare_cells import NOT_RUN, CompareResults, Failure, FailureKey, entry_cells
from heli_analysis.compare_format import (
    FAILED,
    MISSING,
    NOT_APPLICABLE,
    _finite,
    _iae,
    _mse,
    _num,
    _short,
    brief,
    row_label,
)
from heli_analysis.compare_runs import CNN, IR_LABEL, IR_SCHEME, ORACLE, condition_title, lag_pairs
from heli_analysis.compare_verdicts import (
    LAG_BREAKS,
    LAG_BREAKS_MIN_RATIO,
    LAG_DEGRADES,
    LAG_SURVIVES,
    LAG_SURVIVES_MAX_RATIO,
    NOT_MEASURED,
    best_loop,
    best_velocity,
    cnn_vs_reconstructor,
    lag_rows,
)
from heli_analysis.run_metrics import AXES, AXIS_SYMBOLS
from heli_common.execution import STATUS_OK
from heli_sim.batched_metrics import DEFAULT_TRACKING_WINDOW_START_S


def condition_table(results: CompareResults, condition: str) -> str:
    """Rows = (case, estimator) and the IR scheme per case; columns = velocity RMSE and max |error| and
    friction-torque RMSE (shadow run), closed-loop IAE and MSE from the window start (own loop run)."""
    head = [
        "Case",
        "Estimator",
        "θ̇ RMSE",
        "ψ̇ RMSE",
        "θ̇ max abs",
        "ψ̇ max abs",
        "β̂θ RMSE",
        "β̂ψ RMSE",
        "IAE θ",
        "IAE ψ",
        "MSE θ",
        "MSE ψ",
    ]
    lines = ["| " + " | ".join(head) + " |", "|---|---|" + "---:|" * (len(head) - 2)]
    for case in results.cases:
        for name in [*results.estimators, IR_SCHEME]:
            row = [str(case), f"**{row_label(name)}**" if name in (CNN, IR_SCHEME) else row_label(name)]
            if name == IR_SCHEME:
                row += [NOT_APPLICABLE] * 6
            else:
                v = results.velocity.get((case, condition, name))
                if v is None:
                    row += [FAILED if results.failed("velocity", case, condition, name) else MISSING] * 6
                else:
                    mark = (" †" if v.own_loop else "") + ("" if v.against_truth else " ‡")
                    row += (
                        [_num(v.rmse(a)) + mark for a in AXES]
                        + [_num(v.max_abs(a)) for a in AXES]
                        + [_num(v.friction_rmse(a)) for a in AXES]
                    )
            c = results.loop.get((case, condition, name))
            if c is None:
                row += [FAILED if results.failed("loop", case, condition, name) else MISSING] * 4
            else:
                row += [_iae(c.iae(a)) for a in AXES] + [_mse(c.mse(a)) for a in AXES]
            lines.append("| " + " | ".join(row) + " |")
    return "\n".join(lines)


def _best_text(best: tuple[str, float] | None, unit: str, digits: int = 4) -> str:
    return f"{best[0]} ({best[1]:.{digits}g} {unit})" if best is not None else NOT_MEASURED


def condition_statements(results: CompareResults, condition: str) -> list[str]:
    """The computed statements of one condition, one bullet per case and question."""
    out = []
    for case in results.cases:
        s = cnn_vs_reconstructor(results, case, condition)
        out.append(f"- Case {case}, CNN scheme vs {IR_LABEL}: **{s.verdict}** — {s.text}.")
        vel = [f"{AXIS_SYMBOLS[a]}̇ {_best_text(best_velocity(results, case, condition, a), 'rad/s')}" for a in AXES]
        out.append(
            f"- Case {case}, lowest velocity RMSE after {results.options.warmup_s:g} s (oracle excluded): "
            + ", ".join(vel)
            + "."
        )
        iae = [f"{AXIS_SYMBOLS[a]} {_best_text(best_loop(results, case, condition, a), 'rad·s')}" for a in AXES]
        extra = []
        for name, label in ((ORACLE, "oracle"), (IR_SCHEME, IR_LABEL)):
            cell = results.loop.get((case, condition, name))
            if cell is not None and (name != ORACLE or ORACLE in results.estimators):
                extra.append(f"{label} {' / '.join(_iae(cell.iae(a)) for a in AXES)}")
        out.append(
            f"- Case {case}, lowest closed-loop IAE t ≥ {results.options.window_start_s:g} s in the paper's "
            f"scheme (oracle excluded): "
            + ", ".join(iae)
            + (f" (for reference, θ / ψ: {'; '.join(extra)})" if extra else "")
            + "."
        )
    return out


def summary_table(results: CompareResults) -> str:
    """Condition × case: the CNN-vs-reconstructor verdict and the best estimators."""
    lines = [
        "| Condition | Case | CNN scheme vs IR scheme (IAE, MSE, both axes) | lowest θ̇ RMSE | lowest ψ̇ RMSE | "
        "lowest IAE θ (loop) | lowest IAE ψ (loop) |",
        "|---|---|---|---|---|---|---|",
    ]
    for condition in results.conditions:
        for case in results.cases:
            s = cnn_vs_reconstructor(results, case, condition)
            cells = [_best_text(best_velocity(results, case, condition, a), "rad/s", 3) for a in AXES] + [
                _best_text(best_loop(results, case, condition, a), "rad·s", 3) for a in AXES
            ]
            lines.append(f"| {condition} | {case} | **{s.verdict}** | " + " | ".join(cells) + " |")
    return "\n".join(lines)


def lag_section(results: CompareResults) -> list[str]:
    """The effect of the actuator lag on the closed loop, per case and estimator (and the IR scheme)."""
    pairs = lag_pairs(results.conditions)
    window = f"t ≥ {results.options.window_start_s:g} s"
    parts = [
        "",
        "## Actuator lag: does the paper's scheme survive it?",
        "",
        "The feedforward of eq. (25) assumes the commanded PWM acts at once; the `realistic` actuators add a "
        "20 ms rotor lag and a 1000 %PWM/s slew limit that it does not know. Below, each closed loop with and "
        f"without them (same sensors, same seed), IAE {window} [rad·s] and the ratio with/without. Verdict: "
        f"**{LAG_SURVIVES}** when the run completes and the IAE grows by at most ×{LAG_SURVIVES_MAX_RATIO:g} on "
        f"both axes; **{LAG_BREAKS}** when the run fails, its error is not finite or the IAE grows by "
        f"×{LAG_BREAKS_MIN_RATIO:g} or more on an axis; **{LAG_DEGRADES}** in between.",
    ]
    if not pairs:
        return parts + [
            "",
            "Not measured: the comparison holds no pair of conditions that differ only in the "
            "actuators (e.g. `realistic_sensors` and `realistic_sensors_actuators`).",
        ]
    for without, with_lag in pairs:
        rows = lag_rows(results, without, with_lag)
        parts += [
            "",
            f"### `{without}` → `{with_lag}`",
            "",
            "| Case | Loop | IAE θ without | IAE θ with | ratio θ | IAE ψ without | IAE ψ with | ratio ψ | "
            "max abs e θ / ψ with [rad] | verdict |",
            "|---|---|---:|---:|---:|---:|---:|---:|---:|---|",
        ]
        for r in rows:
            cells = []
            for axis in AXES:
                cells += [
                    _iae(r.without.iae(axis)) if r.without else MISSING,
                    _iae(r.with_lag.iae(axis)) if r.with_lag else MISSING,
                    f"{r.ratio[axis]:.2f}" if _finite(r.ratio[axis]) else MISSING,
                ]
            emax = " / ".join(_num(r.with_lag.max_abs_error_rad[a], 3) for a in AXES) if r.with_lag else MISSING
            verdict = f"**{r.verdict}**" + (f" ({r.note})" if r.note else "")
            parts.append(f"| {r.case} | {row_label(r.name)} | " + " | ".join(cells) + f" | {emax} | {verdict} |")
        counts = {
            v: [r for r in rows if r.verdict == v] for v in (LAG_SURVIVES, LAG_DEGRADES, LAG_BREAKS, NOT_MEASURED)
        }
        summary = ", ".join(f"{v} {len(rs)}" for v, rs in counts.items() if rs)
        parts += ["", f"Verdicts of the {len(rows)} closed loops: {summary}."]
        if not counts[LAG_BREAKS] and not counts[LAG_DEGRADES] and counts[LAG_SURVIVES]:
            parts.append(
                f"- No closed loop measured degrades or breaks with the lag (worst IAE ratio "
                f"×{max(max(r.ratio.values()) for r in counts[LAG_SURVIVES]):.2f})."
            )
        for verdict in (LAG_BREAKS, LAG_DEGRADES):
            if counts[verdict]:
                parts.append(
                    f"- {verdict.capitalize()}: "
                    + "; ".join(
                        f"case {r.case} {row_label(r.name)} (×{max(r.ratio.values()):.2f})"
                        if all(_finite(x) for x in r.ratio.values())
                        else f"case {r.case} {row_label(r.name)} ({r.note})"
                        for r in counts[verdict]
                    )
                    + "."
                )
        ours = [r for r in rows if r.name == CNN]
        if ours:
            parts.append(
                "- The CNN scheme: "
                + "; ".join(
                    f"case {r.case} **{r.verdict}**"
                    + (
                        f" (IAE ×{r.ratio['theta']:.2f} θ, ×{r.ratio['psi']:.2f} ψ)"
                        if all(_finite(x) for x in r.ratio.values())
                        else ""
                    )
                    for r in ours
                )
                + "."
            )
    return parts


def failures_section(results: CompareResults) -> list[str]:
    """Every cell without a number, grouped by message: which estimator, which kind of cell, where."""
    failed = {k: f for k, f in results.failures.items() if f != NOT_RUN}
    not_run = sorted(k for k, f in results.failures.items() if f == NOT_RUN)
    parts = ["", "## Failed cells", ""]
    if not failed and not not_run:
        return parts + ["None: every run completed."]
    by_message: dict[str, list[tuple[FailureKey, Failure]]] = {}
    for key, f in sorted(failed.items(), key=lambda kv: (kv[0][3], kv[0][0], kv[0][1], kv[0][2])):
        by_message.setdefault(f.message, []).append((key, f))
    for message, items in by_message.items():
        where: dict[str, dict[str, list[str]]] = {}
        for (kind, case, condition, name), _ in items:
            where.setdefault(row_label(name), {}).setdefault(kind, []).append(f"case {case} `{condition}`")
        runs = sorted({f.run for _, f in items if f.run})
        text = "; ".join(
            f"**{name}** — " + "; ".join(f"{kind}: {', '.join(places)}" for kind, places in kinds.items())
            for name, kinds in where.items()
        )
        if runs:
            text += f" (run{'s' if len(runs) > 1 else ''} {', '.join(runs)})"
        parts += [f"- {text}:", "", "  ```", *[f"  {line}" for line in _short(message).splitlines()], "  ```", ""]
    if not_run:
        parts.append(
            "Not run (no bag, no status): "
            + ", ".join(f"case {c} {cond} {row_label(n)} ({kind})" for kind, c, cond, n in not_run)
            + "."
        )
    return parts


def runs_table(results: CompareResults) -> str:
    lines = ["| Run | Case | Condition | In the loop | Shadows | Steps | Status |", "|---|---|---|---|---|---:|---|"]
    for e in results.entries:
        velocity, loop = entry_cells(e)
        shadows = [v for v in velocity if v != loop]
        steps = str(e.record.steps.size) if e.record is not None else MISSING
        status = STATUS_OK if e.usable else f"{FAILED}: {brief(e.problem, 100)}"
        lines.append(
            f"| {e.name} | {e.case if e.case is not None else '?'} | {e.condition} | "
            f"{row_label(loop) if loop else MISSING} | {', '.join(shadows) or MISSING} | {steps} | {status} |"
        )
    return "\n".join(lines)


def render_markdown(results: CompareResults, figures: Sequence[Path] = ()) -> str:
    """The whole ``compare.md``."""
    o = results.options
    window = f"t ≥ {o.window_start_s:g} s"
    duration = f"{results.duration_s:g} s" if results.duration_s else "the scenarios' duration"
    parts = [
        "# heli-sil comparison: estimators × sensor and actuator conditions",
        "",
        f"{'Cases' if len(results.cases) > 1 else 'Case'} {', '.join(str(c) for c in results.cases)}; each run "
        f"{duration} in lockstep. Conditions:",
        "",
        *[f"- `{c}`: {condition_title(c)}" for c in results.conditions],
        "",
        "How each number is obtained:",
        "",
        "- **Velocity and friction-torque errors** (θ̇, ψ̇ [rad/s]; β̂ [N·m]): estimate − plant truth, RMSE and "
        f"max |error| for t ≥ t₀ + {o.warmup_s:g} s (the warm-up, as in `make demo`'s report: the learned "
        "estimators' NARX history fills in 0.04 s / 0.18 s, the initial transient from θ(0) = 0.92 rad lasts "
        "about a second). From the *shadow run* of each case and condition: the paper's scheme with the truth "
        "oracle in the loop and every other estimator in shadow, so all of them see the same measurements "
        "(the oracle's error is 0 by construction). † marks a number from the estimator's own loop run, when no "
        "shadow run held it."
        + (
            f" ‡ marks a number against the {' / '.join(results.references)} instead of plant truth: the run's bag "
            "has no /heli/plant_truth, so the reference is a smoother over its measurement with the run's nominal "
            "model (docs/decisions.md#bags-without-truth)."
            if results.references
            else ""
        ),
        f"- **Closed loop** (IAE [rad·s], MSE [rad²] of e = γ − γ*, {window}"
        + (
            ", where the reference motions of Table 3 start"
            if o.window_start_s == DEFAULT_TRACKING_WINDOW_START_S
            else f"; the default window starts at {DEFAULT_TRACKING_WINDOW_START_S:g} s"
        )
        + "): one run per estimator in the loop of the paper's feedforward-GPI scheme (eqs. (25), (26)); the "
        "oracle's is the shadow run (shadows are never read by the controller, so it is the same loop). The "
        f"{IR_LABEL} row is the paper's comparison scheme (velocities from the integral reconstructor inside "
        "the GPI, no friction or velocity terms in the feedforward); it has no estimate of its own (n/a).",
        '- **CNN scheme** = the paper\'s scheme fed by the `cnn` estimator (bold rows). "Beats" = strictly '
        'lower IAE *and* MSE on both axes. "Lowest" rankings leave out the oracle (ties: the first listed).',
        "",
        "## Summary (computed from the tables below)",
        "",
        summary_table(results),
    ]
    for condition in results.conditions:
        parts += [
            "",
            f"## Condition `{condition}`: {condition_title(condition)}",
            "",
            f"Velocity errors after {o.warmup_s:g} s (shadow run); IAE [rad·s] and MSE [rad²] {window} (loop runs).",
            "",
            condition_table(results, condition),
            "",
            *condition_statements(results, condition),
        ]
    parts += lag_section(results)
    parts += failures_section(results)
    if figures:
        parts += ["", "## Figures", ""] + [f"![{p.stem}]({p.name})" for p in figures]
    parts += ["", "## Runs", "", runs_table(results)]
    return "\n".join(parts) + "\n"
