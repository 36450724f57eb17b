# `make compare`: every estimator of the catalogue and both schemes under the sensor and actuator conditions,
# through the ROS graph (heli_sweep's graph backend), with the comparison report (heli_analysis.compare).
# Per disturbance case and condition: one shadow run (the paper's scheme with the truth oracle in the loop,
# every other estimator in shadow on the same measurements), one loop run per estimator (the paper's scheme fed
# by it; the oracle's loop is the shadow run) and one run of the integral-reconstructor scheme.
# 2 cases x 3 conditions x 9 runs = 54 graph runs of 120 s.
#   make compare        (= python -m heli_sweep run sweeps/compare.yaml --out runs/compare)
#   python bringup/compare.py --duration 20 --cases 3 --estimators cnn,kalman --out runs/compare-short
name: compare
description: >
  Estimators x sensor/actuator conditions through the ROS graph: shadow runs (velocity and friction errors
  against plant truth), loop runs (closed-loop IAE / MSE from 45 s) and the integral-reconstructor scheme.
base: ../bringup/scenarios/case2_feedforward_truth.yaml
set:
  duration_s: 120.0
  layout: composed          # all nodes in one process: 2.5-3x faster than separate on 2 cores
grid:
  plant.disturbance_case: [2, 3]
  condition:                # names of heli_analysis.compare_runs.CONDITIONS
    noise_free: {sensors: {preset: exact}, actuators: {preset: ideal}}
    realistic_sensors: {sensors: {preset: realistic}, actuators: {preset: ideal}}
    realistic_sensors_actuators: {sensors: {preset: realistic}, actuators: {preset: realistic}}
  run:                      # shadows | integral_reconstructor | loop_<estimator>
    shadows:
      estimator: truth
      shadow_estimators: [reconstructor, cnn, mlp, dnn, backward_difference, levant, kalman]
    integral_reconstructor: {controller: integral_reconstructor, estimator: null, shadow_estimators: []}
    loop_reconstructor: {estimator: reconstructor, shadow_estimators: []}
    loop_cnn: {estimator: cnn, shadow_estimators: []}
    loop_mlp: {estimator: mlp, shadow_estimators: []}
    loop_dnn: {estimator: dnn, shadow_estimators: []}
    loop_backward_difference: {estimator: backward_difference, shadow_estimators: []}
    loop_levant: {estimator: levant, shadow_estimators: []}
    loop_kalman: {estimator: kalman, shadow_estimators: []}
seeds: [2007]
keep: {bags: all}
metrics: {window_start_s: 45.0, velocity_warmup_s: 1.0}
report: {kind: compare}
backend: graph
