"""The hand-tuned stepwise controller of §6.2 (Fig. 6.5), its configuration search and steering (§6.1.2).

The controller is a timed state machine: **detect and move** (classify the bottom face from the
end-cap accelerometers, command that face's motor configuration for ``move_time``), then
**relax** (all motors back to nominal for ``relax_time``), then detect again. Faces without a
configuration (an isosceles face after a short roll, a flank face) get the relax command, so the
robot waits and the next detection decides.

The thesis found the six configurations by hand on the robot. We find them by a documented
search in simulation (:func:`search_configuration`): CMA-ES over the motor retractions of v1,
bounded by its 0.4 m stroke, minimising the time until the robot lies on the next ring face,
with any step whose exact peak cable tension reaches 250 N (or that ends on another face)
rejected by a penalty. The configurations are stored as JSON data
(``superball/control/data/stepwise_v1.json``) with the search settings and results.

Steering (§6.1.2): all three motors of one flank face are retracted by the same amount during
the whole roll, which biases the roll towards that side.
"""

from __future__ import annotations

import json
import math
from dataclasses import dataclass, field
from importlib import resources
from pathlib import Path

import cma
import numpy as np

from superball.errors import UserError
from superball.estimation.faces import FaceClassifier, ImuNoise
from superball.model.structure import Tensegrity
from superball.model.topology import cable_node_pairs
from superball.physics.mujoco_sim import SimulationUnstable, Simulator

DEFAULT_CONFIGS = "stepwise_v1.json"


def flank_motors(robot: Tensegrity) -> dict[int, list[int]]:
    """Flank face -> motor indices of its three sides (v1: both flank faces are fully actuated)."""
    flank = robot.meta.get("flank")
    if not flank:
        raise UserError(f"{robot.name} has no flank faces (needs the v1 actuation pattern metadata)")
    from superball.model.topology import faces

    fcs = faces(robot)
    pairs = cable_node_pairs(robot)
    motor_of = {robot.cables.index(c): k for k, c in enumerate(robot.motors)}
    out = {}
    for f in flank:
        a, b, c = fcs[f].nodes
        sides = [pairs[tuple(sorted(e))] for e in ((a, b), (b, c), (a, c))]
        out[int(f)] = sorted(motor_of[s] for s in sides if s in motor_of)
    return out


def steering_sides(sim: Simulator, face: int, heading=(1.0, 0.0)) -> dict[str, int]:
    """Which flank face is on the left and right of ``heading`` (x, y) when resting on ``face``
    (the simulator's reset placement of that face)."""
    h = np.asarray(heading, float)[:2]
    h = h / np.linalg.norm(h)
    rot = sim.face_rotation(face, sim._heading_yaw(face))
    p = (sim.robot.node_positions - sim.robot.node_positions.mean(axis=0)) @ rot.T
    side = {}
    for f in flank_motors(sim.robot):
        c = p[list(sim.faces[f].nodes)].mean(axis=0)[:2]
        side[f] = float(h[0] * c[1] - h[1] * c[0])  # > 0: left of the heading
    return {"left": max(side, key=side.get), "right": min(side, key=side.get)}


def check_configs(robot: Tensegrity, configs: dict) -> None:
    """Raise ValueError unless every face configuration is ``n_motors`` retractions in [0, stroke] [m]."""
    stroke = np.array([c.motor.stroke for c in robot.motors])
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
        self._nominal = np.array([self.robot.cable_rest_length(c) for c in self.robot.motors])
        check_configs(self.robot, self.configs)
        self._steer = np.zeros(len(self._nominal))
        if self.steer:
            if self.steer_face is None:
                raise UserError("steer needs steer_face (a flank face index)")
            idx = flank_motors(self.robot)[int(self.steer_face)]
            self._steer[idx] = self.steer
        self.reset()

    def reset(self) -> None:
        """Back to the start: detect at the next call; clears the log and reseeds the noise."""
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


