"""``heli_report``: the paper comparison — Tables 2, 5–7, Fig. 7 and the paper's claims — from bags.

    heli_report RUN_BAG_DIR [RUN_BAG_DIR ...] --out DIR [--table2-summary train_summary.json]
                [--replay REPLAY_BAG_DIR ...]

writes ``DIR/report.md`` and PNG figures beside it. Runs are grouped by (case, scheme[/estimator]) from each
bag's ``scenario.yaml`` (:mod:`heli_analysis.runs`); several runs in one cell are averaged (noted in the
cell). Metrics: :mod:`heli_analysis.metrics` (rectangle rule at the samples). Sections: runs; IE / IAE / MSE
(Tables 5–7, whole run and tracking window); Table 2 (training summary, Fig. 5) when a summary is given;
velocity estimates vs truth (Fig. 7) with convergence times; velocity and friction-estimate errors;
estimators on the same recorded data (replay bags; a replay bag given as a run is moved there); PWM
statistics; paper claims with verdicts computed from the numbers (:mod:`heli_analysis.paper`).
"""
from __future__ import annotations

import argparse
import math
import shutil
import sys
from collections import defaultdict
from dataclasses import dataclass, field
from pathlib import Path
from typing import Sequence

import numpy as np
from matplotlib.backends.backend_agg import FigureCanvasAgg
from matplotlib.figure import Figure

from heli_analysis import metrics as mt
from heli_analysis import paper
from heli_analysis.paper import PAPER_TABLE2, PAPER_TABLES  # noqa: F401  (re-exported)
from heli_analysis.runs import (
    SCHEME_FEEDFORWARD_ESTIMATES, SCHEME_INTEGRAL_RECONSTRUCTOR, Run, is_replay_scenario, load_replay, load_run,
    read_scenario,
)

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

# The paper's Tables 5–7 and Table 2 live in heli_analysis.paper (re-exported here).
PAPER_SCHEME_OF = {SCHEME_FEEDFORWARD_ESTIMATES: "cnn", SCHEME_INTEGRAL_RECONSTRUCTOR: "reconstructor"}


FIG7_ZOOM_S = 3.0  # the zoomed Fig. 7 shows the first seconds, where the paper's 0.5 s convergence lies


@dataclass(frozen=True)
class ReportOptions:
    window_start_s: float = mt.DEFAULT_TRACKING_WINDOW_START_S
    velocity_warmup_s: float = mt.DEFAULT_VELOCITY_WARMUP_S
    convergence_tolerance_rad_s: float = mt.DEFAULT_CONVERGENCE_TOLERANCE_RAD_S
    pwm_limit: float = mt.DEFAULT_PWM_LIMIT
    table2_summary: Path | None = None  # train_summary.json of heli_estimator.train → "Table 2" section
    replay_bag_dirs: tuple[Path, ...] = ()  # heli_bringup.replay bags → "Estimators on the same recorded data"
    claim_convergence_max_s: float = paper.DEFAULT_CLAIM_CONVERGENCE_MAX_S  # claim (c): t_c ≤ this agrees


@dataclass
class VelocityResult:
    """One estimate of one axis against plant truth: velocity error after the warm-up, convergence time,
    and the friction-torque error β̂ − friction (after the warm-up, N·m; None without friction fields)."""

    stats: mt.VelocityErrorStats
    convergence_s: float
    friction: mt.ErrorStats | None = None


@dataclass
class RunMetrics:
    run: Run
    whole: dict[str, mt.TrackingMetrics]
    window: dict[str, mt.TrackingMetrics]
    velocity: dict[str, dict[str, VelocityResult]] = field(default_factory=dict)  # source → axis → result
    pwm: dict[str, mt.PwmStats] = field(default_factory=dict)
    velocity_estimators: dict[str, str] = field(default_factory=dict)  # source label → estimator name


@dataclass
class ReplayMetrics:
    """Estimators run on the same recorded data (one replay bag): estimator name → axis → result."""

    run: Run
    estimators: dict[str, dict[str, VelocityResult]]

    @property
    def label(self) -> str:
        return bag_label(self.run.path)


@dataclass
class ReportResult:
    markdown_path: Path
    figure_paths: list[Path]
    run_metrics: list[RunMetrics]
    replay_metrics: list[ReplayMetrics] = field(default_factory=list)
    claims: list[paper.Claim] = field(default_factory=list)


