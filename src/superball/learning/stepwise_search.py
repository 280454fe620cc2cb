"""Search of the stepwise configurations and timing (§6.2): CMA-ES per ring face, then a timing grid.

The thesis found the six configurations by hand on the robot. We find them by a documented search in
simulation (:func:`search_configuration`): CMA-ES over the motor retractions of v1, bounded by its
0.4 m stroke, minimising the time until the robot lies on the next ring face, with any step whose
exact peak cable tension reaches 250 N (or that ends on another face) rejected by a penalty.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, replace

import numpy as np

from superball.control.episode import run_controller
from superball.control.stepwise import StepwiseController
from superball.estimation.faces import FaceClassifier
from superball.extras import require
from superball.model.structure import Tensegrity
from superball.model.topology import require_ring
from superball.physics.mujoco_sim import SimulationUnstable, Simulator


@dataclass(frozen=True)
class SearchSettings:
    """CMA-ES search of one configuration (all SI).

    Attributes:
        tension_limit: exact peak cable tension that rejects a step [N]; None: the robot's
            :attr:`~superball.model.structure.Tensegrity.safe_limit` (v1 250 N, v2 1500 N).
        hold: the configuration is held at most this long [s] (released when the robot tips).
        settle: time after release that the robot must lie on the next ring face [s].
        popsize / iterations / sigma0: CMA-ES settings (sigma0 [m]); seed: CMA-ES seed.
        effort_weight: cost per metre of total retraction [s/m] (prefers small motions).
    """

    tension_limit: float | None = None
    hold: float = 4.0
    settle: float = 2.0
    popsize: int = 10
    iterations: int = 12
    sigma0: float = 0.1
    seed: int = 1
    effort_weight: float = 0.5

    def for_robot(self, robot: Tensegrity) -> SearchSettings:
        """These settings with ``tension_limit`` resolved to ``robot``'s safe limit when it is None."""
        return self if self.tension_limit is not None else replace(self, tension_limit=robot.safe_limit)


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
    settings = settings.for_robot(sim.robot)
    """CMA-ES (``cma``) over the motor retractions in [0, stroke] that tip ``face`` onto ``target``."""
    cma = require("cma", "learning")
    stroke = np.array([c.drive.stroke for c in sim.robot.motors])
    es = cma.CMAEvolutionStrategy(
        np.clip(x0, 0, stroke), settings.sigma0,
        {"bounds": [np.zeros_like(stroke), stroke], "popsize": settings.popsize, "seed": settings.seed,
         "verbose": -9, "maxiter": settings.iterations},
    )  # fmt: skip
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

    settings = settings.for_robot(robot)
    pattern = require_ring(robot, "the stepwise search")
    ring, ring_cable = pattern.faces, pattern.cables
    sim = Simulator(robot)
    names = list(sim.motor_names)
    out = []
    for i in tqdm(range(len(ring)), desc="stepwise search", unit="face", disable=not progress):
        x0 = np.zeros(sim.n_motors)
        x0[names.index(ring_cable[i])] = min(0.35, robot.motors[names.index(ring_cable[i])].drive.stroke)
        out.append(search_configuration(sim, int(ring[i]), int(ring[(i + 1) % len(ring)]), x0, settings))
    return {"robot": robot.name, "motors": names, "settings": settings.__dict__, "configurations": out}


def choose_timing(robot: Tensegrity, configs: dict, classifier: FaceClassifier, move_times=(2.0, 2.25, 2.5),
                  relax_times=(0.5, 1.0, 1.5), duration: float = 60.0, tension_limit: float | None = None,
                  progress: bool = True) -> dict:  # fmt: skip
    """Grid over the state durations: the fastest 60 s run on flat ground whose exact peak cable
    tension stays below ``tension_limit`` [N] (None: the robot's safe limit); returns the chosen timing and
    every grid result."""
    from tqdm.auto import tqdm

    limit = robot.safe_limit if tension_limit is None else tension_limit
    sim = Simulator(robot)
    grid = []
    cells = [(m, r) for m in move_times for r in relax_times]
    for m, r in tqdm(cells, desc="timing grid", unit="run", disable=not progress):
        res = run_controller(sim, StepwiseController(robot, configs, classifier, m, r), duration)
        grid.append({"move_time": m, "relax_time": r, "speed_m_per_min": res.speed_m_per_min,
                     "peak_tension": res.peak_tension, "ok": res.error is None and res.peak_tension < limit})  # fmt: skip
    ok = [g for g in grid if g["ok"]]
    best = max(ok or grid, key=lambda g: g["speed_m_per_min"])
    return {"move_time": best["move_time"], "relax_time": best["relax_time"], "within_limit": bool(ok), "grid": grid}
