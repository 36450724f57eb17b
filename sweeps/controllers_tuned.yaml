# The controller study with every method tuned alike: each built-in controller tuned by `make tune`
# (sweeps/tune_*.yaml: the same 200 trials x 24 validation plants each, TPE, the objective the mean IAE ratio to
# the truth oracle) and included from the fragment it published (sweeps/tuned/<method>.yaml), plus the paper's
# scheme with Table 1's gains as one more row; then 50 test plants (true friction 0.7-1.3 x nominal, a random
# case-2 step schedule, and model mismatch: the true J_eq,p, J_eq,y, K_pp, K_yp, K_yy, K_py each uniform in
# 0.8-1.2 x Table 4, per plant, while the controllers and estimators keep Table 4 as their nominal model; drawn
# from seed 16016 as sweeps/controllers.yaml's, but the mismatch axes make them other plants; none a validation
# plant), cases 2 and 3, exact and realistic sensors, the rig's actuators (rotor lag, slew).
# 2 cases x 2 sensor sets x 6 methods x 50 plants = 1200 runs of 120 s.
#   make study-controllers-tuned  (= make tune, then heli-sil sweep run sweeps/controllers_tuned.yaml
#                                  --out runs/study-controllers-tuned)
name: controllers_tuned
description: >
  Every built-in controller tuned with the same budget on validation plants (sweeps/tune_*.yaml), and the
  paper's scheme with Table 1's gains; cases 2 and 3, exact and realistic sensors, realistic actuators, plant J and
  K at 0.8-1.2 x the nominal (Table 4) the controllers use; 50 test plants, 120 s at Ts = 10 ms; paired by plant.
base: ../bringup/scenarios/case2_feedforward_cnn.yaml
set:
  duration_s: 120.0
  actuators: {preset: realistic}
  layout: composed          # for --backend graph
  controller: null          # the base's controller section goes: each method gives its whole own
grid:
  plant.disturbance_case: [2, 3]
  sensors.preset: [exact, realistic]
  controller:
    ff_gpi_cnn: {include: tuned/ff_gpi_cnn.yaml}
    ff_gpi_kalman: {include: tuned/ff_gpi_kalman.yaml}
    gpi_reconstructor: {include: tuned/gpi_reconstructor.yaml}
    pid_kalman: {include: tuned/pid_kalman.yaml}
    lqr_kalman: {include: tuned/lqr_kalman.yaml}
    gpi_table1_cnn: {controller: feedforward_estimates, estimator: cnn}   # "GPI, Table 1 gains"
random:
  samples: 50
  seed: 16016               # the seed of sweeps/controllers.yaml's test plants (the mismatch axes change the draws)
  axes:
    friction_scale: {uniform: [0.7, 1.3]}
    plant.disturbance_seed: {integers: [100000, 999999]}
    plant.model.j_eq_p_kgm2: {relative: [0.8, 1.2], distribution: uniform}
    plant.model.j_eq_y_kgm2: {relative: [0.8, 1.2], distribution: uniform}
    plant.model.k_pp: {relative: [0.8, 1.2], distribution: uniform}
    plant.model.k_yp: {relative: [0.8, 1.2], distribution: uniform}
    plant.model.k_yy: {relative: [0.8, 1.2], distribution: uniform}
    plant.model.k_py: {relative: [0.8, 1.2], distribution: uniform}
repeats: 1
seed: 16
keep:
  trajectories: {first: 0}
  bags: none
report:
  method: controller        # the choice labels name the methods (tuned and Table 1 GPI + CNN are both 'cnn')
  group_by: [controller, plant.disturbance_case, sensors.preset]
  curve: ""
  pairwise: [ff_gpi_cnn, ff_gpi_kalman, gpi_reconstructor, pid_kalman, lqr_kalman, gpi_table1_cnn]
  tails: true
