"""A sweep's report figures (PNG, matplotlib with the Agg backend, imported only here): box plots per group
(``boxplots.png``), the robustness-degradation curves (``degradation.png``) and the median ratio to the
reference against the ratio's axes (``ratio_vs_axes.png``), from the report's numbers and rows.
"""

from __future__ import annotations

import math
from collections.abc import Mapping, Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from heli_sweep import stats
from heli_sweep.report_settings import METRIC_LABELS, group_name, metric_labels
from heli_sweep.table import column, label

RATIO_FIGURE = "ratio_vs_axes.png"


@dataclass(frozen=True)
class Figures:
    """The figures written (``paths``) and one line per figure that could not be drawn, saying why
    (``skipped``: a partial sweep, e.g. one whose reference method has not run yet)."""

    paths: list[Path] = field(default_factory=list)
    skipped: list[str] = field(default_factory=list)


def _ratio_figure(ratio: Mapping[str, Any], rows: Sequence[Mapping[str, Any]], out_dir: Path) -> Path | str:
    """Median ratio to the reference (all pairs at each value, other axes and conditions pooled) against each
    ``against`` axis, one line per method; bars: the 95 % interval of the median. Returns the figure's path,
    or why it cannot be drawn: no ``against`` axis among the rows' columns, or no pair of a method's run and
    the reference's on the same seed finished (there is no ratio to plot)."""
    against = [a for a in ratio["against"] if rows and f"axis.{a}" in rows[0]]
    if not against:
        return f"no axis of report.ratio.against ({', '.join(ratio['against']) or 'none'}) in the results"
    method_col = column("method", rows)
    metrics = ratio["metrics"]
    reference = ratio["reference"]
    per_axis = {
        axis: stats.paired_ratios(rows, reference, metrics, by=[f"axis.{axis}"], method_column=method_col)
        for axis in against
    }
    if not any(r.pairs for results in per_axis.values() for r in results):
        return f"no pair of runs (a method's and the reference {reference}'s on the same seed) has finished"
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, axes = plt.subplots(
        len(metrics), len(against), figsize=(6.0 * len(against), 3.8 * len(metrics)), squeeze=False
    )
    for j, (axis, results) in enumerate(per_axis.items()):
        for i, m in enumerate(metrics):
            ax = axes[i][j]
            for method in sorted({r.method for r in results}):
                pts = sorted(
                    (float(r.key[0]), r.median, r.interval) for r in results if r.method == method and r.metric == m
                )
                if not pts:
                    continue
                x = [p[0] for p in pts]
                y = [p[1] for p in pts]
                lo = [p[1] - p[2][0] if math.isfinite(p[2][0]) else 0.0 for p in pts]
                hi = [p[2][1] - p[1] if math.isfinite(p[2][1]) else 0.0 for p in pts]
                ax.errorbar(x, y, yerr=[lo, hi], marker="o", markersize=3, capsize=2, label=method)
            for k, v in (ratio.get("target") or {}).items():
                if k == "reference":
                    ax.axhline(v, color="k", linestyle="--", linewidth=0.8)
            ax.axhline(1.0, color="k", linewidth=0.5)
            ax.set_xlabel(axis)
            drawn = [r for r in results if r.metric == m and r.pairs]  # a log axis needs a point on it
            if drawn and all(float(r.key[0]) > 0 for r in results):
                ax.set_xscale("log")
            if _positive(r.median for r in results if r.metric == m):
                ax.set_yscale("log")
            ax.set_title(f"{METRIC_LABELS.get(m, m)} ÷ {ratio['reference']}'s (same seed)", fontsize=9)
            ax.grid(True, alpha=0.3)
            ax.legend(fontsize=6)
    fig.suptitle("Median ratio to the reference (bars: 95 % interval of the median); dashed: the target", fontsize=10)
    fig.tight_layout()
    path = out_dir / RATIO_FIGURE
    fig.savefig(path, dpi=110)
    plt.close(fig)
    return path


