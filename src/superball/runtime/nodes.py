"""The runtime's nodes, each run as its own process by the supervisor (``python -m superball.runtime.node``):

* **plant** — simulates the physics (:class:`~superball.runtime.plant.SimPlant`) and serves every end cap's motor
  and sensors on the wire keys of :mod:`superball.runtime.plant`, at 100 Hz in real time;
* **end cap** (one per end cap) — its motors with their speed, stroke and tension limits, its encoders and IMU
  published as ROS 2 messages, a heartbeat watchdog that holds its motors when the controller or the supervisor goes
  silent, and the e-stop, which holds them whatever else arrives until it is released;
* **controller** — any superball controller at the control rate, on the state the bus gives it;
* **recorder** — every ROS 2 message it receives, written to MCAP with its schema.

Every node beats on ``/superball/heartbeat`` at 10 Hz, follows the supervisor's run clock (the run time in its
heartbeat) and, when the supervisor says STOPPING, writes its statistics to ``nodes/<name>.json`` and exits.
"""

from __future__ import annotations

import json
import os
import signal
import time
from pathlib import Path

import numpy as np
from mcap.writer import Writer as McapWriter
from threadpoolctl import threadpool_limits

from superball.control.base import nominal_rest
from superball.control.registry import make_controller
from superball.control.safety import safe_wrapper
from superball.errors import UserError
from superball.estimation.faces import default_classifier_cached
from superball.estimation.logs import load_calibration
from superball.estimation.settings import FilterSettings
from superball.estimation.tracker import CalibrationResult, Tracker
from superball.io.live import LiveView
from superball.model import get_robot
from superball.model.net import Net
from superball.model.structure import Tensegrity
from superball.model.topology import BottomFace, faces
from superball.runtime import messages as m
from superball.runtime.bus import LinkModel, Node
from superball.runtime.plant import (
    READING_KEY,
    SETPOINT_KEY,
    UWB_KEY,
    SimPlant,
    pack_reading,
    unpack_reading,
    uwb_network,
)
from superball.runtime.plant import UWB_RATE as UWB_RATE_HZ
from superball.runtime.spec import LAPTOP, RuntimeSpec

#: seconds of supervisor silence after which a node that is not an end cap gives up and exits
ORPHAN_AFTER = 10.0
#: period of an end cap's heartbeat [s] (the laptop's nodes beat at 10 Hz; the end caps' are for the supervisor)
END_CAP_BEAT = 0.5


def end_cap_motors(robot: Tensegrity) -> dict[str, list[int]]:
    """End cap -> indices (in ``robot.motors`` order) of the motors it carries."""
    out: dict[str, list[int]] = {n: [] for n in robot.node_names}
    for j, c in enumerate(robot.motors):
        out[c.drive.node].append(j)
    return out


def radio_for(spec: RuntimeSpec, robot: Tensegrity, receiver: str):
    """``link_of(topic)`` for a node: the model of the radio link between an end cap and the laptop (that end cap's
    entry of ``spec.links``, else ``spec.radio``), None within one side (the laptop's nodes talk over its loopback;
    the plant's truth is not a radio message).

    An end cap sends what its topics name it for (``/superball/{module}/imu``, ``motor/state``, ``uwb/ranges``)
    and receives its ``motor/command`` and the laptop's topics (heartbeat, e-stop) over its link."""
    modules = set(robot.node_names)
    on_cap = receiver in modules

    def link_of(topic: m.Topic) -> LinkModel | None:
        if topic.name == m.TRUTH.name:
            return None
        parts = topic.name.split("/")
        cap = parts[2] if len(parts) > 3 and parts[2] in modules else None
        if cap is not None and "/".join(parts[3:]) == "motor/command":
            from_cap = False  # the laptop's command to that end cap
        else:
            from_cap = cap is not None and topic.name != m.HEARTBEAT.name
        if from_cap == on_cap:
            return None
        return spec.links.get(receiver if on_cap else str(cap), spec.radio)

    return link_of


