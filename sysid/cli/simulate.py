"""``sysid simulate``: fly a named scenario on the simulator and write it as a log.

An existing output (the log, a Motive export's side reference, the ``--truth``
file) is refused without ``--force``.  ``--force`` recomputes sysid's own
output, it never overwrites anything else: a file only while the record beside
it lists it as written by sysid, byte for byte (:func:`sysid.ownership.foreign_file`;
every file written here is added to that record), a bag2 directory only when
it is an earlier bag of sysid, unchanged (:func:`sysid.ownership.foreign`).  A
symbolic link is never written through or replaced, and ``--truth`` may not be
one of the log's own paths.
"""

from __future__ import annotations


def register(sub) -> None:
    from sysid.sim.stage import SimulateOptions

    p = sub.add_parser(
        "simulate",
        help="simulate a flight of a named scenario (steps, hover, Crazyflie-style inputs) and write it as a log",
        description="Fly a named scenario on the quadrotor simulator (mocap noise, attitude lag) "
        "and write the flight in one of the log formats the pipeline reads.",
    )
    p.add_argument("--out", required=True, help="output log file (a directory for bag2)")
    SimulateOptions.add_arguments(p)
    p.set_defaults(func=run)


def run(args) -> int:
    from sysid.sim.stage import SimulateOptions
    from sysid.sim.stage import run as simulate

    options = SimulateOptions.from_args(args)
    flight, fmt = simulate(args.out, options)
    print(f"wrote {args.out} ({fmt}, scenario {options.scenario}, seed {options.seed}, "
          f"{flight.n_samples} frames, {(flight.t_ns[-1] - flight.t_ns[0]) / 1e9:.1f} s)")
    return 0
