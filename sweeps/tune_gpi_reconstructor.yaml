# Tuning Section V's GPI (26) with the integral reconstructor's velocities: the poles of (33) of both axes (a fast and a slow pair per axis, always Hurwitz,
# docs/decisions.md#gpi-pole-parametrisation), over the ParamSpec ranges, on the validation plants every tune
# file shares, with the budget every tune file has (200 trials x 24 plants; docs/decisions.md#controller-tuning
# says how the shipped tunings reached it).
#   make tune  (= heli-sil tune sweeps/tune_gpi_reconstructor.yaml --out runs/tune-gpi_reconstructor --publish sweeps/tuned/gpi_reconstructor.yaml, and the others)
name: gpi_reconstructor
description: Section V's GPI (26) with the integral reconstructor's velocities, tuned by the poles of (33).
controller: integral_reconstructor
estimator: null              # it reads no estimate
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