class Process:
    """What every node does: its bus node, heartbeats in and out, the run clock, stopping, its statistics.

    ``niceness``: how much this node yields the CPU to the others (the recorder's work can wait; the end caps',
    the controller's and the estimator's cannot: a late estimator skips to the current cycle)."""

    role = "node"
    niceness = 0

    def __init__(self, spec: RuntimeSpec, name: str, incarnation: int = 0):
        self.spec, self.name, self.incarnation = spec, name, incarnation
        if self.niceness:
            os.nice(self.niceness)
        self.robot = get_robot(spec.robot)
        self.node = Node(name, spec.connect, clock_offset=spec.clock_offsets.get(name, 0.0),
                         seed=spec.seed * 1000 + incarnation)  # fmt: skip
        self.link_of = radio_for(spec, self.robot, name)
        self.beats = self.node.publisher(m.HEARTBEAT)
        self.hb = self.node.subscribe(m.HEARTBEAT, self.link_of)
        self.heard: dict[str, float] = {}  # node -> when last heard [s, own clock]
        self.run_start: float | None = None  # the run's start on this node's clock [s]
        self.stopping = False
        self.state = m.READY
        self.events: list[dict] = []
        self._next_beat = 0.0
        self._cpu0, self._wall0 = time.process_time(), time.time()
        self._ppid = os.getppid()
        self._looping = self._wall0
        self._cpu_run: float | None = None
        self._cpu_stop: float | None = None

    # ---- the run clock and heartbeats ----------------------------------------------------------------------------
    def run_time(self) -> float:
        return 0.0 if self.run_start is None else self.node.now() - self.run_start

    def listen(self) -> None:
        for r in self.hb.take():
            msg = m.decode(r.data, m.HEARTBEAT_TYPE)
            now = self.node.now()
            self.heard[msg.node] = now
            if msg.node == "supervisor":
                if msg.state == m.RUNNING and self.run_start is None:
                    # the sender's clock at sending (not this message's arrival: it may have waited in the queue)
                    self.run_start = r.source_ns * 1e-9 + self.node.clock_offset - msg.run_time
                    self.state = m.RUNNING
                    self._cpu_run = time.process_time()
                if msg.state == m.STOPPING and not self.stopping:
                    self.stopping = True
                    self._cpu_stop = time.process_time()

    def beat(self, every: float = 0.1) -> None:
        """Publish a heartbeat if ``every`` s have passed since the last."""
        now = time.time()
        if now >= self._next_beat:
            self._next_beat = now + every
            self.beats.put(m.heartbeat(self.node.now(), self.name, m.STOPPING if self.stopping else self.state,
                                       self.run_time()))  # fmt: skip

    def orphaned(self) -> bool:
        """The supervisor is gone: its process is not our parent any more, or it has been silent too long."""
        last = self.heard.get("supervisor", self._looping + self.node.clock_offset)
        return os.getppid() != self._ppid or self.node.now() - last > ORPHAN_AFTER

    def event(self, kind: str, **info) -> None:
        self.events.append({"run_time": round(self.run_time(), 4), "event": kind, **info})

    # ---- statistics ----------------------------------------------------------------------------------------------
    def extra(self) -> dict:
        return {}

    def write_stats(self) -> None:
        out = self.spec.nodes_dir()
        out.mkdir(parents=True, exist_ok=True)
        stats = {"role": self.role, "incarnation": self.incarnation, "cpu_s": time.process_time() - self._cpu0,
                 "wall_s": time.time() - self._wall0,
                 "cpu_run_s": None if self._cpu_run is None else (self._cpu_stop or time.process_time()) - self._cpu_run,
                 "run_wall_s": self.run_time(), "events": self.events, **self.node.stats(), **self.extra()}  # fmt: skip
        stem = self.name if not self.incarnation else f"{self.name}.{self.incarnation}"
        tmp = out / f"{stem}.json.part"
        tmp.write_text(json.dumps(stats, indent=1, default=float))
        tmp.replace(out / f"{stem}.json")

    def loop(self) -> None:
        raise NotImplementedError

    def main(self) -> int:
        signal.signal(signal.SIGTERM, lambda *_: (_ for _ in ()).throw(SystemExit(0)))
        self._looping = time.time()
        code = 0
        try:
            self.loop()
        except SystemExit as e:
            code = int(e.code or 0)
        finally:
            self.finish()
            self.write_stats()
            self.node.close()
        return code

    def finish(self) -> None:
        return None


