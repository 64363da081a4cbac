"""The simulated warehouse behind the fake lidars: world geometry, robot motion, sensor models.

`Simulator(default_warehouse(), default_trajectory(), SENSORS["rplidar"]).scan(i)` renders the
i-th revolution with its true laser pose; the fake devices encode it in their byte protocols.
`make_scenario(name)` gives the hard cases (fast turns, a bare corridor, periodic racks, people)
as a world and a `PathMotion` route; `WheelOdometry` is the robot base's drifting odometry.
"""

from drivers.sim.odometry import WheelOdometry
from drivers.sim.path import Arc, Leg, LegTiming, PathMotion, Spin, Straight, Wait
from drivers.sim.scenarios import SCENARIOS, Scenario, make_scenario
from drivers.sim.sensor import SENSORS, SensorModel
from drivers.sim.simulator import SimScan, Simulator
from drivers.sim.trajectory import ConstantTwist, Motion, Trajectory, default_trajectory
from drivers.sim.world import (
    Mover,
    World,
    corridor_world,
    default_warehouse,
    rack_aisle_world,
)

__all__ = [
    "SCENARIOS",
    "SENSORS",
    "Arc",
    "ConstantTwist",
    "Leg",
    "LegTiming",
    "Motion",
    "Mover",
    "PathMotion",
    "Scenario",
    "SensorModel",
    "SimScan",
    "Simulator",
    "Spin",
    "Straight",
    "Trajectory",
    "Wait",
    "WheelOdometry",
    "World",
    "corridor_world",
    "default_trajectory",
    "default_warehouse",
    "make_scenario",
    "rack_aisle_world",
]
