"""`rl train`'s whole loop against raw batch stepping (`make bench`), in one process.

PPO (the default settings: 16 robots, full observation, 10 % input noise, 2048 steps per rollout, 10 epochs of
256-sample minibatches), without in-run evaluations. A run's fixed costs (building the model and the env, the
files at its end) are taken out by timing two run lengths: the learning rate is the difference of their steps
over the difference of their wall times. Raw: the same 16 robots stepped by `mujoco.batch` with random actions
and nothing else (`bench_rl_env.raw_rate`), on the same threads. Both with torch on `rl.TORCH_THREADS` (the
default, 1) and on all cores. Repeats alternate; medians.

Target (issue 28): `rl train` >= 0.5 of raw batch stepping at the same thread count.
"""

from __future__ import annotations

import argparse
import os
import statistics
import tempfile
import time

import numpy as np

from bench_rl_env import raw_rate
from report import machine, report
from superball.envs import SuperballRollVecEnv
from superball.learning import rl
from superball.learning.settings import RLSettings


def train_wall(steps: int, envs: int, torch_threads: int) -> float:
    """Wall time [s] of a fresh `rl train` run of ``steps`` environment steps."""
    rl.TORCH_THREADS = torch_threads
    with tempfile.TemporaryDirectory() as out:
        t0 = time.perf_counter()
        rl.Trainer(RLSettings(steps=steps, envs=envs, eval_every=0, checkpoint_every=10**9), out).run(progress=False)
        return time.perf_counter() - t0


def main() -> None:
    p = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("--envs", type=int, default=16, help="robots stepped together (default: 16)")
    p.add_argument("--steps", type=int, default=24576, help="environment steps of the long run (default: 24576)")
    p.add_argument("--repeats", type=int, default=3, help="alternated repeats (default: 3)")
    p.add_argument("--out", default="benchmarks/results/bench_rl_train.json", help="JSON output path")
    a = p.parse_args()
    cores = len(os.sched_getaffinity(0)) if hasattr(os, "sched_getaffinity") else (os.cpu_count() or 1)
    short = 2048  # one PPO rollout of the default 16 robots
    default = rl.TORCH_THREADS
    env = SuperballRollVecEnv(a.envs, nthread=cores)
    actions = np.random.default_rng(0).uniform(-1, 1, (a.steps // a.envs, *env.action_space.shape)).astype(np.float32)
    counts = sorted({default, cores})

    def name(threads: int) -> str:
        return f"train, torch {threads} thread" + ("s" if threads > 1 else "")

    rates: dict[str, list[float]] = {"raw": [], **{name(t): [] for t in counts}}
    for _ in range(a.repeats):
        rates["raw"].append(raw_rate(env, actions, cores))
        for threads in counts:
            long_wall, short_wall = train_wall(a.steps, a.envs, threads), train_wall(short, a.envs, threads)
            rates[name(threads)].append((a.steps - short) / (long_wall - short_wall))
    rl.TORCH_THREADS = default
    med = {k: statistics.median(v) for k, v in rates.items() if v}
    raw = med["raw"]
    results = {"machine": machine(), "threads": cores, "envs": a.envs, "steps": a.steps, "env_steps_per_s": med,
               "all": rates, "share_of_raw": {k: v / raw for k, v in med.items()}}  # fmt: skip
    rows = [(f"{a.envs} robots, raw mujoco.batch, {cores} threads", f"{raw:.0f} env-steps/s", "-")]
    for k, v in med.items():
        if k != "raw":
            rows.append((f"rl train (PPO), {k}", f"{v:.0f} env-steps/s, share of raw {v / raw:.2f}", ">= 0.5"))
    report(rows, results, a.out, f"superball-v1, flat; medians of {a.repeats} alternated repeats")


if __name__ == "__main__":
    main()
