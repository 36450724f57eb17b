# heli-sil tune sweeps/tune_lqr_kalman.yaml: the best of its trials, trial 49, objective 0.218888 (the mean over the
# plants of the per-plant score = mean of (iae_theta_window, iae_psi_window) each ÷ the reference's
# (feedforward_estimates + truth) on the same plant; a failed run or a score above 100 scores 100; lower is better;
# 24 validation plants). Tuned values: q_theta = 22.5449, q_psi = 256.638, q_theta_dot = 0.0133057, q_psi_dot =
# 147.729, q_int_ratio = 306.81. Include it in a sweep's choice ({include: FILE}) or at a scenario's top level
# (include: FILE).
controller:
  name: lqr
  options:
    r: 1.0
    q_theta: 22.544907854543123
    q_psi: 256.63759996724684
    q_theta_dot: 0.013305710598614745
    q_psi_dot: 147.72946315426105
    q_int_ratio: 306.8102909280248
estimator: kalman
