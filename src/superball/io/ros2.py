"""A real robot's data in: an MCAP of ROS 2 messages (``ros2 bag record -s mcap``) converted to a sensor log
(schema ``superball.sensors/1``, :mod:`superball.io.sensor_log`), which ``superball calibrate``, ``estimate``
and ``sysid`` read. Needs ``superball[ros]`` (``rosbags``, which decodes CDR without a ROS installation).

Topics (defaults; a setup file may rename them, ``{module}`` standing for each end cap's name):

=============================  ==============================  ===================================================
topic                          type                            read as
=============================  ==============================  ===================================================
``/superball/{module}/imu``    ``sensor_msgs/msg/Imu``         ``linear_acceleration`` [m/s^2], ``angular_velocity``
                                                               [rad/s] of that end cap, sensor frame
``/superball/{module}/mag``    ``sensor_msgs/msg/MagneticField``  ``magnetic_field`` [T] (optional topic)
``/superball/motors/state``    ``sensor_msgs/msg/JointState``  ``name`` = motor cables, ``position`` = cable reeled
                                                               in from nominal [m] (the encoders)
``/superball/uwb``             ``superball_msgs/msg/UwbRange``  one two-way range (:data:`UWB_RANGE_MSG`)
=============================  ==============================  ===================================================

Times are the messages' ``header.stamp``. IMU readings go to the nearest tick of ``imu_rate``; ranges are fused
into one message per control period (10 Hz) holding every range measured since the previous one; encoders keep their
stamps. A topic's stamp that goes backwards, or a gap longer than ``max_gap`` s, is refused naming the topic.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from superball.errors import UserError
from superball.extras import require
from superball.io.sensor_log import ENCODERS, IMU, UWB, SensorLogWriter

#: the package and type of the UWB range message superball defines (ROS 2 has no standard one)
UWB_RANGE_TYPE = "superball_msgs/msg/UwbRange"
#: its definition (a ``.msg`` file of a package ``superball_msgs``)
UWB_RANGE_MSG = """\
# One two-way UWB range between two modules of a SUPERball setup.
# Modules 0 .. n_robot-1 are the end caps (in the setup's module order), n_robot + a is anchor a.
std_msgs/Header header  # stamp: when the range was measured
uint16 reporter         # the module that measured the range
uint16 other            # the module it ranged to
float64 distance        # raw distance [m], antenna delays not removed
"""
IMU_TYPE, MAG_TYPE, JOINTS_TYPE = "sensor_msgs/msg/Imu", "sensor_msgs/msg/MagneticField", "sensor_msgs/msg/JointState"


@dataclass(frozen=True)
class Ros2Topics:
    """The ROS 2 topic names (``{module}``: each end cap's name); ``mag`` None: no magnetometers."""

    imu: str = "/superball/{module}/imu"
    mag: str | None = "/superball/{module}/mag"
    encoders: str = "/superball/motors/state"
    uwb: str = "/superball/uwb"


def typestore():
    """The ROS 2 (Humble) type store of ``rosbags`` with :data:`UWB_RANGE_TYPE` registered."""
    typesys = require("rosbags.typesys", "ros")
    store = typesys.get_typestore(typesys.Stores.ROS2_HUMBLE)
    store.register(typesys.get_types_from_msg(UWB_RANGE_MSG, UWB_RANGE_TYPE))
    return store


def _stamp(msg) -> float:
    return float(msg.header.stamp.sec) + 1e-9 * float(msg.header.stamp.nanosec)


def _channels(bag: Path) -> tuple[dict[str, str], list]:
    """topic -> schema name of every channel, and the messages (topic, data) in log-time order."""
    reader_mod = require("mcap.reader", "ros")
    try:
        with open(bag, "rb") as fh:
            reader = reader_mod.make_reader(fh)
            types: dict[str, str] = {}
            msgs = []
            for schema, channel, message in reader.iter_messages(log_time_order=True):
                if channel.message_encoding != "cdr" or schema is None or schema.encoding != "ros2msg":
                    raise UserError(f"{bag}: topic {channel.topic}: encoding {channel.message_encoding!r} with "
                                    f"schema encoding {getattr(schema, 'encoding', None)!r}; a ROS 2 bag has 'cdr' "
                                    "messages with 'ros2msg' schemas")  # fmt: skip
                types[channel.topic] = schema.name
                msgs.append((channel.topic, message.data))
    except UserError:
        raise
    except OSError as e:
        raise UserError(f"{bag}: cannot read ({e.strerror})") from None
    except Exception as e:  # noqa: BLE001 - the mcap reader raises many types for a damaged file
        raise UserError(f"{bag}: not a readable MCAP file ({type(e).__name__}: {e})") from None
    return types, msgs


def _expect(bag: Path, types: dict[str, str], topic: str, msgtype: str) -> None:
    if topic not in types:
        present = ", ".join(sorted(types)) or "none"
        raise UserError(f"{bag}: topic {topic} ({msgtype}) is missing; the bag has: {present}")
    if types[topic] != msgtype:
        raise UserError(f"{bag}: topic {topic} has type {types[topic]}; expected {msgtype}")


class _Clock:
    """Checks each topic's stamps: never backwards, no gap above ``max_gap`` s."""

    def __init__(self, bag: Path, max_gap: float):
        self.bag, self.max_gap = bag, max_gap
        self.last: dict[str, float] = {}

    def __call__(self, topic: str, t: float) -> None:
        prev = self.last.get(topic)
        if prev is not None:
            if t < prev - 1e-6:
                raise UserError(f"{self.bag}: topic {topic}: the clock goes back from {prev:.6f} s to {t:.6f} s "
                                "(header.stamp); a log must be in time order per topic")  # fmt: skip
            if t - prev > self.max_gap:
                raise UserError(f"{self.bag}: topic {topic}: no message from {prev:.3f} s to {t:.3f} s, a gap above "
                                f"{self.max_gap:g} s (a clock jump or a lost link); cut the bag there")  # fmt: skip
        self.last[topic] = t


def convert_ros2(bag: str | Path, out: str | Path, setup: dict, motors: list[str], topics: Ros2Topics = Ros2Topics(),
                 *, max_gap: float = 1.0, uwb_rate: float = 10.0) -> dict:  # fmt: skip
    """Convert the ROS 2 MCAP ``bag`` to the sensor log ``out`` and return counts per channel.

    Args:
        setup: the sensor log's ``superball.sensors`` record (robot, modules, n_anchors, anchors_nominal,
            anchors_measured, sensor_offset, ranging {mode, rate [Hz]}, imu_rate [Hz], ...); ``modules`` names
            the end caps in module order.
        motors: the motor cables in the robot's motor order (the JointState names).
        topics: the topic names.
        max_gap: the longest silence of a topic allowed [s].
        uwb_rate: the rate of the fused range messages [Hz] (the control rate).

    Raises:
        UserError: a missing topic or one of another type, a JointState without every motor, a clock that goes
            back or jumps, an unreadable file; ``out`` is not written then.
    """
    bag, out = Path(bag), Path(out)
    modules = list(setup["modules"])
    imu_rate = float(setup["imu_rate"])
    store = typestore()
    types, msgs = _channels(bag)
    imu_topics = {topics.imu.format(module=m): k for k, m in enumerate(modules)}
    mag_topics = {topics.mag.format(module=m): k for k, m in enumerate(modules)} if topics.mag else {}
    for name in imu_topics:
        _expect(bag, types, name, IMU_TYPE)
    mag_topics = {name: k for name, k in mag_topics.items() if name in types}
    for name in mag_topics:
        _expect(bag, types, name, MAG_TYPE)
    _expect(bag, types, topics.encoders, JOINTS_TYPE)
    _expect(bag, types, topics.uwb, UWB_RANGE_TYPE)
    clock = _Clock(bag, max_gap)
    n = len(modules)
    imu: dict[int, dict[str, np.ndarray]] = {}
    encoders: list[tuple[float, list[float]]] = []
    ranges: list[list[float]] = []
    stamps = []
    decoded = []
    for topic, data in msgs:
        if topic in imu_topics or topic in mag_topics or topic in (topics.encoders, topics.uwb):
            msg = store.deserialize_cdr(data, types[topic])
            t = _stamp(msg)
            clock(topic, t)
            stamps.append(t)
            decoded.append((topic, t, msg))
    if not decoded:
        raise UserError(f"{bag}: no message on the SUPERball topics")
    origin = math.floor(min(stamps) * uwb_rate) / uwb_rate  # the first ranging tick at or before the first stamp

    def tick(t: float, rate: float) -> int:
        return round((t - origin) * rate)

    for topic, t, msg in decoded:
        if topic in imu_topics or topic in mag_topics:
            row = imu.setdefault(tick(t, imu_rate), {"acc": np.full((n, 3), np.nan), "gyro": np.full((n, 3), np.nan),
                                                      "mag": np.full((n, 3), np.nan)})  # fmt: skip
            if topic in imu_topics:
                k = imu_topics[topic]
                a, w = msg.linear_acceleration, msg.angular_velocity
                row["acc"][k], row["gyro"][k] = (a.x, a.y, a.z), (w.x, w.y, w.z)
            else:
                f = msg.magnetic_field
                row["mag"][mag_topics[topic]] = (f.x * 1e6, f.y * 1e6, f.z * 1e6)  # T -> uT
        elif topic == topics.encoders:
            index = {name: j for j, name in enumerate(msg.name)}
            missing = [m for m in motors if m not in index]
            if missing:
                raise UserError(f"{bag}: topic {topic}: JointState at {t:.3f} s lacks motor(s) {', '.join(missing)}; "
                                f"it must name every motor cable ({', '.join(motors)})")  # fmt: skip
            if len(msg.position) != len(msg.name):
                raise UserError(f"{bag}: topic {topic}: JointState at {t:.3f} s has {len(msg.name)} names but "
                                f"{len(msg.position)} positions")  # fmt: skip
            encoders.append((t - origin, [float(msg.position[index[m]]) for m in motors]))
        else:
            if not (0 <= msg.reporter < n + int(setup["n_anchors"]) and 0 <= msg.other < n + int(setup["n_anchors"])):
                raise UserError(f"{bag}: topic {topic}: range at {t:.3f} s between modules {msg.reporter} and "
                                f"{msg.other}; allowed 0 .. {n + int(setup['n_anchors']) - 1}")  # fmt: skip
            ranges.append([t - origin, int(msg.reporter), int(msg.other), float(msg.distance)])
    counts = {"imu": len(imu), "encoders": len(encoders), "ranges": len(ranges), "uwb_messages": 0}

    def write(path: Path) -> None:
        with SensorLogWriter(path, setup, None, channels=(IMU, UWB, ENCODERS)) as w:
            for k in sorted(imu):
                row = imu[k]
                w.write(IMU, {"time": k / imu_rate, **row})
            for t, pos in encoders:
                w.write(ENCODERS, {"time": t, "motor_position": pos})
            ranges.sort(key=lambda r: r[0])
            last = max([r[0] for r in ranges], default=0.0)
            j = 0
            for k in range(1, math.floor(last * uwb_rate + 1e-9) + 2):
                end = k / uwb_rate
                batch = []
                while j < len(ranges) and ranges[j][0] < end - 1e-9:
                    batch.append(ranges[j])
                    j += 1
                w.write(UWB, {"time": end, "ranges": batch})
                counts["uwb_messages"] += 1

    write(out)  # the writer puts the file under its name only once it is whole
    return counts
