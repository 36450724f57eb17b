"""Statistics of a results table (heli_sweep.stats) on synthetic tables with known answers; Clopper–Pearson
against tabulated values of R's stats::binom.test and Hmisc::binconf (exact method)."""

from __future__ import annotations

import math

import numpy as np
import pytest

from heli_sweep import stats


@pytest.mark.parametrize(
    ("k", "n", "alpha", "lower", "upper"),
    [
        (9, 24, 0.05, 0.1879929, 0.5940636),  # R: binom.test(9, 24, 1/6)
        (12, 50, 0.10, 0.1447182, 0.3596557),  # R: binom.test(12, 50, conf.level = 0.90)
        (12, 50, 0.05, 0.130610, 0.381691),  # Hmisc: binconf(12, 50, method = "exact")
        (1, 1497, 0.10, 3.426347e-05, 3.164954e-03),  # R: binom.test(1, 1497, 0.0033, conf.level = 0.9)
    ],
)
def test_clopper_pearson_matches_the_tables(k, n, alpha, lower, upper):
    lo, hi = stats.clopper_pearson(k, n, alpha)
    assert lo == pytest.approx(lower, rel=2e-6) and hi == pytest.approx(upper, rel=2e-6)


def test_clopper_pearson_closed_forms_and_edges():
    for n in (1, 10, 100, 1000):
        assert stats.clopper_pearson(0, n) == (0.0, pytest.approx(1.0 - 0.025 ** (1.0 / n), rel=1e-9))
        assert stats.clopper_pearson(n, n) == (pytest.approx(0.025 ** (1.0 / n), rel=1e-9), 1.0)
    assert all(math.isnan(v) for v in stats.clopper_pearson(0, 0))
    with pytest.raises(ValueError):
        stats.clopper_pearson(5, 4)
    lo, hi = stats.clopper_pearson(50, 100)
    assert lo == pytest.approx(1.0 - hi, abs=1e-12)  # symmetric at k = n/2


def _rows():
    """Two methods, 10 seeds, two conditions; A beats B on seeds 0..6 of case 2 and on every seed of case 3."""
    rows = []
    for case in (2, 3):
        for seed in range(10):
            pair = f"{case}-{seed}"
            a = 1.0 + seed
            b = a + (1.0 if (case == 3 or seed < 7) else -0.5)
            rows.append(
                {
                    "run_id": f"a{pair}",
                    "pair_id": pair,
                    "method": "A",
                    "case": case,
                    "status": "ok",
                    "iae": a,
                    "mse": a * 0.1,
                    "x": 0.7 + 0.1 * (seed % 2),
                }
            )
            rows.append(
                {
                    "run_id": f"b{pair}",
                    "pair_id": pair,
                    "method": "B",
                    "case": case,
                    "status": "ok",
                    "iae": b,
                    "mse": b * 0.1,
                    "x": 0.7 + 0.1 * (seed % 2),
                }
            )
    rows.append({"run_id": "failed", "pair_id": "2-99", "method": "A", "case": 2, "status": "failed", "iae": None})
    rows.append(
        {
            "run_id": "failed-b",
            "pair_id": "2-99",
            "method": "B",
            "case": 2,
            "status": "ok",
            "iae": 5.0,
            "mse": 0.5,
            "x": 0.7,
        }
    )
    return rows


def test_summaries_know_their_answers():
    groups = {g.key: g for g in stats.summarize(_rows(), ["method", "case"], ["iae"])}
    a2 = groups[("A", 2)]
    assert (a2.n, a2.failed) == (11, 1)
    values = np.arange(1.0, 11.0)
    q = a2.metrics["iae"]
    assert q["median"] == pytest.approx(5.5) and q["worst"] == 10.0 and q["mean"] == pytest.approx(5.5)
    assert q["p5"] == pytest.approx(np.percentile(values, 5)) and q["p95"] == pytest.approx(np.percentile(values, 95))
    assert q["p5"] == pytest.approx(1.45) and q["p95"] == pytest.approx(9.55)  # type-7 quantiles of 1..10


def test_paired_comparison_counts_pairs_and_intervals():
    res = {
        (r.key, r.metric): r
        for r in stats.paired_comparison(_rows(), "A", "B", ["iae", "mse"], by=["case"], all_metrics="both")
    }
    case2 = res[((2,), "iae")]
    assert (case2.wins, case2.pairs, case2.incomplete) == (7, 10, 1)
    assert case2.interval == pytest.approx(stats.clopper_pearson(7, 10))
    assert res[((3,), "iae")].wins == 10 and res[((3,), "both")].wins == 10
    pooled = stats.paired_comparison(_rows(), "A", "B", ["iae"])[0]
    assert (pooled.wins, pooled.pairs) == (17, 20) and pooled.probability == pytest.approx(0.85)


