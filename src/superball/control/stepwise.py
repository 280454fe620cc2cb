"""The hand-tuned stepwise controller of §6.2 (Fig. 6.5), its configurations and steering (§6.1.2).

The controller is a timed state machine: **detect and move** (classify the bottom face from the
end-cap accelerometers, command that face's motor configuration for ``move_time``), then
**relax** (all motors back to nominal for ``relax_time``), then detect again. Faces without a
configuration (an isosceles face after a short roll, a flank face) get the relax command, so the
robot waits and the next detection decides.

The thesis found the six configurations by hand on the robot. We find them by a documented
search in simulation (:mod:`superball.learning.stepwise_search`). The configurations are stored as JSON data
(``superball/control/data/stepwise_v1.json``) with the search settings and results.

Steering (§6.1.2): all three motors of one flank face are retracted by the same amount during
the whole roll, which biases the roll towards that side.
"""

from __future__ import annotations

import json
from dataclasses import dataclass, field
from importlib import resources
from pathlib import Path

import numpy as np

from superball.control.base import nominal_rest
from superball.errors import UserError
from superball.estimation.faces import FaceClassifier
from superball.model.structure import Tensegrity
from superball.model.topology import cable_node_pairs, faces, require_ring
from superball.physics.mujoco_sim import Simulator
from superball.sensors.corrupt import ImuNoise

DEFAULT_CONFIGS = "stepwise_v1.json"


def flank_motors(robot: Tensegrity) -> dict[int, list[int]]:
    """Flank face -> motor indices of its three sides (v1: both flank faces are fully actuated)."""
    flank = require_ring(robot, "the stepwise controller").flank

    fcs = faces(robot)
    pairs = cable_node_pairs(robot)
    motor_of = {robot.cables.index(c): k for k, c in enumerate(robot.motors)}
    out = {}
    for f in flank:
        a, b, c = fcs[f].nodes
        sides = [pairs[(min(e), max(e))] for e in ((a, b), (b, c), (a, c))]
        out[int(f)] = sorted(motor_of[s] for s in sides if s in motor_of)
    return out


def steering_sides(sim: Simulator, face: int, heading=(1.0, 0.0)) -> dict[str, int]:
    """Which flank face is on the left and right of ``heading`` (x, y) when resting on ``face``
    (the simulator's reset placement of that face)."""
    h = np.asarray(heading, float)[:2]
    h = h / np.linalg.norm(h)
    rot = sim.face_rotation(face, sim.heading_yaw(face))
    p = (sim.robot.node_positions - sim.robot.node_positions.mean(axis=0)) @ rot.T
    side: dict[int, float] = {}
    for f in flank_motors(sim.robot):
        c = p[list(sim.faces[f].nodes)].mean(axis=0)[:2]
        side[f] = float(h[0] * c[1] - h[1] * c[0])  # > 0: left of the heading
    return {"left": max(side, key=lambda f: side[f]), "right": min(side, key=lambda f: side[f])}


def check_configs(robot: Tensegrity, configs: dict) -> None:
    """Raise ValueError unless every face configuration is ``n_motors`` retractions in [0, stroke] [m]."""
    stroke = np.array([c.drive.stroke for c in robot.motors])
    for f, u in configs.items():
        u = np.asarray(u, float)
        if u.shape != stroke.shape or not np.all(np.isfinite(u)) or np.any(u < -1e-12) or np.any(u > stroke + 1e-9):
            raise UserError(f"configuration of face {f} must be {len(stroke)} retractions in [0, stroke = "
                             f"{stroke.max():g} m], got {np.round(u, 4).tolist()}")  # fmt: skip


