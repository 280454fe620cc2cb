"""MCAP logs of simulation runs, replayable in Foxglove.

Channels (log time = simulated time since reset, in nanoseconds):

* ``/superball/state`` — JSON (schema ``superball.State``, JSON Schema in the file): ``time`` [s],
  ``com`` [m] (3), ``node_pos`` [m] (n, 3), ``node_vel`` [m/s] (n, 3), ``cable_length`` [m],
  ``cable_tension`` [N], ``rest_length`` [m], ``motor_position`` [m], ``bottom_face``,
  ``contacts`` (end-cap names), ``targets`` [m] (the commanded rest lengths).
* ``/superball/scene`` — ``foxglove.SceneUpdate`` (protobuf): rods, end caps, cables coloured by
  tension (green 0 N to red at the safe limit), and the terrain as a triangle mesh.
* Metadata record ``superball`` with robot, terrain and cable/node names.
"""

from __future__ import annotations

import json
from pathlib import Path
from typing import BinaryIO

import numpy as np
from foxglove_schemas_protobuf.Color_pb2 import Color
from foxglove_schemas_protobuf.LinePrimitive_pb2 import LinePrimitive
from foxglove_schemas_protobuf.Point3_pb2 import Point3
from foxglove_schemas_protobuf.SceneEntity_pb2 import SceneEntity
from foxglove_schemas_protobuf.SceneUpdate_pb2 import SceneUpdate
from foxglove_schemas_protobuf.SpherePrimitive_pb2 import SpherePrimitive
from foxglove_schemas_protobuf.TriangleListPrimitive_pb2 import TriangleListPrimitive
from mcap.reader import NonSeekingReader
from mcap.writer import Writer
from mcap_protobuf.schema import register_schema

STATE_TOPIC, SCENE_TOPIC = "/superball/state", "/superball/scene"
STATE_SCHEMA = {
    "type": "object",
    "title": "superball.State",
    "properties": {
        "time": {"type": "number", "description": "simulated time since reset [s]"},
        "com": {"type": "array", "items": {"type": "number"}, "description": "centre of mass [m]"},
        "node_pos": {"type": "array", "description": "end-cap positions [m], (n, 3)"},
        "node_vel": {"type": "array", "description": "end-cap velocities [m/s], (n, 3)"},
        "cable_length": {"type": "array", "description": "cable lengths [m]"},
        "cable_tension": {"type": "array", "description": "cable tensions [N]"},
        "rest_length": {"type": "array", "description": "cable rest lengths [m]"},
        "motor_position": {"type": "array", "description": "cable reeled in per motor [m]"},
        "targets": {"type": "array", "description": "commanded rest lengths [m]"},
        "bottom_face": {"type": "integer"},
        "contacts": {"type": "array", "items": {"type": "string"}},
    },
}


def _ns(t: float) -> int:
    return int(round(t * 1e9))


def _pt(p) -> Point3:
    return Point3(x=float(p[0]), y=float(p[1]), z=float(p[2]))


def _tension_color(t: float, limit: float) -> Color:
    f = float(np.clip(t / limit, 0.0, 1.0))
    return Color(r=f, g=1.0 - f, b=0.1, a=1.0)


class McapFile:
    """An MCAP file being written (``self._w``), closed by :meth:`close` or the ``with`` block."""

    def _open(self, path: str | Path) -> None:
        self.path = Path(path)
        self._fh: BinaryIO | None = open(self.path, "wb")
        self._w = Writer(self._fh)
        self._w.start(profile="", library="superball")

    def close(self) -> None:
        if self._fh is not None:
            self._w.finish()
            self._fh.close()
            self._fh = None

    def __enter__(self):
        return self

    def __exit__(self, *exc):
        self.close()


