"""The report of ``heli-sil identify``: what was estimated, how well, and whether the residuals look like
noise (docs/decisions.md#identification).

A directory with ``report.md`` (the parameters with their 95 % intervals, the ones the data does not
identify, the correlation matrix, fit % per bag and axis on the fitting and the held-out bags, the residual
tests), ``results.json`` (the same numbers) and PNG figures: measured against simulated θ and ψ per bag,
and the residuals' autocorrelation and their cross-correlation with the inputs over ±25 lags with the 99 %
band ±2.58/√N (MATLAB's ``resid``: a model whose residuals stay inside it has left nothing the inputs
explain). The directory is written whole or not at all: built beside the destination, then renamed.

Pure: numpy and matplotlib's Agg canvas (no display).
"""

from __future__ import annotations

import json
import math
import os
import shutil
import tempfile
from collections.abc import Mapping, Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

from heli_common.model_file import RigModel
from heli_sim.grey_box import NOT_IDENTIFIED_RELATIVE, FitResult

MAX_LAG = 25
Z99 = 2.5758293035489004
REPORT_FILE = "report.md"
RESULTS_FILE = "results.json"
AXES = ("θ", "ψ")
AXIS_KEYS = ("theta", "psi")


def correlation_band(n: int) -> float:
    """Half-width of the 99 % band of a white sequence's sample correlation at n samples."""
    return Z99 / math.sqrt(max(n, 1))


def autocorrelation(r: np.ndarray, max_lag: int = MAX_LAG) -> np.ndarray:
    """Normalised autocorrelation of a residual sequence at lags 0..max_lag."""
    r = np.asarray(r, dtype=float) - float(np.mean(r))
    n = r.size
    denom = float(r @ r)
    if denom == 0.0:
        return np.zeros(max_lag + 1)
    return np.array([float(r[: n - k] @ r[k:]) / denom for k in range(max_lag + 1)])


def cross_correlation(r: np.ndarray, u: np.ndarray, max_lag: int = MAX_LAG) -> np.ndarray:
    """Normalised cross-correlation E[r_k u_{k−τ}] of residual and input at τ = −max_lag..max_lag."""
    r = np.asarray(r, dtype=float) - float(np.mean(r))
    u = np.asarray(u, dtype=float) - float(np.mean(u))
    n = r.size
    denom = math.sqrt(float(r @ r) * float(u @ u))
    if denom == 0.0:
        return np.zeros(2 * max_lag + 1)
    out = []
    for tau in range(-max_lag, max_lag + 1):
        out.append(float(r[tau:] @ u[: n - tau]) / denom if tau >= 0 else float(r[: n + tau] @ u[-tau:]) / denom)
    return np.array(out)


@dataclass(frozen=True)
class ResidualTest:
    """One experiment's residual analysis: autocorrelation (axis × lag 0..25), cross-correlation with each
    input (axis × input × lag −25..25), the band, and the fraction of lags outside it."""

    name: str
    n: int
    band: float
    acf: np.ndarray
    xcf: np.ndarray

    @property
    def acf_outside(self) -> np.ndarray:
        return np.mean(np.abs(self.acf[:, 1:]) > self.band, axis=1)

    @property
    def xcf_outside(self) -> np.ndarray:
        return np.mean(np.abs(self.xcf) > self.band, axis=(1, 2))


def residual_tests(result: FitResult) -> list[ResidualTest]:
    out = []
    for e, exp in enumerate(result.experiments):
        res = result.residuals(e)
        acf = np.array([autocorrelation(res[:, a]) for a in range(2)])
        xcf = np.array([[cross_correlation(res[:, a], exp.u[:, i]) for i in range(2)] for a in range(2)])
        out.append(ResidualTest(exp.name, exp.n, correlation_band(exp.n), acf, xcf))
    return out


# ----------------------------------------------------------------------------------------------- figures
def _save(fig: Any, path: Path) -> None:
    from matplotlib.backends.backend_agg import FigureCanvasAgg

    FigureCanvasAgg(fig)
    fig.savefig(path, dpi=110)