def test_curve_per_axis_value():
    c = stats.curve(_rows(), "x", "iae", by=["method"])
    a = c[("A",)]
    assert [p.x for p in a] == [0.7, 0.8]
    assert a[0].n == 10 and a[0].median == pytest.approx(np.median([1, 3, 5, 7, 9] * 2))


def test_tail_statistics_know_their_answers():
    values = [float(v) for v in range(1, 101)]
    t = stats.tail_statistics(values, failures=3)
    assert t["n"] == 100
    assert t["median"]["value"] == pytest.approx(50.5) and t["p95"]["value"] == pytest.approx(95.05)
    assert t["cvar"]["value"] == pytest.approx(95.5)  # the mean of the 10 largest
    for name in ("median", "p95", "cvar"):
        lo, hi = t[name]["ci95"]
        assert lo <= t[name]["value"] <= hi and lo < hi
    assert t["failure_rate"]["value"] == 0.03
    assert t["failure_rate"]["ci95"] == pytest.approx(list(stats.clopper_pearson(3, 100)))
    assert stats.tail_statistics(values, failures=3) == t  # seeded: the same rows, the same intervals
    assert stats.cvar([1.0, 2.0, 3.0, 4.0], 0.5) == 3.5 and stats.cvar([1.0, 2.0, 3.0], 0.1) == 3.0
    assert stats.cvar_count(50, 0.1) == 5 and stats.cvar_count(7, 0.1) == 1


def test_a_run_that_did_not_finish_weighs_in_the_tails_as_infinity():
    values = [float(v) for v in range(1, 91)] + [math.inf] * 10  # 10 % did not finish
    t = stats.tail_statistics(values, failures=10)
    assert math.isfinite(t["median"]["value"]) and t["median"]["value"] == pytest.approx(50.5)
    assert t["p95"]["value"] == math.inf and t["cvar"]["value"] == math.inf
    assert all(not math.isnan(v) for name in ("median", "p95", "cvar") for v in t[name]["ci95"])
    assert t["failure_rate"]["value"] == 0.1


def test_the_report_tails_count_stopped_diverged_and_saturated_runs():
    from heli_sweep.report_markdown import tails_markdown
    from heli_sweep.report_numbers import analyse_tails, failure_kind
    from heli_sweep.report_settings import TailsSpec

    tails = vars(TailsSpec())
    ok = {"status": "ok", "iae_theta_window": 1.0, "iae_psi_window": 1.0, "maxabs_e_theta_window": 0.1,
          "maxabs_e_psi_window": 0.1, "u_theta_sat_fraction": 0.0, "u_psi_sat_fraction": 0.0,
          "method": "a"}  # fmt: skip
    rows = [dict(ok, iae_theta_window=float(i)) for i in range(1, 18)]
    rows.append(dict(ok, maxabs_e_theta_window=1.5))
    rows.append(dict(ok, u_psi_sat_fraction=0.6))
    rows.append({"status": "failed", "method": "a", "run_id": "r-stopped"})
    assert [failure_kind(r, tails) for r in rows[-3:]] == ["diverged", "saturated", "stopped"]
    out = analyse_tails(rows, ["method"], tails)
    (group,) = out["groups"]
    assert group["n"] == 20 and group["failures"] == {"stopped": 1, "diverged": 1, "saturated": 1}
    iae = group["metrics"]["iae_theta_window"]
    assert iae["failure_rate"]["value"] == pytest.approx(3 / 20) and iae["cvar"]["value"] == math.inf
    text = "\n".join(tails_markdown(out))
    assert "## Tails and failures" in text and "| a | 20 | 0.15 [" in text and "(1 / 1 / 1)" in text and "∞" in text
    # from a sweep file's report section (tails: true) through the report's numbers and Markdown
    from pathlib import Path

    from heli_sweep.report_markdown import markdown
    from heli_sweep.report_numbers import analyse
    from heli_sweep.report_settings import analysis_settings

    settings = analysis_settings(rows, {"report": {"tails": True, "metrics": ["iae_theta_window"]}})
    numbers = analyse(rows, settings)
    assert numbers["tails"]["groups"][0]["failures"] == group["failures"]
    assert "## Tails and failures" in markdown(numbers, rows, {"name": "t"}, len(rows), Path("d"), [])
