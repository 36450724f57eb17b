# Section V, case 1: no disturbance (phi = 0). The paper's scheme (feedforward (25) + GPI (26)) fed by the truth oracle,
# the upper bound of every estimator. Swap the estimator with --estimator cnn|mlp|dnn|reconstructor.
name: case1_feedforward_truth
description: "case 1, feedforward_estimates scheme, truth estimator"
duration_s: 120.0
ts_s: 0.01
dt_s: 0.001
mode: lockstep
seed: 1007
plant:
  disturbance_case: 1
loop: controller
controller:
  name: feedforward_estimates
estimator: truth
