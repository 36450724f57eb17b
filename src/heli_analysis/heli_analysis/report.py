"""``heli_report``: the paper comparison — Tables 2, 5–7, Fig. 7 and the paper's claims — from bags.

    heli_report RUN_BAG_DIR [RUN_BAG_DIR ...] --out DIR [--table2-summary train_summary.json]
                [--replay REPLAY_BAG_DIR ...]

writes ``DIR/report.md``, PNG figures beside it and ``DIR/results.json`` (the numbers of the results block of
docs/results.md, :mod:`heli_analysis.readme_results`). Runs are grouped by (case, scheme[/estimator]) from each bag's
``scenario.yaml`` (:func:`heli_analysis.runs.run_group`); several runs in one cell are averaged (noted in the
cell). Sections: runs; IE / IAE / MSE (Tables 5–7, whole run and tracking window); Table 2 (training summary,
Fig. 5) when a summary is given; velocity estimates vs truth (Fig. 7) with convergence times; velocity and
friction-estimate errors; estimators on the same recorded data (replay bags; a replay bag given as a run is
moved there); PWM statistics; for runs in ``mode: realtime``, the step lateness, its histogram and the deadline
misses by cause (:mod:`heli_analysis.lateness`); paper claims with verdicts computed from the numbers
(:mod:`heli_analysis.paper`).
Numbers: :mod:`heli_analysis.run_metrics`; tables: :mod:`heli_analysis.tables`; figures:
:mod:`heli_analysis.figures`. A bag without ``/heli/plant_truth`` (a rig's) gets its tracking metrics as any
run and its estimator errors against the offline reference (RTS) of its measurement, said under "Runs" and in
every velocity table, heading and figure (docs/decisions.md#bags-without-truth).
"""

from __future__ import annotations

import argparse
import json
import shutil
import sys
from collections.abc import Mapping, Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from heli_analysis import lateness, paper, readme_results, tables
from heli_analysis import metrics as mt
from heli_analysis.figures import make_figures
from heli_analysis.run_metrics import (
    MetricOptions,
    ReplayMetrics,
    RunMetrics,
    compute_replay_metrics,
    compute_run_metrics,
    convergence_entries,
    mean_cells,
    versus_labels,
)
from heli_analysis.runs import bag_label, load_replay, load_run, split_replays
from heli_common.bags import ParameterChange, read_parameter_changes
from heli_common.command_line import parse_args, prog
from heli_common.paper_tables import PAPER_CONVERGENCE_S

METRIC_UNITS = {"IE": "rad·s", "IAE": "rad·s", "MSE": "rad²"}
REPORT_FILE = "report.md"


@dataclass(frozen=True)
class ReportOptions(MetricOptions):
    """The metrics' parameters plus the report's extra inputs."""

    table2_summary: Path | None = None  # train_summary.json of heli_estimator.train → "Table 2" section
    replay_bag_dirs: tuple[Path, ...] = ()  # heli_bringup.replay bags → "Estimators on the same recorded data"
    claim_convergence_max_s: float = paper.DEFAULT_CLAIM_CONVERGENCE_MAX_S  # claim (c): t_c ≤ this agrees


@dataclass
class ReportResult:
    markdown_path: Path
    figure_paths: list[Path]
    run_metrics: list[RunMetrics]
    replay_metrics: list[ReplayMetrics] = field(default_factory=list)
    claims: list[paper.Claim] = field(default_factory=list)
    results_path: Path | None = None


def paper_claims(
    results: list[RunMetrics], replays: list[ReplayMetrics], summary: Mapping[str, Any] | None, options: ReportOptions
) -> list[paper.Claim]:
    """Claims (a)–(d) of :mod:`heli_analysis.paper`, from this report's numbers."""
    cells = {"whole run": mean_cells(results, False), f"t ≥ {options.window_start_s:g} s": mean_cells(results, True)}
    return (
        paper.claims_disturbed(cells)
        + paper.claims_undisturbed(cells)
        + paper.claims_convergence(
            convergence_entries(results, replays), options.convergence_tolerance_rad_s, options.claim_convergence_max_s
        )
        + paper.claims_table2(summary)
    )


