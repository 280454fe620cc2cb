"""Simulate a SUPERball run and record every sensor to a sensor log (``superball record``).

Scenarios (§5.3):

* ``global``: the closed-loop stepwise controller rolls the robot from ``start`` towards the centre
  of the anchor field (face rolls, Figs 5.6-5.7).
* ``local``: the robot stays on its face while two actuators track phase-shifted stepwise sines
  (Fig. 5.5).
* ``calibration``: a few minutes of motion for the self-calibration: stepwise rolls of ``segment``
  seconds, each from a new random place inside the anchor field heading for its centre.

The simulator runs at 100 Hz (the IMU rate); the controller and the encoders at 10 Hz; the UWB
network ranges in cycles of ``rate`` Hz and its reports are fused into one message every 0.1 s.
"""

from __future__ import annotations

import math
from dataclasses import asdict

import numpy as np
from tqdm import tqdm

from superball.choices import RECORD_SCENARIOS
from superball.control.base import Controller, Stateless
from superball.control.registry import make_controller
from superball.experiments.configs import RecordConfig
from superball.io.sensor_log import ENCODERS, IMU, TRUTH, UWB, SensorLogWriter
from superball.model import get_robot
from superball.physics.mujoco_sim import Simulator
from superball.sensors.imu import EncoderModel, ImuArray, ImuModel
from superball.sensors.uwb import RangingNoise, UWBNetwork, default_anchors

SCENARIOS = RECORD_SCENARIOS
CONTROL_DT, IMU_DT = 0.1, 0.01


def ranging_noise(cfg: RecordConfig) -> RangingNoise:
    """Range errors of ``cfg`` with the LOS rejection probability set so that ``cfg.rejection`` of all packets go."""
    base = RangingNoise(sigma=cfg.sigma)
    p, rn = base.nlos_probability, base.reject_nlos
    if cfg.rejection < p * rn:
        rn = cfg.rejection / p
    rl = (cfg.rejection - p * rn) / (1 - p)
    return RangingNoise(sigma=cfg.sigma, reject_nlos=rn, reject_los=rl)


class _LocalSines(Stateless):
    """Two actuators tracking phase-shifted stepwise sines (held for ``step`` seconds), the rest nominal."""

    open_loop = True

    def __init__(self, nominal, motors, amplitude, period, step):
        self.nominal, self.motors, self.a, self.T, self.step = np.asarray(nominal), motors, amplitude, period, step

    def __call__(self, t, state):
        ts = math.floor(t / self.step + 1e-9) * self.step
        u = self.nominal.copy()
        for k, m in enumerate(self.motors):
            u[m] -= self.a * (1 - math.cos(2 * math.pi * ts / self.T + k * math.pi / 2))
        return u


def _segments(cfg: RecordConfig, rng, half_extent: np.ndarray) -> list[dict]:
    """Reset arguments and lengths of the recording's segments."""
    if cfg.scenario != "calibration":
        x0, y0 = cfg.start
        yaw = math.atan2(-y0, -x0) if cfg.scenario == "global" and (x0 or y0) else 0.0
        return [{"reset": {"position": (x0, y0), "yaw": yaw}, "duration": cfg.duration}]
    out, left = [], cfg.duration
    while left > 1e-9:
        # start near the edge of the field and cross it, so every anchor sees the robot from many directions
        ang = rng.uniform(-math.pi, math.pi)
        p = 0.8 * half_extent * np.array([math.cos(ang), math.sin(ang)]) / max(abs(math.cos(ang)), abs(math.sin(ang)))
        aim = rng.uniform(-0.3, 0.3, 2) * half_extent
        yaw = math.atan2(aim[1] - p[1], aim[0] - p[0])
        d = min(cfg.segment, left)
        out.append({"reset": {"position": tuple(p), "yaw": yaw}, "duration": d})
        left -= d
    return out