def bag_label(path: Path) -> str:
    """Short name of a bag directory: its own name, or its parent's for the bringup layout ``<run>/bag``."""
    path = Path(path)
    return path.parent.name if path.name == "bag" and path.parent.name else path.name


# ---------------------------------------------------------------- metrics per run

def estimate_sources(run: Run) -> dict[str, tuple[str, dict[str, np.ndarray]]]:
    """Source label → (estimator name, Estimate fields): /heli/estimate as ``estimate (<name>)``, each shadow
    as ``shadow <name>``."""
    sources: dict[str, tuple[str, dict[str, np.ndarray]]] = {}
    if run.estimate:
        name = run.estimator or "?"
        sources[f"estimate ({name})"] = (name, run.estimate)
    sources.update({f"shadow {name}": (name, fields) for name, fields in run.shadows.items()})
    return sources


def estimate_result(t_s: np.ndarray, fields: dict[str, np.ndarray], truth: dict[str, np.ndarray], axis: str,
                    options: ReportOptions) -> VelocityResult:
    """Velocity error, convergence time and friction error of one estimate on one axis (non-finite samples
    of either side dropped)."""
    est, tru = fields[f"{axis}_dot_rad_s"], truth[f"{axis}_dot_rad_s"]
    ok = np.isfinite(est) & np.isfinite(tru)
    t = t_s[ok]
    friction = None
    beta_key, fric_key = f"beta_{axis}_nm", f"friction_{axis}_nm"
    if beta_key in fields and fric_key in truth:
        b, f = fields[beta_key], truth[fric_key]
        okf = np.isfinite(b) & np.isfinite(f)
        friction = mt.error_stats(t_s[okf], b[okf], f[okf], options.velocity_warmup_s)
    return VelocityResult(mt.velocity_error_stats(t, est[ok], tru[ok], options.velocity_warmup_s),
                          mt.convergence_time_s(t, est[ok], tru[ok], options.convergence_tolerance_rad_s), friction)


def _velocity_results(run: Run, options: ReportOptions) -> dict[str, dict[str, VelocityResult]]:
    if not run.truth:
        return {}
    return {label: {axis: estimate_result(run.t_s, fields, run.truth, axis, options) for axis in AXES}
            for label, (_, fields) in estimate_sources(run).items()}


def compute_replay_metrics(run: Run, options: ReportOptions = ReportOptions()) -> ReplayMetrics:
    """Every estimator of a replay bag against the copied plant truth (estimator name → axis → result)."""
    out: dict[str, dict[str, VelocityResult]] = {}
    if run.truth:
        for label, (name, fields) in estimate_sources(run).items():
            key = name if name not in out else label
            out[key] = {axis: estimate_result(run.t_s, fields, run.truth, axis, options) for axis in AXES}
    return ReplayMetrics(run, out)


def compute_run_metrics(run: Run, options: ReportOptions = ReportOptions()) -> RunMetrics:
    """Tracking metrics (whole run and from ``window_start_s``), velocity-estimate errors, PWM statistics."""
    whole, window = {}, {}
    for axis in AXES:
        e = run.tracking[f"e_{axis}_rad"]
        whole[axis] = mt.tracking_metrics(run.t_s, e)
        window[axis] = mt.tracking_metrics(run.t_s, e, start_s=options.window_start_s)
    pwm = {axis: mt.pwm_stats(run.command[f"u_{axis}_pwm"], -options.pwm_limit, options.pwm_limit) for axis in AXES}
    return RunMetrics(run, whole, window, _velocity_results(run, options), pwm,
                      {label: name for label, (name, _) in estimate_sources(run).items()} if run.truth else {})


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


def _conv(value: float) -> str:
    return f"{value:.2f}" if math.isfinite(value) else "not converged"


def _g(value: float | None, digits: int = 4) -> str:
    return f"{value:.{digits}g}" if value is not None and math.isfinite(value) else MISSING


