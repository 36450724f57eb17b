# Which controller, fed by which estimator? The paper's feedforward-GPI (eq. (25) + (26)) fed by the CNN and by
# the Kalman filter, the integral-reconstructor GPI of Section V, and the two tuned baselines (PID and LQR, fed
# by the Kalman filter), in the disturbed cases 2 and 3, with exact angles and with the rig's encoders, on 50
# plants each: a random TRUE friction 0.7-1.3 x nominal (the controllers and estimators keep the nominal B-bar)
# and a random case-2 step schedule per plant, the same 50 for every controller (paired by plant).
# 2 cases x 2 sensor sets x 5 methods x 50 plants = 1000 runs of 120 s.
#   make study-controllers  (= heli-sil sweep run sweeps/controllers.yaml --out runs/study-controllers)
name: controllers
description: >
  Feedforward-GPI + CNN, feedforward-GPI + Kalman, GPI + integral reconstructor, PID + Kalman, LQR + Kalman;
  cases 2 and 3, exact and realistic sensors, 50 plants (true friction 0.7-1.3 x nominal, random step
  schedule), 120 s at Ts = 10 ms; paired by plant.
base: ../bringup/scenarios/case2_feedforward_cnn.yaml
set:
  duration_s: 120.0
  layout: composed          # for --backend graph
grid:
  plant.disturbance_case: [2, 3]
  sensors.preset: [exact, realistic]
  controller:
    ff_gpi_cnn: {controller: feedforward_estimates, estimator: cnn}
    ff_gpi_kalman: {controller: feedforward_estimates, estimator: kalman}
    gpi_reconstructor: {controller: integral_reconstructor, estimator: null}
    pid_kalman: {controller: pid, estimator: kalman}
    lqr_kalman: {controller: lqr, estimator: kalman}
random:
  samples: 50
  seed: 16016               # no shipped scenario, study or tuning run uses these draws
  axes:
    friction_scale: {uniform: [0.7, 1.3]}
    plant.disturbance_seed: {integers: [100000, 999999]}
repeats: 1
seed: 16
keep:
  trajectories: {first: 0}
  bags: none
report:
  group_by: [method, plant.disturbance_case, sensors.preset]
  curve: ""
  compare: {a: cnn, b: integral_reconstructor}
  pairwise: [cnn, kalman, integral_reconstructor, pid+kalman, lqr+kalman]
  tails: true               # median, P95, CVaR 10 %, failure rate, each with a 95 % interval
