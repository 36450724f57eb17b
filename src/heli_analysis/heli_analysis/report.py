"""``heli_report``: metrics tables (shape of the paper's Tables 5–7) and figures (Figs. 6–10) from bags.

    heli_report RUN_BAG_DIR [RUN_BAG_DIR ...] --out DIR

writes ``DIR/report.md`` and PNG figures beside it. Runs are grouped by (case, scheme[/estimator]) from each
bag's ``scenario.yaml`` (:mod:`heli_analysis.runs`); several runs in one cell are averaged (noted in the
cell). Metrics: :mod:`heli_analysis.metrics` (rectangle rule at the samples).
"""
from __future__ import annotations

import argparse
import math
import sys
from collections import defaultdict
from dataclasses import dataclass, field
from pathlib import Path
from typing import Sequence

import numpy as np
from matplotlib.backends.backend_agg import FigureCanvasAgg
from matplotlib.figure import Figure

from heli_analysis import metrics as mt
from heli_analysis.runs import SCHEME_FEEDFORWARD_ESTIMATES, SCHEME_INTEGRAL_RECONSTRUCTOR, Run, load_run

AXES = ("theta", "psi")
AXIS_LABELS = {"theta": "Pitch", "psi": "Yaw"}
AXIS_SYMBOLS = {"theta": "θ", "psi": "ψ"}
METRIC_NAMES = ("IE", "IAE", "MSE")
METRIC_UNITS = {"IE": "rad·s", "IAE": "rad·s", "MSE": "rad²"}
CASES = (1, 2, 3)
FIGSIZE_IN = (7.0, 4.5)
FIGSIZE_TALL_IN = (7.0, 6.5)
DPI = 150
REPORT_FILE = "report.md"
MISSING = "—"

# The paper's Tables 5 (IE), 6 (IAE) and 7 (MSE), copied from the text of Sánchez-Meza et al. (2022):
# {metric: {case: {paper scheme: (pitch, yaw)}}}. "cnn" = "Feedforward with CNN", "reconstructor" =
# "Feedforward with integral reconstructor". The paper does not say over which window they are computed.
PAPER_TABLES: dict[str, dict[int, dict[str, tuple[float, float]]]] = {
    "IE": {
        1: {"cnn": (-0.1135, 0.2999), "reconstructor": (-0.1125, 0.15)},
        2: {"cnn": (-0.1137, 0.2999), "reconstructor": (-4.6972, 17.2636)},
        3: {"cnn": (-0.1264, 0.0821), "reconstructor": (3.9036, 21.8791)},
    },
    "IAE": {
        1: {"cnn": (0.1032, 0.3263), "reconstructor": (0.0754, 1.8060)},
        2: {"cnn": (0.1569, 0.5891), "reconstructor": (1.0461, 7.4910)},
        3: {"cnn": (0.7405, 1.9566), "reconstructor": (10.7584, 4.0783)},
    },
    "MSE": {
        1: {"cnn": (44.89e-6, 0.187e-3), "reconstructor": (0.0478e-3, 0.5977e-3)},
        2: {"cnn": (45.94e-6, 0.2e-3), "reconstructor": (0.2653e-3, 4.27e-3)},
        3: {"cnn": (62.59e-6, 0.31e-3), "reconstructor": (4.212e-3, 1.075e-3)},
    },
}
PAPER_SCHEME_OF = {SCHEME_FEEDFORWARD_ESTIMATES: "cnn", SCHEME_INTEGRAL_RECONSTRUCTOR: "reconstructor"}


@dataclass(frozen=True)
class ReportOptions:
    window_start_s: float = mt.DEFAULT_TRACKING_WINDOW_START_S
    velocity_warmup_s: float = mt.DEFAULT_VELOCITY_WARMUP_S
    convergence_tolerance_rad_s: float = mt.DEFAULT_CONVERGENCE_TOLERANCE_RAD_S
    pwm_limit: float = mt.DEFAULT_PWM_LIMIT


@dataclass
class VelocityResult:
    stats: mt.VelocityErrorStats
    convergence_s: float