def velocity_table(results: list[RunMetrics], options: ReportOptions) -> str:
    lines = ["| Run | Source | Axis | RMSE [rad/s] | max abs [rad/s] | mean [rad/s] | "
             f"convergence time [s] (tol {options.convergence_tolerance_rad_s:g} rad/s) | β̂ RMSE [N·m] |",
             "|---|---|---|---|---|---|---|---|"]
    for r in results:
        for source, per_axis in r.velocity.items():
            for axis, v in per_axis.items():
                fric = _g(v.friction.rmse) if v.friction is not None else MISSING
                lines.append(f"| {r.run.name} | {source} | {AXIS_SYMBOLS[axis]}̇ | {v.stats.rmse_rad_s:.4g} | "
                             f"{v.stats.max_abs_rad_s:.4g} | {v.stats.mean_rad_s:.3g} | {_conv(v.convergence_s)} | "
                             f"{fric} |")
    return "\n".join(lines)


def _is_cnn(name: str | None) -> bool:
    return bool(name) and str(name).lower().startswith("cnn")


def _is_cnn_scheme(run: Run) -> bool:
    return run.group == paper.GROUP_CNN


def _sorted_by_case(results):
    return sorted(results, key=lambda r: (r.run.case is None, r.run.case or 0, r.run.group, r.run.name))


def convergence_table(results: list[RunMetrics], options: ReportOptions) -> str:
    """Fig. 7 companion: convergence time after the start per case / run / estimator / axis (CNN-scheme runs
    first; shadow estimators as extra rows)."""
    lines = ["| Case | Run | Group | Estimator | θ̇ t_c [s] | ψ̇ t_c [s] | paper [s] |", "|---|---|---|---|---|---|---|"]
    ordered = [r for r in _sorted_by_case(results) if _is_cnn_scheme(r.run)] + \
              [r for r in _sorted_by_case(results) if not _is_cnn_scheme(r.run)]
    for r in ordered:
        for source, per_axis in r.velocity.items():
            name = r.velocity_estimators.get(source, source)
            lines.append(f"| {r.run.case if r.run.case is not None else '?'} | {r.run.name} | {r.run.group} | "
                         f"{source} | {_conv(per_axis['theta'].convergence_s)} | {_conv(per_axis['psi'].convergence_s)} "
                         f"| {'≈ ' + format(paper.PAPER_CONVERGENCE_S, 'g') if _is_cnn(name) else MISSING} |")
    return "\n".join(lines)


def replay_table(replays: list[ReplayMetrics], options: ReportOptions) -> str:
    """Per replay bag, estimator and axis: velocity RMSE and max |error| after the warm-up, friction-torque
    RMSE and max |error| (β̂ vs plant truth), convergence time."""
    lines = ["| Replay | Replayed run (case) | Estimator | Axis | velocity RMSE [rad/s] | velocity max abs [rad/s] | "
             "β̂ RMSE [N·m] | β̂ max abs [N·m] | "
             f"convergence time [s] (tol {options.convergence_tolerance_rad_s:g} rad/s) | samples |",
             "|---|---|---|---|---|---|---|---|---|---|"]
    for rp in replays:
        source = f"{rp.run.replay_of or '?'} ({rp.run.case if rp.run.case is not None else '?'})"
        for name, per_axis in rp.estimators.items():
            for axis, v in per_axis.items():
                fr = v.friction
                lines.append(f"| {rp.label} | `{source}` | {name} | {AXIS_SYMBOLS[axis]}̇ | {_g(v.stats.rmse_rad_s)} | "
                             f"{_g(v.stats.max_abs_rad_s)} | {_g(fr.rmse) if fr else MISSING} | "
                             f"{_g(fr.max_abs) if fr else MISSING} | {_conv(v.convergence_s)} | {v.stats.n_samples} |")
    return "\n".join(lines)


def mean_cells(results: list[RunMetrics], windowed: bool) -> dict[tuple[int | None, str], dict[str, mt.TrackingMetrics]]:
    """(case, group) → axis → tracking metrics averaged over the cell's runs (as in the tables)."""
    out = {}
    for key, runs in _cells(results).items():
        out[key] = {}
        for axis in AXES:
            ms = [(r.window if windowed else r.whole)[axis] for r in runs]
            # an empty window (run shorter than window_start_s) has MSE NaN: it measures nothing
            ms = [m if math.isfinite(m.mse_rad2) else mt.TrackingMetrics(math.nan, math.nan, math.nan) for m in ms]
            out[key][axis] = mt.TrackingMetrics(float(np.mean([m.ie_rad_s for m in ms])),
                                                float(np.mean([m.iae_rad_s for m in ms])),
                                                float(np.mean([m.mse_rad2 for m in ms])))
    return out


