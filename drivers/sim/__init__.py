"""The simulated warehouse behind the fake lidars: world geometry, robot motion, sensor models.

`Simulator(default_warehouse(), default_trajectory(), SENSORS["rplidar"]).scan(i)` renders the
i-th revolution with its true laser pose; the fake devices encode it in their byte protocols.
"""

from drivers.sim.sensor import SENSORS, SensorModel
from drivers.sim.simulator import SimScan, Simulator
from drivers.sim.trajectory import ConstantTwist, Motion, Trajectory, default_trajectory
from drivers.sim.world import Mover, World, default_warehouse

__all__ = [
    "SENSORS",
    "ConstantTwist",
    "Motion",
    "Mover",
    "SensorModel",
    "SimScan",
    "Simulator",
    "Trajectory",
    "World",
    "default_trajectory",
    "default_warehouse",
]
