# Section V, case 3: constant oscillation phi = 0.3 sin(2 pi 0.5 t). The paper's scheme (feedforward (25) + GPI (26)) fed by the truth oracle,
# the upper bound of every estimator. Swap the estimator with --estimator cnn|mlp|dnn|reconstructor.
name: case3_feedforward_truth
description: "case 3, feedforward_estimates scheme, truth estimator"
duration_s: 120.0
ts_s: 0.01
dt_s: 0.001
mode: lockstep
seed: 3007
plant:
  disturbance_case: 3
loop: controller
controller:
  name: feedforward_estimates
estimator: truth
