"""The report's PNG figures (matplotlib, Agg canvas, no display): per case the tracking (Figs. 8, 9), the
errors, the integral error IE(t) (Fig. 10) and the velocity estimates; the velocity estimates of the CNN
scheme (Fig. 7, whole run and first seconds); each replay bag's estimators; φ(t) (Fig. 6).

The velocities are drawn against what the metrics measured them against (``against`` of the results): plant
truth ("true"), or for a bag without it the offline reference, named so in the legend and the title
(docs/decisions.md#bags-without-truth)."""

from __future__ import annotations

import math
from collections.abc import Callable, Sequence
from pathlib import Path
from typing import Any

import numpy as np
from matplotlib.backends.backend_agg import FigureCanvasAgg
from matplotlib.figure import Figure

from heli_analysis import metrics as mt
from heli_analysis.run_metrics import (
    AXES,
    AXIS_LABELS,
    AXIS_SYMBOLS,
    MetricOptions,
    ReplayMetrics,
    RunMetrics,
    by_case,
    case_key,
    estimate_sources,
    is_cnn_scheme,
    versus_labels,
)
from heli_analysis.runs import run_group
from heli_common.record import RunRecord, Table
from heli_common.schemes import SCHEME_FEEDFORWARD_ESTIMATES

FIGSIZE_IN = (7.0, 4.5)
FIGSIZE_TALL_IN = (7.0, 6.5)
DPI = 150
RUN_LINESTYLES = ("-", "--", "-.", ":")
FIG7_ZOOM_S = 3.0  # the zoomed Fig. 7 shows the first seconds, where the paper's 0.5 s convergence lies

Signal = Callable[[RunRecord, str], np.ndarray]  # (run, axis) → values on run.t_s


def _new_figure(rows: int, tall: bool = False) -> tuple[Figure, list[Any]]:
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


def _angle(run: RunRecord, axis: str) -> np.ndarray:
    return run.measurement[f"{axis}_rad"]


def _error(run: RunRecord, axis: str) -> np.ndarray:
    assert run.tracking is not None
    return run.tracking[f"e_{axis}_rad"]


def _integral_error(run: RunRecord, axis: str) -> np.ndarray:
    return mt.cumulative_integral_error(run.t_s, _error(run, axis))


def plot_per_axis(
    case: int | None,
    results: list[RunMetrics],
    out_dir: Path,
    stem: str,
    title: str,
    ylabel: str,
    signal: Signal,
    label: str = "{group}",
    reference: bool = False,
) -> Path:
    """One signal of every run of a case over time, pitch above yaw, saved as ``<stem>_<case>.png``.
    ``ylabel`` and ``label`` (per run) are formatted with ``sym`` (θ, ψ) and ``group``; ``reference``: the
    first run's reference γ* is drawn first, dashed."""
    fig, axes = _new_figure(2)
    for ax, axis in zip(axes, AXES, strict=True):
        sym = AXIS_SYMBOLS[axis]
        if reference:
            ref = results[0].run
            assert ref.tracking is not None
            ax.plot(ref.t_s, ref.tracking[f"{axis}_ref_rad"], "k--", lw=1.2, label=f"{sym}*")
        for i, r in enumerate(results):  # a line style per run: runs that agree stay visible under each other
            ax.plot(
                r.run.t_s,
                signal(r.run, axis),
                lw=1.0,
                linestyle=RUN_LINESTYLES[i % len(RUN_LINESTYLES)],
                label=label.format(sym=sym, group=run_group(r.run)),
            )
        ax.set_ylabel(ylabel.format(sym=sym))
        ax.legend(loc="best", fontsize=7)
    axes[0].set_title(f"{_case_title(case)}: {title}")
    axes[-1].set_xlabel("t [s]")
    return _save(fig, out_dir / f"{stem}_{_case_name(case)}.png")


def _against_table(r: RunMetrics | ReplayMetrics) -> Table | None:
    """What the results' velocities were measured against: the plant truth or the offline reference."""
    if r.against is not None:
        return r.against.table
    return r.run.truth


def _against_name(r: RunMetrics | ReplayMetrics) -> str:
    """The legend's name of it: "true" for plant truth, else the reference's label."""
    return "true" if r.against_truth else r.against.label if r.against is not None else "true"


