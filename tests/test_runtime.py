"""The robot runtime: messages a ROS 2 system reads, the link model's accounting, and whole runs on loopback (the
networked stepwise roll against the in-process one, loss, a killed and restarted controller, the e-stop, no process
left behind)."""

from __future__ import annotations

import json
import signal
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import pytest

pytest.importorskip("zenoh")
from mcap.reader import make_reader  # noqa: E402
from mcap.records import Schema  # noqa: E402
from mcap_ros2.decoder import DecoderFactory  # noqa: E402

from superball.cli.main import main  # noqa: E402
from superball.control.episode import run_controller  # noqa: E402
from superball.control.registry import make_controller  # noqa: E402
from superball.control.safety import safe_wrapper  # noqa: E402
from superball.errors import UserError  # noqa: E402
from superball.experiments.runtime import parse_links  # noqa: E402
from superball.model import get_robot  # noqa: E402
from superball.physics.mujoco_sim import Simulator  # noqa: E402
from superball.runtime import messages as m  # noqa: E402
from superball.runtime.bus import LinkModel, Node, open_session  # noqa: E402
from superball.runtime.nodes import radio_for  # noqa: E402
from superball.runtime.spec import RuntimeSpec  # noqa: E402
from superball.runtime.supervisor import free_endpoint  # noqa: E402

WATCHDOG = 0.5


def test_keys_and_attachment_follow_rmw_zenoh():
    # the key rmw_zenoh gives /chatter (std_msgs/String) in domain 0, as its documentation and tests print it
    key = m.Topic("/chatter", "std_msgs/msg/String").key()
    assert (
        key
        == "0/chatter/std_msgs::msg::dds_::String_/RIHS01_df668c740482bbd48fb39d76a70dfd4bd59db1288021743503259e948f6b1a18"
    )
    assert m.topic_of_key(m.imu_topic("n3").key()) == m.imu_topic("n3")
    zext = pytest.importorskip("zenoh.ext")
    gid = bytes(range(16))
    ours = m.attachment(7, 123456789, gid)
    theirs = zext.z_serialize((zext.Int64(7), zext.Int64(123456789), tuple(zext.UInt8(b) for b in gid))).to_bytes()
    assert ours == theirs  # zenoh-ext's serialisation of (int64, int64, uint8[16]), as rmw_zenoh writes it
    assert m.read_attachment(ours) == (7, 123456789, gid)


def test_messages_decode_with_foxglove_s_ros2_decoder():
    msgs = [m.imu(12.5, "n0_imu", [0.1, 0.2, 9.8], [0.0, 0.01, 0.0]),
            m.joint_state(3.0, ["ac0", "ac1"], [0.1, 0.2], [0.0, 0.0], [120.0, 130.0]),
            m.heartbeat(4.0, "controller", m.RUNNING, 2.5), m.boolean(True),
            m.net_state(5.0, np.arange(6.0), np.zeros(6), [100.0], [1.0, 2.0, 0.5])]  # fmt: skip
    factory = DecoderFactory()
    for k, msg in enumerate(msgs):
        schema = Schema(id=k + 1, name=msg.__msgtype__, encoding="ros2msg", data=m.definition(msg.__msgtype__).encode())
        decoded = factory.decoder_for("cdr", schema)(m.encode(msg))
        if msg.__msgtype__ == m.IMU_TYPE:
            assert decoded.linear_acceleration.z == pytest.approx(9.8) and decoded.header.frame_id == "n0_imu"
            assert decoded.header.stamp.sec == 12 and decoded.header.stamp.nanosec == 500_000_000
        elif msg.__msgtype__ == m.JOINTS_TYPE:
            assert list(decoded.name) == ["ac0", "ac1"] and list(decoded.effort) == [120.0, 130.0]
        elif msg.__msgtype__ == m.HEARTBEAT_TYPE:
            assert decoded.node == "controller" and decoded.state == m.RUNNING and decoded.run_time == 2.5
        elif msg.__msgtype__ == m.NET_STATE_TYPE:
            assert list(decoded.position) == list(range(6)) and list(decoded.com) == [1.0, 2.0, 0.5]
        else:
            assert decoded.data is True


