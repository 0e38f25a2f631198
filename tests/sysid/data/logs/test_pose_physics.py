"""The pose is checked against physics (issue 25 item 2): a topic whose values behave as a velocity is
refused as the pose, named or not; a named topic whose name says velocity is refused unless its values
follow the reference as a position does; a pose moving faster than a drone does is refused; the summary
line and dataset.json say why the pose topic was picked.

The logs are written by the project's writers from a simulated flight: the DJI M100 case, a ROS 1 bag
with ``Vector3Stamped`` velocities on ``/dji_sdk/velocity`` beside the real pose, and MCAP / CSV logs.
"""

from __future__ import annotations

import dataclasses
import json
import re

import numpy as np
import pytest
from helpers.flights import takes_off_and_lands
from helpers.log_formats import one_line_exit_2

from sysid.cli import main
from sysid.data import posecheck, writers
from sysid.data.ingest import ingest
from sysid.data.writers import rosbags_common
from sysid.data.writers.rosbag1 import register_extra_types
from sysid.errors import LogFormatError

VELOCITY_TOPIC = "/dji_sdk/velocity"
POSE_TOPIC = "/mocap/drone/point"


@pytest.fixture(scope="module")
def flight():
    return takes_off_and_lands()


@pytest.fixture(scope="module")
def velocity(flight):
    """The same flight whose 'position' is its velocity [m/s] (finite differences of its positions)."""
    ok = np.all(np.isfinite(flight.position), axis=1)
    v = np.full_like(flight.position, np.nan)
    v[ok] = np.gradient(flight.position[ok], flight.t_ns[ok] * 1e-9, axis=0)
    return dataclasses.replace(flight, position=v, quaternion=np.full_like(flight.quaternion, np.nan))


def _dji_bag(flight, velocity, path, velocity_topic=VELOCITY_TOPIC):
    """A ROS 1 bag: the PointStamped pose, the Vector3Stamped velocity and the PointStamped reference."""
    from rosbags.rosbag1 import Writer
    from rosbags.typesys import Stores, get_typestore

    store = get_typestore(Stores.ROS1_NOETIC)
    register_extra_types(store)
    pose = rosbags_common.flight_messages(flight, store, ros1=True, pose_type="PointStamped", pose_topic=POSE_TOPIC)
    vel = [m for m in rosbags_common.flight_messages(velocity, store, ros1=True, pose_type="Vector3Stamped",
                                                     pose_topic=velocity_topic) if m.topic == velocity_topic]
    with Writer(path) as w:
        conns = {}
        for m in sorted(pose + vel, key=lambda m: m.log_ns):
            if m.topic not in conns:
                conns[m.topic] = w.add_connection(m.topic, m.msgtype, typestore=store)
            w.write(conns[m.topic], m.log_ns, store.serialize_ros1(m.msg, m.msgtype))
    return path


@pytest.fixture(scope="module")
def dji(flight, velocity, tmp_path_factory):
    return _dji_bag(flight, velocity, tmp_path_factory.mktemp("dji") / "m100.bag")


def _gains(text):
    """The gains of the values and of their integral a message gives."""
    m = re.search(r"gain (-?[\d.]+) over \d+ step\(s\); their integral's (-?[\d.]+)", text)
    return float(m.group(1)), float(m.group(2))


def test_the_velocity_topic_named_as_the_pose_is_refused_in_one_line(dji, tmp_path, capsys):
    out = tmp_path / "out"
    line = one_line_exit_2(["ingest", dji, "--pose-topic", VELOCITY_TOPIC, "--out", out], capsys, out)
    assert line.startswith(f"sysid ingest: error: {dji}: pose '{VELOCITY_TOPIC}' behaves as a velocity, not a "
                           "position: its values do not follow the reference's steps while their integral does (gain ")
    assert line.endswith("; its name says 'velocity'; name the topic of the measured position with --pose-topic")
    # the gains measured: the velocities' levels do not move with the steps, their integral's do
    g_val, g_int = _gains(line)
    assert abs(g_val) <= posecheck.STILL and posecheck.FOLLOWS[0] <= g_int <= posecheck.FOLLOWS[1]