@dataclass
class RunMetrics:
    run: Run
    whole: dict[str, mt.TrackingMetrics]
    window: dict[str, mt.TrackingMetrics]
    velocity: dict[str, dict[str, VelocityResult]] = field(default_factory=dict)  # source → axis → result
    pwm: dict[str, mt.PwmStats] = field(default_factory=dict)


@dataclass
class ReportResult:
    markdown_path: Path
    figure_paths: list[Path]
    run_metrics: list[RunMetrics]


# ---------------------------------------------------------------- metrics per run

def _velocity_results(run: Run, options: ReportOptions) -> dict[str, dict[str, VelocityResult]]:
    if not run.truth:
        return {}
    sources = {}
    if run.estimate:
        sources[f"estimate ({run.estimator or '?'})"] = run.estimate
    sources.update({f"shadow {name}": fields for name, fields in run.shadows.items()})
    out: dict[str, dict[str, VelocityResult]] = {}
    for label, fields in sources.items():
        out[label] = {}
        for axis in AXES:
            est, tru = fields[f"{axis}_dot_rad_s"], run.truth[f"{axis}_dot_rad_s"]
            ok = np.isfinite(est) & np.isfinite(tru)
            t = run.t_s[ok]
            out[label][axis] = VelocityResult(
                mt.velocity_error_stats(t, est[ok], tru[ok], options.velocity_warmup_s),
                mt.convergence_time_s(t, est[ok], tru[ok], options.convergence_tolerance_rad_s))
    return out


def compute_run_metrics(run: Run, options: ReportOptions = ReportOptions()) -> RunMetrics:
    """Tracking metrics (whole run and from ``window_start_s``), velocity-estimate errors, PWM statistics."""
    whole, window = {}, {}
    for axis in AXES:
        e = run.tracking[f"e_{axis}_rad"]
        whole[axis] = mt.tracking_metrics(run.t_s, e)
        window[axis] = mt.tracking_metrics(run.t_s, e, start_s=options.window_start_s)
    pwm = {axis: mt.pwm_stats(run.command[f"u_{axis}_pwm"], -options.pwm_limit, options.pwm_limit) for axis in AXES}
    return RunMetrics(run, whole, window, _velocity_results(run, options), pwm)


# ---------------------------------------------------------------- tables

def _fmt(value: float, metric: str) -> str:
    if value is None or not math.isfinite(value):
        return MISSING
    return f"{value:.3e}" if metric == "MSE" else f"{value:.4f}"


def _metric_value(m: mt.TrackingMetrics, metric: str) -> float:
    return {"IE": m.ie_rad_s, "IAE": m.iae_rad_s, "MSE": m.mse_rad2}[metric]


def _cells(results: list[RunMetrics]) -> dict[tuple[int | None, str], list[RunMetrics]]:
    cells: dict[tuple[int | None, str], list[RunMetrics]] = defaultdict(list)
    for r in results:
        cells[(r.run.case, r.run.group)].append(r)
    return cells


def _groups(results: list[RunMetrics]) -> list[str]:
    return sorted({r.run.group for r in results})


def _paper_value(group: str, case: int | None, metric: str, axis: str) -> float | None:
    paper_scheme = PAPER_SCHEME_OF.get(group.split("/")[0])
    row = PAPER_TABLES[metric].get(case, {}) if case is not None else {}
    if paper_scheme is None or paper_scheme not in row:
        return None
    return row[paper_scheme][AXES.index(axis)]


def metric_table(results: list[RunMetrics], metric: str, windowed: bool) -> str:
    """Markdown table: rows = cases, columns = pitch/yaw per group, the paper's value beside ours."""
    groups = _groups(results)
    cells = _cells(results)
    header = ["Case"]
    for g in groups:
        for axis in AXES:
            header += [f"{g} {AXIS_LABELS[axis]}", f"paper {AXIS_LABELS[axis]}"]
    lines = ["| " + " | ".join(header) + " |", "|" + "---|" * len(header)]
    cases = sorted({r.run.case for r in results}, key=lambda c: (c is None, c))
    for case in cases:
        row = [str(case) if case is not None else "?"]
        for g in groups:
            runs = cells.get((case, g), [])
            for axis in AXES:
                values = [_metric_value((r.window if windowed else r.whole)[axis], metric) for r in runs]
                ours = _fmt(float(np.mean(values)), metric) if values else MISSING
                if len(values) > 1:
                    ours += f" (mean of {len(values)})"
                paper = _paper_value(g, case, metric, axis)
                row += [ours, _fmt(paper, metric) if paper is not None else MISSING]
        lines.append("| " + " | ".join(row) + " |")
    return "\n".join(lines)


