"""``sysid scenario BUNDLE --scenario NAME --out DIR [--seed N] [--circulation K] [--speed S]``.

Flies one of the seed paper's scenarios (``paper-1``, ``paper-2``) or one whose
geofence changes in flight (``pipe-appears``, ``net-moves``, ``obstacle-crosses``,
``l-room``: :mod:`sysid.closedloop.dynamic`) on the nonlinear simulator with the
bundle's governor in the loop; writes ``metrics.json`` (``min_margin``,
``final_error``, ``settle_time``) and PNG plots into ``DIR`` atomically.
"""

from __future__ import annotations

import json
import math

from sysid.atomic import atomic_dir
from sysid.errors import InputError


class ScenarioError(InputError):
    """The bundle cannot be flown (unreadable, or no constraint of the scenario)."""


def register(subparsers) -> None:
    p = subparsers.add_parser("scenario", help="fly a paper scenario in closed loop with the governor")
    p.add_argument("bundle", help="bundle.json")
    p.add_argument("--scenario", required=True,
                   choices=["paper-1", "paper-2", "pipe-appears", "net-moves", "obstacle-crosses", "l-room"])
    p.add_argument("--out", required=True, help="output directory")
    p.add_argument("--seed", type=int, default=0, help="simulator seed (mocap noise, jitter)")
    p.add_argument("--plant", default="ardrone", choices=("ardrone", "crazyflie"),
                   help="simulated vehicle: the paper's AR Drone, or the Crazyflie-class profile "
                        "(30 ms latency, 100 Hz position-only mocap that freezes) (default: ardrone)")
    p.add_argument("--circulation", type=float, default=0.0,
                   help="tangential gain around cylinders (0 = the paper's field)")
    p.add_argument("--speed", type=float, default=None, metavar="S",
                   help="obstacle speed of obstacle-crosses [m/s] (default: half the derived bound)")
    p.set_defaults(func=run)


def _load(path):
    from erg import load_bundle

    try:
        return load_bundle(path)
    except InputError:
        raise
    except (OSError, ValueError, KeyError, TypeError) as exc:
        raise ScenarioError(path, f"cannot use this bundle: {exc}") from None


def run(args) -> int:
    from sysid.closedloop.governed import run_scenario
    from sysid.closedloop.plots import write_plots

    from sysid.outputs import check_out

    check_out(args.out, stage="scenario", inputs=[args.bundle])
    bundle = _load(args.bundle)
    if not bundle.walls and not bundle.cylinders and not bundle.cells:
        raise ScenarioError(args.bundle, "the bundle has no constraint to fly against")
    if not (args.circulation >= 0 and math.isfinite(args.circulation)):
        raise ScenarioError("--circulation", f"must be a finite number >= 0, got {args.circulation}")
    if args.scenario in ("paper-1", "paper-2"):
        from sysid.closedloop.governed import plant_profile

        plant, mocap, latency = plant_profile(args.plant)
        result = run_scenario(bundle, args.scenario, seed=args.seed, circulation=args.circulation,
                              plant=plant, mocap=mocap, latency=latency)
        plots = lambda tmp: write_plots(result, bundle, tmp)  # noqa: E731
    else:
        from sysid.closedloop.dynamic import ScenarioUnsupported, run_dynamic_scenario, write_dynamic_plots

        if args.speed is not None and not (args.speed > 0 and math.isfinite(args.speed)):
            raise ScenarioError("--speed", f"must be a finite number > 0 [m/s], got {args.speed}")
        try:
            result = run_dynamic_scenario(bundle, args.scenario, seed=args.seed, circulation=args.circulation,
                                          speed=args.speed)
        except ScenarioUnsupported as exc:
            raise ScenarioError(args.bundle, str(exc)) from None
        plots = lambda tmp: write_dynamic_plots(result, tmp)  # noqa: E731
    with atomic_dir(args.out) as tmp:
        (tmp / "metrics.json").write_text(json.dumps(result.metrics, indent=2, sort_keys=True) + "\n")
        plots(tmp)
    m = result.metrics
    margins = ", ".join(f"{k} {v:+.3f} m" for k, v in m["min_margin"].items() if v is not None)
    settle = "not settled" if m["settle_time"] is None else f"settled in {m['settle_time']:.2f} s"
    print(f"{args.scenario}: min margin {margins}; final error {m['final_error']:.3f} m; {settle}")
    return 0
