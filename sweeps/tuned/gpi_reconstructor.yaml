# heli-sil tune sweeps/tune_gpi_reconstructor.yaml: the best of its trials, trial 16, objective 69.58 (the mean over
# the plants of the per-plant score = mean of (iae_theta_window, iae_psi_window) each ÷ the reference's
# (feedforward_estimates + truth) on the same plant; a failed run or a score above 100 scores 100; lower is better;
# 24 validation plants). Tuned values: theta.bandwidth_rad_s = 19.1161, theta.slow_ratio = 0.0494298,
# theta.zeta_fast = 1.13281, theta.zeta_slow = 1.44929, psi.bandwidth_rad_s = 18.3812, psi.slow_ratio = 0.245061,
# psi.zeta_fast = 2.42826, psi.zeta_slow = 0.631681. Include it in a sweep's choice ({include: FILE}) or at a
# scenario's top level (include: FILE).
controller:
  name: integral_reconstructor
  options:
    theta_gains.k3: 46.048963359103205
    theta_gains.k2: 484.9411683792972
    theta_gains.k1: 1039.534861714654
    theta_gains.k0: 326.27116033565335
    psi_gains.k3: 94.95975588963188
    psi_gains.k2: 866.1749206952068
    psi_gains.k1: 3734.0852296798917
    psi_gains.k0: 6855.5957607622995
estimator: null
