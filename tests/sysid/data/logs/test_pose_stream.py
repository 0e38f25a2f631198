"""PoseStream.masked: rows made missing, the rest of the stream as the reader said it."""

from __future__ import annotations

import numpy as np

from sysid.data.logs.types import PoseStream


def test_masked_rows_are_missing_and_every_other_attribute_is_kept():
    t = np.arange(4, dtype=np.int64) * 10_000_000
    pose = PoseStream(t, np.ones((4, 3)), np.tile([0.0, 0.0, 0.0, 1.0], (4, 1)), "/vehicle_local_position",
                      "vehicle_local_position", field="x", parent_frame="map", child_frame="base",
                      why="the log's only position topic", named=True)
    rows = np.array([False, True, False, True])
    out = pose.masked(rows)
    assert np.isnan(out.position[rows]).all() and np.isnan(out.quaternion[rows]).all()
    assert np.array_equal(out.position[~rows], pose.position[~rows]) and np.array_equal(out.t_ns, t)
    assert (out.source, out.type_name, out.field, out.parent_frame, out.child_frame, out.why, out.named) == (
        pose.source, pose.type_name, "x", "map", "base", "the log's only position topic", True)
    assert not np.isnan(pose.position).any()  # the stream it came from is unchanged
