# Section V, case 2: random tail-rotor incidence steps (seeded). The comparison scheme of the paper's [15]: velocities from an integral
# reconstructor inside the GPI only, no friction or velocity terms in the feedforward.
name: case2_integral_reconstructor
description: "case 2, integral_reconstructor scheme"
duration_s: 120.0
ts_s: 0.01
dt_s: 0.001
mode: lockstep
seed: 2007
plant:
  disturbance_case: 2
loop: controller
controller:
  name: integral_reconstructor
