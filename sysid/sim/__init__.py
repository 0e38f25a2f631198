"""Quadrotor flight simulator with motion-capture sampling (ground truth for tests)."""

from .flight import EPOCH_NS, Flight
from .mocap import MocapParams
from .programs import (
    ReferenceProgram,
    hover,
    paper_identification_steps,
    paper_scenario_1,
    paper_scenario_2,
    random_steps,
)
from .quadrotor import QuadrotorParams, attitude_command, linear_pd_model, pd_force
from .scenarios import SCENARIOS, simulate_scenario
from .simulate import simulate

__all__ = [
    "EPOCH_NS",
    "Flight",
    "MocapParams",
    "QuadrotorParams",
    "ReferenceProgram",
    "SCENARIOS",
    "attitude_command",
    "hover",
    "linear_pd_model",
    "paper_identification_steps",
    "paper_scenario_1",
    "paper_scenario_2",
    "pd_force",
    "random_steps",
    "simulate",
    "simulate_scenario",
]
