# Case 2 with the paper's scheme fed by an estimator node the user starts (examples/external_estimator):
# the bringup starts no estimator, records /heli/estimate and waits for a publisher on it.
name: case2_external_estimator
description: Case 2, feedforward-GPI fed by an external estimator node (alpha-beta example)
seed: 7
duration_s: 120.0
plant:
  disturbance_case: 2
loop: controller
controller:
  name: feedforward_estimates
estimator:
  external: true
  name: alpha_beta
