"""Named flights: a reference program plus default settings, flown by :func:`simulate`.

The ``paper-*``, ``random-steps`` and ``hover`` scenarios fly the seed paper's AR
Drone (:class:`QuadrotorParams` defaults) under its 120 Hz mocap; the ``cf-*``
scenarios fly the Crazyflie-class profile of :mod:`sysid.sim.crazyflie`:
trajectory setpoints with velocity feed-forward streamed at 100 Hz, 30 ms of
input latency, a 100 Hz position-only mocap with frozen frames.
"""

from __future__ import annotations

import dataclasses
import inspect
from dataclasses import dataclass, field
from typing import Callable

import numpy as np

from sysid.sim import crazyflie, programs, trajectories
from sysid.sim.flight import Flight
from sysid.sim.mocap import MocapParams
from sysid.sim.quadrotor import QuadrotorParams
from sysid.sim.simulate import simulate


@dataclass(frozen=True)
class Scenario:
    """A named flight.

    Attributes
    ----------
    name : str
    description : str
    program : callable ``program(seed, **kwargs) -> ReferenceProgram | TrajectoryProgram``
    plant : QuadrotorParams or None, default plant (None = the AR Drone defaults)
    mocap : MocapParams or None, default mocap (None = the OptiTrack-like defaults)
    settings : dict, default keywords of :func:`simulate` (e.g. ``latency``, ``ref_rate_hz``)
    """

    name: str
    description: str
    program: Callable[..., programs.ReferenceProgram | trajectories.TrajectoryProgram]
    plant: QuadrotorParams | None = None
    mocap: MocapParams | None = None
    settings: dict = field(default_factory=dict)


def _fixed(factory):
    def build(seed, **kwargs):
        return factory(**kwargs)

    build.__signature__ = inspect.signature(factory)
    return build


def _random_steps(seed, **kwargs):
    return programs.random_steps(np.random.default_rng(np.random.SeedSequence([int(seed), 1])), **kwargs)


_random_steps.__signature__ = inspect.Signature(
    [p for name, p in inspect.signature(programs.random_steps).parameters.items() if name != "rng"]
)


def _seeded(factory, stream):
    """``factory(rng, **kwargs)`` with a generator drawn from the flight seed and ``stream``."""

    def build(seed, **kwargs):
        return factory(np.random.default_rng(np.random.SeedSequence([int(seed), stream])), **kwargs)

    build.__signature__ = inspect.Signature(
        [p for name, p in inspect.signature(factory).parameters.items() if name != "rng"]
    )
    return build


def _planned(build, gain: float, lag: float):
    """``build`` whose programs publish the feed-forward of a planner (:class:`TrajectoryProgram`'s
    ``feedforward_gain`` and ``feedforward_lag``, overridable by keyword)."""

    def planned(seed, feedforward_gain=gain, feedforward_lag=lag, **kwargs):
        return dataclasses.replace(build(seed, **kwargs), feedforward_gain=feedforward_gain,
                                   feedforward_lag=feedforward_lag)

    params = [p for p in inspect.signature(build).parameters.values()]
    params += [inspect.Parameter(k, inspect.Parameter.KEYWORD_ONLY, default=v)
               for k, v in (("feedforward_gain", gain), ("feedforward_lag", lag))]
    planned.__signature__ = inspect.Signature(params)
    return planned


PLANNERS = {"cf-random": (1.0, 0.08), "cf-multisine": (0.7, 0.0), "cf-square": (0.9, 0.03)}
"""Each Crazyflie-class flight's planner, ``(feedforward_gain, feedforward_lag [s])``: the velocity
it publishes is not the derivative of the position it streams (a waypoint planner's lagged
velocity, a multisine script's under-scaled one), and differs between flights, as in real labs
(issue 23 item 9)."""

_CF = dict(
    plant=crazyflie.crazyflie_plant(),
    mocap=crazyflie.crazyflie_mocap(),
    settings={"latency": crazyflie.LATENCY, "ref_rate_hz": crazyflie.SETPOINT_RATE_HZ},
)

