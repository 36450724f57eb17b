# Open-loop plant driven by the scripted PWM excitation (no feedback), case 1 (no disturbance).
# theta starts below the horizontal: open-loop pitch equilibria above it are unstable (gravity), so a
# start at the paper's theta(0) = 0.92 rad would swing over the top without a controller.
name: openloop_excitation
description: plant + scripted hover-multisine PWM, lockstep, recorded
duration_s: 120.0
ts_s: 0.01
dt_s: 0.001
mode: lockstep
seed: 1
loop: scripted
scripted:
  theta_bias_rad: -0.6
plant:
  disturbance_case: 1
  theta0_rad: -0.6