def runs_table(results: list[RunMetrics]) -> str:
    lines = ["| Run | Case | Group | Ts [s] | Samples | Duration [s] | Bag |", "|---|---|---|---|---|---|---|"]
    for r in results:
        run = r.run
        duration = run.t_s[-1] - run.t_s[0] + run.ts_s if run.t_s.size else float("nan")
        lines.append(f"| {run.name} | {run.case if run.case is not None else '?'} | {run.group} | {run.ts_s:g} | "
                     f"{run.steps.size} | {duration:.2f} | `{run.path}` |")
    return "\n".join(lines)


def velocity_table(results: list[RunMetrics], options: ReportOptions) -> str:
    lines = ["| Run | Source | Axis | RMSE [rad/s] | max abs [rad/s] | mean [rad/s] | "
             f"convergence time [s] (tol {options.convergence_tolerance_rad_s:g} rad/s) |",
             "|---|---|---|---|---|---|---|"]
    for r in results:
        for source, per_axis in r.velocity.items():
            for axis, v in per_axis.items():
                conv = f"{v.convergence_s:.2f}" if math.isfinite(v.convergence_s) else "not converged"
                lines.append(f"| {r.run.name} | {source} | {AXIS_SYMBOLS[axis]}̇ | {v.stats.rmse_rad_s:.4g} | "
                             f"{v.stats.max_abs_rad_s:.4g} | {v.stats.mean_rad_s:.3g} | {conv} |")
    return "\n".join(lines)


def pwm_table(results: list[RunMetrics]) -> str:
    lines = ["| Run | Input | mean [%PWM] | std [%PWM] | min [%PWM] | max [%PWM] | fraction saturated |",
             "|---|---|---|---|---|---|---|"]
    for r in results:
        for axis, s in r.pwm.items():
            lines.append(f"| {r.run.name} | U_{AXIS_SYMBOLS[axis]} | {s.mean_pwm:.4g} | {s.std_pwm:.4g} | "
                         f"{s.min_pwm:.4g} | {s.max_pwm:.4g} | {s.fraction_saturated:.4f} |")
    return "\n".join(lines)


# ---------------------------------------------------------------- figures

def _new_figure(rows: int, tall: bool = False) -> tuple[Figure, list]:
    fig = Figure(figsize=FIGSIZE_TALL_IN if tall else FIGSIZE_IN, dpi=DPI)
    FigureCanvasAgg(fig)
    axes = fig.subplots(rows, 1, sharex=True, squeeze=False)[:, 0]
    return fig, list(axes)


def _save(fig: Figure, path: Path) -> Path:
    for ax in fig.axes:
        ax.grid(True, alpha=0.3)
    fig.tight_layout()
    fig.savefig(path)
    return path


def _case_name(case: int | None) -> str:
    return f"case{case}" if case is not None else "case_unknown"


def _case_title(case: int | None) -> str:
    return f"Case {case}" if case is not None else "Case ?"


def plot_tracking(case: int | None, results: list[RunMetrics], out_dir: Path) -> Path:
    """θ, θ* and ψ, ψ* over time (Figs. 8, 9)."""
    fig, axes = _new_figure(2)
    ref_run = results[0].run
    for ax, axis in zip(axes, AXES):
        ax.plot(ref_run.t_s, ref_run.tracking[f"{axis}_ref_rad"], "k--", lw=1.2, label=f"{AXIS_SYMBOLS[axis]}*")
        for r in results:
            ax.plot(r.run.t_s, r.run.measurement[f"{axis}_rad"], lw=1.0, label=f"{AXIS_SYMBOLS[axis]} {r.run.group}")
        ax.set_ylabel(f"{AXIS_SYMBOLS[axis]} [rad]")
        ax.legend(loc="best", fontsize=7)
    axes[0].set_title(f"{_case_title(case)}: trajectory tracking")
    axes[-1].set_xlabel("t [s]")
    return _save(fig, out_dir / f"tracking_{_case_name(case)}.png")