class PlantProcess(Process):
    """The simulated plant: steps the physics in real time once the run starts; serves readings and the truth."""

    role = "plant"

    def __init__(self, spec: RuntimeSpec, name: str = "plant", incarnation: int = 0):
        super().__init__(spec, name, incarnation)
        self.plant = SimPlant(self.robot, spec.terrain, tick=1.0 / spec.imu_rate, seed=spec.seed, face=spec.face,
                              imu_noise=spec.imu_noise)  # fmt: skip
        self.caps = end_cap_motors(self.robot)
        self.setpoints = self.plant.read().motor_position.copy()
        self._sub = self.node.session.declare_subscriber(SETPOINT_KEY.format(module="*"), self._on_setpoint)
        self._modules = {m_: k for k, m_ in enumerate(self.robot.node_names)}
        self.truth_pub = self.node.publisher(m.TRUTH)
        self.path: list[list[float]] = []
        self.peak = 0.0
        self.late_ticks = 0
        self.ticks = 0
        self.max_behind = 0.0

    def _on_setpoint(self, sample) -> None:
        module = str(sample.key_expr).split("/")[2]
        idx = self.caps.get(module)
        if not idx:
            return
        v = np.frombuffer(sample.payload.to_bytes(), "<f8")
        if len(v) == len(idx):
            self.setpoints[idx] = v

    def publish(self, reading) -> None:
        self.node.session.put(READING_KEY, pack_reading(reading))

    def loop(self) -> None:
        tick = self.plant.tick
        reading = self.plant.read()
        every = max(1, round(self.spec.imu_rate / self.spec.state_rate))
        next_t = time.time()
        while not self.stopping and not self.orphaned():
            self.listen()
            self.beat()
            if self.state != m.RUNNING:  # waiting for the start: serve the resting robot's readings at 10 Hz
                self.publish(reading)
                time.sleep(0.1)
                next_t = time.time()
                continue
            reading = self.plant.advance(self.setpoints.copy())
            self.ticks += 1
            ranges = self.plant.ranging()
            if ranges is not None:
                self.node.session.put(UWB_KEY, ranges.astype("<f8").tobytes())
            self.peak = max(self.peak, float(reading.tension.max()))
            self.publish(reading)
            if self.ticks % every == 0:
                tr = self.plant.truth()
                self.truth_pub.put(m.net_state(self.node.now(), tr.node_pos, tr.node_vel, tr.tension, tr.com))
                self.path.append([reading.time, *tr.com])
            next_t += tick
            behind = time.time() - next_t
            if behind > 0:
                self.late_ticks += 1
                self.max_behind = max(self.max_behind, behind)
                if behind > 1.0:  # too far behind real time to catch up: drop the backlog
                    next_t = time.time()
            else:
                time.sleep(-behind)

    def extra(self) -> dict:
        path = np.array(self.path).reshape(-1, 4)
        dist = float(np.linalg.norm(path[-1, 1:3] - path[0, 1:3])) if len(path) > 1 else 0.0
        return {"distance_m": dist, "sim_time_s": self.plant.time, "ticks": self.ticks,
                "late_ticks": self.late_ticks, "max_behind_s": self.max_behind, "peak_tension_N": self.peak,
                "path": path.tolist()}  # fmt: skip


