# heli-sil tune sweeps/tune_ff_gpi_cnn.yaml: the best of its trials, trial 195, objective 0.235085 (the mean over
# the plants of the per-plant score = mean of (iae_theta_window, iae_psi_window) each ÷ the reference's
# (feedforward_estimates + truth) on the same plant; a failed run or a score above 100 scores 100; lower is better;
# 24 validation plants). Tuned values: theta.bandwidth_rad_s = 14.315, theta.slow_ratio = 0.0477149, theta.zeta_fast
# = 0.436406, theta.zeta_slow = 2.97899, psi.bandwidth_rad_s = 8.30907, psi.slow_ratio = 0.424071, psi.zeta_fast =
# 0.482021, psi.zeta_slow = 1.42948. Include it in a sweep's choice ({include: FILE}) or at a scenario's top level
# (include: FILE).
controller:
  name: feedforward_estimates
  options:
    theta_gains.k3: 16.563856071822208
    theta_gains.k2: 256.2325224316101
    theta_gains.k1: 839.7591728613771
    theta_gains.k0: 95.60397482307445
    psi_gains.k3: 18.084241785672162
    psi_gains.k2: 162.15190624127615
    psi_gains.k1: 794.9675043062166
    psi_gains.k0: 857.2080502200596
estimator: cnn
