"""A robot's ROS 2 bag in: a sensor log recorded by ``superball record``, written out as ROS 2 messages by the
maintained tooling (``rosbags``, MCAP storage), in the flat layout (one JointState of every motor, one UwbRange per
range) and in the runtime's (a JointState per end cap, a UwbRanges per ranging cycle, the plant's NetState),
converts back to the same readings; bad bags are refused naming the topic."""

from pathlib import Path

import numpy as np
import pytest
import yaml

from superball.cli import main
from superball.errors import UserError
from superball.experiments.ros2_import import read_setup
from superball.io.ros2 import (
    IMU_TYPE,
    JOINTS_TYPE,
    MAG_TYPE,
    NET_STATE_TYPE,
    UWB_RANGE_TYPE,
    UWB_RANGES_TYPE,
    convert_ros2,
    typestore,
)
from superball.io.sensor_log import ENCODERS, IMU, TRUTH, UWB, read_sensor_log
from superball.model import builtin

rosbag2 = pytest.importorskip("rosbags.rosbag2")


def _header(store, t: float, frame: str):
    T, H = store.types["builtin_interfaces/msg/Time"], store.types["std_msgs/msg/Header"]
    sec = int(np.floor(t))
    return H(stamp=T(sec=sec, nanosec=int(round((t - sec) * 1e9))), frame_id=frame)


def write_bag(log, folder: Path, *, skip_topic: str | None = None, wrong_type: str | None = None,
              jump_at: float | None = None, runtime: bool = False, cap_delay: float = 0.0) -> Path:  # fmt: skip
    """The sensor log as a ROS 2 bag (MCAP storage): one Imu and MagneticField per end cap and reading, one
    JointState per encoder reading, one UwbRange per range; with ``runtime`` the runtime's layout instead: one
    JointState per end cap with its motors (stamped ``cap_delay`` s x the end cap's index late), one UwbRanges per
    reporter and ranging time on the reporter's topic, the truth as NetState. Returns the .mcap file."""
    store = typestore()
    Imu, Mag, Joints, Uwb = (store.types[t] for t in (IMU_TYPE, MAG_TYPE, JOINTS_TYPE, UWB_RANGE_TYPE))
    Cycle, Net = store.types[UWB_RANGES_TYPE], store.types[NET_STATE_TYPE]
    V3, Q = store.types["geometry_msgs/msg/Vector3"], store.types["geometry_msgs/msg/Quaternion"]
    modules, motors = log.setup["modules"], [c.name for c in builtin("superball-v1").motors]
    cov = np.zeros(9)
    out = []  # (topic, type, t, msg)
    for m in log.topic(IMU):
        for k, name in enumerate(modules):
            a, w, f = (np.asarray(m[x], float)[k] for x in ("acc", "gyro", "mag"))
            h = _header(store, m["time"], name)
            out.append((f"/superball/{name}/imu", IMU_TYPE, m["time"], Imu(
                header=h, orientation=Q(x=0.0, y=0.0, z=0.0, w=1.0), orientation_covariance=cov,
                angular_velocity=V3(x=w[0], y=w[1], z=w[2]), angular_velocity_covariance=cov,
                linear_acceleration=V3(x=a[0], y=a[1], z=a[2]), linear_acceleration_covariance=cov)))  # fmt: skip
            out.append((f"/superball/{name}/mag", MAG_TYPE, m["time"], Mag(
                header=h, magnetic_field=V3(x=f[0] * 1e-6, y=f[1] * 1e-6, z=f[2] * 1e-6),
                magnetic_field_covariance=cov)))  # fmt: skip
    robot = builtin("superball-v1")
    caps = sorted({c.drive.node for c in robot.motors})
    for m in log.topic(ENCODERS):
        pos = np.asarray(m["motor_position"], float)
        if not runtime:
            out.append(("/superball/motors/state", JOINTS_TYPE, m["time"], Joints(
                header=_header(store, m["time"], "motors"), name=motors, position=pos, velocity=np.zeros(0),
                effort=np.zeros(0))))  # fmt: skip
            continue
        for k, cap in enumerate(caps):
            idx = [j for j, c in enumerate(robot.motors) if c.drive.node == cap]
            t = m["time"] + k * cap_delay
            out.append((f"/superball/{cap}/motor/state", JOINTS_TYPE, t, Joints(
                header=_header(store, t, cap), name=[motors[j] for j in idx], position=pos[idx],
                velocity=np.zeros(len(idx)), effort=np.zeros(len(idx)))))  # fmt: skip
    for m in log.topic(UWB):
        if not runtime:
            for t, rep, other, dist in m["ranges"]:
                out.append(("/superball/uwb", UWB_RANGE_TYPE, t, Uwb(header=_header(store, t, "uwb"),
                                                                     reporter=int(rep), other=int(other),
                                                                     distance=float(dist))))  # fmt: skip
            continue
        cycles: dict = {}
        for t, rep, other, dist in m["ranges"]:
            cycles.setdefault((t, int(rep)), []).append((int(other), float(dist)))
        for (t, rep), rows in cycles.items():
            assert rep < len(modules)  # end caps report; anchors only answer
            out.append((f"/superball/{modules[rep]}/uwb/ranges", UWB_RANGES_TYPE, t, Cycle(
                header=_header(store, t, "uwb"), reporter=rep, other=np.array([r[0] for r in rows], np.uint16),
                distance=np.array([r[1] for r in rows]))))  # fmt: skip
    if runtime:
        for m in log.topic(TRUTH):
            out.append(("/superball/truth/state", NET_STATE_TYPE, m["time"], Net(
                header=_header(store, m["time"], "world"), position=np.asarray(m["node_pos"], float).ravel(),
                velocity=np.asarray(m["node_vel"], float).ravel(), tension=np.zeros(0),
                com=np.asarray(m["com"], float), position_std=np.zeros(0))))  # fmt: skip
    if jump_at is not None:
        out = [(tp, ty, t + (5.0 if t > jump_at else 0.0), msg) for tp, ty, t, msg in out]
        for _, _, t, msg in out:
            sec = int(np.floor(t))
            msg.header.stamp.sec, msg.header.stamp.nanosec = sec, int(round((t - sec) * 1e9))
    out.sort(key=lambda r: r[2])
    conns: dict = {}
    with rosbag2.Writer(folder, version=8, storage_plugin=rosbag2.StoragePlugin.MCAP) as w:
        for topic, msgtype, t, msg in out:
            if topic == skip_topic:
                continue
            kind = "std_msgs/msg/String" if topic == wrong_type else msgtype
            if topic not in conns:
                conns[topic] = w.add_connection(topic, kind, typestore=store)
            data = store.serialize_cdr(store.types[kind](data="x") if topic == wrong_type else msg, kind)
            w.write(conns[topic], int(round(t * 1e9)) + 1_000_000_000, data)
    return next(folder.glob("*.mcap"))


