"""The single-simulation stepping paths against raw MuJoCo (`make bench`), side by side in one process.

v1 on flat ground, all 12 motors following sine waves, one core (pinned). Each path runs the same control
periods from the same reset; raw is `mujoco.mj_step` x n_sub on the simulator's own model and data with the
motors' controls set as the simulator sets them. The paths run in turn, `--repeats` times; the table gives
medians and each path's share of raw (raw time / path time, both medians).

Paths: `Simulator.advance` (rollouts); `Simulator.step` (state built, nothing read); the closed-loop episode
runner `run_controller` (exact peak tension, centre of mass and bottom face every period; the controller's own
cost excluded by replaying its targets with `OpenLoop`); one `superball/Roll-v1` Gymnasium environment step (observation,
reward and the tension record included). The batched paths are measured by `bench_rl_env.py`.

Targets (issue 28): `step()` and the single environment >= 0.90 of raw; `advance()` >= 0.95.
"""

from __future__ import annotations

import argparse
import os
import statistics
import time

import gymnasium as gym
import mujoco
import numpy as np

from report import machine, report
from superball.control.base import open_loop_targets
from superball.control.episode import run_controller
from superball.control.flop import SineWaves
from superball.control.policies import OpenLoop
from superball.envs import ENV_ID_V1
from superball.model import builtin
from superball.physics.mujoco_sim import Simulator


def main() -> None:
    p = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("--periods", type=int, default=300, help="control periods per run (default: 300 = 30 s)")
    p.add_argument("--repeats", type=int, default=7, help="alternated runs of each path (default: 7)")
    p.add_argument("--out", default="benchmarks/results/bench_paths.json", help="JSON output path")
    a = p.parse_args()
    if hasattr(os, "sched_setaffinity"):
        os.sched_setaffinity(0, {sorted(os.sched_getaffinity(0))[0]})
    robot = builtin("superball-v1")
    sim = Simulator(robot)
    targets = open_loop_targets(SineWaves(robot), sim.control_dt, a.periods * sim.control_dt)
    env = gym.make("superball.envs:" + ENV_ID_V1, max_episode_steps=a.periods + 1)
    env_sim = env.unwrapped.sim
    rng = np.random.default_rng(0)
    actions = rng.uniform(-1, 1, (a.periods, *env.action_space.shape)).astype(np.float32)
    env_targets = []  # the rest-length targets the env's actions map to, for the env's own raw baseline
    env.reset(seed=0)
    for act in actions:
        env_targets.append(env.unwrapped.targets(act))
        env.step(act)

    def raw(s, tgs):
        mm, dd = s.model, s.data
        s.reset(seed=0)
        t0 = time.perf_counter()
        for tg in tgs:
            s.apply(tg)
            for _ in range(s.n_sub):
                mujoco.mj_step(mm, dd)
        return time.perf_counter() - t0

    def advance():
        sim.reset(seed=0)
        t0 = time.perf_counter()
        for tg in targets:
            sim.advance(tg)
        return time.perf_counter() - t0

    def step():
        sim.reset(seed=0)
        t0 = time.perf_counter()
        for tg in targets:
            sim.step(tg)
        return time.perf_counter() - t0

    def episode():
        t0 = time.perf_counter()
        run_controller(sim, OpenLoop(targets, sim.control_dt), a.periods * sim.control_dt, reset={"seed": 0})
        return time.perf_counter() - t0

    def env_step():
        env.reset(seed=0)
        t0 = time.perf_counter()
        for act in actions:
            env.step(act)
        return time.perf_counter() - t0

    paths = {
        "raw mj_step": lambda: raw(sim, targets),
        "Simulator.advance": advance,
        "Simulator.step": step,
        "run_controller episode": episode,
        "raw mj_step (env's targets)": lambda: raw(env_sim, env_targets),
        "Roll-v1 env step": env_step,
    }
    times: dict[str, list[float]] = {k: [] for k in paths}
    for _ in range(a.repeats):
        for name, fn in paths.items():
            times[name].append(fn() / a.periods)
    med = {k: statistics.median(v) for k, v in times.items()}
    base = {
        "raw mj_step (env's targets)": "raw mj_step (env's targets)",
        "Roll-v1 env step": "raw mj_step (env's targets)",
    }
    targets_of = {"Simulator.advance": ">= 0.95", "Simulator.step": ">= 0.90", "Roll-v1 env step": ">= 0.90"}
    results: dict = {"machine": machine(), "periods": a.periods, "repeats": a.repeats, "n_sub": sim.n_sub, "paths": {}}
    rows = []
    for name in paths:
        ref = med[base.get(name, "raw mj_step")]
        share = ref / med[name]
        results["paths"][name] = {"ms_per_period_median": med[name] * 1e3, "share_of_raw": share,
                                  "ms_per_period_all": [t * 1e3 for t in times[name]]}  # fmt: skip
        rows.append((f"v1, flat, 12 motors moving, one core: {name}",
                     f"{med[name] * 1e3:.3f} ms per 0.1 s period, share of raw {share:.2f}", targets_of.get(name, "-")))  # fmt: skip
    report(rows, results, a.out, f"medians of {a.repeats} alternated runs of {a.periods} periods; share = raw / path")


if __name__ == "__main__":
    main()
