# Tuning the paper's feedforward-GPI (25) + (26) fed by the CNN: the poles of (33) of both axes (a fast and a slow pair per axis, always Hurwitz,
# docs/decisions.md#gpi-pole-parametrisation), over the ParamSpec ranges, on the validation plants every tune
# file shares, with the budget every tune file has (200 trials x 24 plants; docs/decisions.md#controller-tuning
# says how the shipped tunings reached it).
#   make tune  (= heli-sil tune sweeps/tune_ff_gpi_cnn.yaml --out runs/tune-ff_gpi_cnn --publish sweeps/tuned/ff_gpi_cnn.yaml, and the others)
name: ff_gpi_cnn
description: the paper's feedforward-GPI (25) + (26) fed by the CNN, tuned by the poles of (33).
controller: feedforward_estimates
estimator: cnn
parametrisation: poles
tune:
  theta.bandwidth_rad_s: {}
  theta.slow_ratio: {}
  theta.zeta_fast: {}
  theta.zeta_slow: {}
  psi.bandwidth_rad_s: {}
  psi.slow_ratio: {}
  psi.zeta_fast: {}
  psi.zeta_slow: {}
plants: validation_plants.yaml
objective:
  metrics: [iae_theta_window, iae_psi_window]
  reference: {controller: feedforward_estimates, estimator: truth}
  aggregate: mean
  failure_score: 100
budget: {trials: 200, parallel: 8}
sampler: {seed: 26, startup_trials: 16}
