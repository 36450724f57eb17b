"""The tuned controller study's generated text (``heli_sweep.controller_verdict``, ``python -m heli_sweep.readme``):
the win score, ranking and tails are right on hand-made rows, and the docs/studies.md table and the README's
verdict are exactly what the committed results (``sweeps/results/controllers_tuned.json``) render, with every
method tuned with the same budget and the paper's Table 1 gains as a row."""

from __future__ import annotations

import json
from pathlib import Path

import pytest
import yaml

from heli_sweep.controller_verdict import (
    TABLE1_LABEL,
    ranking,
    render_table,
    render_verdict,
    results_from_rows,
    win_score,
)
from heli_sweep.readme import README_PAGE, STUDIES_PAGE, blocks, read_block

REPO = Path(__file__).resolve().parents[1]
RESULTS = REPO / "sweeps/results/controllers_tuned.json"
TUNED = ("ff_gpi_cnn", "ff_gpi_kalman", "gpi_reconstructor", "pid_kalman", "lqr_kalman")
PLANTS = 10


def _row(method: str, case: int, plant: int, iae_theta: float, iae_psi: float, **extra) -> dict:
    return {
        "axis.controller": method,
        "axis.plant.disturbance_case": case,
        "pair_id": f"{case}-{plant}",
        "status": "ok",
        "iae_theta_window": iae_theta,
        "iae_psi_window": iae_psi,
        "mse_theta_window": iae_theta**2,
        "mse_psi_window": iae_psi**2,
        "maxabs_e_theta_window": 0.1,
        "maxabs_e_psi_window": 0.1,
        "u_theta_sat_fraction": 0.0,
        "u_psi_sat_fraction": 0.0,
        **extra,
    }


@pytest.fixture(scope="module")
def made():
    """A beats everyone on θ, B everyone on ψ, C beats A on ψ on half the plants; one C run diverges, one
    stops (and so pairs with nothing)."""
    rows = []
    for case in (2, 3):
        for k in range(PLANTS):
            rows.append(_row("A", case, k, 1.0, 2.0))
            rows.append(_row("B", case, k, 2.0, 0.5))
            c_psi = 1.5 if k % 2 == 0 else 2.5
            if case == 3 and k == 0:
                rows.append(_row("C", case, k, 3.0, c_psi, maxabs_e_theta_window=5.0))  # diverged
            elif case == 3 and k == 1:
                rows.append(_row("C", case, k, 3.0, c_psi, status="failed"))  # stopped
            else:
                rows.append(_row("C", case, k, 3.0, c_psi))
    doc = {
        "name": "made",
        "report": {
            "method": "controller",
            "group_by": ["controller", "plant.disturbance_case"],
            "pairwise": ["A", "B", "C"],
            "tails": True,
        },
    }
    pid = {"name": "pid", "options": {"omega_theta_rad_s": 3.5}}
    plan = [
        {"labels": {"controller": "A"}, "scenario": {"controller": pid, "estimator": "kalman"}},
        {"labels": {"controller": "B"}, "scenario": {"controller": "lqr", "estimator": {"name": "kalman"}}},
    ]
    return results_from_rows(rows, doc, plan)


