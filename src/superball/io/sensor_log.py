"""Sensor logs: the streams of a SUPERball run (simulated or real) as MCAP with JSON messages.

A real robot's recording converted to this schema is calibrated and filtered by the same commands
(``superball calibrate LOG``, ``superball estimate LOG``). Log time = message time in ns since the
start of the recording. Schema ``superball.sensors/1``:

Metadata record ``superball.sensors`` (all values JSON text):
    ``schema`` ("superball.sensors/1"), ``robot`` (built-in name or robot YAML path), ``modules``
    (end-cap node names in module order; module k < n_robot is on end cap ``modules[k]``, module
    n_robot + a is anchor a), ``n_anchors``, ``anchors_nominal`` (rough anchor layout [m], (A, 3),
    the calibration's starting point), ``anchors_measured`` ({anchor index: [x, y, z]} hand
    measurements [m], may be empty), ``sensor_offset`` [m] (UWB/IMU site in from the strut end),
    ``ranging`` (mode, rate [Hz]), ``imu_rate`` [Hz], ``scenario``, ``seed``.
Metadata record ``superball.truth`` (simulated logs only): ``anchors`` [m], ``offsets`` [m]
    ((n_modules, n_modules) pair offsets o_ij).

Channels (JSON; ``null`` = no reading, e.g. a failed sensor):
    ``/sensors/imu``      {time [s], acc (n, 3) [m/s^2], gyro (n, 3) [rad/s], mag (n, 3) [uT]}
    ``/sensors/uwb``      {time [s], ranges: [[t [s], reporter, other, raw distance m [m]], ...]}
                          (the fused 10 Hz message: every range reported since the previous one)
    ``/sensors/encoders`` {time [s], motor_position (n_motors,) [m] (cable reeled in from nominal)}
    ``/truth/state``      {time [s], node_pos (n, 3) [m], node_vel (n, 3) [m/s], com (3,) [m],
                          bottom_face} (simulated logs only)
    ``/estimate/state``   {time [s], node_pos (n, 3) [m], node_vel (n, 3) [m/s], com (3,) [m],
                          position_std (n,) [m], bottom_face, ranges_used, ranges_gated}
"""

from __future__ import annotations

import json
from pathlib import Path
from typing import Any

import numpy as np

from superball.errors import UserError
from superball.io.mcap_log import McapFile, read_mcap

SCHEMA = "superball.sensors/1"
IMU, UWB, ENCODERS, TRUTH, ESTIMATE = (
    "/sensors/imu",
    "/sensors/uwb",
    "/sensors/encoders",
    "/truth/state",
    "/estimate/state",
)
_arr = {"type": "array"}
SCHEMAS: dict[str, dict[str, Any]] = {
    IMU: {"title": "superball.Imu", "type": "object", "properties": {
        "time": {"type": "number", "description": "sample time [s]"},
        "acc": {**_arr, "description": "accelerometers, specific force [m/s^2], (n, 3), sensor frame"},
        "gyro": {**_arr, "description": "gyros [rad/s], (n, 3), sensor frame"},
        "mag": {**_arr, "description": "magnetometers [uT], (n, 3), sensor frame"}}},
    UWB: {"title": "superball.Uwb", "type": "object", "properties": {
        "time": {"type": "number", "description": "message time [s]"},
        "ranges": {**_arr, "description": "[t [s], reporter module, other module, raw distance [m]]"}}},
    ENCODERS: {"title": "superball.Encoders", "type": "object", "properties": {
        "time": {"type": "number"}, "motor_position": {**_arr, "description": "cable reeled in [m]"}}},
    TRUTH: {"title": "superball.Truth", "type": "object", "properties": {
        "time": {"type": "number"}, "node_pos": {**_arr, "description": "[m], (n, 3)"},
        "node_vel": {**_arr, "description": "[m/s], (n, 3)"}, "com": {**_arr, "description": "[m]"},
        "bottom_face": {"type": "integer"}}},
    ESTIMATE: {"title": "superball.Estimate", "type": "object", "properties": {
        "time": {"type": "number"}, "node_pos": {**_arr, "description": "[m], (n, 3)"},
        "node_vel": {**_arr, "description": "[m/s], (n, 3)"}, "com": {**_arr, "description": "[m]"},
        "position_std": {**_arr, "description": "1-sigma position uncertainty per node [m]"},
        "bottom_face": {"type": "integer"}, "ranges_used": {"type": "integer"},
        "ranges_gated": {"type": "integer"}}},
}  # fmt: skip