class EndCapProcess(Process):
    """One end cap: its motors, encoders and IMU, its watchdog and the e-stop."""

    role = "endcap"

    def __init__(self, spec: RuntimeSpec, name: str, incarnation: int = 0):
        super().__init__(spec, name, incarnation)
        r = self.robot
        if name not in r.node_names:
            raise UserError(f"end cap {name!r}: not an end cap of {r.name} (allowed {', '.join(r.node_names)})")
        self.motors = end_cap_motors(r)[name]
        drives = [r.motors[j].drive for j in self.motors]
        self.motor_names = [r.motors[j].name for j in self.motors]
        self.low = np.array([-d.extension for d in drives])
        self.high = np.array([d.stroke for d in drives])
        limit = spec.tension_limit
        self.tension_limit = np.array([d.max_tension if limit is None else limit for d in drives])
        n = len(self.motors)
        self.position = np.zeros(n)
        self.velocity = np.zeros(n)
        self.tension = np.zeros(n)
        self.setpoint = np.zeros(n)
        self._held: np.ndarray | None = None
        self.target: np.ndarray | None = None
        self.estop = False
        self.tripped: str | None = "not started"
        self.commands = 0
        self.stale = 0
        self._last_cmd: dict[bytes, int] = {}
        self.readings = self.node.subscribe_raw(READING_KEY)
        self.radio = self.node.subscribe_raw(UWB_KEY)
        self.uwb_pub = self.node.publisher(m.uwb_topic(name))
        self._index = r.node_names.index(name)
        self.cmd = self.node.subscribe(m.motor_command_topic(name), self.link_of)
        self.stop_sub = self.node.subscribe(m.ESTOP, self.link_of)
        self.imu_pub = self.node.publisher(m.imu_topic(name))
        self.state_pub = self.node.publisher(m.motor_state_topic(name))
        self._setpoint_key = SETPOINT_KEY.format(module=name)
        # the encoders go out at state_rate by this node's clock, whatever the readings' rate (10 Hz before the start)
        self._state_period = 1.0 / spec.state_rate - 0.5 / spec.imu_rate
        self._state_due = 0.0
        self._clock_minus_plant: float | None = None
        self._resend = 0.0

    def take_commands(self) -> None:
        for r in self.cmd.take():
            if self._last_cmd.get(r.gid, 0) >= r.seq:  # an older command overtaken by a newer one (jitter)
                self.stale += 1
                continue
            self._last_cmd[r.gid] = r.seq
            msg = m.decode(r.data, m.JOINTS_TYPE)
            idx = {nm: i for i, nm in enumerate(msg.name)}
            if not all(nm in idx for nm in self.motor_names):
                continue
            self.target = np.array([msg.position[idx[nm]] for nm in self.motor_names])
            self.heard["controller"] = self.node.now()
            self.commands += 1
        for r in self.stop_sub.take():
            on = bool(m.decode(r.data, m.BOOL_TYPE).data)
            if on != self.estop:
                self.event("estop" if on else "estop released")
            self.estop = on

    def watchdog(self) -> str | None:
        """Why the motors must hold now, or None."""
        if self.estop:
            return "e-stop"
        if self.state != m.RUNNING:
            return "not started"
        now, limit = self.node.now(), self.spec.watchdog
        for who in ("supervisor", "controller"):
            if now - self.heard.get(who, -np.inf) > limit:
                return f"{who} silent"
        return None

    def step(self) -> None:
        """Decide each motor's position setpoint (the motor drive moves to it at up to its speed) and send it to
        the motor when it changes (and every 0.5 s)."""
        hold = self.watchdog()
        if hold != self.tripped:
            if hold is not None and self.run_start is not None:
                self.event("hold", reason=hold)
            elif hold is None:
                self.event("resume")
            if hold is not None:
                self.target = None  # a resumed controller must command again
            self.tripped = hold
        if hold is not None or self.target is None:
            if self._held is None:  # stop where the motor is
                self._held = self.position.copy()
            setpoint = self._held
        else:
            self._held = None
            setpoint = np.clip(self.target, self.low, self.high)
            over = (self.tension >= self.tension_limit) & (setpoint > self.position)
            setpoint[over] = self.position[over]  # no reeling in above the tension limit: hold that motor
        now = time.time()
        if not np.array_equal(setpoint, self.setpoint) or now >= self._resend:
            self.setpoint = setpoint
            self._resend = now + 0.5
            self.node.session.put(self._setpoint_key, np.asarray(self.setpoint, "<f8").tobytes())

    def loop(self) -> None:
        while not self.stopping and not self.orphaned():
            data = self.readings.wait(0.05)
            self.listen()
            self.take_commands()
            cycle = self.radio.wait(0.0)
            if cycle is not None:  # this end cap's ranges of the cycle, as its radio reports them
                rows = np.frombuffer(cycle, "<f8").reshape(-1, 4)
                mine = rows[rows[:, 1] == self._index]
                if len(mine):  # stamped when the ranges were measured (the plant's time on this node's clock)
                    stamp = self.node.now() if self._clock_minus_plant is None else \
                        float(mine[:, 0].max()) + self._clock_minus_plant  # fmt: skip
                    self.uwb_pub.put(m.uwb_ranges(stamp, self._index, mine[:, 2], mine[:, 3]))
            if data is None:
                self.beat(END_CAP_BEAT)
                continue
            try:
                t, acc, gyro, mot = unpack_reading(data, self._index, self.motors, len(self.robot.motors))
            except ValueError:
                continue
            self.position, self.velocity, self.tension = mot[:, 0], mot[:, 1], mot[:, 2]
            self.step()
            stamp = self.node.now()
            self._clock_minus_plant = stamp - t  # maps the plant's times (the radio's) to this node's clock
            self.imu_pub.put(m.imu(stamp, f"{self.name}_imu", acc, gyro))
            if stamp >= self._state_due:
                self._state_due = stamp + self._state_period
                self.state_pub.put(m.joint_state(stamp, self.motor_names, self.position, self.velocity, self.tension))
            self.beat(END_CAP_BEAT)

    def extra(self) -> dict:
        return {"motors": self.motor_names, "commands": self.commands, "stale_commands": self.stale,
                "final_position_m": self.position.tolist()}  # fmt: skip


