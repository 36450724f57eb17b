# Case 2 closed by a controller node the user starts (examples/external_controller): the bringup starts no
# controller, records /heli/command and waits (timeouts.startup_s) for a publisher on it.
name: case2_external_controller
description: Case 2, an external controller node (PD example), no estimator
seed: 7
duration_s: 120.0
plant:
  disturbance_case: 2
loop: controller
controller:
  external: true
  name: my_pd
