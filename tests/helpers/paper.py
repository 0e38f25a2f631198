"""The seed paper's appendix model and wall certificate (Hermand et al., Appendix "Computed matrices")."""

from __future__ import annotations

import numpy as np

# The seed paper's appendix model (Hermand et al., Appendix "Computed matrices"),
# continuous time, state [p; ~p_dot], identified by the authors with N4SID.
PAPER_A = np.array(
    [
        [-0.0703, 0, 0, 0.9938, 0, 0],
        [0, -0.064, 0, 0, 0.9980, 0],
        [0, 0, -0.0534, 0, 0, 0.9923],
        [-1.7872, 0, 0, -1.1057, 0, 0],
        [0, -1.6302, 0, 0, -1.0044, 0],
        [0, 0, -1.2956, 0, 0, -1.0573],
    ]
)
PAPER_B = np.array(
    [
        [0.0616, 0, 0],
        [0, 0.0556, 0],
        [0, 0, 0.0532],
        [1.5874, 0, 0],
        [0, 1.4382, 0],
        [0, 0, 1.2917],
    ]
)
PAPER_C = np.hstack([np.eye(3), np.zeros((3, 3))])
PAPER_D = np.zeros((3, 3))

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
