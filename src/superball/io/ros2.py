"""A real robot's data in: an MCAP of ROS 2 messages (``ros2 bag record -s mcap``, or the run log of ``superball
runtime up``) converted to a sensor log (schema ``superball.sensors/1``, :mod:`superball.io.sensor_log`), which
``superball calibrate``, ``estimate`` and ``sysid`` read. Needs ``superball[ros]`` (``rosbags``, which decodes CDR
without a ROS installation).

Topics (defaults; a setup file may rename them, ``{module}`` standing for each end cap's name):

=============================  ==============================  ===================================================
topic                          type                            read as
=============================  ==============================  ===================================================
``/superball/{module}/imu``    ``sensor_msgs/msg/Imu``         ``linear_acceleration`` [m/s^2], ``angular_velocity``
                                                               [rad/s] of that end cap, sensor frame
``/superball/{module}/mag``    ``sensor_msgs/msg/MagneticField``  ``magnetic_field`` [T] (optional topic)
``/superball/motors/state``    ``sensor_msgs/msg/JointState``  ``name`` = motor cables, ``position`` = cable reeled
                                                               in from nominal [m] (the encoders); a name with
                                                               ``{module}`` reads one JointState topic per end cap
``/superball/uwb``             ``superball_msgs/msg/UwbRange``  one two-way range (:data:`UWB_RANGE_MSG`), or
                               or ``.../UwbRanges``            one module's ranging cycle (:data:`UWB_RANGES_MSG`);
                                                               a name with ``{module}``: one topic per end cap
``/superball/truth/state``     ``superball_msgs/msg/NetState``  a simulated plant's true node positions (optional;
                                                               :data:`NET_STATE_MSG`)
=============================  ==============================  ===================================================

Times are the messages' ``header.stamp``. IMU readings go to the nearest tick of ``imu_rate``; ranges are fused
into one message per control period (10 Hz) holding every range measured since the previous one (a ``UwbRanges``
cycle's ranges all take its stamp); encoders keep their stamps, except that per-end-cap topics are merged by
interpolating each motor's readings linearly to the control ticks where every motor has a reading on both sides.
A stamp that goes backwards on a topic's channel (its publisher, where the bag has a channel per publisher), or a
gap longer than ``max_gap`` s, is refused naming the topic.
"""

from __future__ import annotations

import math
from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from superball.errors import UserError
from superball.extras import require
from superball.io.sensor_log import ENCODERS, IMU, TRUTH, UWB, SensorLogWriter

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
UWB_RANGES_TYPE = "superball_msgs/msg/UwbRanges"
#: one module's ranging cycle: every range it measured (one message per cycle, not per range)
UWB_RANGES_MSG = """\
# The two-way UWB ranges one module measured in one ranging cycle.
# Modules 0 .. n_robot-1 are the end caps (in the setup's module order), n_robot + a is anchor a.
std_msgs/Header header  # stamp: when the cycle was measured
uint16 reporter         # the module that measured the ranges
uint16[] other          # the module each range is to
float64[] distance      # raw distances [m], antenna delays not removed
"""
NET_STATE_TYPE = "superball_msgs/msg/NetState"
#: the state of the whole net (a simulated plant's truth, or an estimate)
NET_STATE_MSG = """\
# The state of a tensegrity's net in the world frame.
std_msgs/Header header  # stamp: the time the state is of
float64[] position      # node positions [m], n_nodes x 3, row-major, in the robot's node order
float64[] velocity      # node velocities [m/s], same layout
float64[] tension       # cable tensions [N], in the robot's cable order
float64[3] com          # centre of mass [m]
float64[] position_std  # 1-sigma position uncertainty of each node [m] (an estimate; empty for the truth)
"""
IMU_TYPE, MAG_TYPE, JOINTS_TYPE = "sensor_msgs/msg/Imu", "sensor_msgs/msg/MagneticField", "sensor_msgs/msg/JointState"


