"""Bags without truth (issue 25, docs/decisions.md#bags-without-truth): every reader — ``heli-sil report``,
``heli-sil bag info``, the Python API's ``Run.metrics()``, a graph sweep's metrics and report, the compare study
— on a bag with no ``/heli/plant_truth``.

One in-process run (case 2, the CNN scheme, realistic encoders, Kalman and backward-difference shadows) is
written twice: with every topic, and as a rig records it (measurement, command, estimate, tracking; no truth).
The tracking metrics of the two must be equal exactly; the estimators' errors of the truthless bag are against
the offline reference (RTS) and labelled so. Their tolerance is the triangle inequality of the RMSE over the
same samples: |RMSE(est − ref) − RMSE(est − truth)| ≤ RMSE(ref − truth), the reference's own error, which is
measured here (about 0.006 / 0.003 rad/s for θ̇ / ψ̇ with these encoders, held to 0.01 / 0.005); an estimator
whose error is large against it (the CNN, the backward difference) is within 20 % of its error vs truth.
No ROS graph.
"""

from __future__ import annotations

import dataclasses
import math
from pathlib import Path

import numpy as np
import pytest

from heli_analysis.compare import compute_compare
from heli_analysis.compare_report import write_report as write_compare_report
from heli_analysis.compare_runs import entry_from_record
from heli_analysis.report import ReportOptions, build_report
from heli_analysis.run_metrics import compute_run_metrics, estimate_results, estimate_sources
from heli_analysis.runs import load_run
from heli_bringup.record_bag import write_record_bag
from heli_common import topics
from heli_common.record import RunRecord
from heli_common.signals import AXES
from heli_sil import api
from heli_sim.batched_metrics import MetricOptions
from heli_sim.velocity_reference import NONE, OFFLINE_REFERENCE, TRUTH, reference_label, velocity_reference

DURATION_S = 12.0
WINDOW_S = 5.0  # the tracking window of these short runs (45 s by default)
OPTIONS = MetricOptions(window_start_s=WINDOW_S)
LABEL = "offline reference (RTS)"
# The reference's own error measured on this run (realistic encoders): 0.0063 / 0.0026 rad/s; held to
REFERENCE_BOUND_RAD_S = {"theta": 0.01, "psi": 0.005}


def rig_topics(record: RunRecord) -> list[str]:
    """What a rig running heli-sil's estimators records: every topic of the run but the plant truth."""
    return [t for t in record.tables() if t != topics.PLANT_TRUTH]


OVERRIDES = {
    "duration_s": DURATION_S,
    "sensors": {"preset": "realistic"},
    "shadow_estimators": ["kalman", "backward_difference"],
}


@pytest.fixture(scope="module")
def bags(tmp_path_factory) -> dict[str, object]:
    """The run, its bag with truth and its bag without."""
    root = tmp_path_factory.mktemp("truthless")
    run = api.run_inprocess("case2_feedforward_cnn", overrides=OVERRIDES)
    record = run.record()
    scenario = run.scenario.mapping()
    with_truth = write_record_bag(record, root / "with_truth" / "bag", scenario=scenario)
    without = write_record_bag(record, root / "rig" / "bag", rig_topics(record), scenario=scenario)
    return {"run": run, "record": record, "with_truth": with_truth, "without": without, "root": root}


def _kept(t: np.ndarray) -> np.ndarray:
    return t >= t[0] + OPTIONS.velocity_warmup_s


def _same_tracking(a, b) -> None:
    for axis in AXES:
        for part in ("whole", "window"):
            x, y = getattr(a, part)[axis], getattr(b, part)[axis]
            assert (x.ie_rad_s, x.iae_rad_s, x.mse_rad2) == (y.ie_rad_s, y.iae_rad_s, y.mse_rad2), (axis, part)
        assert a.pwm[axis] == b.pwm[axis]


def test_the_rig_bag_has_no_truth_and_the_reference_names_its_model(bags):
    rig = load_run(bags["without"])
    assert rig.truth is None and rig.estimate is not None and rig.tracking is not None
    ref = velocity_reference(rig)
    assert ref.kind == OFFLINE_REFERENCE and ref.label == LABEL == reference_label()
    assert ref.versus == f"vs {LABEL}"
    assert "nominal model table4" in ref.note and "sensors realistic" in ref.note
    assert ref.table is not None and len(ref.table) == rig.steps.size
    full = load_run(bags["with_truth"])
    assert velocity_reference(full).kind == TRUTH
    t = rig.t_s
    for axis in AXES:
        err = ref.table[f"{axis}_dot_rad_s"] - full.truth[f"{axis}_dot_rad_s"]
        rmse = math.sqrt(float(np.nanmean(err[_kept(t)] ** 2)))
        assert 0.0 < rmse < REFERENCE_BOUND_RAD_S[axis], (axis, rmse)