def convergence_entries(results: list[RunMetrics], replays: list[ReplayMetrics]) -> list[paper.ConvergenceEntry]:
    """Every CNN velocity estimate with plant truth: the CNN-scheme runs' estimate, CNN shadows of any run, CNN
    estimators of the replay bags."""
    out = []
    for r in results:
        for source, per_axis in r.velocity.items():
            if _is_cnn(r.velocity_estimators.get(source)):
                for axis, v in per_axis.items():
                    out.append(paper.ConvergenceEntry(r.run.case, f"run {r.run.name} ({r.run.group}), {source}", axis,
                                                      v.convergence_s))
    for rp in replays:
        for name, per_axis in rp.estimators.items():
            if _is_cnn(name):
                for axis, v in per_axis.items():
                    out.append(paper.ConvergenceEntry(rp.run.case, f"replay {rp.label}, {name}", axis, v.convergence_s))
    return out


def paper_claims(results: list[RunMetrics], replays: list[ReplayMetrics], summary: dict | None,
                 options: ReportOptions) -> list[paper.Claim]:
    """Claims (a)–(d) of :mod:`heli_analysis.paper`, from this report's numbers."""
    cells = {"whole run": mean_cells(results, False), f"t ≥ {options.window_start_s:g} s": mean_cells(results, True)}
    return (paper.claims_disturbed(cells) + paper.claims_undisturbed(cells)
            + paper.claims_convergence(convergence_entries(results, replays), options.convergence_tolerance_rad_s,
                                       options.claim_convergence_max_s)
            + paper.claims_table2(summary))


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
        for i, r in enumerate(usable):  # every run has its own trajectory, hence its own truth
            ax.plot(r.run.t_s, r.run.truth[f"{axis}_dot_rad_s"], "k-" if i == 0 else "k:", lw=1.4 if i == 0 else 1.0,
                    label="true" if len(usable) == 1 else f"true ({r.run.group})")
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


def _fig7_runs(rs: list[RunMetrics]) -> list[RunMetrics]:
    """The runs of one case shown in Fig. 7: the CNN-scheme runs, else the other feedforward-with-estimates
    runs, else any run with truth and an estimate."""
    usable = [r for r in rs if r.velocity]
    cnn = [r for r in usable if _is_cnn_scheme(r.run)]
    estimates = [r for r in usable if r.run.scheme == SCHEME_FEEDFORWARD_ESTIMATES]
    return cnn or estimates or usable


def plot_fig7(by_case: dict[int | None, list[RunMetrics]], out_dir: Path, options: ReportOptions,
              zoom_s: float | None = None) -> Path | None:
    """Fig. 7 of the paper: θ̇, ψ̇ estimate vs truth, one row per case (columns θ̇, ψ̇), for the CNN-scheme runs
    (their /heli/estimate and shadows). ``zoom_s``: only the first seconds, with the ± tolerance band around
    the truth and the convergence time t_c of each estimate marked."""
    chosen = {c: _fig7_runs(rs) for c, rs in by_case.items()}
    cases = [c for c in sorted(chosen, key=lambda c: (c is None, c)) if chosen[c]]
    if not cases:
        return None
    fig = Figure(figsize=(10.0, 2.6 * len(cases) + 0.6), dpi=DPI)
    FigureCanvasAgg(fig)
    grid = fig.subplots(len(cases), 2, squeeze=False)
    tol = options.convergence_tolerance_rad_s
    for row, case in zip(grid, cases):
        for ax, axis in zip(row, AXES):
            for i, r in enumerate(chosen[case]):
                run = r.run
                t = run.t_s - run.t_s[0] if zoom_s is not None else run.t_s
                keep = t <= zoom_s if zoom_s is not None else np.ones(t.shape, dtype=bool)
                truth = run.truth[f"{axis}_dot_rad_s"]
                suffix = "" if len(chosen[case]) == 1 else f" ({run.name})"
                ax.plot(t[keep], truth[keep], ("k-", "k--", "k:", "k-.")[i % 4], lw=1.4 if i == 0 else 1.1,
                        label=f"true{suffix}")
                if zoom_s is not None:
                    ax.fill_between(t[keep], truth[keep] - tol, truth[keep] + tol, color="0.6", alpha=0.25,
                                    label=f"± {tol:g} rad/s" if i == 0 else None)
                for label, (name, fields) in estimate_sources(run).items():
                    line, = ax.plot(t[keep], fields[f"{axis}_dot_rad_s"][keep], lw=0.9, alpha=0.9,
                                    label=f"{name} estimate{suffix}" if label.startswith("estimate")
                                    else f"{name} (shadow){suffix}")
                    t_c = r.velocity.get(label, {}).get(axis)
                    if zoom_s is not None and t_c is not None and math.isfinite(t_c.convergence_s) \
                            and t_c.convergence_s <= zoom_s:
                        ax.axvline(t_c.convergence_s, color=line.get_color(), ls="--", lw=0.8)
            ax.set_ylabel(f"{AXIS_SYMBOLS[axis]}̇ [rad/s]")
            ax.set_title(f"{_case_title(case)}: {AXIS_LABELS[axis].lower()} velocity", fontsize=9)
            ax.legend(loc="best", fontsize=6)
    for ax in grid[-1]:
        ax.set_xlabel("t − t₀ [s]" if zoom_s is not None else "t [s]")
    if zoom_s is not None:
        fig.suptitle(f"Velocity estimates, first {zoom_s:g} s (dashed: convergence time t_c)", fontsize=10)
    else:
        fig.suptitle("Velocity estimates vs truth (cf. Fig. 7)", fontsize=10)
    name = "fig7_velocity_start.png" if zoom_s is not None else "fig7_velocity.png"
    return _save(fig, out_dir / name)


