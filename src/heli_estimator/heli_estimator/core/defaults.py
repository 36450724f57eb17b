"""Default options of the estimators, without their kernels: what the catalogue
(:mod:`heli_estimator.core.registry`) declares, so that a process that only names and validates estimators
(the bringup, a sweep's planner) loads neither numba nor torch (docs/decisions.md#start-up). The estimator
modules import them from here; the reasons for the values are there."""

from __future__ import annotations

# heli_estimator.core.kalman: σ_a of the process noise (a spectral density [rad/s²/√Hz]),
# docs/decisions.md#kalman-tuning
DEFAULT_ACCEL_STDDEV_THETA_RAD_S2 = 0.07
DEFAULT_ACCEL_STDDEV_PSI_RAD_S2 = 0.02
DEFAULT_MIN_MEASUREMENT_STDDEV_RAD = 1e-5  # exact sensors: a floor keeps R positive

# heli_estimator.core.levant
DEFAULT_L_THETA_RAD_S2 = 20.0  # bound on |θ̈| in our closed loop's transients
DEFAULT_L_PSI_RAD_S2 = 5.0
DEFAULT_SUBSTEPS = 10

# heli_estimator.core.learned: what is published while an axis' eq. (10) history fills
WARMUP_ZERO = "zero"
WARMUP_NETWORK = "network"
WARMUP_POLICIES = (WARMUP_ZERO, WARMUP_NETWORK)