def _load_summary(path: Path | None) -> dict[str, Any] | None:
    if path is None:
        return None
    try:
        return paper.load_table2_summary(path)
    except (OSError, ValueError):
        return None


def _copy_fig5(summary_path: Path, out_dir: Path) -> Path | None:
    """The Fig.-5 PNG beside the training summary, copied into ``out_dir`` (None when there is none)."""
    source = Path(summary_path).parent / paper.FIG5_FILE
    if not source.is_file():
        return None
    target = out_dir / paper.FIG5_FILE
    if source.resolve() != target.resolve():
        shutil.copyfile(source, target)
    return target


def render_markdown(
    results: list[RunMetrics],
    figures: list[Path],
    options: ReportOptions,
    replays: Sequence[ReplayMetrics] = (),
    claims: Sequence[paper.Claim] = (),
    table2_parts: Sequence[str] = (),
    parameter_changes: Mapping[str, Sequence[ParameterChange]] | None = None,
    realtime_parts: Sequence[str] = (),
) -> str:
    """The whole ``report.md``: sections in order, figures linked by file name."""
    replays = list(replays)
    window = f"tracking window t ≥ {options.window_start_s:g} s"
    parts = [
        "# heli-sil report",
        "",
        "Metrics of Section V of Sánchez-Meza et al. (2022), e = γ − γ*: IE = ∫e dt, IAE = ∫|e| dt, "
        "MSE = mean(e²). Integrals by the rectangle rule at the control samples (sample k weighted by "
        't_{k+1} − t_k). "paper" columns: Tables 5–7 of the paper (feedforward with CNN beside our '
        "`feedforward_estimates` groups, feedforward with integral reconstructor beside "
        "`integral_reconstructor`); the paper does not state their time window.",
        "",
        "## Runs",
        "",
        tables.runs_table(results) if results else "No closed-loop run.",
    ]
    notes = tables.reference_notes(results, replays)
    if notes:
        parts += [
            "",
            "Without plant truth (a rig's bag): tracking metrics as for any run; every velocity and friction error "
            "below is against the offline reference (RTS) — a smoother over the whole record from the measured "
            "angles, the applied PWM and the run's nominal model, with an error of its own "
            "(docs/decisions.md#bags-without-truth) — and labelled so.",
            "",
            *notes,
        ]
    if results:
        for windowed, title in ((False, "whole run"), (True, window)):
            for number, metric in zip((5, 6, 7), mt.TRACKING_METRIC_NAMES, strict=True):
                parts += [
                    "",
                    f"## {metric} [{METRIC_UNITS[metric]}], {title} (cf. Table {number})",
                    "",
                    tables.metric_table(results, metric, windowed),
                ]
    if parameter_changes and any(parameter_changes.values()):
        parts += ["", "## Parameter changes during the runs", "", parameter_changes_table(parameter_changes)]
    parts += list(table2_parts)
    fig7 = [p for p in figures if p.name.startswith("fig7_")]
    tol = options.convergence_tolerance_rad_s
    versus = versus_labels(results)
    parts += [
        "",
        f"## Velocity estimates vs {versus} (cf. Fig. 7)",
        "",
        f"Convergence time t_c: the first time after the start of the run from which |estimate − {versus}| stays "
        f'below {tol:g} rad/s for the rest of the run ("not converged": still outside at the end). The '
        f"paper: the CNN converges in about {PAPER_CONVERGENCE_S:g} s. Figures: CNN-scheme runs "
        "(/heli/estimate and shadow estimators); the per-case figures further down show every run.",
        "",
    ]
    if any(r.velocity for r in results):
        parts += [tables.convergence_table(results), ""]
        parts += [f"![{p.stem}]({p.name})" for p in fig7]
    else:
        parts.append("No run with plant truth and an estimate.")
    parts += [
        "",
        f"## Velocity- and friction-estimate error (after {options.velocity_warmup_s:g} s warm-up)"
        + ("" if versus == "truth" else f", vs {versus}"),
        "",
        tables.velocity_table(results, options)
        if any(r.velocity for r in results)
        else "No plant truth or estimate recorded.",
    ]
    replay_figs = [p for p in figures if p.name.startswith("replay_")]
    if replays:
        parts += [
            "",
            "## Estimators on the same recorded data (replay bags)",
            "",
            "Each replay bag feeds the measurements of one recorded run to several estimators at once "
            "(`heli_bringup.replay`); errors against the recorded plant truth, after a "
            f"{options.velocity_warmup_s:g} s warm-up; β̂ is compared with the true friction torque "
            "(friction_theta_nm / friction_psi_nm)"
            + (
                "."
                if versus_labels(replays) == "truth"
                else f"; a bag without plant truth against the offline reference instead ({versus_labels(replays)})."
            ),
            "",
            tables.replay_table(replays, options),
            "",
        ]
        parts += [f"![{p.stem}]({p.name})" for p in replay_figs]
    if results:
        parts += ["", "## PWM statistics (controller command)", "", tables.pwm_table(results)]
    parts += list(realtime_parts)
    if claims:
        counts = paper.verdict_counts(claims)
        parts += [
            "",
            "## Paper claims: agree / disagree",
            "",
            'Every verdict below is computed from the numbers of this report ("lower" = strictly lower; '
            "groups: CNN scheme = `feedforward_estimates/cnn`, reconstructor scheme = "
            "`integral_reconstructor`, oracle = `feedforward_estimates/truth`). Case 1: the direction is "
            "the one of the paper's Tables 5–6 for each axis and metric (|IE| for IE). "
            f"Summary: {counts[paper.AGREES]} agree, {counts[paper.DISAGREES]} do not agree, "
            f"{counts[paper.NOT_MEASURED]} not measured.",
            "",
            paper.claims_markdown(claims),
        ]
    others = [p for p in figures if p not in fig7 and p not in replay_figs and p.name != lateness.FIGURE_FILE]
    parts += ["", "## Figures", ""]
    parts += [f"![{p.stem}]({p.name})" for p in others]
    return "\n".join(parts) + "\n"


