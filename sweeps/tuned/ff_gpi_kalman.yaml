# heli-sil tune sweeps/tune_ff_gpi_kalman.yaml: the best of its trials, trial 193, objective 0.161108 (the mean over
# the plants of the per-plant score = mean of (iae_theta_window, iae_psi_window) each ÷ the reference's
# (feedforward_estimates + truth) on the same plant; a failed run or a score above 100 scores 100; lower is better;
# 24 validation plants). Tuned values: theta.bandwidth_rad_s = 16.8989, theta.slow_ratio = 0.0912307,
# theta.zeta_fast = 0.371702, theta.zeta_slow = 0.783203, psi.bandwidth_rad_s = 12.201, psi.slow_ratio = 0.581413,
# psi.zeta_fast = 1.3954, psi.zeta_slow = 0.88426. Include it in a sweep's choice ({include: FILE}) or at a
# scenario's top level (include: FILE).
controller:
  name: feedforward_estimates
  options:
    theta_gains.k3: 14.977595385952506
    theta_gains.k2: 318.28638985807765
    theta_gains.k1: 719.4927084113484
    theta_gains.k0: 678.7544651114996
    psi_gains.k3: 46.59628679899105
    psi_gains.k2: 626.373992218369
    psi_gains.k1: 3581.119656377861
    psi_gains.k0: 7491.272439840995
estimator: kalman
