"""The catalogue of estimators a run can name: the built-ins, listed explicitly, and third-party estimators
discovered through the Python entry-point group ``heli_sil.estimators`` (the way pytest finds plugins).

A third-party package declares, in its ``pyproject.toml``::

    [project.entry-points."heli_sil.estimators"]
    my_observer = "my_package.observer:ENTRY"

where ``ENTRY`` is an :class:`~heli_estimator.core.base.EstimatorEntry` (or a callable returning one) whose
``name`` is the entry point's name. After ``pip install`` of that package, ``--estimator my_observer`` works
in every run, in shadow and in replay, without editing this repository
(docs/estimators.md#adding-an-estimator-without-editing-this-repository).
"""

from __future__ import annotations

from collections.abc import Iterable, Mapping
from importlib import metadata
from typing import Any

from heli_common.params import HeliParams
from heli_common.paramspec import ParamSpec
from heli_common.plugins import discover_entries, lookup_entry
from heli_common.sensing import SensorConfig
from heli_estimator.core.base import Estimator, EstimatorEntry, LazyFactory
from heli_estimator.core.checkpoint_selection import FAMILY_AUTO, FAMILY_CHOICES
from heli_estimator.core.defaults import (
    DEFAULT_ACCEL_STDDEV_PSI_RAD_S2,
    DEFAULT_ACCEL_STDDEV_THETA_RAD_S2,
    DEFAULT_L_PSI_RAD_S2,
    DEFAULT_L_THETA_RAD_S2,
    DEFAULT_MIN_MEASUREMENT_STDDEV_RAD,
    DEFAULT_SUBSTEPS,
    WARMUP_POLICIES,
    WARMUP_ZERO,
)

ENTRY_POINT_GROUP = "heli_sil.estimators"
# The built-ins' factories, imported when an estimator is built (the catalogue itself loads no kernels).
make_truth = LazyFactory("heli_estimator.core.truth", "make_truth")
make_reconstructor = LazyFactory("heli_estimator.core.reconstructor", "make_reconstructor")
make_cnn = LazyFactory("heli_estimator.core.learned", "make_cnn")
make_mlp = LazyFactory("heli_estimator.core.learned", "make_mlp")
make_dnn = LazyFactory("heli_estimator.core.learned", "make_dnn")
make_backward_difference = LazyFactory("heli_estimator.core.difference", "make_backward_difference")
make_levant = LazyFactory("heli_estimator.core.levant", "make_levant")
make_kalman = LazyFactory("heli_estimator.core.kalman", "make_kalman")
LEARNED_BACKENDS = ("numpy", "torch", "torchscript")

LEARNED_OPTIONS = (
    ParamSpec(
        "checkpoint_theta",
        "",
        "pitch checkpoint (.pt); empty: the one of the run's sensor preset and Ts, "
        "<model_dir>/<kind>_theta[_<preset>][_ts<ms>ms].pt",
    ),
    ParamSpec(
        "checkpoint_psi",
        "",
        "yaw checkpoint (.pt); empty: the one of the run's sensor preset and Ts, "
        "<model_dir>/<kind>_psi[_<preset>][_ts<ms>ms].pt",
    ),
    ParamSpec("model_dir", "", "directory of the default checkpoints; empty: the installed models/"),
    ParamSpec("backend", "numpy", "per-step inference backend", choices=LEARNED_BACKENDS),
    ParamSpec("warmup", WARMUP_ZERO, "what is published while the eq. (10) history fills", choices=WARMUP_POLICIES),
    ParamSpec("allow_ts_mismatch", False, "accept a checkpoint trained at another Ts"),
    ParamSpec("allow_sensor_mismatch", False, "accept a checkpoint trained on angles measured with other sensors"),
    ParamSpec(
        "checkpoint_family",
        FAMILY_AUTO,
        "checkpoints of this sensor set; auto: the run's preset if it has its own, else the randomised family",
        choices=FAMILY_CHOICES,
    ),
)
RECONSTRUCTOR_OPTIONS = (
    ParamSpec("theta_dot0_rad_s", 0.0, "constant of integration: initial pitch rate [rad/s]", -50.0, 50.0),
    ParamSpec("psi_dot0_rad_s", 0.0, "constant of integration: initial yaw rate [rad/s]", -50.0, 50.0),
)
LEVANT_OPTIONS = (
    ParamSpec(
        "lipschitz_theta_rad_s2", DEFAULT_L_THETA_RAD_S2, "L: bound on |pitch acceleration| [rad/s^2]", 1e-6, 1e6
    ),
    ParamSpec("lipschitz_psi_rad_s2", DEFAULT_L_PSI_RAD_S2, "L: bound on |yaw acceleration| [rad/s^2]", 1e-6, 1e6),
    ParamSpec("substeps", DEFAULT_SUBSTEPS, "Euler steps per sample period [count]", 1, 1000),
)
KALMAN_OPTIONS = (
    ParamSpec(
        "accel_stddev_theta_rad_s2",
        DEFAULT_ACCEL_STDDEV_THETA_RAD_S2,
        "process noise: unmodelled pitch acceleration, stddev density [rad/s^2/sqrt(Hz)]",
        1e-9,
        1e6,
    ),
    ParamSpec(
        "accel_stddev_psi_rad_s2",
        DEFAULT_ACCEL_STDDEV_PSI_RAD_S2,
        "process noise: unmodelled yaw acceleration, stddev density [rad/s^2/sqrt(Hz)]",
        1e-9,
        1e6,
    ),
    ParamSpec(
        "min_measurement_stddev_rad",
        DEFAULT_MIN_MEASUREMENT_STDDEV_RAD,
        "floor of the measurement stddev taken from the sensor model [rad]",
        1e-12,
        1.0,
    ),
)