def test_the_link_model_drops_what_it_says_and_accounts_for_every_message():
    endpoint = free_endpoint()
    router = open_session([], [endpoint], mode="router")
    a = Node("a", [endpoint], seed=1)
    b = Node("b", [endpoint], seed=2)
    link = LinkModel(loss=0.3, latency=0.004, jitter=0.002)
    try:
        sub = b.subscribe(m.ESTOP, lambda _t: link)
        pub = a.publisher(m.ESTOP)
        time.sleep(0.5)
        n = 2000
        for _ in range(n):
            pub.put(m.boolean(False))
            time.sleep(0.0005)
        time.sleep(0.3)
        got = sub.take()
        (flow,) = sub.flows.values()
        assert flow.received == len(got) and flow.received + flow.dropped == n  # every message: delivered or dropped
        assert flow.seqs | flow.dropped_seqs == set(range(1, n + 1)) and not (flow.seqs & flow.dropped_seqs)
        assert flow.duplicates == 0 and flow.summary()["unexplained_missing"] == 0
        assert abs(flow.dropped / n - 0.3) < 4 * np.sqrt(0.3 * 0.7 / n)  # binomial, 4 sigma
        assert min(r.latency for r in got) >= 0.004  # the injected latency is a floor
    finally:
        for s in (a, b):
            s.close()
        router.close()


def test_each_end_cap_s_link_applies_to_its_messages_both_ways():
    robot = get_robot("superball-v1")
    own, default = LinkModel(0.5, 0.02), LinkModel(0.1)
    spec = RuntimeSpec(robot="superball-v1", controller="stepwise", duration=1.0, connect=[], out="unused",
                       radio=default, links={"n3": own})  # fmt: skip
    laptop, n3, n4 = (radio_for(spec, robot, r) for r in ("controller", "n3", "n4"))
    assert laptop(m.imu_topic("n3")) == laptop(m.uwb_topic("n3")) == laptop(m.motor_state_topic("n3")) == own
    assert laptop(m.imu_topic("n4")) == default
    assert n3(m.motor_command_topic("n3")) == n3(m.ESTOP) == n3(m.HEARTBEAT) == own  # the laptop's, over n3's radio
    assert n4(m.motor_command_topic("n4")) == n4(m.ESTOP) == default
    assert laptop(m.motor_command_topic("n3")) is None  # the laptop's own command, seen on the laptop
    assert laptop(m.HEARTBEAT) is None and laptop(m.TRUTH) is None and n3(m.TRUTH) is None
    # on the bus: the laptop's subscription to every end cap's IMU drops each end cap's share
    endpoint = free_endpoint()
    router = open_session([], [endpoint], mode="router")
    caps = [Node(c, [endpoint], seed=k) for k, c in enumerate(("n3", "n4"))]
    lap = Node("controller", [endpoint], seed=9)
    try:
        sub = lap.subscribe(f"{m.DOMAIN}/superball/*/imu/**", laptop)
        pubs = [c.publisher(m.imu_topic(c.name)) for c in caps]
        time.sleep(0.5)
        n = 1000
        for _ in range(n):
            for pub in pubs:
                pub.put(m.boolean(False))
            time.sleep(0.0005)
        time.sleep(0.3)
        got = {name.split("/")[2]: flow for (name, _gid), flow in sub.flows.items()}
        for cap, link in (("n3", own), ("n4", default)):
            assert got[cap].received + got[cap].dropped == n
            assert abs(got[cap].dropped / n - link.loss) < 4 * np.sqrt(link.loss * (1 - link.loss) / n)  # 4 sigma
    finally:
        for node in (*caps, lap):
            node.close()
        router.close()


def test_bad_link_options_are_refused_naming_the_option():
    caps = list(get_robot("superball-v1").node_names)
    default = LinkModel(0.2, 0.01)
    assert parse_links(("n3:loss=0.5", "n7:latency=0.1,jitter=0.02"), caps, default) == {
        "n3": LinkModel(0.5, 0.01), "n7": LinkModel(0.2, 0.1, 0.02)}  # fmt: skip
    for item, message in [("n99:loss=0.5", "'n99' is not an end cap; allowed n0, "),
                          ("n3:loss=1.5", r"--link 'n3:loss=1.5': packet loss 1.5: allowed 0 <= loss < 1"),
                          ("n3:speed=2", "field 'speed=2'; write CAP:loss=...,latency=...,jitter=..."),
                          ("n3:loss=lots", "loss = 'lots' is not a number"), ("n3", "give at least one of loss")]:  # fmt: skip
        with pytest.raises(UserError, match=message):
            parse_links((item,), caps, default)
    with pytest.raises(UserError, match="end cap n3 is given twice"):
        parse_links(("n3:loss=0.1", "n3:loss=0.2"), caps, default)