def test_report_metrics_tracking_equal_and_estimator_errors_within_the_reference_error(bags):
    full, rig = load_run(bags["with_truth"]), load_run(bags["without"])
    m_full, m_rig = compute_run_metrics(full, OPTIONS), compute_run_metrics(rig, OPTIONS)
    _same_tracking(m_full, m_rig)
    assert m_full.against_truth and not m_rig.against_truth
    assert m_rig.against is not None and m_rig.against.label == LABEL
    assert set(m_rig.velocity) == set(m_full.velocity) == set(estimate_sources(full))
    assert len(m_rig.velocity) == 3
    ref = m_rig.against.table
    assert ref is not None
    for source, per_axis in m_rig.velocity.items():
        name, table = estimate_sources(rig)[source]
        for axis, v in per_axis.items():
            truth_rmse = m_full.velocity[source][axis].stats.rmse_rad_s
            err = np.asarray(table[f"{axis}_dot_rad_s"]) - np.asarray(full.truth[f"{axis}_dot_rad_s"])
            ref_err = np.asarray(ref[f"{axis}_dot_rad_s"]) - np.asarray(full.truth[f"{axis}_dot_rad_s"])
            keep = _kept(rig.t_s) & np.isfinite(err) & np.isfinite(ref_err)
            own = math.sqrt(float(np.mean(ref_err[keep] ** 2)))
            assert abs(v.stats.rmse_rad_s - truth_rmse) <= own + 1e-12, (source, axis)
            if truth_rmse > 5.0 * own:  # an error well above the reference's: within 20 %
                assert abs(v.stats.rmse_rad_s - truth_rmse) <= 0.2 * truth_rmse, (source, axis)
            assert v.friction is not None and m_full.velocity[source][axis].friction is not None
    # with truth, the result is the one against truth, as before
    direct = estimate_results(full.t_s, full.estimate, full.truth, OPTIONS)
    assert m_full.velocity[next(iter(m_full.velocity))]["theta"] == direct["theta"]


def test_the_report_of_a_truthless_bag_labels_every_estimator_table_and_figure(bags, tmp_path):
    opts = ReportOptions(window_start_s=WINDOW_S)
    truthless = build_report([bags["without"]], tmp_path / "rig", opts)
    full = build_report([bags["with_truth"]], tmp_path / "full", opts)
    _same_tracking(full.run_metrics[0], truthless.run_metrics[0])
    text = truthless.markdown_path.read_text(encoding="utf-8")
    assert f"## Velocity estimates vs {LABEL} (cf. Fig. 7)" in text
    assert f"warm-up), vs {LABEL}" in text
    assert "| Run | Source | Against | Axis |" in text
    assert text.count(f"| {LABEL} | θ̇ |") == 3 and text.count(f"| {LABEL} | ψ̇ |") == 3
    assert f"estimate (cnn) (vs {LABEL})" in text  # the convergence table
    assert "no /heli/plant_truth; velocity and friction errors are against the offline reference (RTS)" in text
    assert "vs truth" not in text
    names = {p.name for p in truthless.figure_paths}
    assert {"fig7_velocity.png", "velocity_case2.png"} <= names
    results = truthless.results_path.read_text(encoding="utf-8") if truthless.results_path else ""
    assert f'"against": "{LABEL}"' in results
    # the with-truth report: as before, no word of a reference
    full_text = full.markdown_path.read_text(encoding="utf-8")
    assert "## Velocity estimates vs truth (cf. Fig. 7)" in full_text
    assert "offline reference" not in full_text and "| Against |" not in full_text
    assert '"against"' not in (full.results_path.read_text(encoding="utf-8") if full.results_path else "")


def test_the_figure_legends_name_the_reference(bags, tmp_path):
    from heli_analysis import figures

    seen: list[str] = []
    original = figures._save

    def spy(fig, path):
        seen.extend(t.get_text() for ax in fig.axes if ax.get_legend() for t in ax.get_legend().get_texts())
        seen.extend(t.get_text() for t in fig.texts)
        seen.extend(ax.get_title() for ax in fig.axes)
        return original(fig, path)

    figures._save = spy
    try:
        metrics = [compute_run_metrics(load_run(bags["without"]), OPTIONS)]
        figures.make_figures(metrics, tmp_path, OPTIONS)
    finally:
        figures._save = original
    assert LABEL in seen and "true" not in seen
    assert f"Velocity estimates vs {LABEL} (cf. Fig. 7)" in seen


def test_bag_info_says_there_is_no_truth(bags, capsys):
    from heli_bringup import bag_info

    assert bag_info.main([str(bags["without"])]) == 0
    out = capsys.readouterr().out
    assert f"Plant truth:       none ({topics.PLANT_TRUTH} not recorded)" in out
    assert f"against the {LABEL} of {topics.MEASUREMENT}" in out
    assert bag_info.main([str(bags["with_truth"])]) == 0
    assert "Plant truth:" not in capsys.readouterr().out


def test_run_metrics_of_the_public_api_on_a_truthless_bag(bags):
    run = bags["run"]
    graph_like = api.Run(run.scenario, 0, bag_path=bags["without"])
    m = graph_like.metrics(OPTIONS)
    assert m.against is not None and m.against.label == LABEL and m.velocity
    with_truth = api.Run(run.scenario, 0, bag_path=bags["with_truth"]).metrics(OPTIONS)
    _same_tracking(with_truth, m)
    assert with_truth.against_truth
    # the run's own nominal model and sensors, or those its bag's scenario.yaml records: the same reference
    from_bag = compute_run_metrics(load_run(bags["without"]), OPTIONS)
    assert from_bag.velocity == m.velocity