@pytest.fixture(scope="module")
def recorded(tmp_path_factory):
    folder = tmp_path_factory.mktemp("rec")
    assert main(["record", "--scenario", "local", "--duration", "3", "--out", str(folder)]) == 0
    return read_sensor_log(folder / "local.mcap")


def _setup_file(log, path: Path) -> Path:
    s = log.setup
    path.write_text(yaml.safe_dump({"robot": "superball-v1", "anchors_nominal": np.asarray(s["anchors_nominal"]).tolist(),
                                    "ranging": s["ranging"], "imu_rate": s["imu_rate"]}))  # fmt: skip
    return path


def test_a_ros2_bag_of_a_recorded_log_converts_back_to_the_same_readings(recorded, tmp_path, capsys):
    bag = write_bag(recorded, tmp_path / "bag")
    setup = _setup_file(recorded, tmp_path / "setup.yaml")
    assert main(["import-ros2", str(bag), "--setup", str(setup), "--out", str(tmp_path / "conv")]) == 0
    out = tmp_path / "conv" / (bag.stem + ".sensors.mcap")
    assert "fused messages" in capsys.readouterr().out
    back = read_sensor_log(out)
    assert back.setup["modules"] == recorded.setup["modules"] and back.setup["n_anchors"] == recorded.setup["n_anchors"]
    # encoders: every reading, at its own time
    assert np.allclose(back.array(ENCODERS, "motor_position"), recorded.array(ENCODERS, "motor_position"), atol=1e-12)
    assert np.allclose(back.times(ENCODERS), recorded.times(ENCODERS), atol=1e-8)
    # IMU: every reading, on the nearest tick of the IMU rate (the recorder stamps them after its latency)
    acc, acc0 = back.array(IMU, "acc"), recorded.array(IMU, "acc")
    assert acc.shape == acc0.shape and np.allclose(acc, acc0, atol=1e-9)
    assert np.allclose(back.array(IMU, "mag"), recorded.array(IMU, "mag"), atol=1e-6)  # uT -> T -> uT
    assert np.abs(back.times(IMU) - recorded.times(IMU)).max() <= 0.5 / recorded.setup["imu_rate"] + 1e-9
    # ranges: every one, fused per 0.1 s as the recorder does
    r0 = [r for m in recorded.topic(UWB) for r in m["ranges"]]
    r1 = [r for m in back.topic(UWB) for r in m["ranges"]]
    assert len(r1) == len(r0) and np.allclose(np.array(r1), np.array(r0), atol=1e-8)
    assert [len(m["ranges"]) for m in back.topic(UWB)][: len(recorded.topic(UWB))] == [
        len(m["ranges"]) for m in recorded.topic(UWB)
    ]


RUNTIME_TOPICS = {"encoders": "/superball/{module}/motor/state", "uwb": "/superball/{module}/uwb/ranges", "mag": None}