def parameter_changes_table(changes: Mapping[str, Sequence[ParameterChange]]) -> str:
    """Every accepted live change (``ros2 param set``, the viewer's parameter panel), from the bags'
    ``/parameter_events``: when it was recorded, as the step and simulated time of the last measurement
    recorded before it (the node applies it at its next step)."""
    rows = [
        "Accepted while the run was going (from each bag's `/parameter_events`); the node applies a change at "
        "its next step, so it acts from about the step after the one given. The metrics above cover the "
        "whole run, before and after.",
        "",
        "| run | node | parameter | new value | after step | t [s] |",
        "|---|---|---|---|---|---|",
    ]
    for label, items in changes.items():
        for c in items:
            when = f"{c.t_s:.2f}" if c.after_step >= 0 else "before the first step"
            rows.append(f"| {label} | {c.node} | `{c.name}` | {c.value!r} | {c.after_step} | {when} |")
    return "\n".join(rows)


def build_report(
    bag_dirs: Sequence[str | Path], out_dir: str | Path, options: ReportOptions = ReportOptions()
) -> ReportResult:
    """Load the runs (and ``options.replay_bag_dirs``; replay bags among ``bag_dirs`` join them), compute their
    metrics, write ``out_dir/report.md``, the PNG figures and ``out_dir/results.json``."""
    out = Path(out_dir)
    out.mkdir(parents=True, exist_ok=True)
    run_dirs, replay_dirs = split_replays(bag_dirs)
    replay_dirs += [Path(d) for d in options.replay_bag_dirs if Path(d) not in replay_dirs]
    results = [compute_run_metrics(load_run(d), options) for d in run_dirs]
    replays = [compute_replay_metrics(load_replay(d), options) for d in replay_dirs]
    summary = _load_summary(options.table2_summary)
    fig5 = (
        _copy_fig5(options.table2_summary, out) if options.table2_summary is not None and summary is not None else None
    )
    table2_parts = tables.table2_section(options.table2_summary, summary, fig5)
    figures = make_figures(results, out, options, replays)
    claims = paper_claims(results, replays, summary, options)
    md_path = out / REPORT_FILE
    changes = {bag_label(d): read_parameter_changes(d) for d in run_dirs}
    realtime_parts, realtime_figures = lateness.realtime_section({bag_label(d): Path(d) for d in run_dirs}, out)
    figures += realtime_figures
    md_path.write_text(
        render_markdown(results, figures, options, replays, claims, table2_parts, changes, realtime_parts),
        encoding="utf-8",
    )
    results_path = out / readme_results.RESULTS_FILE
    numbers = readme_results.results_numbers(results, replays, summary, options)
    results_path.write_text(json.dumps(numbers, indent=2, ensure_ascii=False) + "\n", encoding="utf-8")
    return ReportResult(md_path, figures + ([fig5] if fig5 else []), results, replays, claims, results_path)