def _positive(values: Any) -> bool:
    """Any value and all values finite and > 0 (a log axis can show them)."""
    seen = False
    for v in values:
        if v is None or not math.isfinite(v) or v <= 0.0:
            return False
        seen = True
    return seen


BOX_ROW_IN = 0.26  # height per group in the box plots [in]

MAX_BANDS = 6  # the degradation curves' P5–P95 bands are drawn for at most this many groups (else a smear)

LINESTYLES = ("-", "--", ":", "-.")


def _log_axis(axis: Any, values: Sequence[float]) -> None:
    """A log axis whose labels never collide and always show a scale: majors only, at 1, 2, 5 × 10ⁿ when fewer
    than two powers of ten fall inside the data (there matplotlib labels the crowded minor ticks, or only
    one tick), minors unlabelled."""
    from matplotlib.ticker import LogLocator, NullFormatter

    lo, hi = min(values), max(values)
    if math.floor(math.log10(hi)) - math.ceil(math.log10(lo)) + 1 < 2:
        axis.set_major_locator(LogLocator(base=10.0, subs=(1.0, 2.0, 5.0)))
    axis.set_minor_formatter(NullFormatter())


def _boxplot_panel(ax: Any, data: list[list[float]], title: str) -> None:
    """Horizontal box plots, on a log axis when there are positive values. Values ≤ 0 (an exact estimator's
    zero error) cannot sit on a log axis: such a group shows "0" (all zero) or its count of zeros."""
    positive = [[v for v in d if v > 0.0] for d in data]
    flat = [v for d in positive for v in d]
    use_log = bool(flat)
    ax.boxplot(
        [d or [math.nan] for d in (positive if use_log else data)],
        orientation="horizontal",
        whis=(5, 95),
        showfliers=True,
        flierprops={"markersize": 2},
        widths=0.6,
    )
    if use_log:
        ax.set_xscale("log")
        _log_axis(ax.xaxis, flat)
        for i, (d, pos) in enumerate(zip(data, positive, strict=True), start=1):
            zeros = len(d) - len(pos)
            if zeros:
                text = "0 (every run)" if not pos else f"+{zeros} at 0"
                ax.annotate(
                    text,
                    (0.0, i),
                    xycoords=("axes fraction", "data"),
                    xytext=(3, 0),
                    textcoords="offset points",
                    va="center",
                    fontsize=6,
                    color="dimgray",
                )
    ax.set_title(title, fontsize=9)
    ax.tick_params(axis="x", labelsize=7)
    ax.grid(True, axis="x", which="major", alpha=0.3)


