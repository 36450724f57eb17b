# heli-sil tune sweeps/tune_gpi_reconstructor.yaml: the best of its trials, trial 169, objective 59.5739 (the mean
# over the plants of the per-plant score = mean of (iae_theta_window, iae_psi_window) each ÷ the reference's
# (feedforward_estimates + truth) on the same plant; a failed run or a score above 100 scores 100; lower is better;
# 24 validation plants). Tuned values: theta.bandwidth_rad_s = 18.8258, theta.slow_ratio = 0.0380922,
# theta.zeta_fast = 0.488606, theta.zeta_slow = 1.9632, psi.bandwidth_rad_s = 16.2382, psi.slow_ratio = 0.261313,
# psi.zeta_fast = 2.43348, psi.zeta_slow = 0.944288. Include it in a sweep's choice ({include: FILE}) or at a
# scenario's top level (include: FILE).
controller:
  name: integral_reconstructor
  options:
    theta_gains.k3: 21.21252296751149
    theta_gains.k2: 406.72634646190227
    theta_gains.k1: 1007.3758180193789
    theta_gains.k0: 182.25901135066192
    psi_gains.k3: 87.0444365720545
    psi_gains.k2: 915.0126328869567
    psi_gains.k1: 3536.0055905820427
    psi_gains.k0: 4747.584641759873
estimator: null