def _trajectory_figure(result: FitResult, e: int, title: str, path: Path) -> None:
    from matplotlib.figure import Figure

    exp = result.experiments[e]
    t = np.arange(exp.n) * exp.ts_s
    fig = Figure(figsize=(10, 6), layout="constrained")
    axes = fig.subplots(2, 1, sharex=True)
    for a, ax in enumerate(axes):
        ax.plot(t, exp.y[:, a], lw=1.0, label="measured")
        ax.plot(t, result.simulated[e][:, a], lw=0.8, ls="--", label="simulated")
        ax.set_ylabel(f"{AXES[a]} [rad]")
        ax.grid(alpha=0.3)
        ax.set_title(f"{AXES[a]}: fit {result.fit_percent[e][a]:.2f} %", fontsize=9)
    axes[0].legend(loc="upper right", fontsize=8)
    axes[-1].set_xlabel("t [s]")
    fig.suptitle(title, fontsize=10)
    _save(fig, path)


def _residual_figure(tests: Sequence[ResidualTest], title: str, path: Path) -> None:
    from matplotlib.figure import Figure

    fig = Figure(figsize=(10, 7), layout="constrained")
    axes = fig.subplots(3, 2)
    lags = np.arange(MAX_LAG + 1)
    xlags = np.arange(-MAX_LAG, MAX_LAG + 1)
    for a in range(2):
        ax = axes[0, a]
        for test in tests:
            ax.plot(lags[1:], test.acf[a, 1:], marker=".", lw=0.8, label=test.name)
        band = max(t.band for t in tests)
        ax.axhspan(-band, band, color="grey", alpha=0.2, label="99 % band")
        ax.set_title(f"autocorrelation of the {AXES[a]} residual", fontsize=9)
        ax.set_xlabel("lag [samples]")
        for i, name in enumerate(("U_θ", "U_ψ")):
            ax2 = axes[1 + i, a]
            for test in tests:
                ax2.plot(xlags, test.xcf[a, i], lw=0.8)
            ax2.axhspan(-band, band, color="grey", alpha=0.2)
            ax2.set_title(f"{AXES[a]} residual × {name}", fontsize=9)
            ax2.set_xlabel("lag [samples]")
    axes[0, 0].legend(fontsize=7)
    fig.suptitle(title, fontsize=10)
    _save(fig, path)


# ----------------------------------------------------------------------------------------------- text
def _fmt(v: float) -> str:
    return "∞" if not math.isfinite(v) else f"{v:.5g}"


def _pct(v: float) -> str:
    return "∞" if not math.isfinite(v) else f"{v:.3g}"


def not_identified_line(result: FitResult) -> str:
    """The one line naming the parameters this data does not identify ('' when it identifies them all)."""
    if not result.not_identified:
        return ""
    why = " (the data fixes only their ratios: JᵀJ is singular)" if result.singular else ""
    return (
        f"not identified by this data: {', '.join(result.not_identified)} — relative 95 % half-width above "
        f"{100 * NOT_IDENTIFIED_RELATIVE:.0f} %{why}; fix one of them (e.g. --fix m_h_kg=... --fix l_cm_m=..., "
        "weighed and measured) or record a richer experiment"
    )


def parameter_rows(result: FitResult, start: RigModel) -> list[dict[str, Any]]:
    rows = []
    start_values = start.values()
    for n in result.free:
        v = result.values[n]
        lo, hi = result.intervals95.get(n, (-math.inf, math.inf))
        rows.append(
            {
                "name": n,
                "unit": result.model.unit(n),
                "start": start_values[n],
                "value": v,
                "stddev": result.stddev[n],
                "interval95": [lo, hi],
                "relative_halfwidth_percent": 100.0 * result.relative_halfwidth(n),
                "identified": n not in result.not_identified,
                "at_bound": n in result.at_bound,
            }
        )
    return rows


