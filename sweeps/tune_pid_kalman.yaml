# Tuning the PID baseline fed by the Kalman filter: the bandwidth of each axis' triple pole, over the ParamSpec
# ranges, on the validation plants every tune file shares, with the budget every tune file has (200 trials x 24
# plants; docs/decisions.md#controller-tuning says how the shipped tunings reached it). It replaces the
# 14-setting grid of the former heli_bringup.controller_tuning.
#   make tune  (= heli-sil tune sweeps/tune_pid_kalman.yaml --out runs/tune-pid_kalman --publish sweeps/tuned/pid_kalman.yaml, ...)
name: pid_kalman
description: PID + Kalman, tuned by the bandwidth of each axis.
controller: pid
estimator: kalman
tune:
  omega_theta_rad_s: {}
  omega_psi_rad_s: {}
plants: validation_plants.yaml
objective:
  metrics: [iae_theta_window, iae_psi_window]
  reference: {controller: feedforward_estimates, estimator: truth}
  aggregate: mean
  failure_score: 100
budget: {trials: 200, parallel: 8}
sampler: {seed: 26, startup_trials: 16}