def test_a_graph_sweep_reads_a_truthless_bag_and_its_report_says_so(bags, tmp_path):
    from heli_sim.scenario_run import run_inprocess
    from heli_sweep.directory import make_row, write_plan
    from heli_sweep.graph_tasks import _graph_metrics
    from heli_sweep.report import write_report
    from heli_sweep.spec import expand, parse_sweep
    from heli_sweep.table import ResultsTable
    from heli_sweep.tasks import parse_point

    root = Path(__file__).resolve().parents[1]
    spec = parse_sweep(
        {
            "name": "rig",
            "base": str(root / "bringup" / "scenarios" / "case2_feedforward_cnn.yaml"),
            "set": {"duration_s": DURATION_S, "sensors": {"preset": "realistic"}},
            "grid": {"method": {"cnn": {"estimator": "cnn"}}},
            "repeats": 2,
            "seed": 3,
            "backend": "graph",
        },
        where="rig.yaml",
    )
    points = expand(spec)
    payload = {"metrics": {"window_start_s": WINDOW_S}}
    rows, results = [], []
    for i, point in enumerate(points):
        record = run_inprocess(parse_point(point.scenario).config, point.scenario)
        topics_ = rig_topics(record) if i == 0 else None  # the first run a rig's bag, the second with truth
        bag = write_record_bag(record, tmp_path / f"bag{i}", topics_, scenario=point.scenario)
        result = _graph_metrics({"scenario": point.scenario}, bag, payload)
        if i == 0:
            full = _graph_metrics(
                {"scenario": point.scenario},
                write_record_bag(record, tmp_path / "full0", scenario=point.scenario),
                payload,
            )
            tracking = [k for k in full["metrics"] if k.startswith(("ie_", "iae_", "mse_", "u_"))]
            assert tracking and all(
                result["metrics"][k] == full["metrics"][k]
                or (math.isnan(result["metrics"][k]) and math.isnan(full["metrics"][k]))
                for k in tracking
            )
            for axis in AXES:
                a, b = result["metrics"][f"vel_rmse_{axis}"], full["metrics"][f"vel_rmse_{axis}"]
                assert math.isfinite(a) and abs(a - b) <= REFERENCE_BOUND_RAD_S[axis], (axis, a, b)
            assert result["velocity_against"] == f"vs {LABEL}" and "velocity_against" not in full
        results.append(result)
        rows.append(make_row(spec, point, result | {"wall_s": 1.0}, "graph"))
    out = tmp_path / "sweep"
    write_plan(out, spec, points, "graph")
    ResultsTable(out).append(rows)
    text = write_report(out).read_text(encoding="utf-8")
    assert f"velocity RMSE θ̇ [rad/s] vs {LABEL} / vs truth median" in text
    assert "1 run(s) had no /heli/plant_truth in their bags" in text


def test_the_compare_study_labels_cells_against_the_reference(bags, tmp_path):
    record: RunRecord = bags["record"]
    rig = dataclasses.replace(record, truth=None)
    full_results = compute_compare([entry_from_record("c2_full", record)])
    rig_results = compute_compare([entry_from_record("c2_rig", rig)])
    assert full_results.references == [] and rig_results.references == [LABEL]
    assert set(rig_results.velocity) == set(full_results.velocity)
    for key, cell in rig_results.velocity.items():
        assert cell.against == LABEL and full_results.velocity[key].against_truth
        for axis in AXES:
            assert abs(cell.rmse(axis) - full_results.velocity[key].rmse(axis)) <= REFERENCE_BOUND_RAD_S[axis]
    for key, cell in rig_results.loop.items():
        assert cell.window == full_results.loop[key].window
    report = write_compare_report(rig_results, tmp_path / "cmp", figures=False)
    text = report.markdown_path.read_text(encoding="utf-8")
    assert f"‡ marks a number against the {LABEL} instead of plant truth" in text and " ‡ |" in text
    full_text = write_compare_report(full_results, tmp_path / "cmp_full", figures=False).markdown_path.read_text(
        encoding="utf-8"
    )
    assert "‡" not in full_text


def test_no_reference_is_said_never_silent(bags):
    """A truthless record whose reference cannot be computed (its measurement lacks the applied PWM): no
    velocity errors, and the reason in one line, in the report's notes."""
    from heli_analysis import tables

    rig = load_run(bags["without"])
    cols = {k: v for k, v in rig.measurement.items() if k != "u_theta_pwm"}
    broken = dataclasses.replace(rig, measurement=type(rig.measurement)(cols))
    m = compute_run_metrics(broken, OPTIONS)
    assert m.velocity == {} and m.against is not None and m.against.kind == NONE
    assert "u_theta_pwm" in m.against.note
    (line,) = tables.reference_notes([m], [])
    assert line.startswith(f"- run {rig.name}: no /heli/plant_truth and no {LABEL}: ") and "u_theta_pwm" in line
