"""Simulator benchmarks (`make bench`): speed of v1 with all 12 motors moving, and batch wall time.

Prints a table and writes benchmarks/results/bench_sim.json. Medians of repeated runs; the
machine is shared and noisy, so compare ratios, not single numbers.

Targets (issue #2): >= 250x real time on one core at the default step; 1000 x 60 s open-loop
episodes in <= 4 min on 2 cores. Reference: NTRT (Bullet) ran SUPERball at ~40x real time at 1 ms.
"""

from __future__ import annotations

import argparse
import statistics
import time

import numpy as np

from report import machine, report
from superball.control.base import open_loop_targets
from superball.control.flop import FlopSequence, SineWaves
from superball.model import builtin
from superball.physics.mjcf import World
from superball.physics.mujoco_sim import Simulator
from superball.physics.rollout import Episode, SimSpec, rollout
from superball.physics.terrain import Flat, Rocky


def speed(terrain, duration: float, repeats: int, full_state: bool, world: World | None = None) -> dict:
    """Real-time factor of one simulator on one core, median of ``repeats`` runs."""
    robot = builtin("superball-v1")
    sim = Simulator(robot, terrain, world)
    ctl = SineWaves(robot)
    targets = open_loop_targets(ctl, sim.control_dt, duration)
    rtf = []
    for _ in range(repeats):
        sim.reset()
        t0 = time.perf_counter()
        for tg in targets:
            if full_state:
                sim.step(tg)
            else:
                sim.advance(tg)
        rtf.append(duration / (time.perf_counter() - t0))
    med = statistics.median(rtf)
    return {"rtf_median": med, "rtf_min": min(rtf), "rtf_max": max(rtf),
            "physics_steps_per_s": med / sim.world.physics_dt}  # fmt: skip


def batch(episodes: int, duration: float, workers: int) -> dict:
    robot = builtin("superball-v1")
    spec = SimSpec(robot)
    rng = np.random.default_rng(0)
    assert robot.ring is not None, "v1 rolls along its ring"
    ring = robot.ring.faces
    eps = []
    for i in range(episodes):
        k = int(rng.integers(6))
        ctl = FlopSequence(robot, amount=float(rng.uniform(0.25, 0.4)), start=k)
        eps.append(Episode(open_loop_targets(ctl, 0.1, duration), {"seed": i, "face": ring[k], "yaw": "random"}))
    t0 = time.perf_counter()
    res = rollout(spec, eps, workers=workers, progress=True)
    wall = time.perf_counter() - t0
    dist = [r.distance for r in res]
    return {"episodes": episodes, "duration_s": duration, "workers": workers, "wall_s": wall,
            "episode_rtf_per_core": episodes * duration / wall / workers,
            "unstable": sum(r.error is not None for r in res), "mean_distance_m": float(np.mean(dist))}  # fmt: skip


def main() -> None:
    p = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("--episodes", type=int, default=1000, help="episodes in the batch benchmark (default: 1000)")
    p.add_argument("--duration", type=float, default=60.0, help="simulated seconds per episode (default: 60)")
    p.add_argument("--workers", type=int, default=2, help="worker processes for the batch (default: 2)")
    p.add_argument("--repeats", type=int, default=5, help="repeats of each speed run (default: 5)")
    p.add_argument("--out", default="benchmarks/results/bench_sim.json", help="JSON output path")
    a = p.parse_args()
    rows, results = [], {"machine": machine(),
                         "physics_dt_s": World().physics_dt, "integrator": World().integrator}  # fmt: skip
    rocky = Rocky(roughness=0.05, feature_size=0.5, seed=0)
    cases = (
        ("flat", Flat(), None),
        ("rocky", rocky, None),
        ("rocky, caps-only contact", rocky, World(rod_terrain_contact=False)),
    )
    for name, terrain, world in cases:
        for full in (True, False):
            r = speed(terrain, 60.0, a.repeats, full, world)
            key = f"{name}_{'step_with_state' if full else 'rollout_path'}"
            results[key] = r
            rows.append((f"v1, 12 motors moving, {name}, {'step()+state' if full else 'advance() (rollouts)'}",
                         f"{r['rtf_median']:.0f}x RT (min {r['rtf_min']:.0f}, max {r['rtf_max']:.0f}); "
                         f"{r['physics_steps_per_s']:.0f} physics steps/s", ">= 250x"))  # fmt: skip
    b = batch(a.episodes, a.duration, a.workers)
    results["batch"] = b
    rows.append((f"{b['episodes']} x {b['duration_s']:.0f} s open-loop, {b['workers']} workers",
                 f"{b['wall_s']:.1f} s wall ({b['wall_s'] / 60:.2f} min), {b['unstable']} unstable", "<= 240 s"))  # fmt: skip
    report(rows, results, a.out, "reference: NTRT (Bullet) ~40x real time at 1 ms on one core")


if __name__ == "__main__":
    main()