class RunLog(McapFile):
    """Writes a run to MCAP. Use as a context manager; call :meth:`write` once per control step."""

    def __init__(self, path: str | Path, sim, terrain_extent: float = 10.0):
        self.sim = sim
        self._open(path)
        robot = sim.robot
        self._w.add_metadata("superball", {
            "robot": robot.name, "terrain": repr(sim.terrain), "nodes": json.dumps(list(robot.node_names)),
            "cables": json.dumps([c.name for c in robot.cables]), "motors": json.dumps(list(sim.motor_names)),
        })  # fmt: skip
        sid = self._w.register_schema("superball.State", "jsonschema", json.dumps(STATE_SCHEMA).encode())
        self._state_ch = self._w.register_channel(STATE_TOPIC, "json", sid)
        self._scene_ch = self._w.register_channel(SCENE_TOPIC, "protobuf", register_schema(self._w, SceneUpdate))
        self._seq = 0
        # the colour scale of the cables: green at no tension, red at the safe limit (a robot without one: at
        # twice its largest pretension)
        pretension = max((robot.cable_pretension(c) for c in robot.cables), default=1.0)
        self._limit = robot.safe_limit if np.isfinite(robot.safe_limit) else max(2.0 * pretension, 1.0)
        self._extent = terrain_extent
        self._ends = sim.cable_ends
        self._rod_idx = robot.rod_node_index

    def write(self, state, targets=None) -> None:
        """Log ``state`` (a SimState) and the commanded ``targets`` [m]."""
        msg = {
            "time": state.time, "com": state.com.tolist(), "node_pos": state.node_pos.tolist(),
            "node_vel": state.node_vel.tolist(), "cable_length": state.cable_length.tolist(),
            "cable_tension": state.cable_tension.tolist(), "rest_length": state.rest_length.tolist(),
            "motor_position": state.motor_position.tolist(), "bottom_face": state.bottom_face,
            "contacts": list(state.contacts), "targets": [] if targets is None else np.asarray(targets).tolist(),
        }  # fmt: skip
        t = _ns(state.time)
        self._w.add_message(self._state_ch, t, json.dumps(msg).encode(), t, self._seq)
        self._w.add_message(self._scene_ch, t, self._scene(state).SerializeToString(), t, self._seq)
        self._seq += 1

    def _scene(self, state) -> SceneUpdate:
        pts = np.vstack([state.node_pos, state.payload_pos])
        ent = SceneEntity(frame_id="world", id="robot")
        ent.timestamp.FromNanoseconds(_ns(state.time))
        rods = LinePrimitive(type=LinePrimitive.LINE_LIST, thickness=0.035, color=Color(r=0.75, g=0.75, b=0.8, a=1))
        rods.points.extend(_pt(pts[i]) for pair in self._rod_idx for i in pair)
        cables = LinePrimitive(type=LinePrimitive.LINE_LIST, thickness=0.008)
        for (a, b), tension in zip(self._ends, state.cable_tension):
            cables.points.extend([_pt(pts[a]), _pt(pts[b])])
            cables.colors.extend([_tension_color(tension, self._limit)] * 2)
        ent.lines.extend([rods, cables])
        for p, r in zip(state.node_pos, [rod.cap_radius for rod in self.sim.robot.rods for _ in range(2)]):
            s = SpherePrimitive(color=Color(r=0.9, g=0.45, b=0.1, a=1))
            s.pose.position.x, s.pose.position.y, s.pose.position.z = (float(v) for v in p)
            s.pose.orientation.w = 1.0
            s.size.x = s.size.y = s.size.z = 2 * r
            ent.spheres.append(s)
        for p, pay in zip(state.payload_pos, self.sim.robot.payloads):
            s = SpherePrimitive(color=Color(r=0.2, g=0.6, b=0.9, a=1))
            s.pose.position.x, s.pose.position.y, s.pose.position.z = (float(v) for v in p)
            s.pose.orientation.w = 1.0
            s.size.x = s.size.y = s.size.z = 2 * pay.radius
            ent.spheres.append(s)
        update = SceneUpdate(entities=[ent])
        if self._seq == 0:
            update.entities.append(self._terrain_entity(state))
        return update

    def _terrain_entity(self, state) -> SceneEntity:
        """Terrain mesh around the start (lifetime 0 = kept for the whole replay)."""
        ent = SceneEntity(frame_id="world", id="terrain")
        ent.timestamp.FromNanoseconds(_ns(state.time))
        n, e = 41, self._extent
        ax = np.linspace(-e, e, n)
        gx, gy = np.meshgrid(ax + state.com[0], ax + state.com[1])
        gz = self.sim.terrain.height(gx, gy)
        tri = TriangleListPrimitive(color=Color(r=0.45, g=0.5, b=0.55, a=1))
        tri.pose.orientation.w = 1.0
        for i in range(n - 1):
            for j in range(n - 1):
                q = [(i, j), (i + 1, j), (i + 1, j + 1), (i, j), (i + 1, j + 1), (i, j + 1)]
                tri.points.extend(Point3(x=gx[a, b], y=gy[a, b], z=gz[a, b]) for a, b in q)
        ent.triangles.append(tri)
        return ent


def checked_reader(fh):
    """An MCAP reader that checks every chunk CRC and the data-section CRC while it reads (a flipped bit
    anywhere in the data raises instead of decoding to wrong numbers)."""
    return NonSeekingReader(fh, validate_crcs=True)


def read_states(path: str | Path) -> list[dict]:
    """The ``/superball/state`` messages of an MCAP log, in time order."""
    with open(path, "rb") as fh:
        reader = checked_reader(fh)
        return [json.loads(m.data) for _, _, m in reader.iter_messages(topics=[STATE_TOPIC])]


def read_metadata(path: str | Path) -> dict:
    """The ``superball`` metadata record of a log."""
    with open(path, "rb") as fh:
        for rec in checked_reader(fh).iter_metadata():
            if rec.name == "superball":
                return dict(rec.metadata)
    return {}
