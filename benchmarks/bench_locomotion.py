"""Locomotion benchmarks (`make bench`): crater-episode throughput and co-evolution time to 30 m.

Prints a table and writes benchmarks/results/bench_locomotion.json. Medians of repeated runs on a
shared, noisy machine: compare ratios, not single numbers.

Targets (issue #5): the two-stage crater study (~2100 episodes x 60 s) in <= 4 min on 2 cores,
extrapolated here from the measured episode rate of generation-0 (random) policies, which run
the whole 60 s unless they escape; co-evolution reaching 30 m in <= 15 min on 2 cores.
"""

from __future__ import annotations

import argparse
import statistics
import tempfile
import time

import numpy as np

from report import machine, report
from superball.control.gaits import SineClusters, equilateral_clusters
from superball.learning.coevolution import CoevoConfig, run
from superball.learning.crater import CraterConfig, crater_terrain
from superball.learning.executor import EpisodeJob, evaluate
from superball.model import get_robot
from superball.physics.rollout import SimSpec


def crater_rate(episodes: int, workers: int, repeats: int) -> dict:
    cfg = CraterConfig()
    robot = get_robot(cfg.robot)
    clusters = equilateral_clusters(robot)
    spec = SimSpec(robot, crater_terrain(cfg))
    rates = []
    for r in range(repeats):
        rng = np.random.default_rng(100 + r)
        X = SineClusters.unit_to_physical(rng.random((episodes, 32)))
        jobs = [EpisodeJob(f"{i}", SineClusters.from_vector(robot, x, clusters), seed=i) for i, x in enumerate(X)]
        t0 = time.perf_counter()
        evaluate(spec, jobs, cfg.duration, stop_distance=cfg.escape, workers=workers, progress="crater episodes")
        rates.append(episodes / (time.perf_counter() - t0))
    med = statistics.median(rates)
    return {"episodes": episodes, "workers": workers, "episodes_per_s_median": med, "all": rates,
            "real_time_factor": med * cfg.duration, "two_stage_2100_s": 2100 / med}  # fmt: skip


def coevo_time(workers: int, limit_generations: int) -> dict:
    with tempfile.TemporaryDirectory() as tmp:
        t0 = time.perf_counter()
        s = run(CoevoConfig(generations=limit_generations), tmp, workers=workers, stop_at=30.0)
        wall = time.perf_counter() - t0
    return {"reached_30m": s["reached_30m"], "best_m": s["best_distance_m"], "generations": s["generations_run"],
            "wall_s": wall}  # fmt: skip


def main() -> None:
    p = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("--episodes", type=int, default=60, help="crater episodes per repeat (default: 60)")
    p.add_argument("--workers", type=int, default=2, help="worker processes (default: 2)")
    p.add_argument("--repeats", type=int, default=3, help="repeats of the crater measurement (default: 3)")
    p.add_argument("--generations", type=int, default=200, help="co-evolution generation cap (default: 200)")
    p.add_argument("--out", default="benchmarks/results/bench_locomotion.json", help="JSON output path")
    a = p.parse_args()
    results = {"machine": machine()}
    results["crater"] = cr = crater_rate(a.episodes, a.workers, a.repeats)
    results["coevolution"] = co = coevo_time(a.workers, a.generations)
    r30 = co["reached_30m"]
    rows = [
        (f"crater episodes (60 s, v2, random sine policies), {cr['workers']} workers",
         f"{cr['episodes_per_s_median']:.2f} episodes/s (median of {len(cr['all'])}), {cr['real_time_factor']:.0f}x "
         f"real time; 2100 episodes -> {cr['two_stage_2100_s']:.0f} s", "<= 240 s"),
        (f"co-evolution to 30 m, {a.workers} workers",
         (f"generation {r30['generation']}, {r30['wall_s']:.0f} s" if r30 else
          f"not reached in {co['generations']} generations ({co['wall_s']:.0f} s), best {co['best_m']:.1f} m"),
         "<= 900 s"),
    ]  # fmt: skip
    report(rows, results, a.out)


if __name__ == "__main__":
    main()