class BusState:
    """The state a controller gets over the bus: what it may read, each attribute saying where it comes from.

    Attributes:
        time: run time [s].
        imu_acc: (n_nodes, 3) mean accelerometer reading of each end cap since the last control step [m/s^2].
        motor_position: (n_motors,) the encoders [m].
    With ``--state estimate`` also ``node_pos``, ``node_vel`` (n_nodes, 3), ``com`` (3,) and ``bottom_face`` from
    the estimator; with ``--state truth`` those and ``cable_tension`` from the simulated plant.
    """

    def __init__(self, time: float, imu_acc: np.ndarray, motor_position: np.ndarray, truth: dict | None,
                 bottom: BottomFace):  # fmt: skip
        self.time, self.imu_acc, self.motor_position = time, imu_acc, motor_position
        self._truth, self._bottom = truth, bottom

    def __getattr__(self, name: str):
        truth = self.__dict__.get("_truth")
        if name in ("node_pos", "node_vel", "com", "cable_tension", "bottom_face"):
            if truth is None or (name not in truth and name != "bottom_face"):
                raise UserError(f"the controller reads state.{name}, which this run's state does not give: node "
                                "positions need --state estimate (or truth, simulated plant only), cable tensions "
                                "--state truth")  # fmt: skip
            if name == "bottom_face":
                return int(self._bottom(np.asarray(truth["node_pos"], float)[None])[0])
            return truth[name]
        raise UserError(f"the controller reads state.{name}, which the runtime does not provide (it gives time, "
                        "imu_acc, motor_position, and with --state truth node_pos, node_vel, com, cable_tension, "
                        "bottom_face)")  # fmt: skip