def plot_replay(rp: ReplayMetrics, out_dir: Path) -> Path | None:
    """θ̇, ψ̇ and β̂θ, β̂ψ of every estimator of one replay bag against the recorded truth."""
    run = rp.run
    sources = estimate_sources(run)
    if not run.truth or not sources:
        return None
    fig = Figure(figsize=(10.0, 5.5), dpi=DPI)
    FigureCanvasAgg(fig)
    grid = fig.subplots(2, 2, sharex=True, squeeze=False)
    for col, axis in enumerate(AXES):
        ax_v, ax_b = grid[0][col], grid[1][col]
        ax_v.plot(run.t_s, run.truth[f"{axis}_dot_rad_s"], "k-", lw=1.4, label="true")
        if f"friction_{axis}_nm" in run.truth:
            ax_b.plot(run.t_s, run.truth[f"friction_{axis}_nm"], "k-", lw=1.4, label="true friction")
        for label, (name, fields) in sources.items():
            ax_v.plot(run.t_s, fields[f"{axis}_dot_rad_s"], lw=0.9, alpha=0.9, label=name)
            if f"beta_{axis}_nm" in fields:
                ax_b.plot(run.t_s, fields[f"beta_{axis}_nm"], lw=0.9, alpha=0.9, label=name)
        ax_v.set_ylabel(f"{AXIS_SYMBOLS[axis]}̇ [rad/s]")
        ax_b.set_ylabel(f"β̂{AXIS_SYMBOLS[axis]} [N·m]")
        ax_b.set_xlabel("t [s]")
        ax_v.set_title(f"{AXIS_LABELS[axis]}", fontsize=9)
        for ax in (ax_v, ax_b):
            ax.legend(loc="best", fontsize=6)
    fig.suptitle(f"Estimators on the same recorded data: replay {rp.label} (case "
                 f"{run.case if run.case is not None else '?'})", fontsize=10)
    safe = "".join(ch if ch.isalnum() or ch in "-_" else "_" for ch in rp.label)
    return _save(fig, out_dir / f"replay_{safe}.png")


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


def make_figures(results: list[RunMetrics], out_dir: Path, options: ReportOptions = ReportOptions(),
                 replays: Sequence[ReplayMetrics] = ()) -> list[Path]:
    by_case: dict[int | None, list[RunMetrics]] = defaultdict(list)
    for r in results:
        by_case[r.run.case].append(r)
    paths: list[Path] = []
    for zoom in (None, FIG7_ZOOM_S):
        fig7 = plot_fig7(by_case, out_dir, options, zoom)
        if fig7 is not None:
            paths.append(fig7)
    for rp in replays:
        replay_fig = plot_replay(rp, out_dir)
        if replay_fig is not None:
            paths.append(replay_fig)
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