def test_a_bad_safety_database_or_controller_is_refused_before_the_run_folder_is_touched(tmp_path, capsys):
    for args, message in [(["--safety", str(tmp_path / "none")], "is not a safety database"),
                          (["--controller", "nonsense"], "unknown controller 'nonsense'"),
                          (["--link", "n3:loss=2"], "--link 'n3:loss=2': packet loss 2.0")]:  # fmt: skip
        assert main(["runtime", "up", "--quiet", "--duration", "1", "--out", str(tmp_path / "rt"), *args]) == 2
        assert message in capsys.readouterr().err and not (tmp_path / "rt").exists()


def _run(out: Path, *args: str) -> dict:
    code = main(["runtime", "up", "--quiet", "--out", str(out), *args])
    assert code == 0
    summary = json.loads((out / "summary.json").read_text())
    left = subprocess.run(["pgrep", "-f", str(out / "runtime.json")], capture_output=True, text=True).stdout.split()
    assert not left and not summary["left_running"], f"processes left running: {left}"
    return summary


def _motor_positions(log: Path) -> dict[str, list[tuple[float, float]]]:
    """End cap -> [(stamp [s], its first motor's encoder [m])] from the recorded JointStates, decoded by Foxglove's
    ROS 2 decoder from the schemas in the file."""
    out: dict[str, list] = {}
    with open(log, "rb") as fh:
        for _schema, channel, _msg, decoded in make_reader(
            fh, decoder_factories=[DecoderFactory()]
        ).iter_decoded_messages():
            if channel.topic.endswith("/motor/state"):
                out.setdefault(channel.topic.split("/")[2], []).append((m.stamp_of(decoded), decoded.position[0]))
    return out


@pytest.mark.realtime
def test_a_lossless_networked_roll_matches_the_in_process_one(tmp_path):
    duration = 12.0
    s = _run(tmp_path / "rt", "--duration", str(duration))
    robot = get_robot("superball-v1")
    ref = run_controller(Simulator(robot), make_controller("stepwise", robot), duration, {"seed": 0})
    # stated tolerance: 5 % of the in-process distance + 5 cm (wall-clock timing of the nodes against exact steps)
    assert abs(s["distance_m"] - ref.distance) <= 0.05 * ref.distance + 0.05, (s["distance_m"], ref.distance)
    assert ref.distance > 1.0
    loss = s["losses"]
    assert loss["dropped_by_links"] == 0 and loss["accounted"]
    assert not s["watchdog"] or all(e["event"] == "resume" for h in s["watchdog"].values() for e in h)
    # the log opens with ROS 2 schemas: every end cap's IMU at ~100 Hz, encoders at ~10 Hz
    for cap in robot.node_names:
        imu = s["topics"][f"/superball/{cap}/imu"]["messages"]
        assert imu >= 0.9 * 100 * duration
    enc = _motor_positions(tmp_path / "rt" / "runtime.mcap")
    assert set(enc) == {c.drive.node for c in robot.motors}
    # the estimator node (UKF, ranges only, true calibration) tracks the plant's truth. The bound is "tracking, not
    # lost" (a lost filter is metres off): 1.4-2.1 cm median in most runs (each estimate at its ranges' time against
    # the truth interpolated there); one of ten was lost (55 cm) when the machine was starved (the plant late in 92
    # ticks), since the node times its cycles by the wall clock. The offline filter's 5 cm target is not claimed for
    # it: 96-119 estimates per 12 s were seen, so at least 3/4 of the 10 Hz cycles are asserted
    assert s["estimate"]["estimates"] >= 0.75 * 10 * duration and s["estimate"]["rmse_median_m"] < 0.15
    # the run's log is a robot's bag: import-ros2 makes a sensor log of it (encoders per end cap merged, UwbRanges
    # cycles, the plant's truth), and the offline filter with the plant's true calibration tracks the truth within
    # the bound of the recorded logs' test (test_estimation: 4-5 cm seen there; 1.6-5.4 cm over 6 runs here)
    run = tmp_path / "rt"
    assert main(["import-ros2", str(run / "runtime.mcap"), "--setup", str(run / "sensors.yaml"), "--out",
                 str(tmp_path / "imp")]) == 0  # fmt: skip
    log = tmp_path / "imp" / "runtime.sensors.mcap"
    assert main(["estimate", str(log), "--calibration", str(run / "calibration-truth.json"), "--quiet", "--out",
                 str(tmp_path / "est")]) == 0  # fmt: skip
    acc = json.loads((tmp_path / "est" / "summary.json").read_text())["accuracy"]
    assert acc["endcap_rmse_m"] < 0.06 and acc["bottom_face_correct"] > 0.85, acc
    # and sysid fits the model to the estimate (the path a lab's log takes); the robot file it writes loads
    assert main(["sysid", str(tmp_path / "est" / "estimate.mcap"), "--params", "stiffness", "--quiet", "--out",
                 str(tmp_path / "sysid")]) == 0  # fmt: skip
    assert get_robot(str(tmp_path / "sysid" / "robot.yaml")).n_nodes == robot.n_nodes