class ControllerProcess(Process):
    """Runs ``spec.controller`` at the control rate on the bus's state and commands every end cap."""

    role = "controller"

    def __init__(self, spec: RuntimeSpec, name: str = "controller", incarnation: int = 0):
        super().__init__(spec, name, incarnation)
        r = self.robot
        if spec.controller.split(":")[0] in ("stepwise", "rolling"):  # a restart reads the classifier, not trains it
            default_classifier_cached(r, spec.classifier_cache())
        self.controller = make_controller(spec.controller, r)
        if spec.safety:
            self.controller = safe_wrapper(self.controller, r, spec.safety)
        self.controller.reset()
        self.nominal = nominal_rest(r)
        self.caps = end_cap_motors(r)
        self.modules = list(r.node_names)
        self.imu = [self.node.subscribe(m.imu_topic(mod), self.link_of) for mod in self.modules]
        self.enc = [self.node.subscribe(m.motor_state_topic(mod), self.link_of) for mod in self.modules]
        source = {"truth": m.TRUTH, "estimate": m.ESTIMATE}.get(spec.state)
        self.truth_sub = None if source is None else self.node.subscribe(source)
        self.pubs = {mod: self.node.publisher(m.motor_command_topic(mod)) for mod in self.modules if self.caps[mod]}
        self.names = [c.name for c in r.motors]
        self.acc = np.zeros((len(self.modules), 3))
        self.motor_position = np.zeros(len(self.names))
        self.truth: dict | None = None
        self.bottom = BottomFace.of(np.array([f.nodes for f in faces(r)], dtype=int).reshape(-1, 3), r.n_nodes)
        self.steps = 0
        self.error: str | None = None

    def gather(self) -> None:
        for k, sub in enumerate(self.imu):
            got = sub.take()
            if got:  # the mean of what arrived since the last step; none arrived (lost): keep the last
                a = [m.decode(r.data, m.IMU_TYPE).linear_acceleration for r in got]
                self.acc[k] = np.mean([(v.x, v.y, v.z) for v in a], axis=0)
        for sub in self.enc:
            for r in sub.take():
                msg = m.decode(r.data, m.JOINTS_TYPE)
                for nm, p in zip(msg.name, msg.position):
                    self.motor_position[self.names.index(nm)] = p
        if self.truth_sub is not None:
            for r in self.truth_sub.take():
                msg = m.decode(r.data, m.NET_STATE_TYPE)
                self.truth = {
                    "node_pos": np.asarray(msg.position).reshape(-1, 3),
                    "node_vel": np.asarray(msg.velocity).reshape(-1, 3),
                    "com": np.asarray(msg.com),
                }
                if len(msg.tension):  # the truth has tensions; an estimate has none
                    self.truth["cable_tension"] = np.asarray(msg.tension)

    def loop(self) -> None:
        period = 1.0 / self.spec.control_rate
        while not self.stopping and not self.orphaned():
            self.listen()
            self.beat(period)
            if self.state != m.RUNNING:
                self.gather()
                time.sleep(0.02)
                continue
            # the next control instant k * period of the run clock (a late step skips to the current one)
            now_k = self.run_time() / period
            k = max(self._k + 1, int(np.floor(now_k + 1e-6))) if self.steps else int(np.ceil(now_k - 1e-6))
            wait = k * period - self.run_time()
            if wait > 0:
                time.sleep(wait)
            self._k = k
            self.gather()
            if self.truth_sub is not None and self.truth is None:
                continue  # no state yet (the estimator's first estimate is on its way): the end caps hold
            t = k * period
            state = BusState(t, self.acc.copy(), self.motor_position.copy(), self.truth, self.bottom)
            try:
                targets = np.asarray(self.controller(t, state), dtype=np.float64)  # type: ignore[arg-type]
            except UserError as e:
                self.error = str(e)
                self.event("error", message=str(e))
                raise SystemExit(1) from None
            pos = self.nominal - targets
            stamp = self.node.now()
            for mod, pub in self.pubs.items():
                idx = self.caps[mod]
                pub.put(m.joint_state(stamp, [self.names[j] for j in idx], pos[idx]))
            self.steps += 1

    _k = 0

    def extra(self) -> dict:
        return {"steps": self.steps, "error": self.error}


