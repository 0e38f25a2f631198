"""``sysid simulate``: fly a named scenario on the simulator and write it as a log."""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np

from sysid.errors import InputError
from sysid.data.logs import registry


def register(sub) -> None:
    from sysid.sim.scenarios import SCENARIOS

    p = sub.add_parser(
        "simulate",
        help="simulate a flight of a named scenario (steps, hover, Crazyflie-style inputs) and write it as a log",
        description="Fly a named scenario on the quadrotor simulator (mocap noise, attitude lag) "
        "and write the flight in one of the log formats the pipeline reads.",
    )
    p.add_argument("--out", required=True, help="output log file (a directory for bag2)")
    p.add_argument("--format", choices=sorted(registry.FORMATS), default=None,
                   help="log format (default: from the suffix; .mcap -> mcap, .bag -> bag1, .csv -> csv, "
                        ".ulg -> ulog)")
    p.add_argument("--seed", type=int, default=0, help="random seed (mocap noise, random programs)")
    p.add_argument("--scenario", choices=sorted(SCENARIOS), default="paper-steps", help="what to fly")
    p.add_argument("--truth", default=None, help="also write the ground truth arrays to this .npz file")
    p.add_argument("--force", action="store_true", help="overwrite an existing output")
    p.set_defaults(func=run)


_SUFFIX = {".mcap": "mcap", ".bag": "bag1", ".csv": "csv", ".ulg": "ulog"}


def run(args) -> int:
    from sysid.sim.scenarios import simulate_scenario

    out = Path(args.out)
    fmt = args.format or _SUFFIX.get(out.suffix.lower())
    if fmt is None:
        raise InputError(str(out), f"cannot tell the format from the suffix; pass --format {'|'.join(registry.FORMATS)}")
    if out.exists() and not args.force:
        raise InputError(str(out), "exists already; pass --force to overwrite it")
    flight = simulate_scenario(args.scenario, seed=args.seed)
    registry.module(fmt).write(flight, out)
    if args.truth:
        write_truth(flight, Path(args.truth))
    print(f"wrote {out} ({fmt}, scenario {args.scenario}, seed {args.seed}, "
          f"{flight.n_samples} frames, {(flight.t_ns[-1] - flight.t_ns[0]) / 1e9:.1f} s)")
    return 0


def write_truth(flight, path: Path) -> None:
    """Ground truth of ``flight`` as .npz (t_ns, position, velocity, quaternion, reference, meta)."""
    from sysid.atomic import atomic_file

    with atomic_file(path, "wb") as fh:
        np.savez(
            fh,
            t_ns=flight.t_ns,
            position=flight.truth_position,
            velocity=flight.truth_velocity,
            quaternion=flight.truth_quaternion,
            reference=flight.truth_reference,
            meta=np.array(json.dumps(flight.meta, sort_keys=True)),
        )
