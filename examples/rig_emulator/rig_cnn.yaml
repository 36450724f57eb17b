# The paper's scheme fed by the CNN, closing the loop around a plant the user starts: the rig emulator
# (examples/rig_emulator/rig_emulator_node.py) or a real rig's driver (docs/plant.md). The bringup starts no
# plant: it waits (timeouts.startup_s) for a publisher on /heli/measurement and a subscriber on /heli/command,
# calls /rig_emulator/start, and records what arrives. Real time: a rig runs on its own clock.
name: rig_cnn
description: feedforward_estimates scheme with the CNN around an external plant (the rig emulator), real time
duration_s: 20.0
ts_s: 0.01
mode: realtime
seed: 7
plant:
  external: true
  name: rig_emulator
loop: controller
controller:
  name: feedforward_estimates
estimator: cnn
