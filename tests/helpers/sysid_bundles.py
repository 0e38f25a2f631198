"""Bundles as sysid writes them: the published appendix model and models identified on a shipped
sample log (the demo's path: ingest, identify, certify, bundle), each certified for the paper's
second scenario (the net and the pipe).

The identified models cover every branch of the state map (``erg.bundle.state_map_of``) with the
output offset ``y0`` that ``sysid identify`` estimates (non-zero):

- ``"paper"``: the appendix model (hand-written model.json, no offsets), ``S = pinv([C; C A])``;
- ``"identified-6"``: order 6 decoupled (the paper pipeline's), derivative basis ``[p; dp/dt - CB u]``,
  ``S = pinv([C; C A])``, ``offset[3:] = -C A C^+ y0 != 0``;
- ``"identified-cb0"``: order 6 with ``C B = 0`` imposed, state basis exactly ``position-velocity``,
  ``S = I6``, ``offset = 0``;
- ``"identified-8"``: orders x 3, y 3, z 2 (8 states): ``S`` of rank 6, the runtime's observer runs.
"""

from __future__ import annotations

import copy
import functools
from pathlib import Path

ROOT = Path(__file__).resolve().parents[2]
FENCE = ROOT / "pipelines" / "geofences" / "paper-2.toml"
VARIANTS = {
    "identified-6": {"order": 6, "structure": "decoupled", "weight": "n4sid"},
    "identified-cb0": {"order": 6, "cb_zero": True},
    "identified-8": {"order": {"x": 3, "y": 3, "z": 2}},
}


def _build(tmp: Path) -> None:
    """Write ``{name}.json``: each bundle document as sysid builds it (ingest, identify, certify, bundle)."""
    import json

    import sysid
    from sysid.identification.model import load_model

    paper = load_model(ROOT / "pipelines" / "models" / "paper-appendix.json")
    docs = {"paper": sysid.bundle(paper, sysid.certify(paper, FENCE))}
    ds = sysid.ingest(ROOT / "data" / "flight-01.mcap")
    for name, options in VARIANTS.items():
        model = sysid.identify(ds, holdout="none", **options)
        docs[name] = sysid.bundle(model, sysid.certify(model, FENCE))
    for name, doc in docs.items():
        (tmp / f"{name}.json").write_text(json.dumps(doc, allow_nan=False))


@functools.lru_cache(maxsize=None)
def _built() -> dict:
    """The documents, built once per distinct code and input (helpers.build_cache: keyed by every file
    of sysid/ and erg/, the log, the model, the geofence and the variants) and read back from JSON."""
    import json

    from helpers.build_cache import cached_build

    inputs = [("flight-01.mcap", ROOT / "data" / "flight-01.mcap"),
              ("paper-appendix.json", ROOT / "pipelines" / "models" / "paper-appendix.json"),
              ("paper-2.toml", FENCE), ("variants", repr(sorted(VARIANTS.items())).encode())]
    entry = cached_build("sysid-bundles", inputs, _build)
    return {name: json.loads((entry / f"{name}.json").read_text()) for name in ["paper", *VARIANTS]}


def sysid_bundles() -> dict:
    """``{name: bundle document}`` (fresh copies; built once per distinct code, 2.6 s of CPU, then read
    from the build cache in 0.16 s)."""
    return copy.deepcopy(_built())
