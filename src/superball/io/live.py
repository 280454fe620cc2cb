"""A live view: a Foxglove WebSocket server (``foxglove-sdk``) streaming a running robot, so a person watches it in
Foxglove (app or browser: *Open connection* -> *Foxglove WebSocket* -> ``ws://HOST:PORT``). Needs
``superball[live]``.

Channels: ``/superball/scene`` (``foxglove.SceneUpdate``, protobuf: rods, end caps, cables coloured by tension, the
terrain) and ``/superball/tension`` (JSON: time [s], every cable's tension [N], the largest, and the safe limit).
"""

from __future__ import annotations

import json

import numpy as np
from foxglove_schemas_protobuf.SceneUpdate_pb2 import SceneUpdate
from mcap_protobuf.schema import build_file_descriptor_set

from superball.errors import UserError
from superball.extras import require
from superball.io.mcap_log import SCENE_TOPIC, Scene

TENSION_TOPIC = "/superball/tension"
TENSION_SCHEMA = {
    "type": "object",
    "title": "superball.Tension",
    "properties": {
        "time": {"type": "number", "description": "time [s]"},
        "tension": {"type": "array", "items": {"type": "number"}, "description": "cable tensions [N], robot order"},
        "largest": {"type": "number", "description": "the largest tension [N]"},
        "limit": {"type": "number", "description": "the motors' safe tension [N] (null: none)"},
    },
}


class LiveView:
    """Streams a robot's scene and tensions to Foxglove clients on ``ws://host:port`` (port 0: a free one, see
    :attr:`port`)."""

    def __init__(self, robot, cable_ends: np.ndarray, terrain=None, host: str = "127.0.0.1", port: int = 8765):
        fg = require("foxglove", "live")
        self.robot = robot
        self.scene = Scene(robot, cable_ends, terrain)
        try:
            self.server = fg.start_server(name=f"superball: {robot.name}", host=host, port=port)
        except Exception as e:  # noqa: BLE001 - foxglove raises its own error type with the address in it
            raise UserError(f"--live: could not serve on {host}:{port}: {e}") from None
        fds = build_file_descriptor_set(SceneUpdate).SerializeToString()
        self._scene = fg.Channel(SCENE_TOPIC, message_encoding="protobuf",
                                 schema=fg.Schema(name="foxglove.SceneUpdate", encoding="protobuf", data=fds))  # fmt: skip
        self._tension = fg.Channel(TENSION_TOPIC, message_encoding="json",
                                   schema=fg.Schema(name="superball.Tension", encoding="jsonschema",
                                                    data=json.dumps(TENSION_SCHEMA).encode()))  # fmt: skip
        self._limit = float(robot.safe_limit) if np.isfinite(robot.safe_limit) else None

    @property
    def port(self) -> int:
        return int(self.server.port)

    @property
    def url(self) -> str:
        return f"ws://127.0.0.1:{self.port}"

    def show(self, time: float, node_pos: np.ndarray, payload_pos: np.ndarray, tension: np.ndarray,
             com: np.ndarray) -> None:  # fmt: skip
        """Send the robot at ``time`` [s]: node positions (n, 3) [m], payload positions (p, 3) [m], cable tensions
        [N], centre of mass (3,) [m]."""
        ns = int(time * 1e9)
        update = self.scene.update(time, node_pos, payload_pos, tension, com)
        self._scene.log(update.SerializeToString(), log_time=ns)
        t = np.asarray(tension, float)
        self._tension.log(json.dumps({"time": time, "tension": t.round(2).tolist(), "largest": float(t.max()),
                                      "limit": self._limit}).encode(), log_time=ns)  # fmt: skip

    def close(self) -> None:
        self.server.stop()
