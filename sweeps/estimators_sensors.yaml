# Every estimator in the paper's scheme (and the comparison scheme) under the sensor presets: exact angles and
# the Quanser encoders (`realistic`: 4096 / 8192 counts per revolution; the learned estimators use the
# checkpoints of that preset), true friction 0.7 / 1.0 / 1.3 x nominal, cases 2 and 3, 20 seeds each.
# 2 x 2 x 3 x 8 x 20 = 1920 runs of 120 s.
#   python -m heli_sweep run sweeps/estimators_sensors.yaml
name: estimators_sensors
description: >
  The paper's scheme fed by every built-in estimator, and the integral-reconstructor scheme, under exact and
  realistic (encoder) sensors, cases 2 and 3, true friction 0.7 / 1.0 / 1.3 x nominal, 20 seeds each.
base: ../bringup/scenarios/case2_feedforward_cnn.yaml
set: {duration_s: 120.0, layout: composed}
grid:
  plant.disturbance_case: [2, 3]
  sensors.preset: [exact, realistic]
  friction_scale: [0.7, 1.0, 1.3]
  method:
    cnn: {estimator: cnn}
    mlp: {estimator: mlp}
    dnn: {estimator: dnn}
    kalman: {estimator: kalman}
    levant: {estimator: levant}
    backward_difference: {estimator: backward_difference}
    reconstructor: {estimator: reconstructor}
    integral_reconstructor: {controller: integral_reconstructor, estimator: null}
repeats: 20
seed: 7
report:
  group_by: [method, sensors.preset, plant.disturbance_case]
  curve: friction_scale
  compare: {a: cnn, b: integral_reconstructor}
