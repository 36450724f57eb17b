# heli-sil tune sweeps/tune_ff_gpi_kalman.yaml: the best of its trials, trial 31, objective 0.183891 (the mean over
# the plants of the per-plant score = mean of (iae_theta_window, iae_psi_window) each ÷ the reference's
# (feedforward_estimates + truth) on the same plant; a failed run or a score above 100 scores 100; lower is better;
# 24 validation plants). Tuned values: theta.bandwidth_rad_s = 17.1007, theta.slow_ratio = 0.0257288,
# theta.zeta_fast = 0.579614, theta.zeta_slow = 0.742619, psi.bandwidth_rad_s = 10.5866, psi.slow_ratio = 0.393099,
# psi.zeta_fast = 1.82653, psi.zeta_slow = 1.57869. Include it in a sweep's choice ({include: FILE}) or at a
# scenario's top level (include: FILE).
controller:
  name: feedforward_estimates
  options:
    theta_gains.k3: 20.477064321092026
    theta_gains.k2: 305.58093988168594
    theta_gains.k1: 194.93544998648673
    theta_gains.k0: 56.60996455317221
    psi_gains.k3: 51.81322003418067
    psi_gains.k2: 637.5542664166062
    psi_gains.k1: 2142.428984493796
    psi_gains.k0: 1941.0240859946557
estimator: kalman
