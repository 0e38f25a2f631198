"""Every option is declared once (issue 27): an option that two options classes share is the same
declaration (``sysid.options.declared``: one default, one help, one converter), never a copy."""

from __future__ import annotations

import dataclasses
import importlib
import pkgutil

import sysid
from sysid.options import _KEY, Options

DIFFERENT = {
    "frame": "ingest: the log's frame; design: the frame of the flights written",
    "rate": "ingest: the resampling grid; bundle: the estimator's rate; design: the setpoint rate",
    "seed": "scenario: the simulator's noise; design: the random phases of the excitation",
    "format": "ingest: the format of the log read (default detected); simulate: of the log written (default "
              "from the suffix)",
    "accept_below_thresholds": "bundle: bundle a model below its thresholds; export-c: export a bundle whose "
                               "verdict is red",
    "force": "run: re-run the selected stages even when fresh; simulate: overwrite a log sysid wrote",
    "workers": "run: processes of the LocalCluster that runs stale stages (default 2, executor 'dask'); fleet: "
               "processes for a fleet's merges (default 0: in this process)",
    "scheduler": "run: the Dask cluster that runs stale stages; fleet: the one that runs a fleet's merges",
    "duration": "design: each flight's excitation [s] (5 s to 1 h, default 30); simulate: the whole flight's "
                "length [s] (default the scenario's own)",
    "plots": "fleet: the fleet report's four figures (the table stays); scenario: the flight's three PNGs "
             "(metrics.json stays)",
}
"""Names that two classes use for different things (each declared once in its class)."""

NARROWED = {("order", "FleetOptions"): "no 'auto' (a fleet's merged identification cannot choose the order on "
                                       "held-out data), default 6; its converter calls IdentifyOptions' own"}
"""An option of another class's name with a narrower domain, by design."""


def _classes() -> set:
    found = set()
    for info in pkgutil.walk_packages(sysid.__path__, "sysid."):
        if info.name.startswith("sysid.cli") or info.name.endswith("__main__"):
            continue
        module = importlib.import_module(info.name)
        for value in vars(module).values():
            if isinstance(value, type) and issubclass(value, Options) and value is not Options:
                found.add(value)
    return found


def test_a_shared_option_is_one_declaration():
    by_name = {}
    classes = _classes()
    assert {"IdentifyOptions", "N4SIDOptions", "FleetOptions", "BundleOptions", "ErgParameters",
            "IngestOptions", "ReaderOptions"} <= {c.__name__ for c in classes}
    for cls in classes:
        for f in dataclasses.fields(cls):
            if _KEY in f.metadata:
                by_name.setdefault(f.name, []).append((cls.__name__, f.metadata[_KEY], f.default))
    copies = {}
    for name, decls in by_name.items():
        decls = [d for d in decls if (name, d[0]) not in NARROWED]
        if name in DIFFERENT or len(decls) < 2:
            continue
        if len({id(spec) for _, spec, _ in decls}) > 1:
            copies[name] = [cls for cls, _, _ in decls]
    assert copies == {}, f"declared more than once: {copies}"


def test_the_governor_parameters_and_their_rule_come_from_one_place():
    from sysid.deploy.bundle import ErgParameters
    from sysid.deploy.stage import BundleOptions
    from sysid.errors import ParameterError

    import pytest

    assert BundleOptions().erg_parameters() == ErgParameters()
    for bad in (BundleOptions(zeta=0.3, delta=0.4), ErgParameters(zeta=0.3, delta=0.4)):
        with pytest.raises(ParameterError, match="must exceed delta") as info:
            bad.validated()
        assert info.value.parameter == "zeta"