# ---- configuration search ---------------------------------------------------------------------------
@dataclass(frozen=True)
class SearchSettings:
    """CMA-ES search of one configuration (all SI).

    Attributes:
        tension_limit: exact peak cable tension that rejects a step [N] (v1 safe limit 250 N).
        hold: the configuration is held at most this long [s] (released when the robot tips).
        settle: time after release that the robot must lie on the next ring face [s].
        popsize / iterations / sigma0: CMA-ES settings (sigma0 [m]); seed: CMA-ES seed.
        effort_weight: cost per metre of total retraction [s/m] (prefers small motions).
    """

    tension_limit: float = 250.0
    hold: float = 4.0
    settle: float = 2.0
    popsize: int = 10
    iterations: int = 12
    sigma0: float = 0.1
    seed: int = 1
    effort_weight: float = 0.5


def try_configuration(sim: Simulator, face: int, target: int, u: np.ndarray, settings: SearchSettings) -> dict:
    """Start at rest on ``face``, hold retractions ``u`` [m] until the robot tips onto ``target`` (or
    ``hold`` s), release, settle; return tip time [s], peak tension [N], final face, progress [m]."""
    sim.reset(face=face)
    c0 = sim.com()
    goal = sim.state().node_pos[list(sim.faces[target].nodes)].mean(axis=0)
    heading = (goal - c0)[:2] / max(np.linalg.norm((goal - c0)[:2]), 1e-9)
    cmd = sim.nominal_rest - np.asarray(u, float)
    peak, tip = 0.0, None
    n_hold, n_settle = int(round(settings.hold / sim.control_dt)), int(round(settings.settle / sim.control_dt))
    try:
        for _ in range(n_hold):
            peak = max(peak, sim.advance_peak(cmd))
            if sim.current_bottom_face() == target:
                tip = sim.time
                break
        for _ in range(n_settle):
            peak = max(peak, sim.advance_peak(sim.nominal_rest))
            if tip is None and sim.current_bottom_face() == target:
                tip = sim.time
    except SimulationUnstable as e:
        return {"tip_time": None, "peak_tension": math.inf, "final_face": -1, "progress": 0.0, "error": str(e)}
    return {"tip_time": tip, "peak_tension": peak, "final_face": sim.current_bottom_face(),
            "progress": float((sim.com() - c0)[:2] @ heading)}  # fmt: skip


def _cost(r: dict, u: np.ndarray, target: int, s: SearchSettings) -> float:
    if r["peak_tension"] >= s.tension_limit:
        return 100.0 + min(r["peak_tension"] - s.tension_limit, 1e4) / 10
    if r["final_face"] != target or r["tip_time"] is None:
        return 50.0 - r["progress"]
    return r["tip_time"] + s.effort_weight * float(np.sum(u))


def search_configuration(sim: Simulator, face: int, target: int, x0: np.ndarray,
                         settings: SearchSettings = SearchSettings()) -> dict:  # fmt: skip
    """CMA-ES (``cma``) over the motor retractions in [0, stroke] that tip ``face`` onto ``target``."""
    stroke = np.array([c.motor.stroke for c in sim.robot.motors])
    es = cma.CMAEvolutionStrategy(
        np.clip(x0, 0, stroke), settings.sigma0,
        {"bounds": [np.zeros_like(stroke), stroke], "popsize": settings.popsize, "seed": settings.seed,
         "verbose": -9, "maxiter": settings.iterations},
    )  # fmt: skip
    best = (math.inf, None, None)
    evals = 0
    r0 = try_configuration(sim, face, target, x0, settings)
    best = (_cost(r0, x0, target, settings), np.asarray(x0, float), r0)
    evals += 1
    while not es.stop():
        xs = es.ask()
        costs = []
        for x in xs:
            r = try_configuration(sim, face, target, x, settings)
            c = _cost(r, x, target, settings)
            costs.append(c)
            evals += 1
            if c < best[0]:
                best = (c, np.asarray(x, float), r)
        es.tell(xs, costs)
    cost, u, r = best
    return {"face": face, "target": target, "retraction": np.round(u, 4).tolist(), "cost": cost,
            "tip_time": r["tip_time"], "peak_tension": r["peak_tension"], "evaluations": evals,
            "success": bool(r["final_face"] == target and r["peak_tension"] < settings.tension_limit)}  # fmt: skip