def plot_errors(case: int | None, results: list[RunMetrics], out_dir: Path) -> Path:
    fig, axes = _new_figure(2)
    for ax, axis in zip(axes, AXES):
        for r in results:
            ax.plot(r.run.t_s, r.run.tracking[f"e_{axis}_rad"], lw=1.0, label=r.run.group)
        ax.set_ylabel(f"e_{AXIS_SYMBOLS[axis]} [rad]")
        ax.legend(loc="best", fontsize=7)
    axes[0].set_title(f"{_case_title(case)}: tracking errors e = γ − γ*")
    axes[-1].set_xlabel("t [s]")
    return _save(fig, out_dir / f"errors_{_case_name(case)}.png")


def plot_ie(case: int | None, results: list[RunMetrics], out_dir: Path) -> Path:
    """IE(t) = ∫₀ᵗ e dt (Fig. 10)."""
    fig, axes = _new_figure(2)
    for ax, axis in zip(axes, AXES):
        for r in results:
            ax.plot(r.run.t_s, mt.cumulative_integral_error(r.run.t_s, r.run.tracking[f"e_{axis}_rad"]),
                    lw=1.0, label=r.run.group)
        ax.set_ylabel(f"IE {AXIS_SYMBOLS[axis]} [rad·s]")
        ax.legend(loc="best", fontsize=7)
    axes[0].set_title(f"{_case_title(case)}: integral error IE(t)")
    axes[-1].set_xlabel("t [s]")
    return _save(fig, out_dir / f"ie_{_case_name(case)}.png")


def plot_velocity(case: int | None, results: list[RunMetrics], out_dir: Path) -> Path | None:
    """True vs estimated velocities (Fig. 7); None when no run of the case has truth and an estimate."""
    usable = [r for r in results if r.run.truth and (r.run.estimate or r.run.shadows)]
    if not usable:
        return None
    fig, axes = _new_figure(2)
    for ax, axis in zip(axes, AXES):
        first = usable[0].run
        ax.plot(first.t_s, first.truth[f"{axis}_dot_rad_s"], "k-", lw=1.4, label="true")
        for r in usable:
            sources = {f"{r.run.group} est.": r.run.estimate} if r.run.estimate else {}
            sources.update({f"{r.run.group} shadow {n}": f for n, f in r.run.shadows.items()})
            for label, fields in sources.items():
                ax.plot(r.run.t_s, fields[f"{axis}_dot_rad_s"], lw=0.9, alpha=0.85, label=label)
        ax.set_ylabel(f"{AXIS_SYMBOLS[axis]}̇ [rad/s]")
        ax.legend(loc="best", fontsize=7)
    axes[0].set_title(f"{_case_title(case)}: velocity estimates")
    axes[-1].set_xlabel("t [s]")
    return _save(fig, out_dir / f"velocity_{_case_name(case)}.png")


def plot_phi(by_case: dict[int | None, list[RunMetrics]], out_dir: Path) -> Path | None:
    """φ(t) per case from plant truth (Fig. 6)."""
    cases = [c for c in sorted(by_case, key=lambda c: (c is None, c)) if any(r.run.truth for r in by_case[c])]
    if not cases:
        return None
    fig, axes = _new_figure(len(cases), tall=len(cases) > 2)
    for ax, case in zip(axes, cases):
        run = next(r.run for r in by_case[case] if r.run.truth)
        ax.plot(run.t_s, run.truth["phi_rad"], lw=1.0, label=_case_title(case))
        ax.set_ylabel("φ [rad]")
        ax.legend(loc="upper right", fontsize=7)
    axes[0].set_title("Tail-rotor incidence disturbance φ(t)")
    axes[-1].set_xlabel("t [s]")
    return _save(fig, out_dir / "phi.png")


