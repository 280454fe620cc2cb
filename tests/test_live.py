"""The live view speaks Foxglove's WebSocket protocol: a client sees the channels advertised, subscribes, and gets
the robot's scene (protobuf SceneUpdate) and tensions (JSON) as they are sent."""

from __future__ import annotations

import json
import struct
import threading
import time

import numpy as np
import pytest

pytest.importorskip("foxglove")
ws_client = pytest.importorskip("websockets.sync.client")
from foxglove_schemas_protobuf.SceneUpdate_pb2 import SceneUpdate  # noqa: E402

from superball.cli.main import main  # noqa: E402
from superball.io.live import TENSION_TOPIC, LiveView  # noqa: E402
from superball.io.mcap_log import SCENE_TOPIC  # noqa: E402
from superball.model import get_robot  # noqa: E402
from superball.model.net import Net  # noqa: E402
from superball.physics.terrain import Flat  # noqa: E402


def test_a_foxglove_client_receives_the_scene_and_the_tensions():
    robot = get_robot("superball-v1")
    live = LiveView(robot, Net.of(robot).ends, Flat(), port=0)
    stop = threading.Event()
    tension = np.linspace(50.0, 260.0, len(robot.cables))

    def send():
        while not stop.is_set():
            live.show(1.5, robot.node_positions, np.zeros((0, 3)), tension, robot.node_positions.mean(axis=0))
            time.sleep(0.05)

    sender = threading.Thread(target=send, daemon=True)
    try:
        with ws_client.connect(live.url, subprotocols=["foxglove.sdk.v1"], open_timeout=10) as ws:
            channels: dict[str, dict] = {}
            deadline = time.time() + 10
            while len(channels) < 2 and time.time() < deadline:
                msg = ws.recv(timeout=10)
                if isinstance(msg, str) and json.loads(msg)["op"] == "advertise":
                    channels.update({c["topic"]: c for c in json.loads(msg)["channels"]})
            assert {SCENE_TOPIC, TENSION_TOPIC} <= set(channels)
            assert channels[SCENE_TOPIC]["schemaName"] == "foxglove.SceneUpdate"
            ws.send(json.dumps({"op": "subscribe", "subscriptions": [
                {"id": 1, "channelId": channels[SCENE_TOPIC]["id"]},
                {"id": 2, "channelId": channels[TENSION_TOPIC]["id"]}]}))  # fmt: skip
            sender.start()
            got: dict[int, bytes] = {}
            while len(got) < 2 and time.time() < deadline + 10:
                msg = ws.recv(timeout=10)
                if isinstance(msg, bytes) and msg[0] == 0x01:  # message data: opcode, subscription, time, payload
                    sub, stamp = struct.unpack_from("<IQ", msg, 1)
                    got[sub] = msg[13:]
                    assert stamp == 1_500_000_000
    finally:
        stop.set()
        live.close()
    scene = SceneUpdate.FromString(got[1])
    robot_entity = next(e for e in scene.entities if e.id == "robot")
    assert len(robot_entity.spheres) == robot.n_nodes
    assert len(robot_entity.lines[1].points) == 2 * len(robot.cables)
    t = json.loads(got[2])
    assert t["largest"] == pytest.approx(260.0) and len(t["tension"]) == len(robot.cables) and t["limit"] == 250.0


def test_sim_live_streams_a_run_paced_to_real_time(tmp_path, capsys):
    t0 = time.perf_counter()
    assert main(["sim", "--duration", "1.5", "--live", "0", "--quiet", "--out", str(tmp_path / "s")]) == 0
    assert time.perf_counter() - t0 >= 1.5  # paced: a person watches it at the speed it happens
    assert "ws://127.0.0.1:" in capsys.readouterr().err
    assert json.loads((tmp_path / "s" / "summary.json").read_text())["simulated_time_s"] == pytest.approx(1.5)
