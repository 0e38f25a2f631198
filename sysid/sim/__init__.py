"""Quadrotor flight simulator with motion-capture sampling (ground truth for tests)."""

from sysid.sim.crazyflie import crazyflie_mocap, crazyflie_plant
from sysid.sim.flight import EPOCH_NS, Flight
from sysid.sim.mocap import MocapParams, freeze_mask
from sysid.sim.programs import (
    ReferenceProgram,
    hover,
    paper_identification_steps,
    paper_scenario_1,
    paper_scenario_2,
    random_steps,
)
from sysid.sim.quadrotor import (
    LinearModel,
    QuadrotorParams,
    attitude_command,
    linear_ff_model,
    linear_pd_model,
    pd_force,
)
from sysid.sim.scenarios import SCENARIOS, simulate_scenario
from sysid.sim.simulate import simulate
from sysid.sim.trajectories import (
    Multisine,
    TrajectoryProgram,
    multisine,
    random_waypoints,
    smoothed_square,
)

__all__ = [
    "EPOCH_NS",
    "Flight",
    "LinearModel",
    "MocapParams",
    "Multisine",
    "QuadrotorParams",
    "ReferenceProgram",
    "SCENARIOS",
    "TrajectoryProgram",
    "attitude_command",
    "crazyflie_mocap",
    "crazyflie_plant",
    "freeze_mask",
    "hover",
    "linear_ff_model",
    "linear_pd_model",
    "multisine",
    "paper_identification_steps",
    "paper_scenario_1",
    "paper_scenario_2",
    "pd_force",
    "random_steps",
    "random_waypoints",
    "simulate",
    "simulate_scenario",
    "smoothed_square",
]