SCENARIOS: dict[str, Scenario] = {
    s.name: s
    for s in (
        Scenario(
            "paper-steps",
            "identification flight: take-off, consecutive steps along x, y, z, landing",
            _fixed(programs.paper_identification_steps),
        ),
        Scenario(
            "random-steps",
            "random single-axis steps about (0, 0, -1.2); the program depends on the seed",
            _random_steps,
        ),
        Scenario("hover", "take-off to (0, 0, -1.2) and hover", _fixed(programs.hover)),
        Scenario(
            "paper-1",
            "seed paper scenario 1, ungoverned: (0,0,-1.2), (-0.5,0.5,-1.2), (-1,-1,-1.2)",
            _fixed(programs.paper_scenario_1),
        ),
        Scenario(
            "paper-2",
            "seed paper scenario 2, ungoverned: (0,0,-0.9), (-1,1.2,-0.9)",
            _fixed(programs.paper_scenario_2),
        ),
        Scenario(
            "cf-square",
            "Crazyflie-class: laps of a 1 m square with minimum-jerk legs at three altitudes, "
            "a planner's velocity feed-forward, 30 ms latency, position-only 100 Hz mocap with freezes and dropouts",
            _planned(_fixed(trajectories.smoothed_square), *PLANNERS["cf-square"]),
            **_CF,
        ),
        Scenario(
            "cf-random",
            "Crazyflie-class: smooth spline through random waypoints (program depends on the seed), "
            "a planner's velocity feed-forward, 30 ms latency, position-only 100 Hz mocap with freezes and dropouts",
            _planned(_seeded(trajectories.random_waypoints, 3), *PLANNERS["cf-random"]),
            **_CF,
        ),
        Scenario(
            "cf-multisine",
            "Crazyflie-class: multisine on x, y, z at once (phases depend on the seed), "
            "a planner's velocity feed-forward, 30 ms latency, position-only 100 Hz mocap with freezes and dropouts",
            _planned(_seeded(trajectories.multisine, 4), *PLANNERS["cf-multisine"]),
            **_CF,
        ),
    )
}

_SIMULATE_KW = ("plant", "mocap", "duration", "x0", "governor", "ref_rate_hz", "substeps", "latency")
_PLANT_KW = tuple(f.name for f in dataclasses.fields(QuadrotorParams))
_MOCAP_KW = tuple(f.name for f in dataclasses.fields(MocapParams))


def simulate_scenario(name: str, seed: int = 0, **overrides) -> Flight:
    """Fly the scenario ``name``.

    Parameters
    ----------
    name : str, a key of :data:`SCENARIOS`
    seed : int, seeds the mocap draws (and the program of 'random-steps',
        'cf-random' and 'cf-multisine')
    **overrides : any keyword of :func:`simulate` (``plant``, ``mocap``,
        ``duration``, ``x0``, ``governor``, ``ref_rate_hz``, ``substeps``,
        ``latency``), any
        field of :class:`QuadrotorParams` or :class:`MocapParams` (e.g.
        ``attitude_tau=0``, ``dropout_probability=0.02``), or any keyword of
        the scenario's program factory (e.g. ``hold=10``).  Plant and mocap
        fields replace those of the scenario's own plant and mocap.

    Returns
    -------
    Flight, with ``meta['scenario'] = name``

    Raises
    ------
    ValueError : unknown scenario name (the message lists the known ones)
    TypeError : an override that nothing accepts
    """
    try:
        scenario = SCENARIOS[name]
    except KeyError:
        raise ValueError(f"unknown scenario {name!r}; known: {', '.join(SCENARIOS)}") from None
    program_kw = tuple(inspect.signature(scenario.program).parameters)
    sim, plant, mocap, prog = {}, {}, {}, {}
    for key, value in overrides.items():
        if key in _SIMULATE_KW:
            sim[key] = value
        elif key in _PLANT_KW:
            plant[key] = value
        elif key in _MOCAP_KW:
            mocap[key] = value
        elif key in program_kw:
            prog[key] = value
        else:
            allowed = sorted(set(_SIMULATE_KW + _PLANT_KW + _MOCAP_KW + program_kw))
            raise TypeError(f"simulate_scenario({name!r}): unknown override {key!r}; allowed: {', '.join(allowed)}")
    sim = {**scenario.settings, **sim}
    if scenario.plant is not None:
        sim.setdefault("plant", scenario.plant)
    if scenario.mocap is not None:
        sim.setdefault("mocap", scenario.mocap)
    if plant:
        sim["plant"] = dataclasses.replace(sim.get("plant", QuadrotorParams()), **plant)
    if mocap:
        sim["mocap"] = dataclasses.replace(sim.get("mocap", MocapParams()), **mocap)
    program = scenario.program(seed, **prog)
    flight = simulate(program, seed=seed, **sim)
    return dataclasses.replace(flight, meta={**flight.meta, "scenario": name})