@pytest.mark.parametrize("delay", [0.0, 0.004])
def test_the_runtime_s_layout_converts_to_the_same_readings(recorded, tmp_path, delay):
    """Per-end-cap JointStates merge into one reading of every motor per 0.1 s tick; UwbRanges cycles give back
    every range; the plant's NetState becomes the log's truth with the bottom faces the recorder saw."""
    bag = write_bag(recorded, tmp_path / "bag", runtime=True, cap_delay=delay)
    setup = _setup_file(recorded, tmp_path / "setup.yaml")
    doc = yaml.safe_load(setup.read_text())
    setup.write_text(yaml.safe_dump({**doc, "topics": RUNTIME_TOPICS}))
    assert main(["import-ros2", str(bag), "--setup", str(setup), "--out", str(tmp_path / "conv")]) == 0
    back = read_sensor_log(tmp_path / "conv" / (bag.stem + ".sensors.mcap"))
    t0, pos0 = recorded.times(ENCODERS), recorded.array(ENCODERS, "motor_position")
    t1, pos1 = back.times(ENCODERS), back.array(ENCODERS, "motor_position")
    assert np.allclose(np.diff(t1), 0.1) and pos1.shape[1] == pos0.shape[1]
    # the ticks where every end cap has a reading on both sides: all but the first when the end caps are late
    assert len(t1) == len(t0) - (delay > 0)
    if delay == 0:
        assert np.allclose(t1, t0, atol=1e-8) and np.allclose(pos1, pos0, rtol=0, atol=1e-9)  # ns stamps
    else:  # each motor between its readings on either side of the tick
        k = np.searchsorted(t0, t1 - 1e-9)
        lo, hi = np.minimum(pos0[k - 1], pos0[k]), np.maximum(pos0[k - 1], pos0[k])
        assert np.all((pos1 >= lo - 1e-12) & (pos1 <= hi + 1e-12))
        assert np.abs(pos1 - pos0[k]).max() > 0  # the late end caps' motors were interpolated, not copied
    r0 = sorted(tuple(r) for m in recorded.topic(UWB) for r in m["ranges"])
    r1 = sorted(tuple(r) for m in back.topic(UWB) for r in m["ranges"])
    assert len(r1) == len(r0) and np.allclose(np.array(r1), np.array(r0), atol=1e-8)
    assert np.allclose(back.array(TRUTH, "node_pos"), recorded.array(TRUTH, "node_pos"), atol=1e-12)
    faces0 = [m["bottom_face"] for m in recorded.topic(TRUTH)]
    assert [m["bottom_face"] for m in back.topic(TRUTH)] == faces0


def test_bad_bags_are_refused_naming_the_topic(recorded, tmp_path):
    setup = yaml.safe_load(_setup_file(recorded, tmp_path / "s.yaml").read_text())
    full = {**recorded.setup, "anchors_nominal": setup["anchors_nominal"]}
    motors = [c.name for c in builtin("superball-v1").motors]
    cases = [
        (dict(skip_topic="/superball/uwb"), r"topic /superball/uwb \(superball_msgs/msg/UwbRange or "
                                           r"superball_msgs/msg/UwbRanges\) is missing"),
        (dict(wrong_type="/superball/n3/imu"), "topic /superball/n3/imu has type std_msgs/msg/String; expected sensor_msgs/msg/Imu"),
        (dict(jump_at=1.5), r"topic /superball/\S+: no message from 1\.\d+ s to 6\.\d+ s, a gap above 1 s"),
    ]  # fmt: skip
    for k, (kw, message) in enumerate(cases):
        bag = write_bag(recorded, tmp_path / f"bad{k}", **kw)
        out = tmp_path / f"bad{k}.sensors.mcap"
        with pytest.raises(UserError, match=message):
            convert_ros2(bag, out, full, motors)
        assert not out.exists()
    with pytest.raises(UserError, match="not a readable MCAP file"):
        junk = tmp_path / "junk.mcap"
        junk.write_bytes(b"\x89MCAP0\r\n" + b"garbage" * 10)
        convert_ros2(junk, tmp_path / "x.mcap", full, motors)


def test_a_bad_setup_file_is_refused_naming_the_field(tmp_path):
    bad = tmp_path / "s.yaml"
    bad.write_text(yaml.safe_dump({"robot": "superball-v1", "anchors_nominal": [[0, 0]]}))
    assert main(["import-ros2", str(tmp_path / "bag.mcap"), "--setup", str(bad)]) == 2
    bad.write_text(yaml.safe_dump({"robot": "superball-v1", "anchors_nominal": [[0, 0, 1]], "colour": 1}))
    with pytest.raises(UserError, match="unknown field 'colour'"):
        read_setup(bad)
    for topics, message in [
        (
            {"imu": "/superball/imu"},
            r"field 'topics.imu' = '/superball/imu': give a topic name "
            r"with \{module\}$",
        ),
        ({"uwb": None}, r"field 'topics.uwb' = None: give a topic name \("),
    ]:
        bad.write_text(yaml.safe_dump({"robot": "superball-v1", "anchors_nominal": [[0, 0, 1]], "topics": topics}))
        with pytest.raises(UserError, match=message):
            read_setup(bad)