@pytest.mark.realtime
def test_a_controller_on_the_estimated_state_rolls(tmp_path):
    duration = 12.0
    s = _run(tmp_path / "rt", "--duration", str(duration), "--controller", "rolling:detect=state", "--state",
             "estimate")  # fmt: skip
    robot = get_robot("superball-v1")
    ref = run_controller(Simulator(robot), make_controller("rolling:detect=state", robot), duration, {"seed": 0})
    # the gait switches on the bottom face of the estimate instead of the truth: same order of distance
    assert s["distance_m"] > 0.5 * ref.distance and ref.distance > 2.0, (s["distance_m"], ref.distance)
    assert s["estimate"]["rmse_median_m"] < 0.15  # tracking, not lost (see the lossless test)


@pytest.mark.realtime
def test_a_learned_policy_behind_the_safety_layer_drives_the_robot_on_its_sensors(tmp_path):
    """The shipped limited MDGPS policy reads the accelerometers only (what the end caps send), behind the thesis's
    safety check: the networked run rolls as the in-process one does."""
    duration, policy, safety = 12.0, "policy:packaged:mdgps-limited-v1", "ray:packaged:safety-free-v1"
    s = _run(tmp_path / "rt", "--duration", str(duration), "--controller", policy, "--safety", safety,
             "--estimator", "none")  # fmt: skip
    robot = get_robot("superball-v1")
    ref = run_controller(Simulator(robot), safe_wrapper(make_controller(policy, robot), robot, safety), duration,
                         {"seed": 0})  # fmt: skip
    assert s["safety"] == safety and not s["controller_error"]
    # the in-process run rolled 5.3 m in 12 s; the networked one is paced by the wall clock, so the same order
    assert ref.distance > 3.0 and s["distance_m"] > 0.5 * ref.distance, (s["distance_m"], ref.distance)


@pytest.mark.realtime
def test_loss_a_killed_controller_its_restart_and_the_estop(tmp_path):
    kill, restart, estop, duration = 5.0, 7.0, 15.0, 19.0
    s = _run(tmp_path / "rt", "--duration", str(duration), "--packet-loss", "0.3", "--watchdog", str(WATCHDOG),
             "--faults", f"kill:controller@{kill},restart:controller@{restart},estop@{estop}")  # fmt: skip
    assert s["distance_m"] > 0.5  # it still rolls at 30 % loss
    loss = s["losses"]
    assert loss["dropped_by_links"] > 0 and loss["accounted"]  # every loss accounted for, nothing duplicated
    robot = get_robot("superball-v1")
    caps = sorted({c.drive.node for c in robot.motors})
    tick = 0.1  # the supervisor's schedule runs at 10 Hz
    enc = _motor_positions(tmp_path / "rt" / "runtime.mcap")
    for cap in caps:
        ev = s["watchdog"][cap]
        # (a hold before the kill is the watchdog doing its job on a lossy start: the controller not heard yet)
        held = [e for e in ev if e["event"] == "hold" and e["reason"] == "controller silent" and e["run_time"] >= kill]
        assert held and kill <= held[0]["run_time"] <= kill + WATCHDOG + tick + 0.05, ev  # tripped in time
        resumed = [e for e in ev if e["event"] == "resume" and held[0]["run_time"] < e["run_time"] < estop]
        assert resumed, f"{cap}: the restarted controller did not resume it: {ev}"
        stopped = [e for e in ev if e["event"] == "hold" and e["reason"] == "e-stop"]
        assert stopped and estop <= stopped[0]["run_time"] <= estop + 1.0, ev
        assert not [e for e in ev if e["event"] == "resume" and e["run_time"] > stopped[0]["run_time"]]
        # the motor holds: its encoder does not move from 0.2 s after each hold until the next resume / the end
        start = s["run_start_unix_s"]
        for a, b in ((held[0]["run_time"], resumed[0]["run_time"]), (stopped[0]["run_time"], duration)):
            pos = [p for t, p in enc[cap] if a + 0.2 < t - start < b - 0.1]
            assert pos and np.ptp(pos) < 1e-4, (cap, a, b, np.ptp(pos))


