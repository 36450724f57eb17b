"""The Table 2 / Fig. 5 report of the trained NARX friction estimators, built from every checkpoint present
in a directory: ``train_summary.json`` and ``train_summary.md`` (Table 2 per (sensor preset, Ts) beside the
paper's values, with the ranking that comes out and what the tuning chose) and
``fig5_friction_estimates.png`` (exact sensors, 10 ms, when that set's test data sets are given).
"""

from __future__ import annotations

import json
from collections.abc import Mapping, Sequence
from pathlib import Path
from typing import Any

import numpy as np

from heli_common.paper_tables import PAPER_TABLE2
from heli_common.sensing import SENSOR_PRESET_EXACT, SENSOR_PRESETS
from heli_common.timing import DEFAULT_TS_S, same_ts
from heli_estimator.core.checkpoint import CheckpointError, checkpoint_file_name, data_label, load_checkpoint
from heli_estimator.core.dataset import NarxDataset
from heli_estimator.core.fingerprint import describe_fingerprint
from heli_estimator.core.model import KINDS
from heli_estimator.core.narx import AXES, axis_dataset, default_order
from heli_estimator.training_metrics import predict
from heli_estimator.training_reproduction import PREDICTION_RTOL, TEST_MSE_RTOL

__all__ = ["FIGURE_PNG", "SUMMARY_JSON", "SUMMARY_MD", "TABLE_ORDER", "plot_fig5", "set_key", "summarize"]

SUMMARY_JSON = "train_summary.json"
SUMMARY_MD = "train_summary.md"
FIGURE_PNG = "fig5_friction_estimates.png"
TABLE_ORDER = ("cnn", "dnn", "mlp")  # the paper's row order of Table 2


def _rank(rows: Mapping[str, Mapping[str, Any]], axis: str) -> list[str]:
    have = [
        (float(r[axis]["test_mse_nm2"]), kind)
        for kind, r in rows.items()
        if axis in r and isinstance(r[axis].get("test_mse_nm2"), (int, float))
    ]
    return [kind for _, kind in sorted(have)]


def _paper_rank(axis: str) -> list[str]:
    return [k for _, k in sorted((v[axis], k) for k, v in PAPER_TABLE2.items())]


def set_key(preset: str, ts_s: float) -> str:
    """The name of a (sensor preset, Ts) set, e.g. ``exact/10ms``."""
    return f"{preset}/{data_label(ts_s)}"


def _collect(out_dir: Path) -> dict[tuple[str, float], dict[str, dict[str, Any]]]:
    """Table 2 rows per (sensor preset, Ts) of every checkpoint in ``out_dir`` under its canonical name."""
    sets: dict[tuple[str, float], dict[str, dict[str, Any]]] = {}
    for path in sorted(out_dir.glob("*.pt")):
        try:
            ck = load_checkpoint(path)
        except CheckpointError as exc:
            print(f"warning: {exc}")
            continue
        if ck.kind not in KINDS or path.name != checkpoint_file_name(ck.kind, ck.axis, ck.sensor_preset, ck.ts_s):
            continue
        m, tc = ck.meta.get("metrics", {}), ck.meta.get("train_config", {})
        key = next(
            (k for k in sets if k[0] == ck.sensor_preset and same_ts(k[1], ck.ts_s)), (ck.sensor_preset, ck.ts_s)
        )
        sets.setdefault(key, {}).setdefault(ck.kind, {})[ck.axis] = {
            "file": path.name,
            "test_mse_nm2": m.get("test_mse_nm2"),
            "paper_mse_nm2": PAPER_TABLE2[ck.kind][ck.axis],
            "val_mse_nm2": m.get("val_mse_nm2"),
            "train_mse_nm2": m.get("train_mse_nm2"),
            "lr": m.get("lr"),
            "best_step": m.get("best_step"),
            "steps_run": m.get("steps_run"),
            "stopped_early": m.get("stopped_early"),
            "grid": m.get("tuning"),
            "max_steps": tc.get("max_steps"),
            "epochs": round(float(m.get("passes_over_train", 0.0)), 1) if m.get("passes_over_train") else None,
            "n_parameters": ck.meta.get("n_parameters"),
            "narx": {"r1": ck.order.r1, "r2": ck.order.r2},
            "train_time_s": m.get("tune_time_s", m.get("train_time_s")),
            "test_velocity_rmse_rad_s": m.get("test_velocity_rmse_rad_s"),
            "test_mse_by_dte_nm2": m.get("test_mse_by_dte_nm2"),
            "datasets": ck.meta.get("datasets"),
            "machine": describe_fingerprint(ck.machine),
        }
    return sets


