# heli-sil tune sweeps/tune_pid_kalman.yaml: the best of its trials, trial 50, objective 0.137486 (the mean over the
# plants of the per-plant score = mean of (iae_theta_window, iae_psi_window) each ÷ the reference's
# (feedforward_estimates + truth) on the same plant; a failed run or a score above 100 scores 100; lower is better;
# 24 validation plants). Tuned values: omega_theta_rad_s = 11.117, omega_psi_rad_s = 15.8061. Include it in a
# sweep's choice ({include: FILE}) or at a scenario's top level (include: FILE).
controller:
  name: pid
  options:
    omega_theta_rad_s: 11.117044367365345
    omega_psi_rad_s: 15.806083855091192
estimator: kalman