def _markdown(
    result: FitResult,
    validation: FitResult | None,
    start: RigModel,
    meta: Mapping[str, Any],
    tests: Sequence[ResidualTest],
    vtests: Sequence[ResidualTest],
    figures: Mapping[str, str],
) -> str:
    lines = [f"# Identification report: {result.model.name}", ""]
    lines += [
        f"Data: {len(result.experiments)} fitting experiment(s) ({sum(e.n for e in result.experiments)} samples"
        f", Ts = {result.experiments[0].ts_s:g} s), RK4 step {meta.get('dt_s', '?')} s, segments of "
        f"{meta.get('segment_s', '?')} s (each with its initial state estimated). Input: the applied PWM of "
        "/heli/measurement. Disturbance: case 1 assumed (φ ≡ 0; a rig does not know its tail-rotor incidence).",
        "",
        f"Fixed (not estimated): {', '.join(meta.get('fixed', [])) or 'none'}.",
        "",
        "## Parameters",
        "",
        "| parameter | unit | start | estimate | 95 % interval | ± % | identified |",
        "|---|---|---:|---:|---|---:|---|",
    ]
    for row in parameter_rows(result, start):
        lo, hi = row["interval95"]
        flag = "yes" if row["identified"] else "**no**"
        if row["at_bound"]:
            flag += " (at its bound)"
        lines.append(
            f"| {row['name']} | {row['unit']} | {_fmt(row['start'])} | {_fmt(row['value'])} | "
            f"[{_fmt(lo)}, {_fmt(hi)}] | {_pct(row['relative_halfwidth_percent'])} | {flag} |"
        )
    line = not_identified_line(result)
    lines += [
        "",
        line
        if line
        else "Every free parameter is identified by this data (relative 95 % half-width ≤ "
        f"{100 * NOT_IDENTIFIED_RELATIVE:.0f} %).",
        "",
    ]
    if result.at_bound:
        lines += [f"At a bound (the interval there is not trustworthy): {', '.join(result.at_bound)}.", ""]
    lines += [
        "Intervals: p ± 1.96 σ_p, σ_p² from (Jᵀ Σ⁻¹ J)⁻¹ with the projected Jacobian (the initial states' "
        "uncertainty included) and Σ the residual variance of each axis.",
        "",
        "## Correlation matrix",
        "",
        "| | " + " | ".join(result.free) + " |",
        "|---|" + "---:|" * len(result.free),
    ]
    for i, n in enumerate(result.free):
        cells = ["" if not math.isfinite(c) else f"{c:+.2f}" for c in result.correlation[i]]
        lines.append(f"| {n} | " + " | ".join(cells) + " |")
    lines += [
        "",
        "## Fit",
        "",
        "fit % = 100·(1 − ‖y − ŷ‖/‖y − ȳ‖) per axis.",
        "",
        "| experiment | set | θ fit % | ψ fit % |",
        "|---|---|---:|---:|",
    ]
    for label, res in (("fitting", result), ("held out", validation)):
        if res is None:
            continue
        for exp, f in zip(res.experiments, res.fit_percent, strict=True):
            lines.append(f"| {exp.name} | {label} | {f[0]:.2f} | {f[1]:.2f} |")
    lines += [
        "",
        f"Residual σ: θ {result.sigma[0]:.3g} rad, ψ {result.sigma[1]:.3g} rad (a quadrature encoder of N counts "
        "per revolution alone gives (2π/N)/√12).",
        "",
        "## Residual analysis",
        "",
        f"Autocorrelation at lags 1–{MAX_LAG} and cross-correlation with U_θ, U_ψ at lags ±{MAX_LAG}; the 99 % band "
        "is ±2.58/√N. Fraction of lags outside it:",
        "",
        "| experiment | set | θ autocorr. | ψ autocorr. | θ × inputs | ψ × inputs |",
        "|---|---|---:|---:|---:|---:|",
    ]
    for label, group in (("fitting", tests), ("held out", vtests)):
        for t in group:
            a, x = t.acf_outside, t.xcf_outside
            lines.append(f"| {t.name} | {label} | {a[0]:.0%} | {a[1]:.0%} | {x[0]:.0%} | {x[1]:.0%} |")
    lines += [
        "",
        "Quantised angles give residuals that are not white where the rig moves slowly (the quantisation error is "
        "then nearly constant), so lags outside the band do not by themselves mean a wrong model; the fit % on "
        "held-out bags is the test of the model.",
        "",
        "## Figures",
        "",
    ]
    lines += [f"![{k}]({v})" for k, v in figures.items()]
    lines += [
        "",
        "## Optimiser",
        "",
        f"scipy.optimize.least_squares (trf, bounds): {result.nfev} evaluations, {result.njev} Jacobians, "
        f"{result.n_simulations} simulations of the data; {result.message} "
        f"({result.n_residuals} residuals, {result.n_estimated} estimated quantities; wall time "
        f"{meta.get('wall_time_s', float('nan')):.1f} s).",
        "",
    ]
    return "\n".join(lines)


