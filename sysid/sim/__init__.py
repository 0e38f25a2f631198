"""Quadrotor flight simulator with motion-capture sampling (ground truth for tests)."""

from .crazyflie import crazyflie_mocap, crazyflie_plant
from .flight import EPOCH_NS, Flight
from .mocap import MocapParams, freeze_mask
from .programs import (
    ReferenceProgram,
    hover,
    paper_identification_steps,
    paper_scenario_1,
    paper_scenario_2,
    random_steps,
)
from .quadrotor import (
    LinearModel,
    QuadrotorParams,
    attitude_command,
    linear_ff_model,
    linear_pd_model,
    pd_force,
)
from .scenarios import SCENARIOS, simulate_scenario
from .simulate import simulate
from .trajectories import (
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
