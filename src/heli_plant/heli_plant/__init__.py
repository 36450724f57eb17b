"""heli_plant: the 2-DOF helicopter plant (pure core in :mod:`heli_plant.core`, ROS node in ``plant_node``)."""
