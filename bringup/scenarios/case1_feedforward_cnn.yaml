# Section V, case 1: no disturbance (phi = 0). The paper's scheme: feedforward (25) + GPI (26) with the friction and
# velocity estimates of the CNN (Section II-A), trained offline (src/heli_estimator/models, make train).
name: case1_feedforward_cnn
description: "case 1, feedforward_estimates scheme, CNN estimator"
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
estimator: cnn
