# Model mismatch: the TRUE plant's inertias J_eq,p, J_eq,y and its four torque constants K_pp, K_yp, K_yy, K_py
# each drawn per plant uniformly in 0.8-1.2 x their value in the base scenario (Table 4, which is also the
# nominal model the controllers and estimators keep: docs/decisions.md#plant-and-nominal-model), the paper's
# scheme (feedforward (25) + GPI fed by the CNN) against LQR fed by the Kalman filter, in the disturbed cases 2
# and 3, on the same 12 plants for both (paired by plant).
# 2 cases x 2 methods x 12 plants = 48 runs of 60 s.
#   heli-sil sweep run sweeps/model_mismatch.yaml --out runs/sweep-model_mismatch
name: model_mismatch
description: >
  Plant J and K at 0.8-1.2 x nominal (uniform, per plant), nominal model Table 4; feedforward-GPI + CNN vs
  LQR + Kalman; cases 2 and 3; 12 plants, 60 s at Ts = 10 ms; paired by plant.
base: ../bringup/scenarios/case2_feedforward_cnn.yaml
set:
  duration_s: 60.0
  layout: composed          # for --backend graph
grid:
  plant.disturbance_case: [2, 3]
  controller:
    ff_gpi_cnn: {controller: feedforward_estimates, estimator: cnn}
    lqr_kalman: {controller: lqr, estimator: kalman}
random:
  samples: 12
  seed: 24024               # no shipped scenario, study or tuning run uses these draws
  axes:
    plant.model.j_eq_p_kgm2: {relative: [0.8, 1.2], distribution: uniform}
    plant.model.j_eq_y_kgm2: {relative: [0.8, 1.2], distribution: uniform}
    plant.model.k_pp: {relative: [0.8, 1.2], distribution: uniform}
    plant.model.k_yp: {relative: [0.8, 1.2], distribution: uniform}
    plant.model.k_yy: {relative: [0.8, 1.2], distribution: uniform}
    plant.model.k_py: {relative: [0.8, 1.2], distribution: uniform}
    plant.disturbance_seed: {integers: [100000, 999999]}
repeats: 1
seed: 24
keep:
  trajectories: {first: 2}
  bags: none
metrics: {window_start_s: 45.0}
report:
  group_by: [method, plant.disturbance_case]
  curve: ""
  compare: {a: cnn, b: lqr+kalman}
backend: batched
