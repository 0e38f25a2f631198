"""Guessing the --columns mapping of CSVs others wrote (shown by ``sysid ingest --list``)."""

from __future__ import annotations

from sysid.data.logs.csvguess import guess

EUROC_HEADER = [  # EuRoC MAV state_groundtruth_estimate0/data.csv
    "#timestamp", "p_RS_R_x [m]", "p_RS_R_y [m]", "p_RS_R_z [m]", "q_RS_w []", "q_RS_x []", "q_RS_y []", "q_RS_z []",
    "v_RS_R_x [m s^-1]", "v_RS_R_y [m s^-1]", "v_RS_R_z [m s^-1]", "b_w_RS_S_x [rad s^-1]", "b_w_RS_S_y [rad s^-1]",
    "b_w_RS_S_z [rad s^-1]", "b_a_RS_S_x [m s^-2]", "b_a_RS_S_y [m s^-2]", "b_a_RS_S_z [m s^-2]",
]  # fmt: skip


def test_euroc_ground_truth_maps_time_position_and_quaternion_only():
    assert guess(EUROC_HEADER) == {
        "t": "#timestamp", "px": "p_RS_R_x [m]", "py": "p_RS_R_y [m]", "pz": "p_RS_R_z [m]",
        "qw": "q_RS_w []", "qx": "q_RS_x []", "qy": "q_RS_y []", "qz": "q_RS_z []",
    }  # fmt: skip


def test_crazyflie_style_and_plain_names():
    cf = ["timestamp", "stateEstimate.x", "stateEstimate.y", "stateEstimate.z", "ctrltarget.x", "ctrltarget.y",
          "ctrltarget.z"]  # fmt: skip
    assert guess(cf) == {"t": "timestamp", "px": "stateEstimate.x", "py": "stateEstimate.y", "pz": "stateEstimate.z",
                         "ref_x": "ctrltarget.x", "ref_y": "ctrltarget.y", "ref_z": "ctrltarget.z"}  # fmt: skip
    assert guess(["time", "x", "y", "z", "setpoint_x", "setpoint_y", "setpoint_z", "ref_vx", "ref_vy", "ref_vz"]) == {
        "t": "time", "px": "x", "py": "y", "pz": "z", "ref_x": "setpoint_x", "ref_y": "setpoint_y",
        "ref_z": "setpoint_z", "ref_vx": "ref_vx", "ref_vy": "ref_vy", "ref_vz": "ref_vz",
    }  # fmt: skip


def test_ambiguous_columns_are_not_proposed():
    assert guess(["t", "x", "pos_x", "y", "z"]) == {"t": "t", "py": "y", "pz": "z"}
    assert guess(["battery", "voltage"]) == {}
