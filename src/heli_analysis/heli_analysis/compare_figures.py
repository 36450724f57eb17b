"""Heat maps of the comparison (:mod:`heli_analysis.compare`): rows = estimators (and the integral-reconstructor
scheme), columns = conditions, one panel per case and axis; colour = log10 of the value, each cell annotated
with its number ("failed" / "—" where there is none). Matplotlib, Agg canvas, no display."""

from __future__ import annotations

import math
from collections.abc import Callable
from pathlib import Path

import numpy as np
from matplotlib.backends.backend_agg import FigureCanvasAgg
from matplotlib.colors import LogNorm
from matplotlib.figure import Figure

from heli_analysis.compare_cells import CompareResults
from heli_analysis.compare_format import FAILED, MISSING, row_label
from heli_analysis.compare_runs import IR_SCHEME
from heli_analysis.run_metrics import AXES, AXIS_SYMBOLS

DPI = 150
IAE_FIGURE = "compare_iae.png"
VELOCITY_FIGURE = "compare_velocity_rmse.png"

CellValue = Callable[[CompareResults, int, str, str, str], float | None]  # (results, case, cond, name, axis)


def _iae(results: CompareResults, case: int, condition: str, name: str, axis: str) -> float | None:
    cell = results.loop.get((case, condition, name))
    return cell.iae(axis) if cell is not None else None


def _rmse(results: CompareResults, case: int, condition: str, name: str, axis: str) -> float | None:
    cell = results.velocity.get((case, condition, name))
    return cell.rmse(axis) if cell is not None else None


def heatmap(
    results: CompareResults, rows: list[str], value: CellValue, kind: str, title: str, unit: str, path: Path
) -> Path | None:
    """One heat map figure (panels: axis × case) of ``value`` over rows × conditions; None without rows."""
    if not rows or not results.cases or not results.conditions:
        return None
    n_cases, n_cond = len(results.cases), len(results.conditions)
    fig = Figure(
        figsize=(1.2 + 2.9 * n_cases * max(1.0, n_cond / 3), 0.8 + 2.0 * len(AXES) * max(1.0, len(rows) / 5)), dpi=DPI
    )
    FigureCanvasAgg(fig)
    grid = fig.subplots(len(AXES), n_cases, squeeze=False)
    for i, axis in enumerate(AXES):
        for j, case in enumerate(results.cases):
            ax = grid[i][j]
            data = np.full((len(rows), n_cond), np.nan)
            text = [["" for _ in range(n_cond)] for _ in rows]
            for r, name in enumerate(rows):
                for c, condition in enumerate(results.conditions):
                    v = value(results, case, condition, name, axis)
                    if v is None or not math.isfinite(v):
                        text[r][c] = FAILED if results.failed(kind, case, condition, name) else MISSING
                        continue
                    text[r][c] = f"{v:.3g}"
                    if v > 0:
                        data[r, c] = v
            positive = data[np.isfinite(data)]
            masked = np.ma.masked_invalid(data)
            norm = None
            if positive.size:
                lo, hi = float(positive.min()), float(positive.max())
                norm = LogNorm(vmin=lo, vmax=hi if hi > lo else lo * 10.0)
                image = ax.imshow(masked, cmap="viridis", norm=norm, aspect="auto")
                bar = fig.colorbar(image, ax=ax, fraction=0.046, pad=0.02)
                bar.set_label(unit, fontsize=7)
                bar.ax.tick_params(labelsize=6, which="both")
            else:
                ax.imshow(np.zeros(data.shape), cmap="Greys", vmin=0, vmax=1, aspect="auto")
            for r in range(len(rows)):
                for c in range(n_cond):
                    # white on the dark half of viridis (by the cell's place on this panel's colour scale)
                    bright = norm is not None and np.isfinite(data[r, c]) and float(norm(data[r, c])) < 0.5
                    ax.text(
                        c, r, text[r][c], ha="center", va="center", fontsize=6, color="white" if bright else "black"
                    )
            ax.set_xticks(range(n_cond))
            ax.set_xticklabels([cond.replace("_", "\n") for cond in results.conditions], fontsize=6)
            ax.set_yticks(range(len(rows)))
            ax.set_yticklabels([row_label(n) for n in rows], fontsize=6)
            ax.set_title(f"case {case}, {AXIS_SYMBOLS[axis]}", fontsize=8)
    fig.suptitle(title, fontsize=9)
    fig.tight_layout()
    fig.savefig(path)
    return path


def make_compare_figures(results: CompareResults, out_dir: Path) -> list[Path]:
    """The closed-loop IAE heat map (estimators and the IR scheme) and the velocity-RMSE heat map (estimators
    but the oracle, whose error is zero)."""
    w = results.options.window_start_s
    paths = [
        heatmap(
            results,
            [*results.estimators, IR_SCHEME],
            _iae,
            "loop",
            f"Closed-loop IAE, t ≥ {w:g} s [rad·s]",
            "IAE [rad·s]",
            out_dir / IAE_FIGURE,
        ),
        heatmap(
            results,
            results.candidates,
            _rmse,
            "velocity",
            f"Velocity RMSE after {results.options.warmup_s:g} s (shadow run)"
            + (f", vs {' / '.join(['truth', *results.references])}" if results.references else "")
            + " [rad/s]",
            "RMSE [rad/s]",
            out_dir / VELOCITY_FIGURE,
        ),
    ]
    return [p for p in paths if p is not None]
