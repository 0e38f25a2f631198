"""The seed paper's appendix model and wall certificate (Hermand et al., Appendix "Computed matrices")."""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np

# The seed paper's appendix model (Hermand et al., Appendix "Computed matrices"),
# continuous time, state [p; ~p_dot], identified by the authors with N4SID: read from the one
# copy of its numbers, pipelines/models/paper-appendix.json.
_MODEL = json.loads((Path(__file__).resolve().parents[2] / "pipelines/models/paper-appendix.json").read_text())
PAPER_A, PAPER_B, PAPER_C, PAPER_D = (np.array(_MODEL["continuous"][k], dtype=float) for k in "ABCD")

# Appendix P_w (x 1e-1), reproduced by min trace with the normalised wall normal
# (see ../shared/PAPER_NOTES.md).
PAPER_PW = 0.1 * np.array(
    [
        [5.0869, 5.0981, 0.0001, 0.3446, 0.3610, 0.0001],
        [5.0981, 5.1194, 0.0001, 0.4039, 0.4261, 0.0002],
        [0.0001, 0.0001, 0.0005, 0.0004, 0.0004, 0.0004],
        [0.3446, 0.4039, 0.0004, 1.3942, 1.4610, 0.0006],
        [0.3610, 0.4261, 0.0004, 1.4610, 1.5416, 0.0007],
        [0.0001, 0.0002, 0.0004, 0.0006, 0.0007, 0.0008],
    ]
)
