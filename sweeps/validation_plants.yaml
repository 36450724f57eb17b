# The validation plants of every shipped tune file (sweeps/tune_*.yaml, `make tune`): the same 24 plants for every
# method, none of them a plant of the controller studies (sweeps/controllers.yaml and controllers_tuned.yaml draw
# theirs from seed 16016 with run seed 16; these come from 26026 and 26; tests/test_tune_files.py checks that the
# two sets share no disturbance schedule). 2 cases x 2 sensor sets x 6 plants (true friction 0.7-1.3 x nominal, a
# random case-2 step schedule, and the model mismatch of the study: the true J_eq,p, J_eq,y, K_pp, K_yp, K_yy, K_py
# each uniform in 0.8-1.2 x Table 4, the nominal the controllers keep, so that each method is tuned for the kind of
# plant it is tested on), the rig's actuators (rotor lag, slew), 120 s at Ts = 10 ms.
base: ../bringup/scenarios/case2_feedforward_truth.yaml
set:
  duration_s: 120.0
  actuators: {preset: realistic}
grid:
  plant.disturbance_case: [2, 3]
  sensors.preset: [exact, realistic]
random:
  samples: 6
  seed: 26026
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
seed: 26
metrics: {window_start_s: 45.0}
