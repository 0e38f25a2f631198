"""The scenario stage: a bundle in, a governed closed-loop flight's metrics and plots out.

:class:`ScenarioOptions` is the one definition of the stage's options (the
``sysid scenario`` flags, the pipeline's ``[scenarios]`` keys).
"""

from __future__ import annotations

import json
from dataclasses import dataclass

from sysid.closedloop.dynamic import SCENARIOS as DYNAMIC
from sysid.closedloop.governed import PLANTS, SCENARIOS as STATIC
from sysid.errors import InputError, ScenarioError
from sysid.options import Options, boolean, declared, integer, number, option, optional
from sysid.viz.options import ViewerOptions

NAMES = STATIC + DYNAMIC
MCAP = "scenario.mcap"
"""The Foxglove file of option ``mcap`` in the output directory."""
RRD = "scenario.rrd"
"""The Rerun recording of option ``rrd`` in the output directory."""


def _requests(value):
    """Waypoints ``[[x, y, z, hold], ...]`` (paper frame: z down, [m]; hold [s]) or text ``x,y,z,hold;...``."""
    import math

    if value is None:
        return None
    rows = [r.split(",") for r in value.split(";") if r.strip()] if isinstance(value, str) else list(value)
    out = []
    for i, row in enumerate(rows):
        try:
            x, y, z, hold = (float(v) for v in row)
        except (TypeError, ValueError):
            raise ValueError(f"request #{i + 1} must be [x, y, z, hold] (numbers), got {row!r}") from None
        if not all(math.isfinite(v) for v in (x, y, z, hold)) or hold <= 0:
            raise ValueError(f"request #{i + 1}: finite x, y, z [m] and a hold > 0 [s] needed, got {row!r}")
        out.append((x, y, z, hold))
    if not out:
        raise ValueError("needs at least one request [x, y, z, hold]")
    return tuple(out)


def _path(value) -> str:
    if not isinstance(value, str) or not value.strip():
        raise ValueError(f"must be the path of a model.json, got {value!r}")
    return value


def requests_program(requests, name: str = "requests"):
    """The reference program of waypoints held in turn (the first from take-off)."""
    import numpy as np

    from sysid.sim.programs import ReferenceProgram

    holds = np.array([r[3] for r in requests])
    times = np.concatenate([[0.0], np.cumsum(holds)[:-1]])
    return ReferenceProgram(times, np.array([r[:3] for r in requests]), float(holds.sum()), name)


@dataclass(frozen=True)
class ScenarioOptions(Options):
    """How a scenario is flown."""

    stage = "scenarios"
    seed: int = option(0, "simulator seed (mocap noise, jitter)", convert=integer(minimum=0), metavar="N")
    plant: str = option("ardrone", "vehicle flown: the paper's AR Drone or the Crazyflie-class profile (30 ms "
                                   "latency, 100 Hz position-only mocap that freezes) on the nonlinear simulator, "
                                   "or 'model': the identified model itself (the bundle's, or plant_model)",
                        choices=PLANTS)
    plant_model: str | None = option(None, "model.json flown as the plant with plant 'model' (e.g. a higher-order "
                                           "model from other flights; default the bundle's own)",
                                     convert=optional(_path), metavar="PATH")
    circulation: float = option(0.0, "tangential gain around cylinders (0 = the paper's field)",
                                convert=number(0.0), metavar="K")
    speed: float | None = option(None, "obstacle speed of obstacle-crosses [m/s] (automatic: half the derived "
                                       "bound)", convert=optional(number(0.0, strict_min=True)), metavar="S")
    requests: tuple | None = option(None, "the lab's own flight: waypoints [x, y, z, hold] held in turn (paper "
                                          "frame, z down [m]; hold [s]); any scenario name then labels it",
                                    convert=_requests, metavar="x,y,z,hold;...", kind="list of [x, y, z, hold]")
    plots: bool = option(True, "write the PNG plots (top view, time series, margin); off: metrics.json (and the "
                               "viewer files) only, for batches of flights no one looks at", convert=boolean,
                         negated=True)
    mcap: bool = declared(ViewerOptions, "mcap")
    rrd: bool = declared(ViewerOptions, "rrd")


