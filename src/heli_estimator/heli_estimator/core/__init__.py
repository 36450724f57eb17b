"""Estimator cores: no rclpy. Every estimator maps Measurement(k) (and, for the oracle only, PlantTruth(k))
to Estimate(k); see :mod:`heli_estimator.core.base`."""
