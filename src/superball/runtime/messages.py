"""The runtime's messages: ROS 2 types serialised as CDR, on Zenoh key expressions laid out as ``rmw_zenoh`` lays
out topics, with ``rmw_zenoh``'s attachment (sequence number, source timestamp, publisher id).

=================================  =================================  ==========================================
topic (``{module}``: an end cap)   type                               content
=================================  =================================  ==========================================
``/superball/{module}/imu``        ``sensor_msgs/msg/Imu``            the end cap's accelerometer [m/s^2] and gyro
                                                                      [rad/s], sensor frame, 100 Hz
``/superball/{module}/motor/state`` ``sensor_msgs/msg/JointState``   its motors: ``position`` = cable reeled in
                                                                      from nominal [m] (the encoder), ``velocity``
                                                                      [m/s], ``effort`` = cable tension [N]
``/superball/{module}/motor/command`` ``sensor_msgs/msg/JointState`` the controller's target ``position`` [m]
                                                                      for each named motor
``/superball/heartbeat``           ``superball_msgs/msg/Heartbeat``   every node (:data:`HEARTBEAT_MSG`): the
                                                                      controller and supervisor 10 Hz, others 2 Hz
``/superball/estop``               ``std_msgs/msg/Bool``              ``true`` stops every motor until ``false``
``/superball/truth/state``         ``superball_msgs/msg/NetState``    the simulated plant's true state, 10 Hz
                                                                      (:data:`superball.io.ros2.NET_STATE_MSG`; a robot has none)
``/superball/estimate/state``      ``superball_msgs/msg/NetState``    the estimator's node positions, 10 Hz
``/superball/{module}/uwb/ranges`` ``superball_msgs/msg/UwbRanges``   the end cap's ranges of a cycle, 10 Hz
                                                                      (:data:`superball.io.ros2.UWB_RANGES_MSG`)
=================================  =================================  ==========================================

Key expression of a topic: ``<domain>/<topic without its leading '/'>/<package>::msg::dds_::<Type>_/<RIHS01 type
hash>`` (the hash of REP 2011, from ``rosbags``). Attachment: int64 sequence number, int64 source timestamp [ns since
the Unix epoch], 16-byte publisher id, little-endian, as zenoh-ext serialises that tuple. Payload: the CDR bytes with
their 4-byte encapsulation header, as ``rosbag2`` stores them. Needs ``superball[runtime]``.
"""

from __future__ import annotations

import functools
import struct
from dataclasses import dataclass

import numpy as np

from superball.errors import UserError
from superball.extras import require
from superball.io.ros2 import IMU_TYPE, JOINTS_TYPE, NET_STATE_TYPE, UWB_RANGES_TYPE
from superball.io.ros2 import typestore as ros2_typestore

HEARTBEAT_TYPE = "superball_msgs/msg/Heartbeat"
#: the heartbeat every node publishes; the end caps' watchdogs listen to the controller's and the supervisor's
HEARTBEAT_MSG = """\
# A node is alive. Published by every node of a superball runtime at 10 Hz.
uint8 READY = 0     # started, waiting for the run to start
uint8 RUNNING = 1   # the run is on
uint8 STOPPING = 2  # the run is over; motors hold
std_msgs/Header header  # stamp: the sender's clock
string node             # the sender (e.g. controller, supervisor, n3)
uint8 state             # READY, RUNNING or STOPPING
float64 run_time        # seconds since the run started, by the sender's clock (0 before)
"""
BOOL_TYPE = "std_msgs/msg/Bool"
DOMAIN = 0
ATTACHMENT = struct.Struct("<qq16s")


@functools.cache
def typestore():
    """The ROS 2 (Humble) type store with superball's message types registered (the sensor types of
    :func:`superball.io.ros2.typestore` and the heartbeat)."""
    typesys = require("rosbags.typesys", "runtime")
    store = ros2_typestore()
    store.register(typesys.get_types_from_msg(HEARTBEAT_MSG, HEARTBEAT_TYPE))
    return store


def dds_name(msgtype: str) -> str:
    """``sensor_msgs/msg/Imu`` -> ``sensor_msgs::msg::dds_::Imu_`` (the name rmw_zenoh puts in its keys)."""
    pkg, kind, name = msgtype.split("/")
    return f"{pkg}::{kind}::dds_::{name}_"


@functools.cache
def type_hash(msgtype: str) -> str:
    """The REP 2011 type hash ``RIHS01_<sha256>`` of ``msgtype``."""
    return typestore().hash_rihs01(msgtype)


@functools.cache
def definition(msgtype: str) -> str:
    """The ``ros2msg`` definition of ``msgtype`` with its dependencies (an MCAP schema's data)."""
    return typestore().generate_msgdef(msgtype, ros_version=2)[0]


@dataclass(frozen=True)
class Topic:
    """A ROS 2 topic: its name (``/superball/n0/imu``) and type (``sensor_msgs/msg/Imu``)."""

    name: str
    type: str

    def key(self, domain: int = DOMAIN) -> str:
        """The Zenoh key expression rmw_zenoh uses for this topic in ``domain``."""
        return f"{domain}/{self.name.lstrip('/')}/{dds_name(self.type)}/{type_hash(self.type)}"


def imu_topic(module: str) -> Topic:
    return Topic(f"/superball/{module}/imu", IMU_TYPE)


def motor_state_topic(module: str) -> Topic:
    return Topic(f"/superball/{module}/motor/state", JOINTS_TYPE)


def motor_command_topic(module: str) -> Topic:
    return Topic(f"/superball/{module}/motor/command", JOINTS_TYPE)