def _clean(v):
    """JSON-ready: arrays to lists, NaN to null."""
    if isinstance(v, np.ndarray):
        v = v.tolist()
    if isinstance(v, float):
        return None if not np.isfinite(v) else v
    if isinstance(v, (list, tuple)):
        return [_clean(x) for x in v]
    if isinstance(v, dict):
        return {k: _clean(x) for k, x in v.items()}
    if isinstance(v, (np.floating, np.integer)):
        return _clean(v.item())
    return v


class SensorLogWriter(McapFile):
    """Writes a sensor log. ``setup`` is the ``superball.sensors`` metadata (see the module docstring)."""

    def __init__(self, path: str | Path, setup: dict, truth: dict | None = None, channels=(IMU, UWB, ENCODERS, TRUTH)):
        missing = {"robot", "modules", "n_anchors", "anchors_nominal", "sensor_offset"} - set(setup)
        if missing:
            raise UserError(f"sensor log setup: missing fields {sorted(missing)}")
        self._open(path)
        self._w.add_metadata(
            "superball.sensors", {k: json.dumps(_clean(v)) for k, v in {"schema": SCHEMA, **setup}.items()}
        )
        if truth is not None:
            self._w.add_metadata("superball.truth", {k: json.dumps(_clean(v)) for k, v in truth.items()})
        self._ch = {}
        for topic in channels:
            sid = self._w.register_schema(SCHEMAS[topic]["title"], "jsonschema", json.dumps(SCHEMAS[topic]).encode())
            self._ch[topic] = self._w.register_channel(topic, "json", sid)
        self._seq = 0

    def write(self, topic: str, msg: dict) -> None:
        if topic not in self._ch:
            raise UserError(f"{self.path}: channel {topic!r} not registered (have {sorted(self._ch)})")
        t = int(round(float(msg["time"]) * 1e9))
        self._w.add_message(self._ch[topic], t, json.dumps(_clean(msg)).encode(), t, self._seq)
        self._seq += 1


class SensorLog:
    """A sensor log read into memory: ``setup``, ``truth`` (or None) and ``messages[topic]`` (lists of dicts)."""

    def __init__(self, setup: dict, truth: dict | None, messages: dict[str, list[dict]], path: Path):
        self.setup, self.truth, self.messages, self.path = setup, truth, messages, path

    def topic(self, name: str) -> list[dict]:
        return self.messages.get(name, [])

    def array(self, topic: str, field: str) -> np.ndarray:
        """One field of every message of ``topic`` stacked as floats (null -> NaN)."""
        msgs = self.topic(topic)
        try:
            return np.array([np.array(m[field], dtype=float) for m in msgs])
        except (KeyError, TypeError, ValueError) as e:
            raise UserError(f"{self.path}: channel {topic}: field {field!r} missing or not numeric ({e})") from None

    def times(self, topic: str) -> np.ndarray:
        return np.array([float(m["time"]) for m in self.topic(topic)])


def read_sensor_log(path: str | Path, topics=None) -> SensorLog:
    """Read and check a sensor log (every CRC, the metadata included, and nothing after the footer:
    :func:`~superball.io.mcap_log.read_mcap`). Corrupt, truncated or foreign files raise a UserError
    naming the file."""
    path = Path(path)
    log = read_mcap(path, "sensor log", topics)
    try:
        setup = {k: json.loads(v) for k, v in log.metadata["superball.sensors"].items()}
    except KeyError:
        raise UserError(
            f"{path}: no 'superball.sensors' metadata record; not a superball sensor log (schema {SCHEMA})"
        ) from None
    except ValueError as e:
        raise UserError(f"{path}: the 'superball.sensors' record is not valid JSON ({e}); the log is corrupt") from None
    truth = None
    if "superball.truth" in log.metadata:
        try:
            truth = {k: json.loads(v) for k, v in log.metadata["superball.truth"].items()}
        except ValueError as e:
            raise UserError(
                f"{path}: the 'superball.truth' record is not valid JSON ({e}); the log is corrupt"
            ) from None
    messages: dict[str, list[dict]] = {}
    for topic, encoding, _, data in log.messages:
        if encoding == "json":
            try:
                messages.setdefault(topic, []).append(json.loads(data))
            except ValueError as e:
                raise UserError(f"{path}: a message on {topic} is not valid JSON ({e}); the log is corrupt") from None
    if setup.get("schema") != SCHEMA:
        raise UserError(f"{path}: field 'schema' = {setup.get('schema')!r}; this version reads {SCHEMA!r}")
    for topic, msgs in messages.items():
        for k, m in enumerate(msgs):
            if "time" not in m or not isinstance(m["time"], (int, float)):
                raise UserError(f"{path}: channel {topic}, message {k}: field 'time' missing or not a number")
    return SensorLog(setup, truth, messages, path)
