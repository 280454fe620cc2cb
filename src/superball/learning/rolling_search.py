"""CMA-ES search of the face-triggered rolling configurations for speed under the robot's static safe limit."""

from __future__ import annotations

import math
import pickle
from dataclasses import asdict, replace
from pathlib import Path

import numpy as np

from superball.control.episode import run_controller
from superball.control.rolling import RollingController
from superball.control.safety import SafetyModel
from superball.control.stepwise import load_configs
from superball.errors import UserError
from superball.estimation.faces import default_classifier
from superball.extras import require
from superball.io.runfolder import atomic_write, write_json
from superball.learning.settings import RollingSearch
from superball.model.structure import Tensegrity
from superball.model.topology import require_ring
from superball.parallel import ProcessCache, worker_pool
from superball.physics.mujoco_sim import Simulator
from superball.settings import settings_of

_SIMS = ProcessCache("rolling-search simulators")


def evaluate_rolling(robot: Tensegrity, configs: dict, starts, duration: float, seed: int = 0,
                     exact_peak: bool = False, detect: str = "classifier") -> dict:  # fmt: skip
    """Run the rolling controller (bottom face from ``detect``) from each ring-face index in ``starts``
    for ``duration`` [s]; returns the speeds [m/min] per start, their mean, the peak tension [N]
    and any instability."""

    sim = _SIMS.get((robot,), lambda: Simulator(robot))
    clf = default_classifier(robot) if detect == "classifier" else None  # "state" needs no classifier
    ring = require_ring(robot, "the rolling search").faces
    speeds, peak, error = [], 0.0, None
    for i in starts:
        ctrl = RollingController(robot, configs, clf, seed=seed + int(i))
        r = run_controller(sim, ctrl, duration, reset={"face": int(ring[int(i) % len(ring)])}, exact_peak=exact_peak)
        speeds.append(0.0 if r.error else r.speed_m_per_min)
        peak, error = max(peak, r.peak_tension), error or r.error
    return {"speeds": speeds, "speed": float(np.mean(speeds)), "peak_tension": peak, "error": error}


def _as_configs(ring, x: np.ndarray, n: int) -> dict[int, np.ndarray]:
    return {int(f): x[k * n : (k + 1) * n] for k, f in enumerate(ring)}