def _parser() -> argparse.ArgumentParser:
    d = ReportOptions()
    p = argparse.ArgumentParser(
        prog=prog("python -m heli_analysis.report"), description=(__doc__ or "").splitlines()[0]
    )
    p.add_argument("runs", nargs="*", help="bag directories (rosbag2 layout, one run each; replay bags allowed)")
    p.add_argument("--out", required=True, help="output directory for report.md and the figures")
    p.add_argument("--window-start", type=float, default=d.window_start_s, help="tracking-window start [s]")
    p.add_argument("--velocity-warmup", type=float, default=d.velocity_warmup_s, help="velocity-error warm-up [s]")
    p.add_argument(
        "--convergence-tol",
        type=float,
        default=d.convergence_tolerance_rad_s,
        help="velocity convergence tolerance [rad/s]",
    )
    p.add_argument("--pwm-limit", type=float, default=d.pwm_limit, help="PWM saturation limit [%%PWM]")
    p.add_argument(
        "--table2-summary",
        type=Path,
        default=None,
        help="train_summary.json of heli_estimator.train (adds the Table 2 section)",
    )
    p.add_argument(
        "--replay",
        type=Path,
        action="append",
        default=[],
        help="replay bag directory (heli_bringup.replay; repeatable)",
    )
    p.add_argument(
        "--claim-convergence-max",
        type=float,
        default=d.claim_convergence_max_s,
        help="claim (c): a CNN convergence time up to this agrees with the paper's ~0.5 s [s]",
    )
    return p


def bag_dir(path: str | Path) -> Path:
    """The bag of ``path``: a bag directory (its ``metadata.yaml``) or a run directory holding one in ``bag/``
    (what ``heli-sil run`` writes); anything else is a :class:`ValueError` naming it."""
    path = Path(path)
    for candidate in (path, path / "bag"):
        if (candidate / "metadata.yaml").is_file():
            return candidate
    raise ValueError(f"{path} is not a bag (no metadata.yaml in it or in {path / 'bag'})")


def main(argv: Sequence[str] | None = None) -> int:
    """The ``heli_report`` command line (module docstring)."""
    args = parse_args(_parser(), argv)
    try:
        args.runs = [str(bag_dir(p)) for p in args.runs]
        args.replay = [str(bag_dir(p)) for p in args.replay]
    except ValueError as error:
        name = prog("python -m heli_analysis.report")
        print(f"{name}: error: {error}", file=sys.stderr)
        return 3
    options = ReportOptions(
        window_start_s=args.window_start,
        velocity_warmup_s=args.velocity_warmup,
        convergence_tolerance_rad_s=args.convergence_tol,
        pwm_limit=args.pwm_limit,
        table2_summary=args.table2_summary,
        replay_bag_dirs=tuple(args.replay),
        claim_convergence_max_s=args.claim_convergence_max,
    )
    result = build_report(args.runs, args.out, options)
    print(f"wrote {result.markdown_path} and {len(result.figure_paths)} figure(s)")
    return 0


if __name__ == "__main__":
    sys.exit(main())