def record(path, cfg: RecordConfig | None = None, anchors: np.ndarray | None = None, progress: bool = True) -> dict:
    """Simulate ``cfg`` (None: :class:`RecordConfig`'s defaults) and write the sensor log to ``path``. Returns a
    summary dict."""
    cfg = cfg or RecordConfig()

    robot = get_robot(cfg.robot)
    anchors = default_anchors() if anchors is None else np.asarray(anchors, float).reshape(-1, 3)
    rng = np.random.default_rng(cfg.seed)
    layout_rng = np.random.default_rng(cfg.hardware_seed + 1000)  # the site survey, shared by all runs
    sim = Simulator(robot, control_dt=IMU_DT)
    imu_model = cfg.imu or ImuModel()
    imu = ImuArray(sim, imu_model, seed=cfg.seed + 1, failed=cfg.failed_imus)
    net = UWBNetwork(robot.n_nodes, anchors, cfg.ranging, cfg.rate, ranging_noise(cfg), seed=cfg.hardware_seed,
                     noise_seed=cfg.seed + 2)  # fmt: skip
    enc = EncoderModel()
    controller: Controller
    if cfg.scenario == "local":
        controller = _LocalSines(sim.nominal_rest, [0, 1], cfg.local_amplitude, cfg.local_period, cfg.local_step)
    else:
        controller = make_controller(f"stepwise:seed={cfg.seed}", robot)
    measured_idx = [0, 1, 2]
    setup = {
        "robot": cfg.robot, "modules": list(robot.node_names), "n_anchors": len(anchors),
        "anchors_nominal": anchors + layout_rng.normal(0, cfg.anchor_layout_error, anchors.shape),
        "anchors_measured": {str(i): anchors[i] + layout_rng.normal(0, cfg.measured_error, 3) for i in measured_idx},
        "sensor_offset": robot.rods[0].sensor_offset, "ranging": {"mode": cfg.ranging, "rate": cfg.rate},
        "imu_rate": 1 / IMU_DT, "scenario": cfg.scenario, "seed": cfg.seed,
        "config": {k: v for k, v in asdict(cfg).items() if k != "imu"}, "imu_model": asdict(imu_model),
    }  # fmt: skip
    truth = {"anchors": anchors, "offsets": net.offsets}
    half = np.abs(anchors[:, :2]).max(axis=0)
    segs = _segments(cfg, rng, half)
    n_total = sum(int(round(s["duration"] / IMU_DT)) for s in segs)
    per_control = int(round(CONTROL_DT / IMU_DT))
    counts = {"imu": 0, "uwb_messages": 0, "ranges": 0, "faces": 0}
    t0 = 0.0
    bar = tqdm(total=n_total, desc=f"record {cfg.scenario}", unit="step", disable=not progress, mininterval=0.5)
    with SensorLogWriter(path, setup, truth) as log:
        for seg in segs:
            controller.reset()
            state = sim.reset(**seg["reset"])
            pending: list = []
            next_cycle, targets, last_face = 0.0, sim.nominal_rest.copy(), None
            for k in range(int(round(seg["duration"] / IMU_DT))):
                t = t0 + sim.time
                if k % per_control == 0:
                    targets = controller(sim.time, state)
                    log.write(ENCODERS, {"time": t, "motor_position": enc.read(state.motor_position)})
                    log.write(TRUTH, {"time": t, "node_pos": state.node_pos, "node_vel": state.node_vel,
                                      "com": state.com, "bottom_face": state.bottom_face})  # fmt: skip
                    if k:
                        log.write(UWB, {"time": t, "ranges": pending})
                        counts["uwb_messages"] += 1
                        counts["ranges"] += len(pending)
                        pending = []
                    if state.bottom_face != last_face:
                        counts["faces"] += last_face is not None
                        last_face = state.bottom_face
                r = imu.read()
                log.write(IMU, {"time": t + imu_model.latency, **r})
                counts["imu"] += 1
                if sim.time + 1e-9 >= next_cycle:
                    for m in net.measure(t, imu.site_positions()):
                        pending.append([m.t, m.reporter, m.other, m.m])
                    next_cycle += 1.0 / cfg.rate
                sim.advance(targets)
                state = sim.state()
                bar.update(1)
            t0 += seg["duration"]
    bar.close()
    return {"path": str(path), "robot": robot.name, "scenario": cfg.scenario, "duration_s": cfg.duration,
            "segments": len(segs), "face_changes": counts["faces"], "imu_samples": counts["imu"],
            "uwb_messages": counts["uwb_messages"], "ranges": counts["ranges"],
            "rejection": cfg.rejection, "sigma_m": cfg.sigma}  # fmt: skip