def _started(out: Path, n: int, timeout: float = 180.0) -> list[str]:
    """Wait until ``n`` node processes of the run in ``out`` run and every one has written to its log."""
    end = time.time() + timeout
    while time.time() < end:
        pids = subprocess.run(["pgrep", "-f", str(out / "runtime.json")], capture_output=True, text=True).stdout.split()
        if len(pids) >= n and (out / "runtime.mcap.part").exists():
            return pids
        time.sleep(0.5)
    raise AssertionError(f"the nodes of {out} did not start")


def _gone(out: Path, timeout: float) -> bool:
    end = time.time() + timeout
    while time.time() < end:
        if not subprocess.run(["pgrep", "-f", str(out / "runtime.json")], capture_output=True).stdout.split():
            return True
        time.sleep(0.2)
    return False


@pytest.mark.realtime
def test_ctrl_c_and_a_killed_supervisor_leave_no_process_behind(tmp_path):
    cmd = [sys.executable, "-m", "superball.cli.main", "runtime", "up", "--quiet", "--duration", "300",
           "--estimator", "none"]  # fmt: skip
    # Ctrl-C: the supervisor stops every node, writes its run folder and exits 130
    out = tmp_path / "int"
    proc = subprocess.Popen([*cmd, "--out", str(out)])
    try:
        _started(out, 15)
        time.sleep(3)
        proc.send_signal(signal.SIGINT)
        assert proc.wait(timeout=60) == 130
    finally:
        if proc.poll() is None:
            proc.kill()
    assert _gone(out, 1.0)
    summary = json.loads((out / "summary.json").read_text())
    assert summary["interrupted"] and (out / "runtime.mcap").exists()
    # the supervisor killed outright: each node dies with it (the kernel's parent-death signal)
    out = tmp_path / "kill"
    proc = subprocess.Popen([*cmd, "--out", str(out)])
    _started(out, 15)
    proc.kill()
    proc.wait(timeout=10)
    assert _gone(out, 5.0), "nodes outlived their supervisor"


@pytest.mark.realtime
def test_end_caps_on_another_host_join_by_the_endpoint(tmp_path):
    """``--plant none --listen``: the laptop's nodes only; the plant and the end caps start elsewhere (here: by hand,
    as on a second machine) from the run's runtime.json and join the laptop's router."""
    out, endpoint = tmp_path / "rt", free_endpoint()
    laptop = subprocess.Popen([sys.executable, "-m", "superball.cli.main", "runtime", "up", "--quiet", "--plant",
                               "none", "--listen", endpoint, "--duration", "8", "--estimator", "none",
                               "--out", str(out)])  # fmt: skip
    spec = out / "runtime.json"
    end = time.time() + 60
    while not spec.exists() and time.time() < end:
        time.sleep(0.2)
    assert json.loads(spec.read_text())["connect"] == [endpoint]
    robot = get_robot("superball-v1")
    remote = [subprocess.Popen([sys.executable, "-m", "superball.runtime.node", role, name, str(spec)])
              for role, name in [("plant", "plant"), *(("endcap", n) for n in robot.node_names)]]  # fmt: skip
    try:
        assert laptop.wait(timeout=240) == 0
        assert all(p.wait(timeout=30) == 0 for p in remote)  # they stop when the laptop's supervisor says so
    finally:
        for p in remote + [laptop]:
            if p.poll() is None:
                p.kill()
    s = json.loads((out / "summary.json").read_text())
    assert s["distance_m"] > 0.5 and s["losses"]["accounted"]
    assert s["topics"]["/superball/n0/imu"]["messages"] > 0.9 * 100 * 8