def _set_order(key: tuple[str, float]) -> tuple[int, float, str]:
    preset, ts = key
    presets = list(SENSOR_PRESETS)
    return (presets.index(preset) if preset in presets else len(presets), -ts, preset)


def _fmt(v: float | int | None, spec: str = ".3g") -> str:
    return "—" if v is None else format(v, spec)


def _table_md(rows: Mapping[str, Mapping[str, Any]]) -> list[str]:
    lines = ["| Model | MSE θ (ours) | MSE θ (paper) | MSE ψ (ours) | MSE ψ (paper) |", "|---|---|---|---|---|"]
    for kind in TABLE_ORDER:
        r = rows.get(kind, {})
        th, ps = r.get("theta", {}), r.get("psi", {})
        lines.append(
            f"| {kind.upper()} | {_fmt(th.get('test_mse_nm2'))} | {PAPER_TABLE2[kind]['theta']:.3g} | "
            f"{_fmt(ps.get('test_mse_nm2'))} | {PAPER_TABLE2[kind]['psi']:.3g} |"
        )
    return lines


def _by_dte_md(rows: Mapping[str, Mapping[str, Any]]) -> list[str]:
    """The randomised family's extra Table 2 columns: the test MSE on its own DTE and on each preset's DTE
    (the models' ``test_mse_by_dte_nm2``); [] for a set without them."""
    dtes: list[str] = []
    for r in rows.values():
        for e in r.values():
            for name in e.get("test_mse_by_dte_nm2") or {}:
                if name not in dtes:
                    dtes.append(name)
    if not dtes:
        return []
    cols = [f"MSE {sym} on {d} DTE" for sym in ("θ", "ψ") for d in dtes]
    lines = [
        "Test MSE on every data set's DTE (the presets' DTE are test sets only: never in this DTR):",
        "",
        "| Model | " + " | ".join(cols) + " |",
        "|---" * (len(cols) + 1) + "|",
    ]
    for kind in TABLE_ORDER:
        r = rows.get(kind, {})
        cells = [_fmt((r.get(axis, {}).get("test_mse_by_dte_nm2") or {}).get(d)) for axis in AXES for d in dtes]
        lines.append(f"| {kind.upper()} | " + " | ".join(cells) + " |")
    return ["", *lines]


def _ranking_md(ranking: Mapping[str, Sequence[str]]) -> str:
    parts = []
    for axis, sym in (("theta", "θ"), ("psi", "ψ")):
        ours = " < ".join(k.upper() for k in ranking.get(axis, [])) or "—"
        paper = " < ".join(k.upper() for k in _paper_rank(axis))
        parts.append(f"{sym}: {ours} (paper: {paper})")
    return "Ranking by test MSE — " + "; ".join(parts) + "."


