"""Nodes validate their parameters at start-up: an out-of-range or inconsistent value fails with exit code 2
and a message naming the parameter (before any topic is created)."""
from __future__ import annotations

import subprocess
import sys

import pytest

pytestmark = pytest.mark.graph
START_TIMEOUT_S = 60


@pytest.mark.parametrize("module, args, needle", [
    ("heli_plant.plant_node", ["-p", "ts_s:=5.0"], "parameter 'ts_s'"),
    ("heli_plant.plant_node", ["-p", "disturbance_case:=0"], "parameter 'disturbance_case'"),
    ("heli_plant.plant_node", ["-p", "mode:=fast"], "parameter 'mode' = 'fast' is not one of"),
    ("heli_plant.plant_node", ["-p", "ts_s:=0.0105"], "whole multiple"),
    ("heli_plant.plant_node", ["-p", "u_theta_min_pwm:=50.0", "-p", "u_theta_max_pwm:=10.0"], "u_theta_min_pwm"),
    ("heli_estimator.estimator_node", ["-p", "estimator:=kalman"], "parameter 'estimator' = 'kalman'"),
    ("heli_controller.controller_node", ["-p", "options_yaml:='{scheme: pid}'"], "scheme"),
])
def test_bad_parameter_fails_start_up_naming_it(module, args, needle):
    proc = subprocess.run([sys.executable, "-m", module, "--ros-args", *args], capture_output=True, text=True,
                          timeout=START_TIMEOUT_S)
    assert proc.returncode == 2, proc.stderr
    assert needle in proc.stderr, proc.stderr
    if "out of range" in proc.stderr:  # rclpy's own range check names the limits too
        assert "Min:" in proc.stderr and "Max:" in proc.stderr