def plot_velocity(case: int | None, results: list[RunMetrics], out_dir: Path) -> Path | None:
    """True (or reference) vs estimated velocities (Fig. 7); None when no run of the case has truth (or an
    offline reference) and an estimate."""
    usable = [r for r in results if _against_table(r) is not None and (r.run.estimate is not None or r.run.shadows)]
    if not usable:
        return None
    fig, axes = _new_figure(2)
    for ax, axis in zip(axes, AXES, strict=True):
        for i, r in enumerate(usable):  # every run has its own trajectory, hence its own truth
            truth = _against_table(r)
            assert truth is not None
            ax.plot(
                r.run.t_s,
                truth[f"{axis}_dot_rad_s"],
                "k-" if i == 0 else "k:",
                lw=1.4 if i == 0 else 1.0,
                label=_against_name(r) if len(usable) == 1 else f"{_against_name(r)} ({run_group(r.run)})",
            )
        for r in usable:
            group = run_group(r.run)
            sources = {f"{group} est.": r.run.estimate} if r.run.estimate is not None else {}
            sources.update({f"{group} shadow {n}": table for n, table in r.run.shadows.items()})
            for label, table in sources.items():
                ax.plot(r.run.t_s, table[f"{axis}_dot_rad_s"], lw=0.9, alpha=0.85, label=label)
        ax.set_ylabel(f"{AXIS_SYMBOLS[axis]}̇ [rad/s]")
        ax.legend(loc="best", fontsize=7)
    versus = versus_labels(usable)
    axes[0].set_title(f"{_case_title(case)}: velocity estimates" + ("" if versus == "truth" else f" vs {versus}"))
    axes[-1].set_xlabel("t [s]")
    return _save(fig, out_dir / f"velocity_{_case_name(case)}.png")


def _fig7_runs(rs: list[RunMetrics]) -> list[RunMetrics]:
    """The runs of one case shown in Fig. 7: the CNN-scheme runs, else the other feedforward-with-estimates
    runs, else any run with truth and an estimate."""
    usable = [r for r in rs if r.velocity]
    cnn = [r for r in usable if is_cnn_scheme(r.run)]
    estimates = [r for r in usable if r.run.scheme == SCHEME_FEEDFORWARD_ESTIMATES]
    return cnn or estimates or usable


def plot_fig7(
    per_case: dict[int | None, list[RunMetrics]], out_dir: Path, options: MetricOptions, zoom_s: float | None = None
) -> Path | None:
    """Fig. 7 of the paper: θ̇, ψ̇ estimate vs truth, one row per case (columns θ̇, ψ̇), for the CNN-scheme runs
    (their /heli/estimate and shadows). ``zoom_s``: only the first seconds, with the ± tolerance band around
    the truth and the convergence time t_c of each estimate marked."""
    chosen = {c: _fig7_runs(rs) for c, rs in per_case.items()}
    cases = [c for c in sorted(chosen, key=case_key) if chosen[c]]
    if not cases:
        return None
    fig = Figure(figsize=(10.0, 2.6 * len(cases) + 0.6), dpi=DPI)
    FigureCanvasAgg(fig)
    grid = fig.subplots(len(cases), 2, squeeze=False)
    tol = options.convergence_tolerance_rad_s
    for row, case in zip(grid, cases, strict=True):
        for ax, axis in zip(row, AXES, strict=True):
            for i, r in enumerate(chosen[case]):
                run = r.run
                against = _against_table(r)
                assert against is not None  # r.velocity is non-empty only with plant truth or the reference
                t = run.t_s - run.t_s[0] if zoom_s is not None else run.t_s
                keep = t <= zoom_s if zoom_s is not None else np.ones(t.shape, dtype=bool)
                truth = against[f"{axis}_dot_rad_s"]
                suffix = "" if len(chosen[case]) == 1 else f" ({run.name})"
                ax.plot(
                    t[keep],
                    truth[keep],
                    ("k-", "k--", "k:", "k-.")[i % 4],
                    lw=1.4 if i == 0 else 1.1,
                    label=f"{_against_name(r)}{suffix}",
                )
                if zoom_s is not None:
                    ax.fill_between(
                        t[keep],
                        truth[keep] - tol,
                        truth[keep] + tol,
                        color="0.6",
                        alpha=0.25,
                        label=f"± {tol:g} rad/s" if i == 0 else None,
                    )
                for label, (name, table) in estimate_sources(run).items():
                    (line,) = ax.plot(
                        t[keep],
                        table[f"{axis}_dot_rad_s"][keep],
                        lw=0.9,
                        alpha=0.9,
                        label=f"{name} estimate{suffix}"
                        if label.startswith("estimate")
                        else f"{name} (shadow){suffix}",
                    )
                    t_c = r.velocity.get(label, {}).get(axis)
                    if (
                        zoom_s is not None
                        and t_c is not None
                        and math.isfinite(t_c.convergence_s)
                        and t_c.convergence_s <= zoom_s
                    ):
                        ax.axvline(t_c.convergence_s, color=line.get_color(), ls="--", lw=0.8)
            ax.set_ylabel(f"{AXIS_SYMBOLS[axis]}̇ [rad/s]")
            ax.set_title(f"{_case_title(case)}: {AXIS_LABELS[axis].lower()} velocity", fontsize=9)
            ax.legend(loc="best", fontsize=6)
    for ax in grid[-1]:
        ax.set_xlabel("t − t₀ [s]" if zoom_s is not None else "t [s]")
    versus = versus_labels([r for rs in chosen.values() for r in rs])
    if zoom_s is not None:
        fig.suptitle(
            f"Velocity estimates, first {zoom_s:g} s (dashed: convergence time t_c)"
            + ("" if versus == "truth" else f", vs {versus}"),
            fontsize=10,
        )
    else:
        fig.suptitle(f"Velocity estimates vs {versus} (cf. Fig. 7)", fontsize=10)
    name = "fig7_velocity_start.png" if zoom_s is not None else "fig7_velocity.png"
    return _save(fig, out_dir / name)


