"""heli_controller: feedforward-GPI controller (core in :mod:`heli_controller.core`) and the scripted commander."""