def make_figures(
    numbers: Mapping[str, Any], rows: Sequence[Mapping[str, Any]], settings: Mapping[str, Any], out_dir: Path
) -> Figures:
    """``boxplots.png``: one row of panels per metric pair (θ | ψ), the groups on a shared y-axis labelled once,
    first group on top; ``degradation.png``: the curves, one colour per first grouping value (the method) and
    one line style per combination of the others, with a single legend beside the panels; ``ratio_vs_axes.png``
    with ``report.ratio``, or a line in ``skipped`` saying why it cannot be drawn."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    paths: list[Path] = []
    group_by, metrics = settings["group_by"], settings["metrics"]
    labels = metric_labels(numbers)
    groups = stats.group_rows([r for r in rows if r.get("status") == "ok"], group_by)
    names = [group_name(dict(zip([label(c) for c in group_by], key, strict=True))) for key in groups]
    ncols = 2
    nrows = -(-len(metrics) // ncols)
    fig, axes = plt.subplots(
        nrows,
        ncols,
        figsize=(11.0, BOX_ROW_IN * max(6, len(names)) * nrows + 1.2),
        squeeze=False,
        sharey=True,
        layout="constrained",
    )
    for ax, m in zip(axes.flat, metrics, strict=False):
        data = [[r[m] for r in members if r.get(m) is not None and math.isfinite(r[m])] for members in groups.values()]
        _boxplot_panel(ax, data, labels.get(m, m))
    for ax in axes[:, 0]:
        ax.set_yticks(range(1, len(names) + 1), names, fontsize=7)
        ax.set_ylim(len(names) + 0.5, 0.5)  # the first group on top, as in the tables
    for ax in list(axes.flat)[len(metrics) :]:
        ax.axis("off")
    fig.suptitle("Per group: box = P25–P75, whiskers = P5–P95, points beyond", fontsize=10)
    path = out_dir / "boxplots.png"
    fig.savefig(path, dpi=110)
    plt.close(fig)
    paths.append(path)
    curve = numbers.get("curve")
    if curve:
        fig, axes = plt.subplots(
            nrows,
            ncols,
            figsize=(11.0, 3.2 * nrows + 0.8 + 0.1 * len(numbers["curve"]["metrics"].get(metrics[0], [])) / 3),
            squeeze=False,
            layout="constrained",
        )
        entries = curve["metrics"][metrics[0]] if metrics else []
        firsts = list(dict.fromkeys(str(next(iter(e["group"].values()), "")) for e in entries))
        rests = list(dict.fromkeys(tuple(list(e["group"].values())[1:]) for e in entries))
        colours = plt.get_cmap("tab10" if len(firsts) <= 10 else "tab20")
        bands = len(entries) <= MAX_BANDS
        handles: list[Any] = []
        for ax, m in zip(axes.flat, metrics, strict=False):
            handles = []
            for entry in curve["metrics"][m]:
                pts = entry["points"]
                if not pts:
                    continue
                values = list(entry["group"].values())
                colour = colours(firsts.index(str(values[0])) % colours.N) if values else None
                style = LINESTYLES[rests.index(tuple(values[1:])) % len(LINESTYLES)] if values else "-"
                x = [p["x"] for p in pts]
                line = ax.plot(
                    x,
                    [p["median"] for p in pts],
                    marker="o",
                    markersize=3,
                    color=colour,
                    linestyle=style,
                    label=group_name(entry["group"]) or "all",
                )[0]
                handles.append(line)
                if bands:
                    ax.fill_between(
                        x, [p["p5"] for p in pts], [p["p95"] for p in pts], color=line.get_color(), alpha=0.15
                    )
            positives = [p["p5"] for e in curve["metrics"][m] for p in e["points"]]
            if _positive(positives):
                ax.set_yscale("log")
                _log_axis(ax.yaxis, positives + [p["p95"] for e in curve["metrics"][m] for p in e["points"]])
            ax.set_xlabel(curve["x"])
            ax.set_title(labels.get(m, m), fontsize=9)
            ax.tick_params(labelsize=7)
            ax.grid(True, alpha=0.3)
        for ax in list(axes.flat)[len(metrics) :]:
            ax.axis("off")
        if handles:
            fig.legend(handles=handles, loc="outside lower center", ncols=3, fontsize=6, frameon=False)
        band_note = "P5–P95 (band)" if bands else f"P5–P95 in summary.json (bands drawn for ≤ {MAX_BANDS} groups)"
        fig.suptitle(f"Robustness: median (line) and {band_note} against {curve['x']}", fontsize=10)
        path = out_dir / "degradation.png"
        fig.savefig(path, dpi=110)
        plt.close(fig)
        paths.append(path)
    skipped: list[str] = []
    if numbers.get("ratio"):
        ratio_path = _ratio_figure(numbers["ratio"], [r for r in rows if r.get("status") == "ok"], out_dir)
        if isinstance(ratio_path, Path):
            paths.append(ratio_path)
        else:
            skipped.append(f"`{RATIO_FIGURE}` not drawn: {ratio_path}")
    return Figures(paths, skipped)
