"""Sweep files (heli_sweep.spec): every mistake is one line naming the file and the field (or the point), the
expansion is the product of the axes × random samples × repeats, run ids are stable hashes of the resolved
scenarios, seeds are shared across axes, pairs differ only in the control method."""

from __future__ import annotations

from pathlib import Path

import pytest
import yaml

from heli_common.params import B_PSI_NMS_RAD, B_THETA_NMS_RAD
from heli_sweep.spec import SweepError, derive_seed, expand, load_sweep, parse_sweep, run_id_of

ROOT = Path(__file__).resolve().parents[1]
BASE = str(ROOT / "bringup" / "scenarios" / "case2_feedforward_cnn.yaml")
METHOD = {
    "cnn": {"controller.name": "feedforward_estimates", "estimator": "cnn"},
    "integral_reconstructor": {"controller.name": "integral_reconstructor", "estimator": None},
}


def doc(**extra):
    return {"name": "t", "base": BASE, "set": {"duration_s": 1.0}} | extra


def test_expansion_labels_seeds_and_ids():
    spec = parse_sweep(
        doc(
            grid={"plant.disturbance_case": [2, 3], "method": METHOD, "friction_scale": {"range": [0.7, 1.3, 0.3]}},
            repeats=3,
            seed=4,
        )
    )
    points = expand(spec)
    assert len(points) == 2 * 2 * 3 * 3
    assert len({p.run_id for p in points}) == len(points)
    assert {p.labels["friction_scale"] for p in points} == {0.7, 1.0, 1.3}
    p = next(p for p in points if p.labels["friction_scale"] == 1.3)
    assert p.parsed.config.plant.params.b_theta_nms_rad == pytest.approx(1.3 * B_THETA_NMS_RAD)
    assert p.parsed.config.plant.params.b_psi_nms_rad == pytest.approx(1.3 * B_PSI_NMS_RAD)
    assert {p.seed for p in points} == {derive_seed(4, r) for r in range(3)}
    ir = next(q for q in points if q.labels["method"] == "integral_reconstructor")
    assert ir.parsed.config.estimator is None and ir.parsed.config.controller.scheme == "integral_reconstructor"
    # A pair: the same scenario and seed but for the method.
    pairs = {}
    for q in points:
        pairs.setdefault(q.pair_id, set()).add(q.labels["method"])
    assert len(pairs) == len(points) // 2 and all(v == {"cnn", "integral_reconstructor"} for v in pairs.values())
    # Stable: the same file gives the same ids; the id is the hash of the resolved scenario.
    again = expand(
        parse_sweep(
            doc(
                grid={"plant.disturbance_case": [2, 3], "method": METHOD, "friction_scale": {"range": [0.7, 1.3, 0.3]}},
                repeats=3,
                seed=4,
            )
        )
    )
    assert [q.run_id for q in again] == [q.run_id for q in points]
    assert run_id_of({k: v for k, v in points[0].scenario.items() if k != "name"}) == points[0].run_id


def test_random_axes_are_seeded():
    d = doc(
        random={
            "samples": 5,
            "seed": 9,
            "axes": {"plant.theta0_rad": {"uniform": [0.8, 1.0]}, "sensors.preset": {"choice": ["exact", "realistic"]}},
        }
    )
    a, b = expand(parse_sweep(d)), expand(parse_sweep(d))
    assert [p.labels for p in a] == [p.labels for p in b]
    assert all(0.8 <= p.labels["plant.theta0_rad"] <= 1.0 for p in a)
    assert a[0].parsed.config.plant.config.theta0_rad == a[0].labels["plant.theta0_rad"]
    other = expand(parse_sweep(d | {"random": d["random"] | {"seed": 10}}))
    assert [p.labels for p in other] != [p.labels for p in a]


def test_keep_selectors():
    spec = parse_sweep(
        doc(grid={"method": METHOD}, repeats=3, keep={"trajectories": 2, "bags": {"where": {"method": "cnn"}}})
    )
    points = expand(spec)
    assert spec.keep_trajectories.pick(points) == {points[0].run_id, points[1].run_id}
    assert spec.keep_bags.pick(points) == {p.run_id for p in points if p.labels["method"] == "cnn"}