def _tuning_md(rows: Mapping[str, Mapping[str, Any]]) -> list[str]:
    lines = [
        "| Model / axis | r₁, r₂ | params | lr kept | best step / run / max | val MSE | train MSE | "
        "vel. RMSE [rad/s] | val MSE per lr | time [s] |",
        "|---|---|---|---|---|---|---|---|---|---|",
    ]
    for kind in TABLE_ORDER:
        for axis, sym in (("theta", "θ"), ("psi", "ψ")):
            e = rows.get(kind, {}).get(axis)
            if not e:
                continue
            grid = ", ".join(f"{g['lr']:g}: {_fmt(g.get('val_mse_nm2'))}" for g in e.get("grid") or [])
            lines.append(
                f"| {kind.upper()} {sym} | {e['narx']['r1']}, {e['narx']['r2']} | "
                f"{_fmt(e.get('n_parameters'), 'd')} | {_fmt(e.get('lr'), 'g')} | "
                f"{_fmt(e.get('best_step'), 'd')} / {_fmt(e.get('steps_run'), 'd')} / "
                f"{_fmt(e.get('max_steps'), 'd')} | {_fmt(e.get('val_mse_nm2'))} | "
                f"{_fmt(e.get('train_mse_nm2'))} | {_fmt(e.get('test_velocity_rmse_rad_s'))} | "
                f"{grid or '—'} | {_fmt(e.get('train_time_s'), '.0f')} |"
            )
    return lines


def _data_md(datasets: Mapping[str, Any]) -> str:
    """One line: what a checkpoint was trained, validated and tested on."""

    def names(which: str) -> str:
        return (
            ", ".join(
                f"{n} [{h[:8]}]"
                for n, h in zip(datasets.get(f"{which}_names", []), datasets.get(which, []), strict=False)
            )
            or "—"
        )

    val = datasets.get("validation") or {}
    blocks = "; ".join(str(b) for b in val.get("val_blocks", []))
    held_out = f"validation: blocks {blocks} of {val.get('blocks')} held out" if val else "no validation split"
    return f"Trained on {names('train')}, {held_out}; tested on {names('test')}."


def summarize(out_dir: Path, test_sets: Sequence[NarxDataset] | None = None, *, figure: bool = True) -> dict[str, Any]:
    """Table 2 (JSON + Markdown) per (sensor preset, Ts) from every checkpoint in ``out_dir``; Fig. 5 PNG of
    the exact-sensor 10 ms models if that set's test data sets are given.

    JSON: ``table2_sets`` — one entry per (preset, Ts): ``sensor_preset``, ``ts_s``, ``label``, ``table2``
    ({model: {axis: row}}), ``ranking`` ({axis: models by test MSE}); ``table2`` — the rows of the paper's
    set (exact sensors, 10 ms; else the first set); ``paper_table2``, ``paper_ranking``."""
    collected = _collect(out_dir)
    sets: list[dict[str, Any]] = []
    for key in sorted(collected, key=_set_order):
        rows = collected[key]
        sets.append(
            {
                "key": set_key(*key),
                "sensor_preset": key[0],
                "ts_s": key[1],
                "label": f"{key[0]} sensors, Ts = {round(key[1] * 1000.0, 6):g} ms",
                "table2": rows,
                "ranking": {axis: _rank(rows, axis) for axis in AXES},
            }
        )
    primary = next(
        (s for s in sets if s["sensor_preset"] == SENSOR_PRESET_EXACT and same_ts(s["ts_s"], DEFAULT_TS_S)),
        sets[0] if sets else None,
    )
    summary = {
        "table2": primary["table2"] if primary else {},
        "table2_sets": sets,
        "paper_table2": PAPER_TABLE2,
        "paper_ranking": {axis: _paper_rank(axis) for axis in AXES},
    }
    (out_dir / SUMMARY_JSON).write_text(json.dumps(summary, indent=2, sort_keys=True) + "\n", encoding="utf-8")
    lines = [
        "# Table 2 — test MSE of the friction estimates [N·m]² (ours vs Sánchez-Meza et al. 2022)",
        "",
        "One table per training / test data set (sensor preset of the measured angles, Ts). The paper's "
        "values are for its own (exact-angle, 10 ms) data and repeat in every table. Every model had the "
        "same tuning budget: learning rates, steps, early stopping on a validation split of DTR; DTE gives "
        "only these numbers (docs/decisions.md#training-and-baselines).",
        "",
        "Reproducing them: `make train` is deterministic on one machine (a second training is bitwise equal to "
        "the first), and bitwise equal to these checkpoints where the machine fingerprint below matches yours. "
        "On another machine (or where the fingerprint is unknown) the test MSE agrees within "
        f"{TEST_MSE_RTOL:.0%} and β̂ on DTE within {PREDICTION_RTOL:.0%} of the test RMSE; `make train-check` "
        "checks either (docs/decisions.md#training-reproducibility).",
    ]
    for s in sets:
        rows = s["table2"]
        data = sorted({_data_md(v["datasets"]) for r in rows.values() for v in r.values() if v.get("datasets")})
        machines = sorted(
            {str(v.get("machine") or describe_fingerprint(None)) for r in rows.values() for v in r.values()}
        )
        lines += [
            "",
            f"## {s['label']}",
            "",
            *_table_md(rows),
            *_by_dte_md(rows),
            "",
            _ranking_md(s["ranking"]),
            "",
            *_tuning_md(rows),
            "",
            *data,
            "",
            *(f"Machine: {m}." for m in machines),
        ]
    (out_dir / SUMMARY_MD).write_text("\n".join(lines) + "\n", encoding="utf-8")
    if (
        figure
        and test_sets
        and primary is not None
        and primary["sensor_preset"] == SENSOR_PRESET_EXACT
        and same_ts(primary["ts_s"], DEFAULT_TS_S)
    ):
        plot_fig5(out_dir, test_sets, primary["table2"])
    return summary


