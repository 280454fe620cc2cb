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
import os
import struct
import zlib
from dataclasses import dataclass, field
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
from mcap.opcode import Opcode
from mcap.records import Channel, Chunk, DataEnd, Footer, Header, Message, Metadata
from mcap.stream_reader import CRCValidationError, StreamReader, breakup_chunk
from mcap.writer import MCAP0_MAGIC, Writer
from mcap_protobuf.schema import register_schema

from superball.errors import UserError
from superball.io.files import open_regular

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
        self._tmp = self.path.with_name(f".{self.path.name}.{os.getpid()}.tmp")
        self._fh: BinaryIO | None = open(self._tmp, "wb")
        self._w = Writer(self._fh, enable_crcs=True, enable_data_crcs=True)  # the data CRC covers the metadata
        self._w.start(profile="", library="superball")

    def close(self) -> None:
        """Finish the file and put it under its name (a log cut short by Ctrl-C is a whole, valid file)."""
        if self._fh is not None:
            fh, self._fh = self._fh, None
            try:
                self._w.finish()
                fh.flush()
                os.fsync(fh.fileno())
            except BaseException:
                fh.close()
                self._tmp.unlink(missing_ok=True)
                raise
            fh.close()
            os.replace(self._tmp, self.path)

    def discard(self) -> None:
        """Drop the file being written: nothing is left under its name or beside it."""
        if self._fh is not None:
            fh, self._fh = self._fh, None
            fh.close()
            self._tmp.unlink(missing_ok=True)

    def __enter__(self):
        return self

    def __exit__(self, exc_type, exc, tb):
        if exc_type is None or issubclass(exc_type, KeyboardInterrupt):
            self.close()
        else:  # a failure (a full disk, a crash): no torn log under the final name
            self.discard()


class Scene:
    """The 3D scene of a robot as ``foxglove.SceneUpdate`` messages: rods, end caps, payloads, and cables coloured
    by tension (green at none, red at the safe limit; a robot without one: at twice its largest pretension), with
    the terrain around the start in the first update (``terrain`` None: no terrain entity)."""

    def __init__(self, robot, cable_ends: np.ndarray, terrain=None, terrain_extent: float = 10.0):
        self.robot, self.terrain, self._extent = robot, terrain, terrain_extent
        pretension = max((robot.cable_pretension(c) for c in robot.cables), default=1.0)
        self._limit = robot.safe_limit if np.isfinite(robot.safe_limit) else max(2.0 * pretension, 1.0)
        self._ends = cable_ends
        self._rod_idx = robot.rod_node_index
        self._radii = [rod.cap_radius for rod in robot.rods for _ in range(2)]
        self._count = 0

    def update(self, time: float, node_pos: np.ndarray, payload_pos: np.ndarray, tension: np.ndarray,
               com: np.ndarray) -> SceneUpdate:  # fmt: skip
        """The scene at ``time`` [s]: node positions (n, 3) [m], payload positions (p, 3) [m], cable tensions [N],
        centre of mass (3,) [m] (where the terrain is centred)."""
        pts = np.vstack([node_pos, np.asarray(payload_pos, float).reshape(-1, 3)])
        ent = SceneEntity(frame_id="world", id="robot")
        ent.timestamp.FromNanoseconds(_ns(time))
        rods = LinePrimitive(type=LinePrimitive.LINE_LIST, thickness=0.035, color=Color(r=0.75, g=0.75, b=0.8, a=1))
        rods.points.extend(_pt(pts[i]) for pair in self._rod_idx for i in pair)
        cables = LinePrimitive(type=LinePrimitive.LINE_LIST, thickness=0.008)
        for (a, b), t in zip(self._ends, tension):
            cables.points.extend([_pt(pts[a]), _pt(pts[b])])
            cables.colors.extend([_tension_color(t, self._limit)] * 2)
        ent.lines.extend([rods, cables])
        for p, r in zip(node_pos, self._radii):
            ent.spheres.append(_sphere(p, r, Color(r=0.9, g=0.45, b=0.1, a=1)))
        for p, pay in zip(np.asarray(payload_pos, float).reshape(-1, 3), self.robot.payloads):
            ent.spheres.append(_sphere(p, pay.radius, Color(r=0.2, g=0.6, b=0.9, a=1)))
        update = SceneUpdate(entities=[ent])
        if self._count == 0 and self.terrain is not None:
            update.entities.append(self._terrain_entity(time, com))
        self._count += 1
        return update

    def _terrain_entity(self, time: float, com: np.ndarray) -> SceneEntity:
        """Terrain mesh around the start (lifetime 0 = kept for the whole replay)."""
        ent = SceneEntity(frame_id="world", id="terrain")
        ent.timestamp.FromNanoseconds(_ns(time))
        n, e = 41, self._extent
        ax = np.linspace(-e, e, n)
        gx, gy = np.meshgrid(ax + com[0], ax + com[1])
        gz = self.terrain.height(gx, gy)
        tri = TriangleListPrimitive(color=Color(r=0.45, g=0.5, b=0.55, a=1))
        tri.pose.orientation.w = 1.0
        for i in range(n - 1):
            for j in range(n - 1):
                q = [(i, j), (i + 1, j), (i + 1, j + 1), (i, j), (i + 1, j + 1), (i, j + 1)]
                tri.points.extend(Point3(x=gx[a, b], y=gy[a, b], z=gz[a, b]) for a, b in q)
        ent.triangles.append(tri)
        return ent


