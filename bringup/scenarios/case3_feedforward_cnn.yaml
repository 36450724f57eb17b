# Section V, case 3: constant oscillation phi = 0.3 sin(2 pi 0.5 t). The paper's scheme: feedforward (25) + GPI (26) with the friction and
# velocity estimates of the CNN (Section II-A), trained offline (src/heli_estimator/models, make train).
name: case3_feedforward_cnn
description: "case 3, feedforward_estimates scheme, CNN estimator"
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
estimator: cnn