def test_list_says_the_named_velocity_topic_will_be_checked(dji, capsys):
    assert main(["ingest", "--list", str(dji), "--pose-topic", VELOCITY_TOPIC]) == 0
    assert (f"  pose: {VELOCITY_TOPIC}: named by --pose-topic; its name says 'velocity': ingest refuses it unless its "
            "values follow the reference's steps as a position does") in capsys.readouterr().out.splitlines()


def test_the_real_pose_beside_it_is_read_and_the_reason_said(dji, tmp_path, capsys):
    assert main(["ingest", str(dji), "--out", str(tmp_path / "auto")]) == 0
    summary = capsys.readouterr().out
    why = ("the only other topic of a pose type (geometry_msgs/msg/PointStamped); passed over /dji_sdk/velocity (its "
           "name says 'velocity': a velocity or acceleration, not a position); /reference (its name says 'ref': a "
           "setpoint, not the measured pose)")
    assert f"; pose {POSE_TOPIC} ({why}); frame enu" in summary
    meta = json.loads((tmp_path / "auto" / "dataset.json").read_text())["metadata"]
    assert meta["topics"]["pose"] == POSE_TOPIC and meta["pose_why"] == why
    assert main(["ingest", str(dji), "--pose-topic", POSE_TOPIC, "--out", str(tmp_path / "named")]) == 0
    assert f"; pose {POSE_TOPIC} (named by pose_topic); frame enu" in capsys.readouterr().out
    meta = json.loads((tmp_path / "named" / "dataset.json").read_text())["metadata"]
    assert meta["pose_why"] == "named by pose_topic" and not any("gain" in w for w in meta["warnings"])


def test_velocities_under_a_neutral_name_are_refused_by_physics(flight, velocity, tmp_path):
    """The name says nothing: the topic is picked, and the data refuse it."""
    path = tmp_path / "state.bag"
    writers.write("bag1", velocity, path, pose_type="Vector3Stamped", pose_topic="/drone/state")
    with pytest.raises(LogFormatError) as info:
        ingest([path])
    assert str(info.value).startswith(f"{path}: pose '/drone/state' behaves as a velocity, not a position: its "
                                      "values do not follow the reference's steps while their integral does")
    assert "its name says" not in str(info.value)


def test_an_mcap_velocity_topic_named_explicitly_is_refused(velocity, tmp_path):
    path = tmp_path / "vel.mcap"
    writers.write("mcap", velocity, path, pose_type="geometry_msgs/msg/Vector3Stamped", pose_topic="/mavros/local_position/velocity")
    with pytest.raises(LogFormatError, match=r"pose '/mavros/local_position/velocity' behaves as a velocity, not a "
                                             r"position: .*; its name says 'velocity'; name the topic of the measured "
                                             r"position with pose_topic"):
        ingest([path], pose_topic="/mavros/local_position/velocity")


def test_a_position_under_a_velocity_name_is_read_when_its_values_say_position(flight, tmp_path):
    """The name is evidence, the data decide: a position it is, with a warning saying both."""
    path = tmp_path / "odd.mcap"
    writers.write("mcap", flight, path, pose_type="geometry_msgs/msg/PointStamped", pose_topic="/vehicle/velocity_frame/position")
    ds = ingest([path], pose_topic="/vehicle/velocity_frame/position")[0]
    (said,) = [w for w in ds.metadata["warnings"] if "gain" in w]
    assert said.startswith("pose '/vehicle/velocity_frame/position': its name says 'velocity', but its values follow "
                           "the reference's steps as a position does (gain ")
    g_val = _gains(said)[0]
    assert posecheck.FOLLOWS[0] <= g_val <= posecheck.FOLLOWS[1]
    assert ds.metadata["pose_why"] == "named by pose_topic"


