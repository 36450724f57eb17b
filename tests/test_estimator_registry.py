"""The estimator catalogue: the built-ins are an explicit table, third-party estimators come from the
``heli_sil.estimators`` entry-point group. Discovery is proved with the example package under
``examples/estimator_plugin``, declared through a distribution's metadata on a temporary path (the
``importlib.metadata`` form of an installed package; nothing is installed)."""

from __future__ import annotations

import math
from importlib import metadata
from pathlib import Path

import pytest

from heli_common.params import HeliParams
from heli_common.paramspec import ParameterValidationError
from heli_common.signals import Measurement
from heli_estimator.core import registry
from heli_estimator.core.registry import (
    BUILTIN_ESTIMATORS,
    ENTRY_POINT_GROUP,
    EstimatorPluginError,
    discover_plugins,
    estimator_entry,
    make_estimator,
    needs_truth,
)

ROOT = Path(__file__).resolve().parents[1]
EXAMPLE_DIR = ROOT / "examples" / "estimator_plugin"


@pytest.fixture
def plugin_on_path(tmp_path, monkeypatch):
    """The example plug-in as if pip-installed: its module and a dist-info with its entry points."""
    dist = tmp_path / "heli_plugin_example-0.1.0.dist-info"
    dist.mkdir()
    (dist / "METADATA").write_text(
        "Metadata-Version: 2.1\nName: heli-plugin-example\nVersion: 0.1.0\n", encoding="utf-8"
    )
    (dist / "entry_points.txt").write_text(
        f"[{ENTRY_POINT_GROUP}]\nexample_difference = heli_plugin_example:ENTRY\n", encoding="utf-8"
    )
    monkeypatch.syspath_prepend(str(tmp_path))
    monkeypatch.syspath_prepend(str(EXAMPLE_DIR))
    return tmp_path


def test_builtins_are_explicit_and_complete():
    assert set(BUILTIN_ESTIMATORS) == {
        "truth",
        "reconstructor",
        "cnn",
        "mlp",
        "dnn",
        "backward_difference",
        "levant",
        "kalman",
    }
    assert [name for name, e in BUILTIN_ESTIMATORS.items() if e.needs_truth] == ["truth"]
    assert needs_truth("truth") and not needs_truth("cnn")


def test_unknown_estimator_lists_the_known_ones():
    with pytest.raises(ValueError, match=r"unknown estimator 'nope'.*'reconstructor'"):
        estimator_entry("nope")


def test_options_are_validated_and_completed():
    entry = estimator_entry("reconstructor")
    assert entry.resolve_options({"theta_dot0_rad_s": 1}) == {"theta_dot0_rad_s": 1.0, "psi_dot0_rad_s": 0.0}
    with pytest.raises(ParameterValidationError, match="unknown option.*'gain'"):
        entry.resolve_options({"gain": 1.0})
    with pytest.raises(ParameterValidationError, match="backend"):
        estimator_entry("cnn").resolve_options({"backend": "onnx"})


def test_entry_point_plugin_is_discovered_and_runs(plugin_on_path):
    assert "example_difference" in discover_plugins()
    est = make_estimator("example_difference", ts_s=0.01, params=HeliParams(), options={"gain": 2.0})
    first = est.update(Measurement(0, 0.0, 0.5, 0.0, 0.0, 0.0, 0.0, 0.0))
    second = est.update(Measurement(1, 0.01, 0.51, -0.02, 0.0, 0.0, 0.0, 0.0))
    assert not first.warmed_up and second.warmed_up
    assert math.isclose(second.theta_dot_rad_s, 2.0 * 0.01 / 0.01)
    assert math.isclose(second.psi_dot_rad_s, 2.0 * -0.02 / 0.01)
    assert math.isclose(second.beta_theta_nm, HeliParams().b_theta_nms_rad * second.theta_dot_rad_s)


def test_plugin_without_the_path_is_not_known():
    assert "example_difference" not in discover_plugins()
    with pytest.raises(ValueError, match="unknown estimator 'example_difference'"):
        estimator_entry("example_difference")


def _point(name: str, value: str) -> metadata.EntryPoint:
    return metadata.EntryPoint(name=name, value=value, group=ENTRY_POINT_GROUP)


def test_malformed_plugins_are_named(plugin_on_path):
    with pytest.raises(EstimatorPluginError, match="'broken'.*failed to load"):
        discover_plugins([_point("broken", "no_such_module_xyz:ENTRY")])
    with pytest.raises(EstimatorPluginError, match="not an EstimatorEntry"):
        discover_plugins([_point("bad", "heli_plugin_example:NAME")])
    with pytest.raises(EstimatorPluginError, match="names its entry 'example_difference'"):
        discover_plugins([_point("other_name", "heli_plugin_example:ENTRY")])
    with pytest.raises(EstimatorPluginError, match="replace a built-in"):
        discover_plugins([_point("cnn", "heli_plugin_example:ENTRY")])


def test_registry_module_has_no_import_side_effects():
    """The catalogue is data: importing it registers nothing anywhere and builds no estimator."""
    assert not hasattr(registry, "register")
