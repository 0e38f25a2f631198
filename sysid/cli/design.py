"""``sysid design --geofence FENCE --out DIR``: identification flights for the lab's room.

Writes one setpoint CSV per signal (``t,x,y,z[,vx,vy,vz]``: multisine, PRBS and steps by
default) that a Crazyflie (cflib) or PX4 offboard script streams at ``--rate`` Hz, every
setpoint ``--margin`` inside the geofence around its ``start`` (or ``--center``), and
DIR/design.json: the signals, amplitude, bandwidth and each axis's persistently exciting
order.  Positions are in the bundle frame (x north, y east, z down) unless ``--frame enu``.
"""

from __future__ import annotations

from sysid.experiment import DesignOptions


def register(subparsers) -> None:
    p = subparsers.add_parser("design", help="design identification flights inside a geofence (setpoint CSVs)",
                              description=__doc__.split("\n\n", 1)[1])
    p.add_argument("--geofence", required=True, metavar="FENCE", help="geofence TOML (its start is the centre)")
    p.add_argument("--out", required=True, metavar="DIR", help="output directory")
    DesignOptions.add_arguments(p)
    p.set_defaults(func=run, options=DesignOptions)


def run(args) -> int:
    from sysid import experiment

    result = experiment.run(args.geofence, args.out, DesignOptions.from_args(args))
    for f in result["design"]["flights"]:
        pe = f["persistently_exciting_order"]
        print(f"{f['flight']}.csv: {f['signal']}, {f['seconds']:.1f} s, amplitude {f['amplitude_m']:g} m up to "
              f"{f['bandwidth_hz']:g} Hz, clearance {f['clearance_m']:.2f} m, persistently exciting order "
              + "/".join(str(pe[a]) for a in "xyz") + " (x/y/z)")
    print(f"wrote {args.out} (design.json)")
    return 0
