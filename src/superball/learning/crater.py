"""Crater escape (§6.3.1, Figs 6.7–6.8): two-stage Monte Carlo over sine-cluster policies, the
half-actuated comparison, and the same policy class searched by CMA-ES.

* Generation 0: ``gen0`` policies with every parameter uniform in its range (A in [0, 0.5] L0,
  f in [0.3, 5] Hz, phi in [-pi, pi], D in [-0.5, 0.5] L0) for each of the 8 clusters.
* Generation 1: around every successful generation-0 policy, ``perturbations`` policies whose
  every parameter is within +-``spread`` (0.5 %) of the original value, uniformly.
* Comparison: ``compare`` fresh random policies on the fully actuated robot and the same policies
  with half the actuators dead (locked at their nominal rest length: passive springs).
* CMA-ES (``cma``): the 32 parameters scaled to the unit cube, fitness = the largest distance
  reached, the same number of episodes as the two-stage search.

A policy succeeds when the centre of mass gets ``escape`` metres (horizontally) from its start
within ``duration`` seconds; a successful episode is stopped there. Every episode goes through the
executor (pool or Ray) and one checkpoint, so an interrupted study resumes where it stopped.
"""

from __future__ import annotations

import time
from dataclasses import asdict
from pathlib import Path
from typing import Any

import numpy as np

from superball.control.gaits import SineClusters, equilateral_clusters, save_policy
from superball.extras import require
from superball.io.figures import pyplot
from superball.io.runfolder import guard, write_json
from superball.learning.executor import EpisodeJob, Outcome, evaluate
from superball.learning.settings import CraterConfig
from superball.model import get_robot
from superball.physics.mjcf import Variant
from superball.physics.rollout import SimSpec
from superball.physics.terrain import Crater
from superball.thesis import CRATER


def crater_terrain(cfg: CraterConfig) -> Crater:
    """The crater heightfield of ``cfg``: 0.25 m cells (the surface is two cones and two planes, so a finer grid
    adds nothing but collision cost: 0.1 m cells ran 25 % slower with the same statistics)."""
    extent = max(30.0, cfg.escape + 5.0, cfg.radius + 5.0)
    return Crater(radius=cfg.radius, depth=cfg.depth, wall_angle=cfg.wall_angle, extent=extent, cell=0.25)


def perturb(x: np.ndarray, spread: float, n: int, rng: np.random.Generator) -> np.ndarray:
    """``n`` copies of physical parameters ``x`` with every value within +-``spread`` of itself, (n, len(x))."""
    x = np.asarray(x, float)
    return x * (1.0 + rng.uniform(-spread, spread, (n, len(x))))


def _jobs(prefix: str, robot, X: np.ndarray, seed: int, clusters) -> list[EpisodeJob]:
    return [EpisodeJob(f"{prefix}{i}", SineClusters.from_vector(robot, x, clusters), seed=seed + i)
            for i, x in enumerate(X)]  # fmt: skip


def _rates(outs: list[Outcome]) -> dict:
    n = len(outs)
    ok = sum(o.reached for o in outs)
    return {"episodes": n, "successes": ok, "success_rate": ok / n if n else None,
            "unstable": sum(o.error is not None for o in outs),
            "median_distance_m": float(np.median([o.max_distance for o in outs])) if n else None,
            "max_distance_m": float(max(o.max_distance for o in outs)) if n else None}  # fmt: skip


