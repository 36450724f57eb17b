# heli-sil tune sweeps/tune_ff_gpi_cnn.yaml: the best of its trials, trial 53, objective 0.486509 (the mean over the
# plants of the per-plant score = mean of (iae_theta_window, iae_psi_window) each ÷ the reference's
# (feedforward_estimates + truth) on the same plant; a failed run or a score above 100 scores 100; lower is better;
# 24 validation plants). Tuned values: theta.bandwidth_rad_s = 8.43113, theta.slow_ratio = 0.034428, theta.zeta_fast
# = 0.484345, theta.zeta_slow = 2.79184, psi.bandwidth_rad_s = 4.74943, psi.slow_ratio = 0.344697, psi.zeta_fast =
# 0.738388, psi.zeta_slow = 1.37948. Include it in a sweep's choice ({include: FILE}) or at a scenario's top level
# (include: FILE).
controller:
  name: feedforward_estimates
  options:
    theta_gains.k3: 9.78789654637183
    theta_gains.k2: 84.40506465897982
    theta_gains.k1: 115.89768688716654
    theta_gains.k0: 5.989162112432092
    psi_gains.k3: 11.530573545276992
    psi_gains.k2: 56.91687280657187
    psi_gains.k1: 120.68236321588616
    psi_gains.k0: 60.45615386172955
estimator: cnn