def _results(
    result: FitResult,
    validation: FitResult | None,
    start: RigModel,
    meta: Mapping[str, Any],
    tests: Sequence[ResidualTest],
    vtests: Sequence[ResidualTest],
) -> dict[str, Any]:
    def fits(res: FitResult | None) -> dict[str, Any]:
        if res is None:
            return {}
        return {
            e.name: {k: float(v) for k, v in zip(AXIS_KEYS, f, strict=True)}
            for e, f in zip(res.experiments, res.fit_percent, strict=True)
        }

    def finite(v: float) -> float | None:
        return float(v) if math.isfinite(v) else None

    rows = parameter_rows(result, start)
    for row in rows:
        row["stddev"] = finite(row["stddev"])
        row["interval95"] = [finite(v) for v in row["interval95"]]
        row["relative_halfwidth_percent"] = finite(row["relative_halfwidth_percent"])
    return {
        "model": result.model.name,
        "parameters": rows,
        "not_identified": list(result.not_identified),
        "singular": result.singular,
        "correlation": {
            "names": list(result.free),
            "matrix": [[finite(c) for c in row] for row in result.correlation.tolist()],
        },
        "fit_percent": {"fitting": fits(result), "held_out": fits(validation)},
        "residual_sigma_rad": {k: float(v) for k, v in zip(AXIS_KEYS, result.sigma, strict=True)},
        "residual_tests": {
            t.name: {
                "band": t.band,
                "acf_outside": {k: float(v) for k, v in zip(AXIS_KEYS, t.acf_outside, strict=True)},
                "xcf_outside": {k: float(v) for k, v in zip(AXIS_KEYS, t.xcf_outside, strict=True)},
            }
            for t in [*tests, *vtests]
        },
        "optimiser": {
            "nfev": result.nfev,
            "njev": result.njev,
            "simulations": result.n_simulations,
            "message": result.message,
            "residuals": result.n_residuals,
            "estimated": result.n_estimated,
        },
        "meta": dict(meta),
    }


def _file_name(name: str) -> str:
    return "".join(c if c.isalnum() or c in "-_." else "_" for c in name)


def write_report(
    directory: str | os.PathLike[str],
    result: FitResult,
    validation: FitResult | None,
    start: RigModel,
    meta: Mapping[str, Any],
) -> Path:
    """Write the report into ``directory`` whole or not at all (an existing one is replaced only once the new
    one is complete)."""
    target = Path(directory)
    target.parent.mkdir(parents=True, exist_ok=True)
    tmp = Path(tempfile.mkdtemp(prefix=f".{target.name}.", dir=target.parent))
    try:
        tests = residual_tests(result)
        vtests = residual_tests(validation) if validation is not None else []
        figures: dict[str, str] = {}
        for label, res in (("fit", result), ("validation", validation)):
            if res is None:
                continue
            for e, exp in enumerate(res.experiments):
                name = f"{label}_{_file_name(exp.name)}.png"
                _trajectory_figure(res, e, f"{exp.name} ({'fitting' if label == 'fit' else 'held out'})", tmp / name)
                figures[f"{exp.name} ({label})"] = name
        _residual_figure(tests, "residuals of the fitting experiments", tmp / "residuals_fit.png")
        figures["residuals (fitting)"] = "residuals_fit.png"
        if vtests:
            _residual_figure(vtests, "residuals of the held-out experiments", tmp / "residuals_validation.png")
            figures["residuals (held out)"] = "residuals_validation.png"
        (tmp / REPORT_FILE).write_text(
            _markdown(result, validation, start, meta, tests, vtests, figures), encoding="utf-8"
        )
        (tmp / RESULTS_FILE).write_text(
            json.dumps(_results(result, validation, start, meta, tests, vtests), indent=2, ensure_ascii=False) + "\n",
            encoding="utf-8",
        )
        old = None
        if target.exists():
            old = Path(tempfile.mkdtemp(prefix=f".{target.name}.old.", dir=target.parent))
            os.replace(target, old / target.name)
        os.replace(tmp, target)
        if old is not None:
            shutil.rmtree(old, ignore_errors=True)
    except BaseException:
        shutil.rmtree(tmp, ignore_errors=True)
        raise
    return target


__all__ = [
    "autocorrelation",
    "correlation_band",
    "cross_correlation",
    "not_identified_line",
    "residual_tests",
    "write_report",
]
