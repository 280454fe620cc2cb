"""Probe (issue 32, the crater gap): why so few random sine-cluster policies get SUPERball v2 out of a crater
(thesis §6.3.1: 110 of 1000 reach 25 m), one hypothesis per arm, the same seeded random policies where the arms
allow it, 60 s episodes:

- ``ours``: the study's policy class, frequencies 0.3-5 Hz commanded at 10 Hz;
- ``100 Hz commands``: frequencies 0.3-20 Hz commanded every 10 ms, as the 2017 release allowed (the physics
  steps at v2's stable 5 ms in every arm);
- ``fast motors``: ours with the motors' cable speed x2;
- ``flat ground``: ours without the crater (how far the class moves at all).

For each arm: the share reaching 25 m (and its 95 % Wilson interval), the share leaving the 5 m crater, the
median and largest distance.

    python benchmarks/probes/crater_hypotheses.py [N]        # N random policies per arm (default 200)
"""

from __future__ import annotations

import sys

import numpy as np

from superball.control.gaits import SineClusters, equilateral_clusters
from superball.experiments.reproduce_items import wilson
from superball.learning.crater import crater_terrain
from superball.learning.executor import EpisodeJob, evaluate
from superball.learning.settings import CraterConfig
from superball.model import get_robot
from superball.physics.mjcf import Variant
from superball.physics.rollout import SimSpec
from superball.physics.terrain import Flat

ESCAPE, RIM = 25.0, 5.0


def policies(robot, n: int, f_hi: float, seed: int) -> list[SineClusters]:
    clusters = equilateral_clusters(robot)
    rng = np.random.default_rng(seed)
    lo = np.array([0.0, 0.3, -np.pi, -0.5] * len(clusters))
    hi = np.array([0.5, f_hi, np.pi, 0.5] * len(clusters))
    return [SineClusters.from_vector(robot, lo + rng.uniform(size=len(lo)) * (hi - lo), clusters) for _ in range(n)]


def main() -> None:
    n = int(sys.argv[1]) if len(sys.argv) > 1 else 200
    cfg = CraterConfig()
    robot = get_robot(cfg.robot)
    crater = crater_terrain(cfg)
    arms = {
        "ours (0.3-5 Hz at 10 Hz)": (SimSpec(robot, crater), 5.0),
        "100 Hz commands (0.3-20 Hz at 100 Hz)": (SimSpec(robot, crater, None, Variant(), control_dt=0.01), 20.0),
        "fast motors (x2 cable speed)": (SimSpec(robot, crater, None, Variant(motor_speed=2.0)), 5.0),
        "flat ground (no crater)": (SimSpec(robot, Flat()), 5.0),
    }
    print(f"{robot.name}, crater rim {cfg.radius:g} m, depth {cfg.depth:g} m, walls {cfg.wall_angle:g} deg; "
          f"{n} random policies per arm, {cfg.duration:g} s")  # fmt: skip
    for name, (spec, f_hi) in arms.items():
        jobs = [EpisodeJob(f"p{i}", p, seed=i) for i, p in enumerate(policies(robot, n, f_hi, 0))]
        outs, fails = evaluate(spec, jobs, cfg.duration, stop_distance=ESCAPE, progress=None)
        d = np.array([o.distance for o in outs])
        best = np.array([o.max_distance for o in outs])
        k = int((best >= ESCAPE).sum())
        lo, hi = wilson(k, len(outs))
        print(f"  {name}: 25 m {k}/{len(outs)} ({k / len(outs):.1%}, 95 % {lo:.1%}-{hi:.1%}); leave the crater "
              f"(>= {RIM:g} m) {(best >= RIM).mean():.1%}; distance median {np.median(d):.1f} m, max "
              f"{best.max():.1f} m; {len(fails)} failed", flush=True)  # fmt: skip


if __name__ == "__main__":
    main()