class EstimatorProcess(Process):
    """The UKF of §5.2 on the bus: every end cap's ranges and encoders in, ``/superball/estimate/state`` out once
    per ranging cycle (10 Hz). Ranges only (the §5.3.3 ``no_imu`` setting): the IMU strut axes need the Madgwick
    filter run online, which this node does not do. Calibration: ``truth`` (the simulated plant's anchors and
    antenna offsets) or a file of ``superball calibrate``."""

    role = "estimator"

    def __init__(self, spec: RuntimeSpec, name: str = "estimator", incarnation: int = 0):
        super().__init__(spec, name, incarnation)
        r = self.robot
        net = uwb_network(r, spec.seed)
        n, na = r.n_nodes, len(net.anchors)
        if spec.estimator == "truth":
            calib = CalibrationResult(net.anchors, net.offsets[:n, n:], net.offsets[:n, :n])
        else:
            calib = load_calibration(str(spec.estimator), n, na)
        self.tracker = Tracker(r, calib, FilterSettings().preset("no_imu", na))
        # warm up (the JAX spring-mass model compiles on its first call) on exact ranges of the design pose
        rows = [[0.0, q.reporter, q.other, q.m] for q in net.measure(0.0, self.tracker.sites(r.node_positions),
                                                                     exact=True)]  # fmt: skip
        with threadpool_limits(1):
            self.tracker.begin(0.0, rows)
            for k in (1, 2):
                self.tracker.step(k * 0.1, [[k * 0.1, *row[1:]] for row in rows], np.zeros(len(r.motors)))
        self.names = [c.name for c in r.motors]
        self.motor_position = np.zeros(len(self.names))
        self.ranges = self.node.subscribe(m.UWB_KEYS, self.link_of)
        self.enc = [self.node.subscribe(m.motor_state_topic(mod), self.link_of) for mod in r.node_names]
        self.pub = self.node.publisher(m.ESTIMATE)
        self.period = 1.0 / UWB_RATE_HZ
        self.started = False
        self.updates = 0
        self.wall: list[float] = []

    def loop(self) -> None:
        k: int | None = None
        while not self.stopping and not self.orphaned():
            self.listen()
            self.beat(END_CAP_BEAT)
            if self.state != m.RUNNING:
                time.sleep(0.05)
                continue
            # cycle k is ranged at k * period; fuse it half a period later, once every end cap's report is in. A late
            # step skips to the current cycle (the ranges of the skipped ones are fused with it)
            now_k = int(np.ceil(self.run_time() / self.period - 0.5 - 1e-6))
            k = now_k if k is None else max(k + 1, now_k)
            wait = (k + 0.5) * self.period - self.run_time()
            if wait > 0:
                time.sleep(wait)
            for sub in self.enc:
                for r in sub.take():
                    msg = m.decode(r.data, m.JOINTS_TYPE)
                    for nm, p in zip(msg.name, msg.position):
                        self.motor_position[self.names.index(nm)] = p
            t = k * self.period
            rows = []
            measured = None  # the latest cycle's time by the radios' clocks (this node's clock) [s]
            for r in self.ranges.take():  # each range at its cycle's time (a late step may hold several cycles)
                msg = m.decode(r.data, m.UWB_RANGES_TYPE)
                sent = r.source_ns * 1e-9 + self.node.clock_offset - (self.run_start or 0.0)
                measured = sent if measured is None else max(measured, sent)
                cycle = min(t, round(sent / self.period) * self.period)
                rows += [[cycle, msg.reporter, o, d] for o, d in zip(msg.other, msg.distance)]
            if not rows:
                continue
            w0 = time.perf_counter()
            with threadpool_limits(1):
                if not self.started:
                    self.tracker.begin(t, rows)
                    self.started = True
                est = self.tracker.step(t, rows, self.motor_position)
            self.wall.append(time.perf_counter() - w0)
            self.updates += 1
            com = est["node_pos"].mean(axis=0)
            # stamped with the time the state is of (when its latest ranges were sent, on this node's clock), not
            # the time it is published
            self.pub.put(m.net_state((self.run_start or 0.0) + (measured or t), est["node_pos"], est["node_vel"], (),
                                     com, est["position_std"]))  # fmt: skip

    def extra(self) -> dict:
        w = np.array(self.wall) if self.wall else np.zeros(1)
        return {"updates": self.updates, "update_ms_median": float(np.median(w) * 1e3),
                "reinit_times": list(getattr(self.tracker, "reinit_times", []))}  # fmt: skip


#: the MCAP metadata record of the sequence numbers the recorder's links dropped: "TOPIC GID" -> "seq seq ..."
LINK_DROPS = "superball.link_drops"


