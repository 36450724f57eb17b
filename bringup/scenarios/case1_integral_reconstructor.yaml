# Section V, case 1: no disturbance (phi = 0). The comparison scheme of the paper's [15]: velocities from an integral
# reconstructor inside the GPI only, no friction or velocity terms in the feedforward.
name: case1_integral_reconstructor
description: "case 1, integral_reconstructor scheme"
duration_s: 120.0
ts_s: 0.01
dt_s: 0.001
mode: lockstep
seed: 1007
plant:
  disturbance_case: 1
loop: controller
controller:
  name: integral_reconstructor