def search_rolling(robot: Tensegrity, settings: RollingSearch | None = None, x0: dict | None = None,
                   workers: int | None = None, checkpoint: str | Path | None = None, progress: bool = True) -> dict:  # fmt: skip
    """CMA-ES over the ring-face configurations; returns the search record (``configurations`` as
    in the stepwise files, plus ``history`` per generation and the best mean speed [m/min]).

    ``x0``: start configurations (default: the packaged stepwise ones). ``checkpoint``: a file the
    CMA-ES state is pickled to after every generation; an existing one is resumed (same settings;
    only ``generations`` may grow). ``settings``: None = the defaults of :class:`RollingSearch`.
    ``workers``: processes evaluating candidates (default: all cores; 1 runs here).
    """
    import os

    cma = require("cma", "learning")
    from tqdm.auto import tqdm

    ring = list(require_ring(robot, "the rolling search").faces)
    # a command's config that extends RollingSearch: only the search's fields count
    settings = RollingSearch() if settings is None else settings_of(settings, RollingSearch)
    if settings.tension_limit is None:
        settings = replace(settings, tension_limit=robot.safe_limit)
    n = len(robot.motors)
    stroke = np.array([c.drive.stroke for c in robot.motors])
    safe = SafetyModel(robot, settings.tension_limit, statics="free")  # the gait's constraint: the thesis's check
    x0 = load_configs(None, robot) if x0 is None else x0
    start = np.concatenate([np.clip(np.asarray(x0[f], float), 0, stroke) for f in ring])
    ckpt = Path(checkpoint) if checkpoint is not None else None
    if ckpt is not None and ckpt.exists():
        state = pickle.loads(ckpt.read_bytes())
        same = {k: v for k, v in asdict(settings).items() if k != "generations"}
        if {k: v for k, v in state["settings"].items() if k != "generations"} != same or state["robot"] != robot.name:
            raise UserError(f"{ckpt}: a search with other settings or robot ({state['robot']}, {state['settings']}); "
                             "only --generations may change on resume; delete it or use another run folder")  # fmt: skip
        es, best, history, start_speed = state["es"], state["best"], state["history"], state["start_speed"]
    else:
        es = cma.CMAEvolutionStrategy(start, settings.sigma0, {
            "bounds": [np.tile(np.zeros(n), len(ring)), np.tile(stroke, len(ring))], "popsize": settings.popsize,
            "seed": settings.seed, "verbose": -9, "maxiter": settings.generations})  # fmt: skip
        best, history = {"cost": math.inf, "x": start, "speeds": None}, []
        if safe.max_tension(start.reshape(len(ring), n))[0].max() < settings.tension_limit:  # the start itself
            r = evaluate_rolling(robot, _as_configs(ring, start, n), settings.starts, settings.search_duration, settings.seed,
                                 detect=settings.detect)  # fmt: skip
            best = {"cost": -r["speed"], "x": start, "speeds": r["speeds"], "peak_tension": r["peak_tension"]}
        start_speed = -best["cost"] if best["speeds"] is not None else None
    workers = workers or os.cpu_count() or 1
    pool = worker_pool(workers, __name__) if workers > 1 else None
    bar = tqdm(
        total=settings.generations, initial=len(history), desc="rolling search", unit="gen", disable=not progress
    )
    try:
        while len(history) < settings.generations:
            xs = [np.clip(x, 0, np.tile(stroke, len(ring))) for x in es.ask()]
            T = safe.max_tension(np.concatenate([x.reshape(len(ring), n) for x in xs]))[0].reshape(len(xs), -1)
            over = np.maximum(T.max(axis=1) - settings.tension_limit, 0.0)
            costs = [100.0 + float(o) / 10 for o in over]
            todo = [i for i in range(len(xs)) if over[i] == 0]
            args = [(robot, _as_configs(ring, xs[i], n), settings.starts, settings.search_duration, settings.seed, False,
                     settings.detect) for i in todo]  # fmt: skip
            res = (
                list(pool.map(evaluate_rolling, *zip(*args))) if pool and args else [evaluate_rolling(*a) for a in args]
            )
            for i, r in zip(todo, res):
                costs[i] = -r["speed"]
                if costs[i] < best["cost"]:
                    best = {"cost": costs[i], "x": xs[i], "speeds": r["speeds"], "peak_tension": r["peak_tension"]}
            es.tell(xs, costs)
            ok = [-c for c in costs if c < 50]
            history.append({"generation": len(history), "best_m_per_min": -best["cost"],
                            "generation_best_m_per_min": max(ok) if ok else None,
                            "generation_median_m_per_min": float(np.median(ok)) if ok else None,
                            "statically_unsafe": int(np.sum(over > 0))})  # fmt: skip
            if ckpt is not None:
                state = pickle.dumps({"settings": asdict(settings), "robot": robot.name, "es": es, "best": best,
                                      "history": history, "start_speed": start_speed})  # fmt: skip
                atomic_write(ckpt, lambda tmp: tmp.write_bytes(state))  # noqa: B023 - called at once
            bar.update(1)
            bar.set_postfix(best=f"{-best['cost']:.1f} m/min")
    finally:
        bar.close()
        if pool:
            pool.shutdown(cancel_futures=True)
    configs = _as_configs(ring, np.asarray(best["x"]), n)
    T = safe.max_tension(np.array(list(configs.values())))[0]
    return {"robot": robot.name, "motors": [c.name for c in robot.motors], "settings": asdict(settings),
            "configurations": [{"face": f, "retraction": u.tolist(), "static_tension_N": float(t)}
                               for (f, u), t in zip(configs.items(), T)],
            "start_m_per_min": start_speed, "best_m_per_min": -best["cost"], "best_speeds_m_per_min": best["speeds"],
            "history": history}  # fmt: skip


def save_search(result: dict, path: str | Path) -> Path:
    """Write a search record as JSON (loadable by :func:`load_rolling`)."""
    path = Path(path)
    write_json(path, result, indent=1)
    return path
