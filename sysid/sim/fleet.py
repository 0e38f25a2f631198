"""A simulated fleet: N vehicles x M flights of the simulated AR Drone, one vehicle with a tired motor.

    python -m sysid.sim.fleet OUTDIR --vehicles 10 --flights 20 [--degraded veh-03] [--jobs 2]

writes ``OUTDIR/<vehicle>/flight-NN.mcap`` (ROS 2 CDR MCAP, the ``mcap`` format of
:mod:`sysid.data.logs.registry`) and ``OUTDIR/fleet-manifest.json`` (every log, its
vehicle and plant).  The vehicle id is in the path and in the log itself: an MCAP
metadata record ``fleet`` with keys ``vehicle``, ``flight``, ``degraded`` and
``motor_effectiveness`` (:func:`read_vehicle_id` reads it back).

Plants.  Every vehicle is the seed paper's AR Drone (:class:`QuadrotorParams` defaults),
with a manufacturing spread: mass x U(0.97, 1.03) drawn per vehicle from the fleet seed.

The degraded motor.  A worn motor delivers only a fraction ``eta`` (default
:data:`DEGRADED_EFFECTIVENESS` = 0.55) of the thrust it is commanded.  In the model of
:mod:`sysid.sim.quadrotor` the position loop's force is ``-Kp (p - v) - Kd p_dot``, so
the loss scales both gains: ``Kp -> eta Kp``, ``Kd -> eta Kd`` (every axis: the thrust
vector is what tilts the drone), and the inner attitude loop, driven by the same
motors, slows: ``attitude_tau -> attitude_tau / eta``.  The hover trim is assumed to
be re-learned by the autopilot (gravity is still compensated), so the DC gain stays
one and what changes is the dynamics: the closed-loop poles of ``m s^2 + eta Kd s +
eta Kp`` move towards the origin (x: -0.53 +- 0.88j rad/s -> -0.29 +- 0.71j at eta =
0.55), i.e. a slower dominant pole.  That is what the fleet statistics should find.

Flights.  Each flight takes off to (0, 0, -1.2) m, flies ``steps`` single-axis steps
(every axis at least once, random order, +-U(0.2, 0.6) m, held U(2, 4) s), and lands;
mocap at 120 Hz with the default noise.  Flight ``f`` of vehicle ``v`` is seeded from
``(seed, v, f)``: the fleet is reproducible bit for bit.
"""

from __future__ import annotations

import argparse
import dataclasses
import json
import os
import sys
from concurrent.futures import ProcessPoolExecutor
from pathlib import Path

import numpy as np

from sysid.atomic import write_json
from sysid.errors import InputError, ParameterError
from sysid.sim.programs import ReferenceProgram
from sysid.sim.quadrotor import QuadrotorParams
from sysid.sim.simulate import simulate

DEGRADED_EFFECTIVENESS = 0.55
"""Fraction of the commanded thrust the degraded vehicle's motors deliver."""
METADATA_NAME = "fleet"
BASE = (0.0, 0.0, -1.2)


def vehicle_ids(n: int) -> list[str]:
    """``veh-00``, ``veh-01``, ..."""
    return [f"veh-{k:02d}" for k in range(int(n))]


def default_degraded(n: int) -> str:
    """The degraded vehicle when none is named: ``veh-03`` (the last one in a smaller fleet)."""
    return vehicle_ids(n)[min(3, int(n) - 1)]


def vehicle_plant(index: int, seed: int = 0, degraded: bool = False,
                  effectiveness: float = DEGRADED_EFFECTIVENESS) -> QuadrotorParams:
    """The plant of vehicle ``index``: the AR Drone with its mass spread, and the motor loss if degraded."""
    rng = np.random.default_rng(np.random.SeedSequence([int(seed), int(index), 7]))
    nominal = QuadrotorParams()
    plant = dataclasses.replace(nominal, mass=nominal.mass * float(rng.uniform(0.97, 1.03)))
    if degraded:
        eta = float(effectiveness)
        plant = dataclasses.replace(plant, kp=tuple(eta * k for k in plant.kp), kd=tuple(eta * k for k in plant.kd),
                                    attitude_tau=plant.attitude_tau / eta)
    return plant


def flight_program(seed_seq, steps: int = 6) -> ReferenceProgram:
    """Take-off, ``steps`` single-axis steps (every axis at least once), landing."""
    rng = np.random.default_rng(seed_seq)
    steps = max(3, int(steps))
    axes = list(rng.permutation(3)) + list(rng.integers(0, 3, steps - 3))
    base = np.array(BASE)
    times, positions, t = [0.0], [(0.0, 0.0, 0.0)], 1.0
    times.append(t)
    positions.append(tuple(base))
    t += 4.0
    for axis in axes:
        target = base.copy()
        a = float(rng.uniform(0.2, 0.6)) * (1.0 if rng.random() < 0.5 else -1.0)
        if axis == 2 and base[2] + a > -0.5:
            a = -a
        target[axis] += a
        times.append(t)
        positions.append(tuple(target))
        t += float(rng.uniform(2.0, 4.0))
    times.append(t)
    positions.append((base[0], base[1], 0.0))
    t += 4.0
    return ReferenceProgram(np.array(times), np.array(positions), duration=t, name="fleet-steps")


def simulate_flight(vehicle_index: int, flight: int, *, seed: int = 0, degraded: bool = False,
                    effectiveness: float = DEGRADED_EFFECTIVENESS, steps: int = 6):
    """One flight of one vehicle (a :class:`sysid.sim.flight.Flight`)."""
    plant = vehicle_plant(vehicle_index, seed, degraded, effectiveness)
    seq = np.random.SeedSequence([int(seed), int(vehicle_index), int(flight)])
    program = flight_program(seq, steps)
    flight_seed = int(seq.generate_state(1)[0])
    f = simulate(program, plant=plant, seed=flight_seed)
    return dataclasses.replace(f, meta={**f.meta, "scenario": "fleet-steps"})