class RecorderProcess(Process):
    """Writes every ROS 2 message it receives to ``runtime.mcap``: one channel per topic and publisher (its id in
    the channel's metadata), the publisher's sequence number in each record, schemas as ``ros2msg``, and at the end
    the metadata record :data:`LINK_DROPS`."""

    role = "recorder"
    niceness = 5

    def __init__(self, spec: RuntimeSpec, name: str = "recorder", incarnation: int = 0):
        super().__init__(spec, name, incarnation)
        self.path = Path(spec.out) / "runtime.mcap"
        self._tmp = self.path.with_suffix(".mcap.part")
        self._fh = open(self._tmp, "wb")
        self.writer = McapWriter(self._fh)
        self.writer.start(profile="ros2", library="superball runtime")
        self.schemas: dict[str, int] = {}
        self.channels: dict[tuple[str, bytes], int] = {}
        self.all = self.node.subscribe(f"{self.node.domain}/**", self.link_of)
        self.count = 0
        self.live: LiveView | None = None
        if spec.live is not None:  # the plant's truth, as it arrives, to Foxglove
            self.live = LiveView(self.robot, Net.of(self.robot).ends, port=spec.live)
            print(f"live view: {self.live.url}", flush=True)

    def channel(self, topic: m.Topic, gid: bytes) -> int:
        key = (topic.name, gid)
        if key not in self.channels:
            if topic.type not in self.schemas:
                self.schemas[topic.type] = self.writer.register_schema(topic.type, "ros2msg",
                                                                       m.definition(topic.type).encode())  # fmt: skip
            self.channels[key] = self.writer.register_channel(topic.name, "cdr", self.schemas[topic.type],
                                                              {"publisher_gid": gid.hex()})  # fmt: skip
        return self.channels[key]

    def loop(self) -> None:
        while not self.stopping and not self.orphaned():
            self.listen()
            self.beat(END_CAP_BEAT)
            self.write()
            time.sleep(0.02)

    def write(self, *, everything: bool = False) -> None:
        for r in self.all.take(everything=everything):
            if self.live is not None and r.topic.name == m.TRUTH.name:
                t = m.decode(r.data, m.NET_STATE_TYPE)
                self.live.show(m.stamp_of(t), np.asarray(t.position).reshape(-1, 3), np.zeros((0, 3)),
                               np.asarray(t.tension), np.asarray(t.com))  # fmt: skip
            self.writer.add_message(self.channel(r.topic, r.gid), log_time=int(r.delivered * 1e9), data=r.data,
                                    publish_time=r.source_ns, sequence=r.seq & 0xFFFFFFFF)  # fmt: skip
            self.count += 1

    def finish(self) -> None:
        self.all.close()  # the log and its drop record end here, together
        self.write(everything=True)
        drops = {f"{name} {gid}": " ".join(map(str, sorted(flow.dropped_seqs)))
                 for (name, gid), flow in self.all.flows.items()}  # fmt: skip
        self.writer.add_metadata(LINK_DROPS, drops)  # what the recorder's link lost, so the log accounts for it
        self.writer.finish()
        self._fh.close()
        if self.live is not None:
            self.live.close()
        self._tmp.replace(self.path)

    def extra(self) -> dict:
        return {"messages": self.count, "log": str(self.path), "live": None if self.live is None else self.live.url}


ROLES = {"plant": PlantProcess, "endcap": EndCapProcess, "controller": ControllerProcess,
         "recorder": RecorderProcess, "estimator": EstimatorProcess}  # fmt: skip


def run_node(role: str, name: str, spec_file: str, incarnation: int = 0) -> int:
    """Run one node until the supervisor stops it; returns its exit code."""
    spec = RuntimeSpec.read(spec_file)
    if role not in ROLES:
        raise UserError(f"node role {role!r}: allowed {', '.join(ROLES)}")
    if role != "endcap" and name in LAPTOP + ("plant",) and name != role:
        raise UserError(f"node {name!r} is not a {role}")
    return ROLES[role](spec, name, incarnation).main()
