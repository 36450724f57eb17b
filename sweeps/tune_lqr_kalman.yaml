# Tuning the LQR baseline fed by the Kalman filter: every state weight (angle errors over the ParamSpec range;
# rates and the integral ratio over six decades each, their ParamSpec reaching 0), the input weight r held at 1
# (the gains depend on Q / R only), on the validation plants every tune file shares, with the budget every tune
# file has (200 trials x 24 plants; docs/decisions.md#controller-tuning says how the shipped tunings reached it).
# It replaces the 14-setting grid of the former heli_bringup.controller_tuning.
#   make tune  (= heli-sil tune sweeps/tune_lqr_kalman.yaml --out runs/tune-lqr_kalman --publish sweeps/tuned/lqr_kalman.yaml, ...)
name: lqr_kalman
description: LQR + Kalman, tuned by its state weights (r = 1).
controller: lqr
estimator: kalman
options: {r: 1.0}
tune:
  q_theta: {}
  q_psi: {}
  q_theta_dot: {range: [1.0e-3, 1.0e+3]}
  q_psi_dot: {range: [1.0e-3, 1.0e+3]}
  q_int_ratio: {range: [1.0e-3, 1.0e+3]}
plants: validation_plants.yaml
objective:
  metrics: [iae_theta_window, iae_psi_window]
  reference: {controller: feedforward_estimates, estimator: truth}
  aggregate: mean
  failure_score: 100
budget: {trials: 200, parallel: 8}
sampler: {seed: 26, startup_trials: 16}
