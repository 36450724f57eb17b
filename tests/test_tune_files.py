"""The shipped tune files (``sweeps/tune_*.yaml``) and the study they feed (``sweeps/controllers_tuned.yaml``):
one per built-in method, all with the same validation plants, objective, budget and sampler; the plants none of
the study's; the study includes each method's published fragment, pairs every method by plant, and keeps the
paper's Table 1 gains as a row; the make targets exist."""

from __future__ import annotations

import shutil
from collections import Counter
from pathlib import Path

import pytest
import yaml

from heli_sweep.spec import expand, load_sweep
from heli_sweep.tune_spec import load_tune

ROOT = Path(__file__).resolve().parents[1]
SWEEPS = ROOT / "sweeps"
METHODS = {
    "ff_gpi_cnn": ("feedforward_estimates", "cnn"),
    "ff_gpi_kalman": ("feedforward_estimates", "kalman"),
    "gpi_reconstructor": ("integral_reconstructor", None),
    "pid_kalman": ("pid", "kalman"),
    "lqr_kalman": ("lqr", "kalman"),
}


@pytest.fixture(scope="module")
def specs():
    return {m: load_tune(SWEEPS / f"tune_{m}.yaml") for m in METHODS}


def test_one_tune_file_per_method_with_the_same_plants_objective_budget_and_sampler(specs):
    assert {p.name for p in SWEEPS.glob("tune_*.yaml")} == {f"tune_{m}.yaml" for m in METHODS}
    for method, spec in specs.items():
        assert spec.name == method and (spec.controller, spec.estimator) == METHODS[method]
    first = specs["pid_kalman"]
    plants = [p.scenario for p in first.points(first.method(first.defaults()))]
    assert len(plants) == 24
    for spec in specs.values():
        assert (spec.trials, spec.parallel, spec.sampler_seed, spec.startup_trials) == (200, 8, 26, 16)
        assert spec.objective == first.objective and spec.objective.reference is not None
        mine = spec.points(spec.method(spec.defaults()))
        strip = ("name", "controller", "estimator", "shadow_estimators")
        assert [{k: v for k, v in p.scenario.items() if k not in strip} for p in mine] == [
            {k: v for k, v in s.items() if k not in strip} for s in plants
        ]
    gpi = [s for s in specs.values() if s.parametrisation is not None]
    assert {s.name for s in gpi} == {"ff_gpi_cnn", "ff_gpi_kalman", "gpi_reconstructor"}
    assert all(len(s.tunables) == 8 for s in gpi)


def _plant_keys(points) -> set[tuple]:
    return {
        (
            p.parsed.config.plant_parameters["disturbance_seed"],
            round(p.parsed.config.plant.params.b_theta_nms_rad, 12),
        )
        for p in points
    }


def test_the_study_includes_the_tuned_fragments_and_never_uses_a_validation_plant(specs, tmp_path):
    # the study as it runs after `make tune`: its file beside the fragments tune publishes
    (tmp_path / "sweeps" / "tuned").mkdir(parents=True)
    shutil.copy(SWEEPS / "controllers_tuned.yaml", tmp_path / "sweeps")
    (tmp_path / "bringup").symlink_to(ROOT / "bringup")
    for method, spec in specs.items():
        fragment = {"controller": {"name": spec.controller, "options": spec.options_of(spec.defaults())},
                    "estimator": spec.estimator}  # fmt: skip
        (tmp_path / "sweeps" / "tuned" / f"{method}.yaml").write_text(yaml.safe_dump(fragment), encoding="utf-8")
    study = load_sweep(tmp_path / "sweeps" / "controllers_tuned.yaml")
    points = expand(study)
    assert len(points) == 2 * 2 * 6 * 50
    labels = Counter(p.labels["controller"] for p in points)
    assert labels == dict.fromkeys([*METHODS, "gpi_table1_cnn"], 200)
    pairs: dict[str, set[str]] = {}
    for p in points:
        pairs.setdefault(p.pair_id, set()).add(p.labels["controller"])
    assert len(pairs) == 200 and all(len(v) == 6 for v in pairs.values())
    assert {p.parsed.config.plant.config.actuators.preset for p in points} == {"realistic"}
    by_label = {p.labels["controller"]: p.parsed.config for p in points if p.repeat == 0}
    assert (
        by_label["pid_kalman"].controller_choice.options["omega_theta_rad_s"]
        == specs["pid_kalman"].defaults()["omega_theta_rad_s"]
    )
    table1, tuned = by_label["gpi_table1_cnn"].controller.theta_gains, by_label["ff_gpi_cnn"].controller.theta_gains
    assert tuned.k3 == pytest.approx(table1.k3, rel=1e-12)  # the fragments here hold the defaults: Table 1's poles
    spec = specs["pid_kalman"]
    validation = _plant_keys(spec.points(spec.method(spec.defaults())))
    assert not validation & _plant_keys(points)
    assert not validation & _plant_keys(expand(load_sweep(SWEEPS / "controllers.yaml")))
    assert study.report.method == "controller" and study.report.tails is not None


MISMATCH = ("j_eq_p_kgm2", "j_eq_y_kgm2", "k_pp", "k_yp", "k_yy", "k_py")


def _mismatch_points(points) -> list:
    """Per point: the factors of its labels, the true plant over Table 4 and the nominal over Table 4."""
    from heli_common.params import HeliParams

    table4 = HeliParams()
    out = []
    for p in points:
        cfg = p.parsed.config
        out.append(
            (
                [p.labels[f"plant.model.{f}"] for f in MISMATCH],
                [getattr(cfg.plant.params, f) / getattr(table4, f) for f in MISMATCH],
                [getattr(cfg.nominal.params, f) / getattr(table4, f) for f in MISMATCH],
            )
        )
    return out


def test_validation_and_test_plants_have_the_model_mismatch_and_the_controllers_keep_table4(specs, tmp_path):
    spec = specs["lqr_kalman"]
    validation = _mismatch_points(spec.points(spec.method(spec.defaults())))
    (tmp_path / "sweeps" / "tuned").mkdir(parents=True)
    shutil.copy(SWEEPS / "controllers_tuned.yaml", tmp_path / "sweeps")
    (tmp_path / "bringup").symlink_to(ROOT / "bringup")
    for method, s in specs.items():
        fragment = {"controller": {"name": s.controller}, "estimator": s.estimator}
        (tmp_path / "sweeps" / "tuned" / f"{method}.yaml").write_text(yaml.safe_dump(fragment), encoding="utf-8")
    study = _mismatch_points(expand(load_sweep(tmp_path / "sweeps" / "controllers_tuned.yaml")))
    for points in (validation, study):
        factors = [f for labels, _, _ in points for f in labels]
        assert min(factors) >= 0.8 and max(factors) <= 1.2 and max(factors) - min(factors) > 0.3
        for labels, true, nominal in points:
            assert true == pytest.approx(labels, rel=1e-12)  # the plant is the factor times Table 4
            assert nominal == [1.0] * len(MISMATCH)  # the controllers' and estimators' model stays Table 4
    assert len({tuple(labels) for labels, _, _ in study}) == 50  # one draw per plant, every method the same


def test_the_make_targets_exist():
    text = (ROOT / "Makefile").read_text(encoding="utf-8")
    assert "\ntune: setup\n" in text and "python -m heli_sweep.tune $$f" in text and "--publish sweeps/tuned/" in text
    assert "\nstudy-controllers-tuned: tune\n" in text and "sweeps/controllers_tuned.yaml" in text