@dataclass(frozen=True)
class Ros2Topics:
    """The ROS 2 topic names (``{module}``: each end cap's name); ``mag`` None: no magnetometers; ``truth`` None:
    not read (it is read only where the bag has it)."""

    imu: str = "/superball/{module}/imu"
    mag: str | None = "/superball/{module}/mag"
    encoders: str = "/superball/motors/state"
    uwb: str = "/superball/uwb"
    truth: str | None = "/superball/truth/state"


def typestore():
    """The ROS 2 (Humble) type store of ``rosbags`` with superball's sensor types registered (:data:`UWB_RANGE_TYPE`,
    :data:`UWB_RANGES_TYPE`, :data:`NET_STATE_TYPE`)."""
    typesys = require("rosbags.typesys", "ros")
    store = typesys.get_typestore(typesys.Stores.ROS2_HUMBLE)
    for text, name in ((UWB_RANGE_MSG, UWB_RANGE_TYPE), (UWB_RANGES_MSG, UWB_RANGES_TYPE),
                       (NET_STATE_MSG, NET_STATE_TYPE)):  # fmt: skip
        store.register(typesys.get_types_from_msg(text, name))
    return store


def _stamp(msg) -> float:
    return float(msg.header.stamp.sec) + 1e-9 * float(msg.header.stamp.nanosec)


def _channels(bag: Path) -> tuple[dict[str, str], list]:
    """topic -> schema name of every channel, and the messages (topic, channel id, data) in log-time order (a
    topic may have a channel per publisher, as the runtime's recorder writes it)."""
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
                msgs.append((channel.topic, channel.id, message.data))
    except UserError:
        raise
    except OSError as e:
        raise UserError(f"{bag}: cannot read ({e.strerror})") from None
    except Exception as e:  # noqa: BLE001 - the mcap reader raises many types for a damaged file
        raise UserError(f"{bag}: not a readable MCAP file ({type(e).__name__}: {e})") from None
    return types, msgs


def _expect(bag: Path, types: dict[str, str], topic: str, *msgtypes: str) -> None:
    if topic not in types:
        present = ", ".join(sorted(types)) or "none"
        raise UserError(f"{bag}: topic {topic} ({' or '.join(msgtypes)}) is missing; the bag has: {present}")
    if types[topic] not in msgtypes:
        raise UserError(f"{bag}: topic {topic} has type {types[topic]}; expected {' or '.join(msgtypes)}")


def _present(bag: Path, types: dict[str, str], name: str, modules: list[str], *msgtypes: str) -> list[str]:
    """The topics of ``name`` in the bag, each of one of ``msgtypes``: one per end cap with ``{module}`` in it (those
    the bag has; refused when it has none), else ``name`` itself."""
    names = [name.format(module=m) for m in modules] if "{module}" in name else [name]
    names = [t for t in names if t in types] or names[:1]  # none there: the first is named as missing
    for topic in names:
        _expect(bag, types, topic, *msgtypes)
    return names


class _Clock:
    """Checks the stamps of each topic's publisher (each channel of a topic): never backwards, no gap above
    ``max_gap`` s."""

    def __init__(self, bag: Path, max_gap: float):
        self.bag, self.max_gap = bag, max_gap
        self.last: dict[tuple[str, int], float] = {}

    def __call__(self, topic: str, channel: int, t: float) -> None:
        prev = self.last.get((topic, channel))
        if prev is not None:
            if t < prev - 1e-6:
                raise UserError(f"{self.bag}: topic {topic}: the clock goes back from {prev:.6f} s to {t:.6f} s "
                                "(header.stamp); a log must be in time order per topic")  # fmt: skip
            if t - prev > self.max_gap:
                raise UserError(f"{self.bag}: topic {topic}: no message from {prev:.3f} s to {t:.3f} s, a gap above "
                                f"{self.max_gap:g} s (a clock jump or a lost link); cut the bag there")  # fmt: skip
        self.last[(topic, channel)] = t


