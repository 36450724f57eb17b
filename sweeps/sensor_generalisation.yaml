# How far each estimator carries to sensors no checkpoint was trained on (docs/studies.md, "Sensor generalisation").
# A held-out grid of sensor models: encoder resolution 3000 / 12000 counts per revolution on pitch (twice
# that on yaw) x white noise 0 / 1 mrad (1 sigma, both axes), one sample of delay, no bias. None
# of these settings can occur in the randomised training data (heli_sim.sensor_distribution: resolutions are
# exact angles or powers of two 1024 ... 32768, noise levels 0 / 0.5 / 1 / 2 counts of the drawn resolution;
# tests/test_sensor_generalisation.py checks every held-out axis against that support), and none is a preset,
# so the Kalman tuning (realistic encoders, seed 4242) and the preset checkpoints never saw them either.
# The paper's scheme fed by each estimator, cases 2 and 3, 20 seeds per cell (run seeds derived from 1818,
# disjoint from the identification seeds 11000-11009 / 12000-12003 of the randomised DTR / DTE):
# 4 settings x 2 cases x 9 methods x 20 seeds = 1440 runs of 120 s, batched backend. The randomised 10 ms CNN
# is not a method: that pair destabilises the loop and is withheld (docs/decisions.md#randomised-sensor-training).
#   python -m heli_sweep run sweeps/sensor_generalisation.yaml --out runs/study-sensor_generalisation
name: sensor_generalisation
description: >
  The paper's scheme fed by the preset-trained CNN, MLP and DNN, the randomised MLP and DNN, the Kalman filter, Levant's
  differentiator, the backward difference and the truth oracle, on a held-out grid of encoder resolutions and
  noise levels (one sample of delay), cases 2 and 3, 20 seeds per cell, 120 s at Ts = 10 ms.
base: ../bringup/scenarios/case2_feedforward_cnn.yaml
set:
  duration_s: 120.0
  layout: composed
  sensors: {delay_steps: 1}
grid:
  plant.disturbance_case: [2, 3]
  resolution:                     # pitch counts per revolution; yaw twice that (like the Quanser encoders)
    "3000": {sensors.theta.counts_per_rev: 3000, sensors.psi.counts_per_rev: 6000}
    "12000": {sensors.theta.counts_per_rev: 12000, sensors.psi.counts_per_rev: 24000}
  noise:                          # white noise, 1 sigma [rad], both axes
    "0": {sensors.theta.noise_stddev_rad: 0.0, sensors.psi.noise_stddev_rad: 0.0}
    "0.001": {sensors.theta.noise_stddev_rad: 0.001, sensors.psi.noise_stddev_rad: 0.001}
  method:
    # preset-trained: the encoder (realistic) checkpoints, accepted on other sensors by allow_sensor_mismatch
    cnn_preset: {estimator: {name: cnn, options: {checkpoint_family: realistic, allow_sensor_mismatch: true}}}
    mlp_preset: {estimator: {name: mlp, options: {checkpoint_family: realistic, allow_sensor_mismatch: true}}}
    dnn_preset: {estimator: {name: dnn, options: {checkpoint_family: realistic, allow_sensor_mismatch: true}}}
    # no options: the selection rule picks the randomised family for sensors without checkpoints of their own
    mlp_randomised: {estimator: mlp}
    dnn_randomised: {estimator: dnn}
    kalman: {estimator: kalman}
    levant: {estimator: levant}
    backward_difference: {estimator: backward_difference}
    truth: {estimator: truth}
repeats: 20
seed: 1818
report:
  group_by: [method, resolution, noise, plant.disturbance_case]
  metrics: [iae_theta_window, iae_psi_window, vel_rmse_theta, vel_rmse_psi]
  ratio:
    reference: truth                # the oracle on the same seed and sensors
    baseline: backward_difference   # the target's second bound
    metrics: [iae_theta_window, iae_psi_window]
    against: [resolution, noise]    # the figure's x axes
    target: {reference: 1.10, baseline: 1.05}