def test_a_named_velocity_without_steps_to_tell_is_refused_by_its_name(velocity, tmp_path):
    path = tmp_path / "hover.mcap"
    hover = dataclasses.replace(velocity, ref_t_ns=velocity.ref_t_ns[:1], ref_position=velocity.ref_position[:1])
    writers.write("mcap", hover, path, pose_type="geometry_msgs/msg/Vector3Stamped", pose_topic="/dji_sdk/velocity")
    with pytest.raises(LogFormatError) as info:
        ingest([path], pose_topic="/dji_sdk/velocity")
    assert str(info.value) == (f"{path}: pose '/dji_sdk/velocity', named as the pose, looks like a motion, not a "
                               "position: its name says 'velocity', and the reference makes no step and holds no velocity "
                               "to tell from the data; name the topic of the measured position")


def test_a_pose_faster_than_a_drone_is_refused(flight, tmp_path):
    """Stamps 50 times too close (a clock in the wrong unit): accelerations of hundreds of g, sustained."""
    fast = dataclasses.replace(flight, t_ns=flight.t_ns[0] + (flight.t_ns - flight.t_ns[0]) // 50,
                               ref_t_ns=flight.t_ns[0] + (flight.ref_t_ns - flight.t_ns[0]) // 50)
    path = tmp_path / "fast.mcap"
    writers.write("mcap", fast, path)
    with pytest.raises(LogFormatError) as info:
        ingest([path])
    message = str(info.value)
    assert message.startswith(f"{path}: pose '/mocap/drone/pose' has a")
    assert message.endswith(": no drone flies so; it is not a position in metres (a velocity, another unit, another "
                            "field?)")
    share = float(message.split(" in ")[1].split(" %")[0])
    assert share > 100 * posecheck.REFUSED_SHARE


def test_the_derivative_of_the_simulated_flight_is_plausible(flight):
    t = (flight.t_ns - flight.t_ns[0]) / 1e9
    ok = np.all(np.isfinite(flight.position), axis=1)
    found = {what: (share, p90) for what, share, p90 in posecheck.derivative_findings(t[ok], flight.position[ok])}
    assert found["speed"][0] == 0 and found["acceleration"][0] == 0
    assert found["speed"][1] < 2.0 and found["acceleration"][1] < 10.0


def test_the_position_follows_the_steps_and_its_velocity_does_not(flight, velocity):
    t = (flight.t_ns - flight.t_ns[0]) / 1e9
    ref_t = (flight.ref_t_ns - flight.t_ns[0]) / 1e9
    ok = np.all(np.isfinite(flight.position), axis=1)
    g_pos = posecheck.step_gains(t[ok], flight.position[ok], ref_t, flight.ref_position)
    g_vel = posecheck.step_gains(t[ok], velocity.position[ok], ref_t, flight.ref_position)
    assert posecheck.FOLLOWS[0] <= g_pos[0] <= posecheck.FOLLOWS[1] and g_pos[2] == g_vel[2] > 3
    assert abs(g_vel[0]) <= posecheck.STILL and posecheck.FOLLOWS[0] <= g_vel[1] <= posecheck.FOLLOWS[1]


@pytest.mark.parametrize("source, type_name, field, claim", [
    ("/dji_sdk/velocity", "geometry_msgs/msg/Vector3Stamped", None, "its name says 'velocity'"),
    ("/drone/state", "geometry_msgs/msg/TwistStamped", None, "its type 'geometry_msgs/msg/TwistStamped' says 'twist'"),
    ("/drone/odom", "nav_msgs/msg/Odometry", "twist.twist.linear", "its field 'twist.twist.linear' says 'twist'"),
    ("/vrpn_client_node/cf1/pose", "geometry_msgs/msg/PoseStamped", None, None),
    ("/drone/odom", "nav_msgs/msg/Odometry", "pose.pose", None),
])
def test_what_claims_a_motion(source, type_name, field, claim):
    assert posecheck.motion_claim(source, type_name, field) == claim


def test_other_formats_say_why_their_pose(flight, tmp_path, capsys):
    vicon = tmp_path / "trial.csv"
    writers.write("vicon-csv", flight, vicon)
    assert main(["ingest", str(vicon), "--out", str(tmp_path / "v")]) == 0
    assert "; pose drone:drone (the export's only subject, 'drone'); frame enu" in capsys.readouterr().out
    csv = tmp_path / "flight.csv"
    writers.write("csv", flight, csv)
    assert ingest([csv])[0].metadata["pose_why"] == "the columns named as a position"
    tum = tmp_path / "flight.tum"
    writers.write("tum", flight, tum)
    assert main(["ingest", str(tum), "--out", str(tmp_path / "t")]) == 0
    assert "; pose flight.tum (the file's trajectory (a TUM file holds one)); frame enu" in capsys.readouterr().out
    qtm = tmp_path / "flight.tsv"
    writers.write("qualisys-tsv", flight, qtm)
    assert ingest([qtm])[0].metadata["pose_why"] == "the export's only 6DOF body"
    assert ingest([qtm], rigid_body="drone")[0].metadata["pose_why"] == "named by rigid_body"


def test_a_continuous_trajectory_reference_makes_no_step_and_tells_nothing():
    """Setpoints streamed at 10 Hz along a smooth path: no hold, no step of 0.1 m, no verdict."""
    t = np.arange(120_000) / 120.0
    ref_t = np.arange(10_000) / 10.0
    ref = np.column_stack([np.sin(ref_t / 5), np.cos(ref_t / 7), 1 + 0.1 * np.sin(ref_t)])
    pos = np.column_stack([np.sin(t / 5), np.cos(t / 7), 1 + 0.1 * np.sin(t)])
    assert posecheck.step_gains(t, pos, ref_t, ref) is None


@pytest.fixture(scope="module")
def streamed():
    """A Crazyflie multisine flight: trajectory setpoints with velocity feed-forward at 100 Hz (no steps), and
    the same flight whose 'position' is its velocity.  Its first 20 s (of 54): the verdicts' distances are
    those of the whole flight (velocity 0.29 m from the reference position, 0.10 m/s from its feed-forward;
    54 s: 0.29, 0.11), each read costs 2,000 trajectory messages instead of 5,400."""
    from sysid.sim.scenarios import simulate_scenario

    f = simulate_scenario("cf-multisine", 1, duration=20.0)
    ok = np.all(np.isfinite(f.position), axis=1)
    v = np.full_like(f.position, np.nan)
    v[ok] = np.gradient(f.position[ok], f.t_ns[ok] * 1e-9, axis=0)
    return f, dataclasses.replace(f, position=v, quaternion=np.full_like(f.quaternion, np.nan))


def test_without_steps_the_velocity_feed_forward_tells_a_velocity(streamed, tmp_path):
    flight, velocity = streamed
    path = tmp_path / "state.mcap"
    writers.write("mcap", velocity, path, pose_type="geometry_msgs/msg/Vector3Stamped", pose_topic="/cf1/state")
    with pytest.raises(LogFormatError) as info:
        ingest([path])
    m = re.search(r"behaves as a velocity, not a position: its values follow the reference's velocity, not its "
                  r"position \(([\d.]+) m from the reference position, ([\d.]+) m/s from its velocity feed-forward\); "
                  r"name the topic of the measured position with pose_topic$", str(info.value))
    assert m, str(info.value)
    assert float(m.group(2)) <= posecheck.FEEDFORWARD_MARGIN * float(m.group(1))
    # the position of the same flight is read, and under a name saying velocity too, with a warning
    good = tmp_path / "pose.mcap"
    writers.write("mcap", flight, good)
    assert not any("velocity" in w for w in ingest([good])[0].metadata["warnings"])
    odd = tmp_path / "odd.mcap"
    writers.write("mcap", flight, odd, pose_type="geometry_msgs/msg/PointStamped", pose_topic="/cf1/velocity_frame")
    said = [w for w in ingest([odd], pose_topic="/cf1/velocity_frame")[0].metadata["warnings"] if "feed-forward" in w]
    assert said and said[0].startswith("pose '/cf1/velocity_frame': its name says 'velocity', but its values follow "
                                       "the reference's position as a position does (")