def convert_ros2(bag: str | Path, out: str | Path, setup: dict, motors: list[str], topics: Ros2Topics = Ros2Topics(),
                 *, max_gap: float = 1.0, uwb_rate: float = 10.0,
                 bottom_face: Callable[[np.ndarray], np.ndarray] | None = None) -> dict:  # fmt: skip
    """Convert the ROS 2 MCAP ``bag`` to the sensor log ``out`` and return counts per channel.

    Args:
        setup: the sensor log's ``superball.sensors`` record (robot, modules, n_anchors, anchors_nominal,
            anchors_measured, sensor_offset, ranging {mode, rate [Hz]}, imu_rate [Hz], ...); ``modules`` names
            the end caps in module order.
        motors: the motor cables in the robot's motor order (the JointState names).
        topics: the topic names.
        max_gap: the longest silence of a topic allowed [s].
        uwb_rate: the rate of the fused range messages and of merged per-end-cap encoder readings [Hz] (the
            control rate).
        bottom_face: node positions (T, n, 3) [m] -> the bottom face of each (T,) (the robot's face test), for a
            bag with a truth topic; without it the truth's faces are -1.

    Raises:
        UserError: a missing topic or one of another type, a JointState without every motor, a clock that goes
            back or jumps, an unreadable file; ``out`` is not written then.
    """
    bag, out = Path(bag), Path(out)
    modules = list(setup["modules"])
    n, n_modules = len(modules), len(modules) + int(setup["n_anchors"])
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
    per_cap = "{module}" in topics.encoders
    enc_topics = _present(bag, types, topics.encoders, modules, JOINTS_TYPE)
    uwb_topics = _present(bag, types, topics.uwb, modules, UWB_RANGE_TYPE, UWB_RANGES_TYPE)
    truth_topic = topics.truth if topics.truth and topics.truth in types else None
    if truth_topic:
        _expect(bag, types, truth_topic, NET_STATE_TYPE)
    wanted = {*imu_topics, *mag_topics, *enc_topics, *uwb_topics, *([truth_topic] if truth_topic else [])}
    clock = _Clock(bag, max_gap)
    imu: dict[int, dict[str, np.ndarray]] = {}
    encoders: list[tuple[float, list[float]]] = []
    per_motor: dict[str, list[tuple[float, float]]] = {}
    ranges: list[list[float]] = []
    truth: list[dict] = []
    stamps = []
    decoded = []
    for topic, channel, data in msgs:
        if topic in wanted:
            try:
                msg = store.deserialize_cdr(data, types[topic])
            except Exception as e:  # noqa: BLE001 - rosbags raises assorted errors on bad bytes
                raise UserError(f"{bag}: topic {topic}: a {types[topic]} message does not decode ({e})") from None
            t = _stamp(msg)
            clock(topic, channel, t)
            stamps.append(t)
            decoded.append((topic, t, msg))
    if not decoded:
        raise UserError(f"{bag}: no message on the SUPERball topics")
    origin = math.floor(min(stamps) * uwb_rate) / uwb_rate  # the first ranging tick at or before the first stamp

    def tick(t: float, rate: float) -> int:
        return round((t - origin) * rate)

    def module(topic: str, t: float, k: int) -> int:
        if not 0 <= k < n_modules:
            raise UserError(f"{bag}: topic {topic}: range at {t:.3f} s names module {k}; allowed 0 .. {n_modules - 1}")
        return int(k)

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
        elif topic in enc_topics:
            if len(msg.position) != len(msg.name):
                raise UserError(f"{bag}: topic {topic}: JointState at {t:.3f} s has {len(msg.name)} names but "
                                f"{len(msg.position)} positions")  # fmt: skip
            index = {name: j for j, name in enumerate(msg.name)}
            if per_cap:
                for name in motors:
                    if name in index:
                        per_motor.setdefault(name, []).append((t, float(msg.position[index[name]])))
                continue
            missing = [m for m in motors if m not in index]
            if missing:
                raise UserError(f"{bag}: topic {topic}: JointState at {t:.3f} s lacks motor(s) {', '.join(missing)}; "
                                f"it must name every motor cable ({', '.join(motors)})")  # fmt: skip
            encoders.append((t - origin, [float(msg.position[index[m]]) for m in motors]))
        elif topic == truth_topic:
            pos = np.asarray(msg.position, float)
            if pos.size != 3 * n or np.asarray(msg.velocity).size != 3 * n:
                raise UserError(f"{bag}: topic {topic}: state at {t:.3f} s holds {pos.size // 3} node positions; the "
                                f"setup has {n} end caps")  # fmt: skip
            truth.append({"time": t - origin, "node_pos": pos.reshape(n, 3),
                          "node_vel": np.asarray(msg.velocity, float).reshape(n, 3),
                          "com": np.asarray(msg.com, float)})  # fmt: skip
        elif types[topic] == UWB_RANGES_TYPE:
            if len(msg.other) != len(msg.distance):
                raise UserError(f"{bag}: topic {topic}: cycle at {t:.3f} s has {len(msg.other)} modules but "
                                f"{len(msg.distance)} distances")  # fmt: skip
            reporter = module(topic, t, msg.reporter)
            ranges += [[t - origin, reporter, module(topic, t, o), float(d)] for o, d in zip(msg.other, msg.distance)]
        else:
            ranges.append(
                [t - origin, module(topic, t, msg.reporter), module(topic, t, msg.other), float(msg.distance)]
            )
    if per_cap:
        encoders = _merge_encoders(bag, enc_topics, per_motor, motors, origin, uwb_rate)
    if truth:
        faces = (np.asarray(bottom_face(np.array([r["node_pos"] for r in truth])), int) if bottom_face is not None
                 else np.full(len(truth), -1))  # fmt: skip
        for r, f in zip(truth, faces):
            r["bottom_face"] = int(f)
    counts = {"imu": len(imu), "encoders": len(encoders), "ranges": len(ranges), "uwb_messages": 0,
              "truth": len(truth)}  # fmt: skip

    def write(path: Path) -> None:
        channels = (IMU, UWB, ENCODERS, TRUTH) if truth else (IMU, UWB, ENCODERS)
        with SensorLogWriter(path, setup, None, channels=channels) as w:
            for k in sorted(imu):
                row = imu[k]
                w.write(IMU, {"time": k / imu_rate, **row})
            for t, pos in encoders:
                w.write(ENCODERS, {"time": t, "motor_position": pos})
            for r in truth:
                w.write(TRUTH, r)
            ranges.sort(key=lambda r: r[0])
            first = min([r[0] for r in ranges], default=0.0)  # the fused messages start with the first range
            last = max([r[0] for r in ranges], default=0.0)
            j = 0
            for k in range(math.floor(first * uwb_rate + 1e-9) + 1, math.floor(last * uwb_rate + 1e-9) + 2):
                end = k / uwb_rate
                batch = []
                while j < len(ranges) and ranges[j][0] < end - 1e-9:
                    batch.append(ranges[j])
                    j += 1
                w.write(UWB, {"time": end, "ranges": batch})
                counts["uwb_messages"] += 1

    write(out)  # the writer puts the file under its name only once it is whole
    return counts


def _merge_encoders(bag: Path, enc_topics: list[str], per_motor: dict[str, list[tuple[float, float]]],
                    motors: list[str], origin: float, rate: float) -> list[tuple[float, list[float]]]:  # fmt: skip
    """Per-end-cap encoder readings as one reading of every motor per tick of ``rate`` [Hz] (times from ``origin``):
    each motor's readings interpolated linearly, at the ticks where every motor has a reading at or before and at or
    after."""
    missing = [m for m in motors if m not in per_motor]
    if missing:
        raise UserError(f"{bag}: topics {', '.join(enc_topics)}: no JointState names motor(s) {', '.join(missing)}; "
                        f"together they must name every motor cable ({', '.join(motors)})")  # fmt: skip
    series = [np.array(per_motor[m]) for m in motors]
    lo, hi = max(s[0, 0] for s in series), min(s[-1, 0] for s in series)
    ticks = np.arange(math.ceil((lo - origin) * rate - 1e-9), math.floor((hi - origin) * rate + 1e-9) + 1) / rate
    pos = np.stack([np.interp(origin + ticks, s[:, 0], s[:, 1]) for s in series], axis=1)
    return [(float(t), p.tolist()) for t, p in zip(ticks, pos)]