def make_figures(results: list[RunMetrics], out_dir: Path) -> list[Path]:
    by_case: dict[int | None, list[RunMetrics]] = defaultdict(list)
    for r in results:
        by_case[r.run.case].append(r)
    paths: list[Path] = []
    for case, rs in sorted(by_case.items(), key=lambda kv: (kv[0] is None, kv[0])):
        paths += [plot_tracking(case, rs, out_dir), plot_errors(case, rs, out_dir), plot_ie(case, rs, out_dir)]
        velocity = plot_velocity(case, rs, out_dir)
        if velocity is not None:
            paths.append(velocity)
    phi = plot_phi(by_case, out_dir)
    if phi is not None:
        paths.append(phi)
    return paths


# ---------------------------------------------------------------- report

def render_markdown(results: list[RunMetrics], figures: list[Path], options: ReportOptions) -> str:
    window = f"tracking window t ≥ {options.window_start_s:g} s"
    parts = [
        "# heli-sil report",
        "",
        "Metrics of Section V of Sánchez-Meza et al. (2022), e = γ − γ*: IE = ∫e dt, IAE = ∫|e| dt, "
        "MSE = mean(e²). Integrals by the rectangle rule at the control samples (sample k weighted by "
        "t_{k+1} − t_k). \"paper\" columns: Tables 5–7 of the paper (feedforward with CNN beside our "
        "`feedforward_estimates` groups, feedforward with integral reconstructor beside "
        "`integral_reconstructor`); the paper does not state their time window.",
        "",
        "## Runs",
        "",
        runs_table(results),
    ]
    for windowed, title in ((False, "whole run"), (True, window)):
        for number, metric in zip((5, 6, 7), METRIC_NAMES):
            parts += ["", f"## {metric} [{METRIC_UNITS[metric]}], {title} (cf. Table {number})", "",
                      metric_table(results, metric, windowed)]
    parts += ["", f"## Velocity-estimate error (after {options.velocity_warmup_s:g} s warm-up)", "",
              velocity_table(results, options) if any(r.velocity for r in results) else "No plant truth or estimate recorded.",
              "", "## PWM statistics (controller command)", "", pwm_table(results), "", "## Figures", ""]
    parts += [f"![{p.stem}]({p.name})" for p in figures]
    return "\n".join(parts) + "\n"


def build_report(bag_dirs: Sequence[str | Path], out_dir: str | Path,
                 options: ReportOptions = ReportOptions()) -> ReportResult:
    """Load the runs, compute their metrics, write ``out_dir/report.md`` and the PNG figures."""
    out = Path(out_dir)
    out.mkdir(parents=True, exist_ok=True)
    results = [compute_run_metrics(load_run(d), options) for d in bag_dirs]
    figures = make_figures(results, out)
    md_path = out / REPORT_FILE
    md_path.write_text(render_markdown(results, figures, options), encoding="utf-8")
    return ReportResult(md_path, figures, results)


def _parser() -> argparse.ArgumentParser:
    d = ReportOptions()
    p = argparse.ArgumentParser(prog="heli_report", description=__doc__.splitlines()[0])
    p.add_argument("runs", nargs="+", help="bag directories (rosbag2 layout, one run each)")
    p.add_argument("--out", required=True, help="output directory for report.md and the figures")
    p.add_argument("--window-start", type=float, default=d.window_start_s, help="tracking-window start [s]")
    p.add_argument("--velocity-warmup", type=float, default=d.velocity_warmup_s, help="velocity-error warm-up [s]")
    p.add_argument("--convergence-tol", type=float, default=d.convergence_tolerance_rad_s,
                   help="velocity convergence tolerance [rad/s]")
    p.add_argument("--pwm-limit", type=float, default=d.pwm_limit, help="PWM saturation limit [%%PWM]")
    return p


def main(argv: Sequence[str] | None = None) -> int:
    args = _parser().parse_args(argv)
    options = ReportOptions(args.window_start, args.velocity_warmup, args.convergence_tol, args.pwm_limit)
    result = build_report(args.runs, args.out, options)
    print(f"wrote {result.markdown_path} and {len(result.figure_paths)} figure(s)")
    return 0


if __name__ == "__main__":
    sys.exit(main())