def table2_section(summary_path: Path | None, summary: dict | None, out_dir: Path) -> tuple[list[str], Path | None]:
    """Markdown lines of the "Table 2" section and the copied Fig.-5 PNG (None when absent)."""
    if summary_path is None:
        return [], None
    parts = ["", "## Table 2: test MSE of the friction estimators (CNN, DNN, MLP)", ""]
    if summary is None:
        return parts + [f"Training summary `{summary_path}` could not be read."], None
    parts += [f"Our test MSE of β̂θ and β̂ψ (from `{summary_path}`, written by `python -m heli_estimator.train`) "
              "beside the paper's Table 2. MSE in (N·m)²; \"trained on\" / \"tested on\" name the data sets "
              "(content hashes in brackets).", "", paper.table2_markdown(summary)]
    notes = paper.table2_paper_mismatches(summary)
    if notes:
        parts += ["", "Note: the summary's copy of the paper's Table 2 differs from ours: " + "; ".join(notes) + "."]
    fig5_src = Path(summary_path).parent / paper.FIG5_FILE
    fig5 = None
    if fig5_src.is_file():
        fig5 = out_dir / paper.FIG5_FILE
        if fig5_src.resolve() != fig5.resolve():
            shutil.copyfile(fig5_src, fig5)
        parts += ["", "Friction estimates on the test set (cf. Fig. 5):", "", f"![Fig. 5]({fig5.name})"]
    else:
        parts += ["", f"No `{paper.FIG5_FILE}` beside the summary."]
    return parts, fig5


def render_markdown(results: list[RunMetrics], figures: list[Path], options: ReportOptions,
                    replays: Sequence[ReplayMetrics] = (), claims: Sequence[paper.Claim] = (),
                    table2_parts: Sequence[str] = ()) -> str:
    replays = list(replays)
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
        runs_table(results) if results else "No closed-loop run.",
    ]
    if results:
        for windowed, title in ((False, "whole run"), (True, window)):
            for number, metric in zip((5, 6, 7), METRIC_NAMES):
                parts += ["", f"## {metric} [{METRIC_UNITS[metric]}], {title} (cf. Table {number})", "",
                          metric_table(results, metric, windowed)]
    parts += list(table2_parts)
    fig7 = [p for p in figures if p.name.startswith("fig7_")]
    tol = options.convergence_tolerance_rad_s
    parts += ["", "## Velocity estimates vs truth (cf. Fig. 7)", "",
              f"Convergence time t_c: the first time after the start of the run from which |estimate − truth| stays "
              f"below {tol:g} rad/s for the rest of the run (\"not converged\": still outside at the end). The "
              f"paper: the CNN converges in about {paper.PAPER_CONVERGENCE_S:g} s. Figures: CNN-scheme runs "
              "(/heli/estimate and shadow estimators); the per-case figures further down show every run.", ""]
    if any(r.velocity for r in results):
        parts += [convergence_table(results, options), ""]
        parts += [f"![{p.stem}]({p.name})" for p in fig7]
    else:
        parts.append("No run with plant truth and an estimate.")
    parts += ["", f"## Velocity- and friction-estimate error (after {options.velocity_warmup_s:g} s warm-up)", "",
              velocity_table(results, options) if any(r.velocity for r in results) else "No plant truth or estimate recorded."]
    replay_figs = [p for p in figures if p.name.startswith("replay_")]
    if replays:
        parts += ["", "## Estimators on the same recorded data (replay bags)", "",
                  "Each replay bag feeds the measurements of one recorded run to several estimators at once "
                  "(`heli_bringup.replay`); errors against the recorded plant truth, after a "
                  f"{options.velocity_warmup_s:g} s warm-up; β̂ is compared with the true friction torque "
                  "(friction_theta_nm / friction_psi_nm).", "", replay_table(replays, options), ""]
        parts += [f"![{p.stem}]({p.name})" for p in replay_figs]
    if results:
        parts += ["", "## PWM statistics (controller command)", "", pwm_table(results)]
    if claims:
        counts = paper.verdict_counts(claims)
        parts += ["", "## Paper claims: agree / disagree", "",
                  "Every verdict below is computed from the numbers of this report (\"lower\" = strictly lower; "
                  "groups: CNN scheme = `feedforward_estimates/cnn`, reconstructor scheme = "
                  "`integral_reconstructor`, oracle = `feedforward_estimates/truth`). Case 1: the direction is "
                  "the one of the paper's Tables 5–6 for each axis and metric (|IE| for IE). "
                  f"Summary: {counts[paper.AGREES]} agree, {counts[paper.DISAGREES]} do not agree, "
                  f"{counts[paper.NOT_MEASURED]} not measured.", "", paper.claims_markdown(claims)]
    others = [p for p in figures if p not in fig7 and p not in replay_figs]
    parts += ["", "## Figures", ""]
    parts += [f"![{p.stem}]({p.name})" for p in others]
    return "\n".join(parts) + "\n"


