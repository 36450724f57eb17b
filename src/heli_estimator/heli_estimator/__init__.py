"""heli_estimator: friction/velocity estimators (pure cores in :mod:`heli_estimator.core`, one ROS node)."""
