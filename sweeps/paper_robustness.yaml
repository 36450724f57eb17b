# The paper's claim under a population of disturbances and plants: the CNN scheme (eq. (25) + GPI fed by the
# CNN's friction and velocity estimates) against the integral-reconstructor scheme of Section V, in the
# disturbed cases 2 (seeded random tail-rotor steps) and 3 (0.3 rad sinusoid), on 100 seeds each, with the TRUE
# plant friction B_theta, B_psi scaled from 0.7 to 1.3 (the estimators and the controller keep the nominal
# B-bar of Table 4: a model mismatch of -30 % ... +30 %). 2 x 7 x 2 x 100 = 2800 runs of 120 s.
#   make study    (= python -m heli_sweep run sweeps/paper_robustness.yaml --out runs/study-paper_robustness)
name: paper_robustness
description: >
  CNN scheme vs integral-reconstructor scheme, cases 2 and 3, 100 seeds each, true friction 0.7-1.3 x nominal,
  120 s at Ts = 10 ms, exact sensors and ideal rotors (the paper's plant).
base: ../bringup/scenarios/case2_feedforward_cnn.yaml
set:
  duration_s: 120.0
  layout: composed          # for --backend graph: all nodes in one process (2.4x faster than separate)
grid:
  plant.disturbance_case: [2, 3]
  friction_scale: {range: [0.7, 1.3, 0.1]}
  method:
    cnn: {controller: feedforward_estimates, estimator: cnn}
    integral_reconstructor: {controller: integral_reconstructor, estimator: null}
repeats: 100
seed: 2022
keep:
  trajectories: {where: {friction_scale: 1.0}, first: 4}
  bags: {where: {friction_scale: 1.0}, first: 4}
report:
  group_by: [method, plant.disturbance_case]
  curve: friction_scale
  compare: {a: cnn, b: integral_reconstructor}
