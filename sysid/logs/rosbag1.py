"""ROS 1 bags (``.bag``, format 2.0) written and read with rosbags.

See :mod:`sysid.logs.rosbags_common` for the topics, types and timing of the
bags written here.  Frame: ``enu``.
"""

from __future__ import annotations

import shutil
import tempfile
from pathlib import Path

from ..atomic import atomic_file
from . import rosbags_common
from .types import ChannelInfo, RawLog

FORMAT = "bag1"


def write(
    flight,
    path: str | Path,
    *,
    pose_type: str | None = None,
    pose_topic: str = rosbags_common.POSE_TOPIC,
    ref_topic: str = rosbags_common.REF_TOPIC,
) -> None:
    """Write ``flight`` as a ROS 1 bag, atomically.

    Parameters
    ----------
    flight : sysid.sim.Flight
    path : str or Path, destination (should end in ``.bag``)
    pose_type : {'PoseStamped', 'TransformStamped', 'Odometry', 'PointStamped', 'Vector3Stamped'}, default
        ``PoseStamped`` (``PointStamped`` for a position-only flight); see
        :func:`sysid.logs.rosbags_common.flight_messages`
    pose_topic, ref_topic : str, topic names
    """
    from rosbags.rosbag1 import Writer
    from rosbags.typesys import Stores, get_typestore

    path = Path(path)
    store = get_typestore(Stores.ROS1_NOETIC)
    messages = rosbags_common.flight_messages(
        flight, store, ros1=True, pose_type=pose_type, pose_topic=pose_topic, ref_topic=ref_topic
    )
    path.parent.mkdir(parents=True, exist_ok=True)
    with tempfile.TemporaryDirectory(prefix=f".{path.name}.", dir=path.parent) as tmp:
        staged = Path(tmp) / "flight.bag"
        with Writer(staged) as writer:
            conns = {}
            for m in messages:
                if m.topic not in conns:
                    conns[m.topic] = writer.add_connection(m.topic, m.msgtype, typestore=store)
                writer.write(conns[m.topic], m.log_ns, store.serialize_ros1(m.msg, m.msgtype))
        with atomic_file(path, "wb") as fh, staged.open("rb") as src:
            shutil.copyfileobj(src, fh)


def read(
    path: str | Path,
    *,
    pose_topic: str | None = None,
    ref_topic: str | None = None,
    time_source: str = "header",
    ref_field: str | None = None,
    ref_velocity_field: str | None = None,
    ref_acceleration_field: str | None = None,
) -> RawLog:
    """Read pose and reference of a ROS 1 bag; see :func:`sysid.logs.rosbags_common.read`."""
    return rosbags_common.read(
        path, FORMAT, pose_topic=pose_topic, ref_topic=ref_topic, time_source=time_source, ref_field=ref_field,
        ref_velocity_field=ref_velocity_field, ref_acceleration_field=ref_acceleration_field,
    )


def list_channels(path: str | Path) -> list[ChannelInfo]:
    """Every topic with type, count, median rate [Hz] and the role ingest would pick."""
    return rosbags_common.list_channels(path, FORMAT)
