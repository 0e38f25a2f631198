"""``sysid scenario BUNDLE --scenario paper-1|paper-2 --out DIR [--seed N]``.

Flies one of the seed paper's scenarios on the nonlinear simulator with the
bundle's governor in the loop; writes ``metrics.json`` (``min_margin``,
``final_error``, ``settle_time``) and PNG plots into ``DIR`` atomically.
"""

from __future__ import annotations

import json
import math

from ..atomic import atomic_dir
from ..errors import InputError


class ScenarioError(InputError):
    """The bundle cannot be flown (unreadable, or no constraint of the scenario)."""


def register(subparsers) -> None:
    p = subparsers.add_parser("scenario", help="fly a paper scenario in closed loop with the governor")
    p.add_argument("bundle", help="bundle.json")
    p.add_argument("--scenario", required=True, choices=["paper-1", "paper-2"])
    p.add_argument("--out", required=True, help="output directory")
    p.add_argument("--seed", type=int, default=0, help="simulator seed (mocap noise, jitter)")
    p.add_argument("--plant", default="ardrone", choices=("ardrone", "crazyflie"),
                   help="simulated vehicle: the paper's AR Drone, or the Crazyflie-class profile "
                        "(30 ms latency, 100 Hz position-only mocap that freezes) (default: ardrone)")
    p.add_argument("--circulation", type=float, default=0.0,
                   help="tangential gain around cylinders (0 = the paper's field)")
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
    from ..scenario import run_scenario
    from ..scenario_plots import write_plots

    from ..outputs import check_out

    check_out(args.out, stage="scenario", inputs=[args.bundle])
    bundle = _load(args.bundle)
    if not bundle.walls and not bundle.cylinders:
        raise ScenarioError(args.bundle, "the bundle has no constraint to fly against")
    if not (args.circulation >= 0 and math.isfinite(args.circulation)):
        raise ScenarioError("--circulation", f"must be a finite number >= 0, got {args.circulation}")
    from ..scenario import plant_profile

    plant, mocap, latency = plant_profile(args.plant)
    result = run_scenario(bundle, args.scenario, seed=args.seed, circulation=args.circulation,
                          plant=plant, mocap=mocap, latency=latency)
    with atomic_dir(args.out) as tmp:
        (tmp / "metrics.json").write_text(json.dumps(result.metrics, indent=2, sort_keys=True) + "\n")
        write_plots(result, bundle, tmp)
    m = result.metrics
    margins = ", ".join(f"{k} {v:+.3f} m" for k, v in m["min_margin"].items())
    settle = "not settled" if m["settle_time"] is None else f"settled in {m['settle_time']:.2f} s"
    print(f"{args.scenario}: min margin {margins}; final error {m['final_error']:.3f} m; {settle}")
    return 0
