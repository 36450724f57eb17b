"""Plant core: no rclpy. Eq. (6) (``heli_common.model``) integrated by RK4 (``kernels``), disturbance cases,
sensors, the sampled plant."""

from heli_plant.core.disturbance import (
    Disturbance,
    NoDisturbance,
    RandomStepDisturbance,
    SinusoidDisturbance,
    make_disturbance,
)
from heli_plant.core.dynamics import heli_rhs
from heli_plant.core.simulator import PlantConfig, PlantSimulator, Saturation

__all__ = [
    "heli_rhs",
    "Disturbance",
    "NoDisturbance",
    "RandomStepDisturbance",
    "SinusoidDisturbance",
    "make_disturbance",
    "PlantConfig",
    "PlantSimulator",
    "Saturation",
]
