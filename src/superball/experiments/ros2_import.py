"""``superball import-ros2``: a ROS 2 MCAP bag of a robot's sensors to a sensor log the other commands read."""

from __future__ import annotations

import math
from pathlib import Path

import numpy as np

from superball.errors import UserError
from superball.experiments.configs import ImportRos2Config
from superball.io.ros2 import Ros2Topics, convert_ros2
from superball.model import get_robot
from superball.model.topology import BottomFace, faces
from superball.model.yaml_io import read_yaml

SETUP_KEYS = {"robot", "modules", "n_anchors", "anchors_nominal", "anchors_measured", "sensor_offset", "ranging",
              "imu_rate", "topics", "scenario"}  # fmt: skip


def _points(src: str, key: str, value, rows: int | None = None) -> list[list[float]]:
    try:
        arr = np.asarray(value, float)
    except (TypeError, ValueError):
        arr = np.empty(0)
    if arr.ndim != 2 or arr.shape[1] != 3 or not np.isfinite(arr).all() or (rows is not None and len(arr) != rows):
        want = f"{rows} " if rows is not None else ""
        raise UserError(f"{src}: field {key!r} = {value!r:.80}: give {want}[x, y, z] points in metres")
    return arr.tolist()


def read_setup(path: str | Path) -> tuple[dict, list[str], Ros2Topics]:
    """The sensor-log setup, the motor names and the topics of a setup file (YAML; see docs/ros2.md)."""
    src = str(path)
    doc = read_yaml(path)
    if not isinstance(doc, dict):
        raise UserError(f"{src}: a setup file is a mapping of fields ({', '.join(sorted(SETUP_KEYS))})")
    unknown = sorted(set(doc) - SETUP_KEYS)
    if unknown:
        raise UserError(f"{src}: unknown field {unknown[0]!r}; allowed {', '.join(sorted(SETUP_KEYS))}")
    if "robot" not in doc or "anchors_nominal" not in doc:
        raise UserError(f"{src}: fields 'robot' and 'anchors_nominal' are required")
    robot = get_robot(str(doc["robot"]))
    modules = doc.get("modules", list(robot.node_names))
    if not isinstance(modules, list) or sorted(map(str, modules)) != sorted(robot.node_names):
        raise UserError(f"{src}: field 'modules' = {modules!r:.80}: list each end cap of {robot.name} once "
                        f"({', '.join(robot.node_names)})")  # fmt: skip
    anchors = _points(src, "anchors_nominal", doc["anchors_nominal"])
    measured = doc.get("anchors_measured", {}) or {}
    if not isinstance(measured, dict) or any(not (isinstance(k, int) and 0 <= k < len(anchors)) for k in measured):
        raise UserError(
            f"{src}: field 'anchors_measured': a mapping anchor index (0 .. {len(anchors) - 1}) -> [x, y, z]"
        )
    measured_pts = {str(k): _points(src, f"anchors_measured[{k}]", [v])[0] for k, v in measured.items()}
    ranging = doc.get("ranging", {"mode": "broadcast", "rate": 15.0})
    rate = ranging.get("rate") if isinstance(ranging, dict) else None
    if not isinstance(rate, (int, float)) or not math.isfinite(rate) or rate <= 0:
        raise UserError(f"{src}: field 'ranging' = {ranging!r:.80}: give {{mode: broadcast|pairwise, rate: HZ}}")
    imu_rate = doc.get("imu_rate", 100.0)
    if not isinstance(imu_rate, (int, float)) or not math.isfinite(imu_rate) or imu_rate <= 0:
        raise UserError(f"{src}: field 'imu_rate' = {imu_rate!r}: give the IMU rate in Hz (> 0)")
    offset = doc.get("sensor_offset", robot.rods[0].sensor_offset)
    topics_doc = doc.get("topics", {}) or {}
    allowed = set(Ros2Topics.__dataclass_fields__)
    if not isinstance(topics_doc, dict) or set(topics_doc) - allowed:
        raise UserError(f"{src}: field 'topics': a mapping with keys among {', '.join(sorted(allowed))}")
    for key, name in topics_doc.items():
        optional = key in ("mag", "truth")
        ok = (name is None and optional) or (isinstance(name, str) and name.startswith("/") and
                                             ("{module}" in name or key not in ("imu", "mag")))  # fmt: skip
        if not ok:
            need = "a topic name with {module}" if key in ("imu", "mag") else "a topic name (starting with /)"
            raise UserError(f"{src}: field 'topics.{key}' = {name!r:.80}: give {need}"
                            + (", or null for none" if optional else ""))  # fmt: skip
    topics = Ros2Topics(**topics_doc)
    setup = {"robot": str(doc["robot"]), "modules": [str(m) for m in modules], "n_anchors": len(anchors),
             "anchors_nominal": anchors, "anchors_measured": measured_pts, "sensor_offset": float(offset),
             "ranging": {"mode": str(ranging.get("mode", "broadcast")), "rate": float(rate)},
             "imu_rate": float(imu_rate), "scenario": str(doc.get("scenario", "ros2")), "seed": None,
             "source": "ros2"}  # fmt: skip
    return setup, [c.name for c in robot.motors], topics


def cmd_import_ros2(args: ImportRos2Config) -> int:
    setup, motors, topics = read_setup(args.setup)
    out = Path(args.out or Path(args.bag).parent) / (Path(args.bag).stem + ".sensors.mcap")
    robot = get_robot(setup["robot"])
    face_test = BottomFace.of(np.array([f.nodes for f in faces(robot)], int).reshape(-1, 3), robot.n_nodes)
    counts = convert_ros2(args.bag, out, setup, motors, topics, max_gap=args.max_gap, bottom_face=face_test)
    truth = f", {counts['truth']} true states" if counts["truth"] else ""
    print(f"{args.bag}: {counts['imu']} IMU samples, {counts['encoders']} encoder readings, {counts['ranges']} ranges "
          f"in {counts['uwb_messages']} fused messages{truth} -> {out} (superball calibrate / estimate / sysid read "
          "it)")  # fmt: skip
    return 0