BUILTIN_ESTIMATORS: dict[str, EstimatorEntry] = {
    entry.name: entry
    for entry in (
        EstimatorEntry(
            "truth", make_truth, "oracle: republishes plant truth (upper bound of every comparison)", needs_truth=True
        ),
        EstimatorEntry(
            "reconstructor",
            make_reconstructor,
            "integral reconstructor (generalised momenta of eq. (2) without friction and φ)",
            options=RECONSTRUCTOR_OPTIONS,
        ),
        # The learned estimators read the sensor preset: it picks the checkpoint (one per preset and Ts).
        EstimatorEntry(
            "cnn",
            make_cnn,
            "the paper's CNN (Fig. 3, eqs. (9)–(15)), velocities by eq. (7)",
            options=LEARNED_OPTIONS,
            uses_sensors=True,
        ),
        EstimatorEntry(
            "mlp", make_mlp, "Table 2 baseline: one hidden layer", options=LEARNED_OPTIONS, uses_sensors=True
        ),
        EstimatorEntry(
            "dnn", make_dnn, "Table 2 baseline: five hidden layers", options=LEARNED_OPTIONS, uses_sensors=True
        ),
        EstimatorEntry(
            "backward_difference",
            make_backward_difference,
            "backward difference of the measured angles: the floor every estimator must beat",
        ),
        EstimatorEntry(
            "levant", make_levant, "Levant's robust exact differentiator (super-twisting)", options=LEVANT_OPTIONS
        ),
        EstimatorEntry(
            "kalman",
            make_kalman,
            "linear Kalman filter per axis on the nominal model, R from the sensor model",
            options=KALMAN_OPTIONS,
            uses_sensors=True,
        ),
    )
}


class EstimatorPluginError(RuntimeError):
    """A third-party estimator entry point could not be loaded or is malformed; the message names it."""


def discover_plugins(entry_points: Iterable[metadata.EntryPoint] | None = None) -> dict[str, EstimatorEntry]:
    """Third-party estimators of the entry-point group :data:`ENTRY_POINT_GROUP` (installed distributions
    unless ``entry_points`` is given)."""
    return discover_entries(
        ENTRY_POINT_GROUP, BUILTIN_ESTIMATORS, EstimatorEntry, "estimator", EstimatorPluginError, entry_points
    )


def estimator_entry(name: str) -> EstimatorEntry:
    """The entry of a named estimator; an unknown name is a ValueError listing the known ones."""
    return lookup_entry(name, BUILTIN_ESTIMATORS, discover_plugins, "estimator")


def needs_truth(name: str) -> bool:
    return estimator_entry(name).needs_truth


def make_estimator(
    name: str,
    *,
    ts_s: float,
    params: HeliParams,
    options: Mapping[str, Any] | None = None,
    sensors: SensorConfig | None = None,
) -> Estimator:
    """Build an estimator by name with its options (validated against the entry's option specs) and, for an
    estimator that uses it, the run's sensor model."""
    return estimator_entry(name).build(ts_s=ts_s, params=params, options=options, sensors=sensors)