def run_study(cfg: CraterConfig, out: str | Path, workers: int | None = None, ray_address: str | None = None,
              progress: bool = True) -> dict:  # fmt: skip
    """Run the whole study into ``out`` (resumable) and return the summary (also ``summary.json``)."""
    out = guard(out, {"study": "crater", **asdict(cfg)}, "a crater study")
    robot = get_robot(cfg.robot)
    clusters = equilateral_clusters(robot)
    n_par = 4 * len(clusters)
    spec = SimSpec(robot, crater_terrain(cfg))
    ckpt = out / "episodes.jsonl"
    kw: dict[str, Any] = dict(stop_distance=cfg.escape, workers=workers, ray_address=ray_address, checkpoint=ckpt)
    label = (lambda s: s) if progress else (lambda s: None)
    rng = np.random.default_rng(cfg.seed)
    t0 = time.perf_counter()

    # generation 0 and 1: the two-stage Monte Carlo
    X0 = SineClusters.unit_to_physical(rng.random((cfg.gen0, n_par)))
    gen0, fail0 = evaluate(
        spec, _jobs("g0-", robot, X0, cfg.seed, clusters), cfg.duration, progress=label("gen 0"), **kw
    )
    winners = [i for i, o in enumerate(gen0) if o.reached]
    X1 = (
        np.vstack([perturb(X0[i], cfg.spread, cfg.perturbations, rng) for i in winners])
        if winners
        else np.zeros((0, n_par))
    )
    jobs1 = [EpisodeJob(f"g1-{i}-{j}", SineClusters.from_vector(robot, X1[k * cfg.perturbations + j], clusters),
                        seed=cfg.seed + i) for k, i in enumerate(winners) for j in range(cfg.perturbations)]  # fmt: skip
    gen1, fail1 = evaluate(spec, jobs1, cfg.duration, progress=label("gen 1"), **kw) if jobs1 else ([], [])
    t_mc = time.perf_counter() - t0

    # full vs half-actuated
    cmp_full: list[Outcome] = []
    cmp_half: list[Outcome] = []
    dead: list = []
    if cfg.compare:
        Xc = SineClusters.unit_to_physical(rng.random((cfg.compare, n_par)))
        names = [c.name for c in robot.motors]
        dead = sorted(rng.choice(names, int(round(cfg.dead_fraction * len(names))), replace=False).tolist())
        half = SimSpec(robot, crater_terrain(cfg), None, Variant(dead_motors={n: "passive" for n in dead}))
        cmp_full, _ = evaluate(
            spec, _jobs("cf-", robot, Xc, cfg.seed, clusters), cfg.duration, progress=label("compare, all"), **kw
        )
        cmp_half, _ = evaluate(
            half, _jobs("ch-", robot, Xc, cfg.seed, clusters), cfg.duration, progress=label("compare, half"), **kw
        )

    # CMA-ES with the same episode budget
    budget = len(gen0) + len(gen1) if cfg.cma_budget is None else cfg.cma_budget
    cma_outs: list[Outcome] = []
    cma_first, cma_best = None, (None, -1.0)
    if budget and cfg.cma_popsize:
        cma = require("cma", "learning")
        es = cma.CMAEvolutionStrategy(np.full(n_par, 0.5), 0.3, {"bounds": [0, 1], "popsize": cfg.cma_popsize,
                                                                 "seed": cfg.seed + 1, "verbose": -9})  # fmt: skip
        g = 0
        while len(cma_outs) < budget:
            U = np.asarray(es.ask())[: budget - len(cma_outs)]
            X = SineClusters.unit_to_physical(U)
            outs, _ = evaluate(spec, _jobs(f"cma-{g}-", robot, X, cfg.seed, clusters), cfg.duration,
                               progress=label(f"CMA-ES gen {g}") if g % 10 == 0 else None, **kw)  # fmt: skip
            for o, x in zip(outs, X):
                cma_outs.append(o)
                if o.reached and cma_first is None:
                    cma_first = len(cma_outs)
                if o.max_distance > cma_best[1]:
                    cma_best = (x, o.max_distance)
            if len(U) == cfg.cma_popsize and len(outs) == len(U):
                es.tell(list(U), [-o.max_distance for o in outs])
            g += 1
    wall = time.perf_counter() - t0

    best_mc = max(gen0 + gen1, key=lambda o: o.max_distance, default=None)
    if best_mc is not None:
        x_best = X0[int(best_mc.key[3:])] if best_mc.key.startswith("g0-") else X1[
            [j.key for j in jobs1].index(best_mc.key)]  # fmt: skip
        save_policy(out / "best_policy.json", SineClusters.from_vector(robot, x_best, clusters), robot.name,
                    max_distance_m=best_mc.max_distance, source="two-stage Monte Carlo")  # fmt: skip
    if cma_best[0] is not None:
        save_policy(out / "best_cma_policy.json", SineClusters.from_vector(robot, cma_best[0], clusters), robot.name,
                    max_distance_m=cma_best[1], source="CMA-ES")  # fmt: skip
    half_budget = cma_outs[: len(cma_outs) // 2]
    summary = {
        "robot": robot.name, "crater": {"radius_m": cfg.radius, "depth_m": cfg.depth, "wall_angle_deg": cfg.wall_angle},
        "escape_m": cfg.escape, "duration_s": cfg.duration,
        "gen0": _rates(gen0), "gen1": _rates(gen1), "gen0_winners": len(winners),
        "compare_full": _rates(cmp_full), "compare_half": _rates(cmp_half), "dead_actuators": dead,
        "cma": {**_rates(cma_outs), "first_success_episode": cma_first, "best_distance_m": cma_best[1],
                "second_half_success_rate": _rates(cma_outs[len(half_budget):])["success_rate"] if cma_outs else None},
        "two_stage": {**_rates(gen0 + gen1),
                      "first_success_episode": (winners[0] + 1) if winners else None},
        "failures": [f.error for f in fail0 + fail1],
        "wall_time_s": {"two_stage": round(t_mc, 1), "total": round(wall, 1)},
        "thesis": CRATER,
    }  # fmt: skip
    write_json((out / "summary.json"), summary, indent=1)
    plot_study(gen0, gen1, cmp_full, cmp_half, cma_outs, cfg, out / "crater.png")
    return summary


def plot_study(gen0, gen1, full, half, cma_outs, cfg: CraterConfig, path: Path) -> None:
    """Histograms of displacement per generation (Fig. 6.7), full vs half (Fig. 6.8), CMA-ES curve."""

    plt = pyplot()

    fig, ax = plt.subplots(2, 2, figsize=(11, 8))
    bins = np.linspace(0, cfg.escape, 26)
    for a, outs, title in ((ax[0, 0], gen0, "generation 0"), (ax[0, 1], gen1, "generation 1")):
        d = [o.max_distance for o in outs]
        a.hist(d, bins=bins, color="tab:blue")
        ok = sum(o.reached for o in outs)
        a.set_title(f"{title}: {ok}/{len(outs)} reached {cfg.escape:g} m")
        a.set_xlabel("largest displacement of the centre of mass [m]")
        a.set_ylabel("episodes")
    a = ax[1, 0]
    for outs, lab, c in ((full, "all actuators", "tab:green"), (half, "half dead", "tab:red")):
        if outs:
            a.hist([o.max_distance for o in outs], bins=bins, alpha=0.6, color=c,
                   label=f"{lab}: {sum(o.reached for o in outs)}/{len(outs)}")  # fmt: skip
    a.set_title("comparison (same random policies)")
    a.set_xlabel("largest displacement [m]")
    if full or half:
        a.legend()
    a = ax[1, 1]
    if cma_outs:
        best_so_far = np.array([o.max_distance for o in cma_outs])
        mc = np.array([o.max_distance for o in gen0 + gen1])
        a.plot(np.maximum.accumulate(best_so_far), label="CMA-ES, best so far")
        if len(mc):
            a.plot(np.maximum.accumulate(mc), label="two-stage MC, best so far")
        a.plot(best_so_far, ".", ms=2, alpha=0.3, color="tab:blue")
        a.axhline(cfg.escape, color="k", ls="--", lw=0.8)
        a.set_xlabel("episodes")
        a.set_ylabel("largest displacement [m]")
        a.legend()
        a.set_title("CMA-ES vs two-stage Monte Carlo")
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)