@dataclass
class StepwiseController:
    """Detect-and-move / relax state machine (Fig. 6.5).

    Args:
        robot: the robot (v1 pattern).
        configs: ring face -> motor retractions [m] (n_motors,), >= 0.
        classifier: face classifier on accelerometer readings.
        move_time / relax_time: state durations [s].
        wait_time: how long to wait before detecting again when the robot lies on a face without
            a configuration (still rolling through an isosceles face, or off the ring) [s].
        steer: flank retraction [m] (> 0 squeezes ``steer_face``), 0 rolls straight.
        steer_face: flank face to squeeze (see :func:`steering_sides`).
        noise: accelerometer noise applied before classification; seed: its seed.
    ``log`` records (time [s], detected face, commanded face configuration or -1) per detection.
    """

    robot: Tensegrity
    configs: dict[int, np.ndarray]
    classifier: FaceClassifier
    move_time: float = 2.0
    relax_time: float = 1.0
    wait_time: float = 0.5
    steer: float = 0.0
    steer_face: int | None = None
    noise: ImuNoise | None = ImuNoise()
    seed: int = 0
    log: list = field(default_factory=list)
    open_loop = False

    def __post_init__(self):
        if self.move_time <= 0 or self.relax_time < 0 or self.wait_time <= 0:
            raise UserError(f"move_time = {self.move_time} s and wait_time = {self.wait_time} s must be > 0, "
                             f"relax_time = {self.relax_time} s >= 0")  # fmt: skip
        self._nominal = nominal_rest(self.robot)
        check_configs(self.robot, self.configs)
        self._steer = np.zeros(len(self._nominal))
        if self.steer_face is not None:
            flanks = flank_motors(self.robot)
            if int(self.steer_face) not in flanks:
                raise UserError(f"steer_face = {self.steer_face}: allowed {sorted(flanks)} (the flank faces)")
        if self.steer:
            if self.steer_face is None:
                raise UserError("steer needs steer_face (a flank face index)")
            idx = flank_motors(self.robot)[int(self.steer_face)]
            self._steer[idx] = self.steer
        self.reset()

    def reset(self, seed: int | None = None) -> None:
        """Back to the start: detect at the next call; clears the log and reseeds the noise (``seed``, or its own)."""
        if seed is not None:
            self.seed = seed
        self._rng = np.random.default_rng(self.seed)
        self._phase_end, self._moving = -1.0, False
        self._command = self._nominal.copy()
        self.log = []

    def __call__(self, t: float, state) -> np.ndarray:
        if t + 1e-9 >= self._phase_end and self._moving:  # move over: relax
            self._moving = False
            self._command = self._nominal.copy()
            self._phase_end = t + self.relax_time
        if t + 1e-9 >= self._phase_end and not self._moving:  # relax over: detect and move
            acc = state.imu_acc if self.noise is None else self.noise.apply(state.imu_acc, self._rng)
            face = self.classifier.detect(acc)
            u = self.configs.get(face)
            self.log.append((round(t, 6), face, face if u is not None else -1))
            self._command = self._nominal - (u if u is not None else 0.0)
            self._moving = u is not None
            self._phase_end = t + (self.move_time if u is not None else self.wait_time)
        return self._command - self._steer


def _config_text(path: str | Path | None, default: str = DEFAULT_CONFIGS) -> tuple[str, str]:
    """(text, name for messages) of a configuration file, or of the packaged data file ``default``."""
    if path is None:
        return resources.files("superball.control").joinpath("data", default).read_text(), f"packaged {default}"
    p = Path(path)
    if not p.exists():
        raise UserError(f"configuration file {p} does not exist")
    return p.read_text(), str(p)


def load_configs(path: str | Path | None, robot: Tensegrity, default: str = DEFAULT_CONFIGS) -> dict[int, np.ndarray]:
    """Ring face -> retractions [m] from a search file (default: the packaged v1 data file ``default``:
    the stepwise configurations, or ``rolling_v1.json`` for :mod:`superball.control.rolling`)."""
    text, where = _config_text(path, default)
    try:
        d = json.loads(text)
        if d["robot"] != robot.name:
            raise UserError(f"{where}: configurations are for {d['robot']}, not {robot.name}")
        if list(d["motors"]) != [c.name for c in robot.motors]:
            raise UserError(f"{where}: field 'motors' {d['motors']} does not match {robot.name}'s motors")
        configs = {int(c["face"]): np.asarray(c["retraction"], float) for c in d["configurations"]}
    except (json.JSONDecodeError, KeyError, TypeError) as e:
        raise UserError(
            f"{where}: not a configuration file of superball stepwise/rolling --search ({type(e).__name__}: {e})"
        ) from None
    try:
        check_configs(robot, configs)
    except ValueError as e:
        raise UserError(f"{where}: field 'configurations': {e}") from None
    return configs


def load_timing(path: str | Path | None = None) -> dict:
    """The ``timing`` entry of a configuration file (default: the packaged v1 data)."""
    text, where = _config_text(path)
    try:
        t = json.loads(text).get("timing") or {}
    except (json.JSONDecodeError, AttributeError) as e:
        raise UserError(
            f"{where}: not a configuration file of superball stepwise/rolling --search ({type(e).__name__}: {e})"
        ) from None
    return {"move_time": float(t.get("move_time", 2.0)), "relax_time": float(t.get("relax_time", 1.0))}