def search_all(robot: Tensegrity, settings: SearchSettings = SearchSettings(), progress: bool = True) -> dict:
    """Search one configuration per ring face; starts from the ring cable retracted to 0.35 m."""
    from tqdm.auto import tqdm

    ring, ring_cable = robot.meta["ring"], robot.meta["ring_cable"]
    sim = Simulator(robot)
    names = list(sim.motor_names)
    out = []
    for i in tqdm(range(len(ring)), desc="stepwise search", unit="face", disable=not progress):
        x0 = np.zeros(sim.n_motors)
        x0[names.index(ring_cable[i])] = min(0.35, robot.motors[names.index(ring_cable[i])].motor.stroke)
        out.append(search_configuration(sim, int(ring[i]), int(ring[(i + 1) % len(ring)]), x0, settings))
    return {"robot": robot.name, "motors": names, "settings": settings.__dict__, "configurations": out}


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


def run_controller(sim: Simulator, controller, duration: float, reset: dict | None = None,
                   exact_peak: bool = True) -> dict:  # fmt: skip
    """Run a closed-loop controller ``controller(t, state)`` for ``duration`` [s] from ``sim.reset(**reset)``.

    Returns distance [m] and speed [m/min] of the centre of mass in the ground plane, the
    path (n, 3) [m], the exact peak cable tension [N], the faces visited and any instability.
    """
    if hasattr(controller, "reset"):
        controller.reset()
    state = sim.reset(**(reset or {}))
    path, faces, peak, error = [state.com], [state.bottom_face], 0.0, None
    try:
        for _ in range(int(round(duration / sim.control_dt))):
            targets = controller(sim.time, state)
            if exact_peak:
                peak = max(peak, sim.advance_peak(targets))
            else:
                sim.advance(targets)
            state = sim.state()
            peak = max(peak, float(state.cable_tension.max()))
            path.append(state.com)
            if state.bottom_face != faces[-1]:
                faces.append(state.bottom_face)
    except SimulationUnstable as e:
        error = str(e)
    path = np.array(path)
    dist = float(np.linalg.norm(path[-1, :2] - path[0, :2]))
    t = (len(path) - 1) * sim.control_dt
    return {"distance": dist, "speed_m_per_min": dist / t * 60 if t else 0.0, "path": path, "peak_tension": peak,
            "faces": faces, "error": error, "duration": t}  # fmt: skip


def choose_timing(robot: Tensegrity, configs: dict, classifier: FaceClassifier, move_times=(2.0, 2.25, 2.5),
                  relax_times=(0.5, 1.0, 1.5), duration: float = 60.0, tension_limit: float = 250.0,
                  progress: bool = True) -> dict:  # fmt: skip
    """Grid over the state durations: the fastest 60 s run on flat ground whose exact peak cable
    tension stays below ``tension_limit``; returns the chosen timing and every grid result."""
    from tqdm.auto import tqdm

    sim = Simulator(robot)
    grid = []
    cells = [(m, r) for m in move_times for r in relax_times]
    for m, r in tqdm(cells, desc="timing grid", unit="run", disable=not progress):
        res = run_controller(sim, StepwiseController(robot, configs, classifier, m, r), duration)
        grid.append({"move_time": m, "relax_time": r, "speed_m_per_min": res["speed_m_per_min"],
                     "peak_tension": res["peak_tension"], "ok": res["error"] is None and res["peak_tension"] < tension_limit})  # fmt: skip
    ok = [g for g in grid if g["ok"]]
    best = max(ok or grid, key=lambda g: g["speed_m_per_min"])
    return {"move_time": best["move_time"], "relax_time": best["relax_time"], "within_limit": bool(ok), "grid": grid}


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
