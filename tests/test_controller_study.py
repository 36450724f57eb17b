"""The controller study: its sweep file expands to 2 cases x 2 sensor sets x 5 methods x 50 plants, paired by
plant (every method sees the same 50 frictions and step schedules), and the report's pairwise comparison
counts wins on the same seed with Clopper-Pearson intervals."""

from __future__ import annotations

from collections import Counter
from pathlib import Path

import pytest

from heli_sweep.directory import method_of
from heli_sweep.report_markdown import _pairwise_markdown
from heli_sweep.report_numbers import pairwise_comparisons
from heli_sweep.spec import expand, load_sweep
from heli_sweep.stats import clopper_pearson

ROOT = Path(__file__).resolve().parents[1]
METHODS = ("cnn", "kalman", "integral_reconstructor", "pid+kalman", "lqr+kalman")


def test_the_study_is_paired_by_plant():
    spec = load_sweep(ROOT / "sweeps" / "controllers.yaml")
    points = expand(spec)
    assert len(points) == 1000
    assert Counter(method_of(p.parsed.config) for p in points) == dict.fromkeys(METHODS, 200)
    pairs: dict[str, set[str]] = {}
    for p in points:
        pairs.setdefault(p.pair_id, set()).add(method_of(p.parsed.config))
    assert len(pairs) == 200 and all(v == set(METHODS) for v in pairs.values())
    frictions = {round(p.parsed.config.plant.params.b_theta_nms_rad / 0.8, 9) for p in points}
    assert len(frictions) == 50 and min(frictions) >= 0.7 and max(frictions) <= 1.3
    assert spec.report.pairwise == METHODS
    # no validation seed of the baselines' tuning (4242, 4243) among the study's plants
    assert not {p.parsed.config.plant_parameters["disturbance_seed"] for p in points} & {4242, 4243}


def _row(method: str, pair: int, iae: float, case: int = 2) -> dict:
    return {
        "method": method,
        "pair_id": f"p{pair}",
        "status": "ok",
        "case": case,
        "iae_theta_window": iae,
        "iae_psi_window": iae,
        "mse_theta_window": iae,
        "mse_psi_window": iae,
    }


def test_pairwise_counts_wins_on_the_same_seed():
    rows = []
    for i in range(10):
        rows.append(_row("a", i, 1.0))
        rows.append(_row("b", i, 2.0 if i < 7 else 0.5))  # a beats b on 7 of 10 pairs
        rows.append(_row("c", i, 3.0))
    out = pairwise_comparisons(rows, ["a", "b", "c"], ["method", "case"])
    ab = [e for e in out if e["a"] == "a" and e["b"] == "b" and e["metric"] == "all four"]
    assert {str(e["group"]) for e in ab} == {"{'case': 2}", "pooled"}
    for e in ab:
        assert (e["wins"], e["pairs"]) == (7, 10)
        assert e["ci95"] == pytest.approx(list(clopper_pearson(7, 10)))
    assert {(e["a"], e["b"]) for e in out} == {("a", "b"), ("a", "c"), ("b", "c")}
    text = "\n".join(_pairwise_markdown(out))
    assert "| pooled | a | b | " in text and "7/10 P=0.7" in text
