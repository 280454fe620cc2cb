"""Vectorised environment benchmark (`make bench`): env-steps/s of ``superball/Roll-v1`` batched on MuJoCo's
thread pool, against raw ``mujoco.batch`` stepping of the same model and against one thread.

For each N the three are measured side by side in this process, ``--repeats`` times in turn, on the same
placed robots and random actions; the table gives medians and the ratios of medians. An env-step is one
robot advanced one 0.1 s control period (10 physics substeps for v1), with its observation and reward.

Goals (issue 18): the vector environment at >= 90 % of raw batch stepping, and >= 1.7x one thread on 2 cores.
"""

from __future__ import annotations

import argparse
import os
import statistics
import time

import mujoco.batch
import numpy as np

from report import machine, report
from superball.envs import SuperballRollVecEnv


def vec_rate(env: SuperballRollVecEnv, actions: np.ndarray) -> float:
    env.reset(seed=0)
    t0 = time.perf_counter()
    for a in actions:
        env.step(a)
    return actions.shape[0] * actions.shape[1] / (time.perf_counter() - t0)


def raw_rate(env: SuperballRollVecEnv, actions: np.ndarray, nthread: int) -> float:
    """Raw ``mujoco.batch`` stepping of the env's placed robots: the env's rate controls towards the actions'
    rest lengths (the same motion), the substeps, nothing else (no observation, reward, limit record or checks)."""
    env.reset(seed=0)
    src = env.batch
    b = mujoco.batch.Batch(src.sims[0].model, src.n, nthread=nthread)
    for name in ("qpos", "qvel", "act", "qacc_warmstart", "time"):
        b.bind(name)[:] = src.batch.bind(name)
    ctrl, act, lay = b.bind("ctrl"), b.bind("act"), src.layout
    t0 = time.perf_counter()
    for a in actions:
        rate = (env.targets(a) - act[:, lay.motor_actadr]) / src.control_dt
        ctrl[:, lay.motor_act] = np.clip(rate, -lay.max_speed, lay.max_speed)
        b.step(nstep=src.n_sub)
    return actions.shape[0] * actions.shape[1] / (time.perf_counter() - t0)


def main() -> None:
    p = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument(
        "--sizes", default="1,8,64,256", help="numbers of environments N, comma-separated (default: 1,8,64,256)"
    )
    p.add_argument(
        "--env-steps", type=int, default=6400, help="env-steps per measurement (at least 20 per robot) (default: 6400)"
    )
    p.add_argument("--repeats", type=int, default=3, help="repeats of each measurement (default: 3)")
    p.add_argument("--out", default="benchmarks/results/bench_rl_env.json", help="JSON output path")
    a = p.parse_args()
    cores = len(os.sched_getaffinity(0)) if hasattr(os, "sched_getaffinity") else os.cpu_count()
    rows, results = [], {"machine": machine(), "threads": cores, "sizes": {}}
    for n in (int(s) for s in a.sizes.split(",")):
        env, env1 = SuperballRollVecEnv(n, nthread=cores), SuperballRollVecEnv(n, nthread=1)
        steps = max(20, a.env_steps // n)
        actions = np.random.default_rng(0).uniform(-1, 1, (steps, *env.action_space.shape)).astype(np.float32)
        vec, raw, one = [], [], []
        for _ in range(a.repeats):
            vec.append(vec_rate(env, actions))
            raw.append(raw_rate(env, actions, cores))
            one.append(vec_rate(env1, actions))
        r = {"vec_env_steps_per_s": statistics.median(vec), "raw_batch_steps_per_s": statistics.median(raw),
             "vec_one_thread_steps_per_s": statistics.median(one), "steps_per_robot": steps}  # fmt: skip
        r["vec_over_raw"] = r["vec_env_steps_per_s"] / r["raw_batch_steps_per_s"]
        r["threads_over_one"] = r["vec_env_steps_per_s"] / r["vec_one_thread_steps_per_s"]
        results["sizes"][str(n)] = r
        rows.append((f"N = {n}: vector env, {cores} threads", f"{r['vec_env_steps_per_s']:.0f} env-steps/s", "-"))
        rows.append((f"N = {n}: raw mujoco.batch, {cores} threads", f"{r['raw_batch_steps_per_s']:.0f} env-steps/s; "
                     f"vector env {100 * r['vec_over_raw']:.0f} % of it", ">= 90 %"))  # fmt: skip
        rows.append((f"N = {n}: vector env, 1 thread", f"{r['vec_one_thread_steps_per_s']:.0f} env-steps/s; "
                     f"{cores} threads {r['threads_over_one']:.2f}x", ">= 1.7x"))  # fmt: skip
        env.close()
        env1.close()
    report(rows, results, a.out, "superball-v1 on flat ground, 10 ms physics step, random actions in [-1, 1]")


if __name__ == "__main__":
    main()
