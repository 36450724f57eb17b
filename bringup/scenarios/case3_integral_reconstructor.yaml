# Section V, case 3: constant oscillation phi = 0.3 sin(2 pi 0.5 t). The comparison scheme of the paper's [15]: velocities from an integral
# reconstructor inside the GPI only, no friction or velocity terms in the feedforward.
name: case3_integral_reconstructor
description: "case 3, integral_reconstructor scheme"
duration_s: 120.0
ts_s: 0.01
dt_s: 0.001
mode: lockstep
seed: 3007
plant:
  disturbance_case: 3
loop: controller
controller:
  name: integral_reconstructor