def split_replays(bag_dirs: Sequence[str | Path]) -> tuple[list[Path], list[Path]]:
    """(closed-loop bags, replay bags): a bag whose scenario has ``replay_of`` is a replay."""
    runs, replays = [], []
    for d in bag_dirs:
        (replays if is_replay_scenario(read_scenario(d)) else runs).append(Path(d))
    return runs, replays


def build_report(bag_dirs: Sequence[str | Path], out_dir: str | Path,
                 options: ReportOptions = ReportOptions()) -> ReportResult:
    """Load the runs (and ``options.replay_bag_dirs``; replay bags among ``bag_dirs`` join them), compute their
    metrics, write ``out_dir/report.md`` and the PNG figures."""
    out = Path(out_dir)
    out.mkdir(parents=True, exist_ok=True)
    run_dirs, replay_dirs = split_replays(bag_dirs)
    replay_dirs += [Path(d) for d in options.replay_bag_dirs if Path(d) not in replay_dirs]
    results = [compute_run_metrics(load_run(d), options) for d in run_dirs]
    replays = [compute_replay_metrics(load_replay(d), options) for d in replay_dirs]
    summary = None
    if options.table2_summary is not None:
        try:
            summary = paper.load_table2_summary(options.table2_summary)
        except (OSError, ValueError):
            summary = None
    table2_parts, fig5 = table2_section(options.table2_summary, summary, out)
    figures = make_figures(results, out, options, replays)
    claims = paper_claims(results, replays, summary, options)
    md_path = out / REPORT_FILE
    md_path.write_text(render_markdown(results, figures, options, replays, claims, table2_parts), encoding="utf-8")
    return ReportResult(md_path, figures + ([fig5] if fig5 else []), results, replays, claims)


def _parser() -> argparse.ArgumentParser:
    d = ReportOptions()
    p = argparse.ArgumentParser(prog="heli_report", description=__doc__.splitlines()[0])
    p.add_argument("runs", nargs="*", help="bag directories (rosbag2 layout, one run each; replay bags allowed)")
    p.add_argument("--out", required=True, help="output directory for report.md and the figures")
    p.add_argument("--window-start", type=float, default=d.window_start_s, help="tracking-window start [s]")
    p.add_argument("--velocity-warmup", type=float, default=d.velocity_warmup_s, help="velocity-error warm-up [s]")
    p.add_argument("--convergence-tol", type=float, default=d.convergence_tolerance_rad_s,
                   help="velocity convergence tolerance [rad/s]")
    p.add_argument("--pwm-limit", type=float, default=d.pwm_limit, help="PWM saturation limit [%%PWM]")
    p.add_argument("--table2-summary", type=Path, default=None,
                   help="train_summary.json of heli_estimator.train (adds the Table 2 section)")
    p.add_argument("--replay", type=Path, action="append", default=[],
                   help="replay bag directory (heli_bringup.replay; repeatable)")
    p.add_argument("--claim-convergence-max", type=float, default=d.claim_convergence_max_s,
                   help="claim (c): a CNN convergence time up to this agrees with the paper's ~0.5 s [s]")
    return p


def main(argv: Sequence[str] | None = None) -> int:
    args = _parser().parse_args(argv)
    options = ReportOptions(window_start_s=args.window_start, velocity_warmup_s=args.velocity_warmup,
                            convergence_tolerance_rad_s=args.convergence_tol, pwm_limit=args.pwm_limit,
                            table2_summary=args.table2_summary, replay_bag_dirs=tuple(args.replay),
                            claim_convergence_max_s=args.claim_convergence_max)
    result = build_report(args.runs, args.out, options)
    print(f"wrote {result.markdown_path} and {len(result.figure_paths)} figure(s)")
    return 0


if __name__ == "__main__":
    sys.exit(main())
