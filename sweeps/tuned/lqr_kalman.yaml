# heli-sil tune sweeps/tune_lqr_kalman.yaml: the best of its trials, trial 157, objective 0.127757 (the mean over
# the plants of the per-plant score = mean of (iae_theta_window, iae_psi_window) each ÷ the reference's
# (feedforward_estimates + truth) on the same plant; a failed run or a score above 100 scores 100; lower is better;
# 24 validation plants). Tuned values: q_theta = 137.641, q_psi = 5099.47, q_theta_dot = 0.00504149, q_psi_dot =
# 285.913, q_int_ratio = 627.376. Include it in a sweep's choice ({include: FILE}) or at a scenario's top level
# (include: FILE).
controller:
  name: lqr
  options:
    r: 1.0
    q_theta: 137.64079772963848
    q_psi: 5099.473293150855
    q_theta_dot: 0.0050414889376513145
    q_psi_dot: 285.9131709643959
    q_int_ratio: 627.375587561083
estimator: kalman