def plot_replay(rp: ReplayMetrics, out_dir: Path) -> Path | None:
    """θ̇, ψ̇ and β̂θ, β̂ψ of every estimator of one replay bag against the recorded truth (or the offline
    reference of a bag without it)."""
    run = rp.run
    sources = estimate_sources(run)
    against = _against_table(rp)
    if against is None or not sources:
        return None
    name = _against_name(rp)
    fig = Figure(figsize=(10.0, 5.5), dpi=DPI)
    FigureCanvasAgg(fig)
    grid = fig.subplots(2, 2, sharex=True, squeeze=False)
    for col, axis in enumerate(AXES):
        ax_v, ax_b = grid[0][col], grid[1][col]
        ax_v.plot(run.t_s, against[f"{axis}_dot_rad_s"], "k-", lw=1.4, label=name)
        if f"friction_{axis}_nm" in against:
            ax_b.plot(run.t_s, against[f"friction_{axis}_nm"], "k-", lw=1.4, label=f"{name} friction")
        for name, table in sources.values():
            ax_v.plot(run.t_s, table[f"{axis}_dot_rad_s"], lw=0.9, alpha=0.9, label=name)
            if f"beta_{axis}_nm" in table:
                ax_b.plot(run.t_s, table[f"beta_{axis}_nm"], lw=0.9, alpha=0.9, label=name)
        ax_v.set_ylabel(f"{AXIS_SYMBOLS[axis]}̇ [rad/s]")
        ax_b.set_ylabel(f"β̂{AXIS_SYMBOLS[axis]} [N·m]")
        ax_b.set_xlabel("t [s]")
        ax_v.set_title(f"{AXIS_LABELS[axis]}", fontsize=9)
        for ax in (ax_v, ax_b):
            ax.legend(loc="best", fontsize=6)
    fig.suptitle(
        f"Estimators on the same recorded data: replay {rp.label} (case {run.case if run.case is not None else '?'})"
        + ("" if rp.against_truth else f", vs {name}"),
        fontsize=10,
    )
    safe = "".join(ch if ch.isalnum() or ch in "-_" else "_" for ch in rp.label)
    return _save(fig, out_dir / f"replay_{safe}.png")


def plot_phi(per_case: dict[int | None, list[RunMetrics]], out_dir: Path) -> Path | None:
    """φ(t) per case from plant truth (Fig. 6)."""
    cases = [c for c in sorted(per_case, key=case_key) if any(r.run.truth is not None for r in per_case[c])]
    if not cases:
        return None
    fig, axes = _new_figure(len(cases), tall=len(cases) > 2)
    for ax, case in zip(axes, cases, strict=True):
        run = next(r.run for r in per_case[case] if r.run.truth is not None)
        assert run.truth is not None
        ax.plot(run.t_s, run.truth["phi_rad"], lw=1.0, label=_case_title(case))
        ax.set_ylabel("φ [rad]")
        ax.legend(loc="upper right", fontsize=7)
    axes[0].set_title("Tail-rotor incidence disturbance φ(t)")
    axes[-1].set_xlabel("t [s]")
    return _save(fig, out_dir / "phi.png")


def make_figures(
    results: list[RunMetrics], out_dir: Path, options: MetricOptions, replays: Sequence[ReplayMetrics] = ()
) -> list[Path]:
    """Every figure of the report, written to ``out_dir``; their paths in report order."""
    per_case = by_case(results)
    paths: list[Path] = []
    for zoom in (None, FIG7_ZOOM_S):
        fig7 = plot_fig7(per_case, out_dir, options, zoom)
        if fig7 is not None:
            paths.append(fig7)
    for rp in replays:
        replay_fig = plot_replay(rp, out_dir)
        if replay_fig is not None:
            paths.append(replay_fig)
    for case, rs in sorted(per_case.items(), key=lambda kv: case_key(kv[0])):
        paths += [
            plot_per_axis(
                case,
                rs,
                out_dir,
                "tracking",
                "trajectory tracking",
                "{sym} [rad]",
                _angle,  # Figs. 8, 9
                label="{sym} {group}",
                reference=True,
            ),
            plot_per_axis(case, rs, out_dir, "errors", "tracking errors e = γ − γ*", "e_{sym} [rad]", _error),
            plot_per_axis(
                case,
                rs,
                out_dir,
                "ie",
                "integral error IE(t)",
                "IE {sym} [rad·s]",  # Fig. 10
                _integral_error,
            ),
        ]
        velocity = plot_velocity(case, rs, out_dir)
        if velocity is not None:
            paths.append(velocity)
    phi = plot_phi(per_case, out_dir)
    if phi is not None:
        paths.append(phi)
    return paths