def test_win_score_ranking_and_tails_on_hand_made_rows(made):
    # pooled: A vs B (θ 1, ψ 0), vs C (θ 1, ψ 9/19: C's stopped run, an odd plant, pairs with nothing)
    assert win_score(made, "A") == pytest.approx((1 + 0 + 1 + 9 / 19) / 4)
    assert win_score(made, "B") == pytest.approx((0 + 1 + 1 + 1) / 4)
    assert win_score(made, "C") == pytest.approx((0 + 10 / 19 + 0 + 0) / 4)
    assert win_score(made, "A", {"plant.disturbance_case": 2}) == pytest.approx((1 + 0 + 1 + 0.5) / 4)
    assert [m for m, _ in ranking(made)] == ["B", "A", "C"]
    groups = {(g["group"]["controller"], g["group"]["plant.disturbance_case"]): g for g in made["tails"]["groups"]}
    assert groups[("C", 3)]["failures"] == {"stopped": 1, "diverged": 1, "saturated": 0}
    assert groups[("C", 3)]["metrics"]["iae_theta_window"]["failure_rate"]["value"] == pytest.approx(0.2)
    assert groups[("A", 2)]["metrics"]["iae_psi_window"]["median"]["value"] == pytest.approx(2.0)
    assert made["ran_with"]["A"] == {"controller": "pid", "options": {"omega_theta_rad_s": 3.5}, "estimator": "kalman"}
    assert made["ran_with"]["B"] == {"controller": "lqr", "options": {}, "estimator": "kalman"}
    table, verdict = render_table(made), render_verdict(made)
    assert table.index("| B | case 2 |") < table.index("| A | case 2 |") < table.index("| C | case 2 |")
    assert "| A | 0/20 = 0 [0, 0.168] | — |" in table  # A never beats B on all four metrics at once
    assert "1. B — 0.75\n2. A — 0.618\n3. C — 0.132" in verdict
    assert "C 2 of 20" in verdict  # its failed runs
    assert "| C | — | not tuned: the controller's defaults" in table  # no planned run of C
    assert "Tuning budget: not recorded." in verdict
    budget = {"trials": 3, "plants": 2, "runs": 6}
    tuned = {
        "budget": budget,
        "trials_complete": 3,
        "objective": "",
        "best_trial": 2,
        "best_value": 0.5,
        "params": {"omega": 9.9},
        "options": {},
        "edge_warnings": ["omega = 9.9 lies within 2% of the upper edge"],
    }
    verdict = render_verdict({**made, "tuned": {"A": tuned, "B": {**tuned, "edge_warnings": []}}})  # fmt: skip
    assert "3 trials × 2 validation plants = 6 runs (the same for every tuned method" in verdict
    assert "range's edge (the tuning report's warning): A: omega = 9.9." in verdict
    unequal = {"A": tuned, "B": {**tuned, "budget": {**budget, "trials": 4}}}
    assert "NOT the same for every method" in render_verdict({**made, "tuned": unequal})


def test_committed_results_have_every_method_tuned_with_the_same_budget():
    results = json.loads(RESULTS.read_text(encoding="utf-8"))
    assert results["methods"] == [*TUNED, TABLE1_LABEL]
    assert results["runs"]["finished"] == results["runs"]["planned"] == 1200
    groups = results["tails"]["groups"]
    assert len(groups) == 6 * 4 and all(g["n"] == 50 for g in groups)
    budgets = [results["tuned"][m]["budget"] for m in TUNED]
    assert all(b == budgets[0] for b in budgets) and budgets[0]["trials"] * budgets[0]["plants"] == budgets[0]["runs"]
    assert all(results["tuned"][m]["trials_complete"] >= budgets[0]["trials"] for m in TUNED)
    assert TABLE1_LABEL not in results["tuned"]
    for m in TUNED:  # what the study ran is the published fragment
        fragment = yaml.safe_load((REPO / "sweeps" / "tuned" / f"{m}.yaml").read_text(encoding="utf-8"))
        assert results["ran_with"][m]["controller"] == fragment["controller"]["name"]
        assert results["ran_with"][m]["options"] == pytest.approx(fragment["controller"].get("options") or {})
    pooled = {(e["a"], e["b"], e["metric"]): e for e in results["wins"] if e["condition"] == "pooled"}
    for (a, b, metric), e in pooled.items():  # strict wins: A's and B's wins on a pair never overlap
        assert e["wins"] + pooled[(b, a, metric)]["wins"] <= e["pairs"] == pooled[(b, a, metric)]["pairs"]


def test_the_generated_blocks_are_what_the_committed_results_render():
    results = json.loads(RESULTS.read_text(encoding="utf-8"))
    found = blocks(results, REPO / STUDIES_PAGE, REPO / README_PAGE)
    assert [(p.name, n) for p, n, _ in found] == [
        ("studies.md", "controllers_tuned"),
        ("README.md", "controllers_tuned:verdict"),
    ]
    for page, name, block in found:
        assert read_block(page.read_text(encoding="utf-8"), name) == block.strip(), f"{page}: block {name}"
    assert "GPI, Table 1 gains" in found[1][2]