@pytest.mark.parametrize(
    ("patch", "message"),
    [
        ({"name": None}, "field 'name' is required"),
        ({"bogus": 1}, "unknown field(s) ['bogus']"),
        ({"base": "no/such/file.yaml"}, "field 'base': cannot read scenario"),
        ({"base": 3}, "field 'base' is required"),
        ({"grid": {"plant.disturbance_case": []}}, "field 'grid.plant.disturbance_case' is an empty list"),
        (
            {"grid": {"friction_scale": {"range": [1.3, 0.7, 0.1]}}},
            "field 'grid.friction_scale.range' needs start <= stop",
        ),
        ({"grid": {"friction_scale": {"linspace": [0.7, 1.3]}}}, "field 'grid.friction_scale.linspace' must be a list"),
        ({"grid": {"friction_scale": [-1.0]}}, "field 'grid.friction_scale[0]' must be a number >= 0"),
        ({"grid": {"method": {"cnn": 3}}}, "field 'grid.method.cnn' must be a mapping of scenario overrides"),
        ({"grid": {"seed": [1, 2]}}, "'seed' cannot be an axis"),
        ({"grid": {"bad name": [1]}}, "axis name 'bad name'"),
        (
            {"random": {"axes": {"plant.theta0_rad": {"gauss": [0, 1]}}}},
            "field 'random.axes.plant.theta0_rad' must be one of",
        ),
        ({"random": {"axes": {"plant.theta0_rad": {"uniform": [1.0, 0.5]}}}}, "needs low <= high"),
        ({"random": {"samples": 0, "axes": {"plant.theta0_rad": {"uniform": [0, 1]}}}}, "field 'random.samples' = 0"),
        ({"random": {"axes": {}}}, "field 'random.axes' is empty"),
        ({"repeats": 0}, "field 'repeats' = 0"),
        ({"repeats": 2, "seeds": [1, 2]}, "not both"),
        ({"seeds": [1, "x"]}, "field 'seeds[1]' must be an integer"),
        ({"keep": {"bag": 1}}, "unknown field(s) ['keep.bag']"),
        ({"keep": {"trajectories": "some"}}, "field 'keep.trajectories' must be none, all"),
        ({"metrics": {"window_start": 1}}, "unknown field(s) ['metrics.window_start']"),
        ({"metrics": {"window_start_s": float("nan")}}, "field 'metrics.window_start_s' must be a finite number"),
        ({"report": {"compare": {"a": "cnn"}}}, "field 'report.compare' must be {a: METHOD, b: METHOD}"),
        ({"backend": "gpu"}, "field 'backend' must be one of"),
        ({"engine": {"exact": True}}, "unknown field(s) ['engine.exact']"),
        ({"engine": {"exact_learned": 1}}, "field 'engine.exact_learned' must be true or false"),
    ],
)
def test_bad_sweep_files_name_the_field(tmp_path, patch, message):
    d = {k: v for k, v in (doc() | patch).items() if v is not None}
    path = tmp_path / "s.yaml"
    path.write_text(yaml.safe_dump(d), encoding="utf-8")
    with pytest.raises(SweepError) as err:
        expand(load_sweep(path))
    text = str(err.value)
    assert text.startswith(f"sweep {path}") and message in text, text
    assert "\n" not in text


def test_an_invalid_point_names_the_point_and_the_scenario_field():
    spec = parse_sweep(doc(grid={"plant.disturbance_case": [2, 4]}))
    with pytest.raises(
        SweepError,
        match=r"point 1 \(plant.disturbance_case=4, repeat 0\).*"
        r"field 'plant.disturbance_case' = 4 is above its maximum 3",
    ):
        expand(spec)


def test_not_yaml_and_not_found(tmp_path):
    bad = tmp_path / "bad.yaml"
    bad.write_text("name: [unclosed\n", encoding="utf-8")
    with pytest.raises(SweepError, match="not valid YAML"):
        load_sweep(bad)
    with pytest.raises(SweepError, match="cannot read"):
        load_sweep(tmp_path / "none.yaml")


def test_the_shipped_sweeps_are_valid():
    # not sweep files: the tune files and their plants (tests/test_tune_files.py), and the study of the tuned
    # methods, which includes the fragments `make tune` publishes (tested there with fragments of its own)
    others = {"validation_plants.yaml", "controllers_tuned.yaml"}
    files = [
        p for p in sorted((ROOT / "sweeps").glob("*.yaml")) if not p.name.startswith("tune_") and p.name not in others
    ]
    assert files
    for path in files:
        spec = load_sweep(path)
        assert expand(spec, validate=False)
        assert spec.name