def plot_fig5(out_dir: Path, test_sets: Sequence[NarxDataset], rows: dict[str, Any]) -> Path:
    """Fig. 5 analogue: (a) β̂ψ and (b) β̂θ of each trained model (exact sensors, 10 ms) vs the true friction
    over the test set (left), and the estimation errors (right)."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, axes = plt.subplots(2, 2, figsize=(14, 7), gridspec_kw={"width_ratios": [3, 2]})
    for row, axis, label in ((0, "psi", "(a) β_ψ = B_ψ ψ̇"), (1, "theta", "(b) β_θ = B_θ θ̇")):
        ax, ax_err = axes[row]
        order = default_order(axis, DEFAULT_TS_S)
        x, y = axis_dataset(test_sets, axis, order)
        single = len(test_sets) == 1
        t = (
            (test_sets[0].arrays["step"][order.warmup_steps :] * float(test_sets[0].meta["ts_s"]))
            if single
            else np.arange(y.size)
        )
        ax.plot(t, y, color="black", lw=1.2, label="true B γ̇ (plant)")
        for kind, color in (("cnn", "tab:red"), ("dnn", "tab:blue"), ("mlp", "tab:green")):
            path = out_dir / checkpoint_file_name(kind, axis)
            if kind in rows and axis in rows[kind] and path.is_file():
                beta = predict(load_checkpoint(path).net, x)
                mse_label = f"{kind.upper()} (MSE {rows[kind][axis]['test_mse_nm2']:.2e} (N·m)²)"
                ax.plot(t, beta, color=color, lw=0.8, alpha=0.8, label=mse_label)
                ax_err.plot(t, beta - y, color=color, lw=0.7, alpha=0.8, label=kind.upper())
        ax.set_title(f"{label}: estimate vs true friction torque, test set")
        ax_err.set_title(f"{label}: estimation error β̂ − β")
        for a in (ax, ax_err):
            a.set_xlabel("time [s]" if single else "test sample")
            a.grid(alpha=0.3)
            if a.get_legend_handles_labels()[0]:
                a.legend(loc="upper right", fontsize=8)
        ax.set_ylabel("friction torque [N·m]")
        ax_err.set_ylabel("error [N·m]")
    fig.tight_layout()
    path = out_dir / FIGURE_PNG
    fig.savefig(path, dpi=90)
    plt.close(fig)
    return path