def _sphere(p, radius: float, color: Color) -> SpherePrimitive:
    s = SpherePrimitive(color=color)
    s.pose.position.x, s.pose.position.y, s.pose.position.z = (float(v) for v in p)
    s.pose.orientation.w = 1.0
    s.size.x = s.size.y = s.size.z = 2 * radius
    return s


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
        self.scene = Scene(robot, sim.cable_ends, sim.terrain, terrain_extent)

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
        scene = self.scene.update(state.time, state.node_pos, state.payload_pos, state.cable_tension, state.com)
        self._w.add_message(self._scene_ch, t, scene.SerializeToString(), t, self._seq)
        self._seq += 1


#: the largest MCAP file a reader accepts [bytes], and the most its chunks may expand to
MCAP_LIMIT, MCAP_EXPANDED_LIMIT = 4_000_000_000, 16_000_000_000
_FOOTER = struct.Struct("<BQQQI")  # opcode, record length, summary_start, summary_offset_start, summary_crc


@dataclass
class McapContents:
    """What :func:`read_mcap` read: the writing ``library`` (from the header), every metadata record
    (``metadata[name]``: its key-value text) and the messages of the topics asked for, in file order, as
    (topic, message encoding, log time [ns], data)."""

    library: str
    metadata: dict[str, dict[str, str]] = field(default_factory=dict)
    messages: list[tuple[str, str, int, bytes]] = field(default_factory=list)