def uwb_topic(module: str) -> Topic:
    return Topic(f"/superball/{module}/uwb/ranges", UWB_RANGES_TYPE)


HEARTBEAT = Topic("/superball/heartbeat", HEARTBEAT_TYPE)
ESTOP = Topic("/superball/estop", BOOL_TYPE)
TRUTH = Topic("/superball/truth/state", NET_STATE_TYPE)
ESTIMATE = Topic("/superball/estimate/state", NET_STATE_TYPE)
#: every end cap's ranging cycles (a key expression to subscribe to)
UWB_KEYS = f"{DOMAIN}/superball/*/uwb/ranges/**"
READY, RUNNING, STOPPING = 0, 1, 2


def topic_of_key(key: str) -> Topic | None:
    """The topic of a key expression laid out by :meth:`Topic.key`, or None for another key."""
    parts = str(key).split("/")
    if len(parts) < 4 or not parts[-1].startswith("RIHS01_") or "::dds_::" not in parts[-2]:
        return None
    pkg, kind, _, name = parts[-2].split("::")
    return Topic("/" + "/".join(parts[1:-2]), f"{pkg}/{kind}/{name[:-1]}")


def attachment(seq: int, stamp_ns: int, gid: bytes) -> bytes:
    """rmw_zenoh's attachment: sequence number, source timestamp [ns], 16-byte publisher id."""
    return ATTACHMENT.pack(seq, stamp_ns, gid)


def read_attachment(data: bytes | None) -> tuple[int, int, bytes]:
    """(sequence number, source timestamp [ns], publisher id) of an attachment; ValueError if malformed."""
    if data is None or len(data) != ATTACHMENT.size:
        raise ValueError(f"attachment of {0 if data is None else len(data)} bytes, expected {ATTACHMENT.size}")
    return ATTACHMENT.unpack(data)


# ---- building messages --------------------------------------------------------------------------------------------
def _types():
    return typestore().types


def header(stamp: float, frame: str = ""):
    """A ``std_msgs/Header`` at ``stamp`` [s since the epoch]."""
    t = _types()
    sec = int(np.floor(stamp))
    return t["std_msgs/msg/Header"](stamp=t["builtin_interfaces/msg/Time"](sec=sec, nanosec=int((stamp - sec) * 1e9)),
                                    frame_id=frame)  # fmt: skip


def stamp_of(msg) -> float:
    """A message's ``header.stamp`` [s]."""
    return float(msg.header.stamp.sec) + 1e-9 * float(msg.header.stamp.nanosec)


_UNKNOWN = np.zeros(9)
_NO_ORIENTATION = np.array([-1.0, 0, 0, 0, 0, 0, 0, 0, 0])  # REP 145: orientation not estimated


def imu(stamp: float, frame: str, acc, gyro):
    """``sensor_msgs/Imu`` of one end cap: acceleration [m/s^2] and angular velocity [rad/s], no orientation."""
    t = _types()
    v3 = t["geometry_msgs/msg/Vector3"]
    return t[IMU_TYPE](
        header=header(stamp, frame),
        orientation=t["geometry_msgs/msg/Quaternion"](x=0.0, y=0.0, z=0.0, w=1.0),
        orientation_covariance=_NO_ORIENTATION,
        angular_velocity=v3(x=float(gyro[0]), y=float(gyro[1]), z=float(gyro[2])),
        angular_velocity_covariance=_UNKNOWN,
        linear_acceleration=v3(x=float(acc[0]), y=float(acc[1]), z=float(acc[2])),
        linear_acceleration_covariance=_UNKNOWN,
    )


def joint_state(stamp: float, names, position=(), velocity=(), effort=()):
    """``sensor_msgs/JointState``: one entry per motor cable."""
    f = lambda v: np.ascontiguousarray(v, float).reshape(-1)  # noqa: E731
    return _types()[JOINTS_TYPE](header=header(stamp), name=list(names), position=f(position), velocity=f(velocity),
                                 effort=f(effort))  # fmt: skip


def heartbeat(stamp: float, node: str, state: int, run_time: float):
    return _types()[HEARTBEAT_TYPE](header=header(stamp), node=node, state=state, run_time=float(run_time))


def boolean(value: bool):
    return _types()[BOOL_TYPE](data=bool(value))


def net_state(stamp: float, position, velocity, tension, com, position_std=()):
    f = lambda v: np.ascontiguousarray(v, float).reshape(-1)  # noqa: E731
    return _types()[NET_STATE_TYPE](header=header(stamp), position=f(position), velocity=f(velocity),
                                    tension=f(tension), com=f(com), position_std=f(position_std))  # fmt: skip


def uwb_ranges(stamp: float, reporter: int, other, distance):
    return _types()[UWB_RANGES_TYPE](header=header(stamp), reporter=int(reporter),
                                     other=np.ascontiguousarray(other, np.uint16).reshape(-1),
                                     distance=np.ascontiguousarray(distance, float).reshape(-1))  # fmt: skip


def encode(msg) -> bytes:
    """CDR bytes of a message built above."""
    return bytes(typestore().serialize_cdr(msg, msg.__msgtype__))


def decode(data: bytes, msgtype: str):
    """A message of ``msgtype`` from its CDR bytes; UserError naming the type when they do not decode."""
    try:
        return typestore().deserialize_cdr(data, msgtype)
    except Exception as e:  # noqa: BLE001 - rosbags raises assorted errors on bad bytes
        raise UserError(f"a {msgtype} message did not decode: {e}") from None