def write_flight_log(flight, path, fleet_meta: dict) -> Path:
    """Write ``flight`` as a ROS 2 MCAP with an extra ``fleet`` metadata record (atomic)."""
    from sysid.data import writers

    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    writers.write("mcap", flight, path, metadata={METADATA_NAME: fleet_meta})
    return path


def read_vehicle_id(path) -> str:
    """The vehicle id of a fleet log, from its ``fleet`` metadata record.

    Raises :class:`InputError` naming the file if it has none."""
    from mcap.reader import make_reader

    try:
        with open(path, "rb") as fh:
            for record in make_reader(fh).iter_metadata():
                if record.name == METADATA_NAME and "vehicle" in record.metadata:
                    return record.metadata["vehicle"]
    except OSError as exc:
        raise InputError(str(path), f"cannot read: {exc.strerror}") from None
    except Exception as exc:  # mcap raises its own errors on a damaged file
        raise InputError(str(path), f"not a readable MCAP file ({type(exc).__name__}: {exc})") from None
    raise InputError(str(path), f"has no '{METADATA_NAME}' metadata record with a vehicle id")


def _one(job):
    out, vid, index, flight, seed, degraded, eta, steps = job
    f = simulate_flight(index, flight, seed=seed, degraded=degraded, effectiveness=eta, steps=steps)
    path = Path(out) / vid / f"flight-{flight:02d}.mcap"
    write_flight_log(f, path, {"vehicle": vid, "flight": flight, "degraded": degraded,
                               "motor_effectiveness": eta if degraded else 1.0})
    return str(path), f.n_samples


def write_fleet(out, vehicles: int = 10, flights: int = 20, *, degraded: str | None = None, seed: int = 0,
                effectiveness: float = DEGRADED_EFFECTIVENESS, steps: int = 6, jobs: int = 1,
                quiet: bool = False) -> dict:
    """Simulate and write the fleet; returns the manifest (also written to ``out/fleet-manifest.json``).

    Manifest: ``{"vehicles": {id: {"degraded", "plant", "logs": [relative paths]}}, "degraded": id, ...}``."""
    if not (isinstance(vehicles, int) and vehicles >= 1):
        raise ParameterError("vehicles", f"must be a positive integer, got {vehicles!r}")
    if not (isinstance(flights, int) and 1 <= flights <= 99):
        raise ParameterError("flights", f"must be an integer in 1..99, got {flights!r}")
    if not (0.0 < effectiveness <= 1.0):
        raise ParameterError("effectiveness", f"must be in (0, 1], got {effectiveness!r}")
    ids = vehicle_ids(vehicles)
    degraded = default_degraded(vehicles) if degraded is None else degraded
    if degraded not in ids and degraded != "none":
        raise ParameterError("degraded", f"unknown vehicle {degraded!r}; expected one of {ids[0]}..{ids[-1]} or 'none'")
    out = Path(out)
    jobs_list = [(str(out), vid, k, f, seed, vid == degraded, effectiveness, steps)
                 for k, vid in enumerate(ids) for f in range(1, flights + 1)]
    if jobs > 1:
        with ProcessPoolExecutor(max_workers=int(jobs)) as pool:
            results = list(pool.map(_one, jobs_list, chunksize=4))
    else:
        results = [_one(j) for j in jobs_list]
    manifest = {"seed": seed, "flights_per_vehicle": flights, "degraded": None if degraded == "none" else degraded,
                "motor_effectiveness": effectiveness, "degradation_model": "Kp, Kd x eta; attitude_tau / eta",
                "vehicles": {}}
    for k, vid in enumerate(ids):
        plant = vehicle_plant(k, seed, vid == degraded, effectiveness)
        manifest["vehicles"][vid] = {"degraded": vid == degraded, "plant": plant.to_dict(), "logs": []}
    for (path, n), job in zip(results, jobs_list):
        manifest["vehicles"][job[1]]["logs"].append(os.path.relpath(path, out))
        if not quiet:
            print(f"wrote {path} ({n} frames)")
    write_json(out / "fleet-manifest.json", manifest)
    return manifest


def main(argv=None) -> int:
    from sysid.options import flags

    ap = argparse.ArgumentParser(prog="python -m sysid.sim.fleet", description=__doc__.splitlines()[0])
    ap.add_argument("out", help="output directory (OUT/<vehicle>/flight-NN.mcap)")
    ap.add_argument("--vehicles", type=int, default=10)
    ap.add_argument("--flights", type=int, default=20)
    ap.add_argument("--degraded", default=None, help="vehicle with the tired motor (default veh-03; 'none')")
    ap.add_argument("--effectiveness", type=float, default=DEGRADED_EFFECTIVENESS,
                    help="fraction of commanded thrust the degraded motors deliver")
    ap.add_argument("--steps", type=int, default=6, help="steps per flight (>= 3)")
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--jobs", type=int, default=1, help="processes simulating flights")
    ap.add_argument("--quiet", action="store_true")
    args = ap.parse_args(argv)
    try:
        m = write_fleet(args.out, args.vehicles, args.flights, degraded=args.degraded, seed=args.seed,
                        effectiveness=args.effectiveness, steps=args.steps, jobs=args.jobs, quiet=args.quiet)
    except InputError as exc:
        print(f"error: {exc.rendered(flags())}", file=sys.stderr)
        return 2
    print(json.dumps({"vehicles": len(m["vehicles"]), "flights_per_vehicle": m["flights_per_vehicle"],
                      "degraded": m["degraded"]}))
    return 0


if __name__ == "__main__":
    sys.exit(main())