def read_mcap(path: str | Path, what: str = "MCAP log", topics=None) -> McapContents:
    """Read a whole MCAP file, checking its integrity first to last; a :class:`UserError` naming the file
    when anything is wrong.

    Checked: a regular file of at most :data:`MCAP_LIMIT` bytes; the footer and the closing magic at the
    very end (no truncation, nothing appended); the summary section's CRC (its index and statistics);
    every chunk's CRC and expanded size; the data section's CRC, which covers everything outside the
    chunks as well, the metadata records included. A file written without a data-section or summary CRC
    is refused, since its metadata (e.g. a sensor log's measured anchors) could change unseen.
    ``topics``: the topics whose messages are kept (None: all).
    """
    path = Path(path)
    keep = None if topics is None else set(topics)
    try:
        with open_regular(path, what, MCAP_LIMIT) as fh:
            size = os.fstat(fh.fileno()).st_size
            _check_ends(fh, path, size)
            fh.seek(0)
            out = McapContents(library="")
            channels: dict[int, Channel] = {}
            data_crc, expanded = None, 0
            for rec in StreamReader(fh, validate_crcs=True, emit_chunks=True, record_size_limit=MCAP_LIMIT).records:
                if isinstance(rec, Chunk):
                    expanded += rec.uncompressed_size
                    if expanded > MCAP_EXPANDED_LIMIT:
                        raise UserError(f"{path}: its chunks expand to more than {MCAP_EXPANDED_LIMIT / 1e9:g} GB")
                    records = breakup_chunk(rec, validate_crc=True)
                else:
                    records = [rec]
                for r in records:
                    if isinstance(r, Header):
                        out.library = r.library
                    elif isinstance(r, Channel):
                        channels[r.id] = r
                    elif isinstance(r, Message):
                        ch = channels.get(r.channel_id)
                        if ch is None:
                            raise UserError(f"{path}: a message on channel {r.channel_id}, which is not declared")
                        if keep is None or ch.topic in keep:
                            out.messages.append((ch.topic, ch.message_encoding, r.log_time, r.data))
                    elif isinstance(r, Metadata):
                        out.metadata[r.name] = dict(r.metadata)
                    elif isinstance(r, DataEnd):
                        data_crc = r.data_section_crc
                    elif isinstance(r, Footer):
                        break
            if fh.tell() != size:
                raise UserError(f"{path}: {size - fh.tell()} bytes follow the MCAP footer; the file was appended to")
            if not data_crc:
                raise UserError(
                    f"{path}: written without a data-section CRC, so its metadata cannot be checked; write it with "
                    "superball (or an MCAP writer with data CRCs enabled)"
                )
    except CRCValidationError as e:
        raise UserError(f"{path}: corrupt: {e}; the file changed after it was written (a damaged copy?)") from None
    except UserError:
        raise
    except Exception as e:  # mcap raises its own error types for bad magic, records and truncation
        raise UserError(f"{path}: not a readable MCAP file ({type(e).__name__}: {e}); corrupt or truncated?") from None
    return out


def _check_ends(fh: BinaryIO, path: Path, size: int) -> None:
    """The footer record and the closing magic end the file, and the summary CRC matches."""
    if size < 2 * len(MCAP0_MAGIC) + _FOOTER.size:
        raise UserError(f"{path}: {size} bytes, too short to be an MCAP file")
    fh.seek(size - len(MCAP0_MAGIC) - _FOOTER.size)
    tail = fh.read(_FOOTER.size + len(MCAP0_MAGIC))
    if tail[-len(MCAP0_MAGIC) :] != MCAP0_MAGIC:
        raise UserError(f"{path}: does not end with the MCAP closing magic: truncated, or bytes were appended")
    opcode, length, summary_start, _, summary_crc = _FOOTER.unpack(tail[: _FOOTER.size])
    footer_at = size - len(MCAP0_MAGIC) - _FOOTER.size
    if opcode != Opcode.FOOTER or length != _FOOTER.size - 9 or summary_start > footer_at:
        raise UserError(f"{path}: its footer record is damaged: truncated, or bytes were appended")
    if summary_crc == 0:
        raise UserError(f"{path}: written without a summary CRC; write it with superball (MCAP CRCs enabled)")
    start = summary_start or footer_at
    fh.seek(start)
    covered = fh.read(footer_at + _FOOTER.size - 4 - start)  # through the footer's summary_offset_start
    if zlib.crc32(covered) != summary_crc:
        raise UserError(
            f"{path}: corrupt: the summary section's CRC does not match; the file changed after it was written"
        )


def read_states(path: str | Path) -> list[dict]:
    """The ``/superball/state`` messages of an MCAP log, in time order (the file checked by :func:`read_mcap`)."""
    log = read_mcap(path, "run log", topics=[STATE_TOPIC])
    return [json.loads(data) for _, _, _, data in log.messages]


def read_metadata(path: str | Path) -> dict:
    """The ``superball`` metadata record of a run log (the file checked by :func:`read_mcap`)."""
    return read_mcap(path, "run log", topics=[]).metadata.get("superball", {})