def load(path):
    """A bundle.json, loaded; a bad one is a ScenarioError naming it."""
    from erg import load_bundle

    try:
        return load_bundle(path)
    except InputError:
        raise
    except (OSError, ValueError, KeyError, TypeError) as exc:
        raise ScenarioError(path, f"cannot use this bundle: {exc}") from None


def fly(bundle, scenario: str, options: ScenarioOptions | None = None):
    """Fly ``scenario`` with a loaded :class:`erg.Bundle`; returns ``(result, write_plots(dir))``."""
    from sysid.closedloop.plots import write_plots

    options = (options or ScenarioOptions()).validated()
    if options.requests is not None:
        from sysid.closedloop.governed import plant_profile, run_scenario

        plant, mocap, latency = plant_profile(options.plant, bundle, options.plant_model)
        result = run_scenario(bundle, "requests", seed=options.seed, circulation=options.circulation, plant=plant,
                              mocap=mocap, latency=latency, program=requests_program(options.requests, scenario))
        return result, lambda tmp: write_plots(result, bundle, tmp)
    if scenario not in NAMES:
        raise InputError("scenario", f"must be one of {', '.join(NAMES)} (or give requests), got {scenario!r}")
    if scenario in STATIC:
        from sysid.closedloop.governed import plant_profile, run_scenario

        plant, mocap, latency = plant_profile(options.plant, bundle, options.plant_model)
        result = run_scenario(bundle, scenario, seed=options.seed, circulation=options.circulation,
                              plant=plant, mocap=mocap, latency=latency)
        return result, lambda tmp: write_plots(result, bundle, tmp)
    from sysid.closedloop.dynamic import ScenarioUnsupported, run_dynamic_scenario, write_dynamic_plots

    if options.plant != "ardrone":
        raise InputError("plant", f"the dynamic scenario {scenario!r} flies the simulator's AR Drone only "
                                  f"(plant {options.plant!r}); use a paper scenario or requests")

    try:
        result = run_dynamic_scenario(bundle, scenario, seed=options.seed, circulation=options.circulation,
                                      speed=options.speed)
    except ScenarioUnsupported as exc:
        raise ScenarioError("bundle", str(exc)) from None
    return result, lambda tmp: write_dynamic_plots(result, tmp)


def run(bundle, scenario: str, out, options: ScenarioOptions | None = None):
    """Fly ``scenario`` with ``bundle`` (bundle.json) and write ``out/``: metrics.json, the plots (unless
    ``options.plots`` is off), scenario.mcap with ``options.mcap``, scenario.rrd with ``options.rrd``."""
    from sysid.atomic import atomic_dir
    from sysid.outputs import check_out

    options = (options or ScenarioOptions()).validated()
    if scenario not in NAMES and options.requests is None:
        raise InputError("scenario", f"must be one of {', '.join(NAMES)} (or give requests), got {scenario!r}")
    check_out(out, stage="scenarios", inputs=[str(bundle)])
    loaded = load(bundle)
    if not loaded.walls and not loaded.cylinders and not loaded.cells:
        raise ScenarioError(bundle, "the bundle has no constraint to fly against")
    try:
        result, plots = fly(loaded, scenario, options)
    except ScenarioError as exc:
        raise ScenarioError(bundle, exc.marked) from None
    with atomic_dir(out) as tmp:
        (tmp / "metrics.json").write_text(json.dumps(result.metrics, indent=2, sort_keys=True) + "\n")
        if options.plots:
            plots(tmp)
        if options.mcap or options.rrd:
            from sysid.closedloop.views import scenario_scene
            from sysid.viz import foxglove, rrd

            scene = scenario_scene(result, loaded)
            if options.mcap:
                foxglove.write(scene, tmp / MCAP)
            if options.rrd:
                rrd.write(scene, tmp / RRD)
    return result


def summary_line(scenario: str, result) -> str:
    m = result.metrics
    margins = ", ".join(f"{k} {v:+.3f} m" for k, v in m["min_margin"].items() if v is not None)
    settle = "not settled" if m["settle_time"] is None else f"settled in {m['settle_time']:.2f} s"
    line = f"{scenario}: min margin {margins}; final error {m['final_error']:.3f} m; {settle}"
    if "held_steps" in m:
        arrival = "never arrived" if m["arrival_time"] is None else f"arrived in {m['arrival_time']:.2f} s"
        line += f"; {arrival}; held {m['held_steps']}, violation {m['violation_steps']} of {m['frames']} frames"
    return line
