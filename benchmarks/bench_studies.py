"""Batched closed-loop episodes (`make bench`): `run_batch` against raw `mujoco.batch` and against one by one.

v1 on flat ground, `--episodes` episodes of `--duration` s from the ring faces (Table 6.1's protocol), in one
process, alternated `--repeats` times; medians. Three measurements of the same episodes:

- raw: the episodes' placed robots in one `mujoco.batch.Batch`, each period the rate controls towards the
  episodes' targets and the substeps, nothing else, on all the process's cores;
- `run_batch`: the closed-loop runner, the targets replayed by `OpenLoop` (a controller that costs nothing: its own cost
  excluded), on the same threads; its share of raw is the issue's measure;
- one by one: `run_controller` of each episode in turn, one core, as the evaluations ran before.

Then Table 6.1's evaluation (`evaluate`) with the stepwise controller (its real cost included), side by side
against one by one. Targets (issue 28): batched closed-loop studies >= 0.85 of raw `mujoco.batch`.
"""

from __future__ import annotations

import argparse
import os
import statistics
import time

import mujoco.batch
import numpy as np

from report import machine, report
from superball.control.base import open_loop_targets
from superball.control.episode import ring_starts, run_batch, run_controller
from superball.control.evaluation import evaluate
from superball.control.flop import SineWaves
from superball.control.policies import OpenLoop
from superball.experiments.table61 import stepwise_controller
from superball.model import builtin
from superball.physics.batch import BatchSimulator
from superball.physics.mujoco_sim import Simulator


def main() -> None:
    p = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("--episodes", type=int, default=8, help="episodes side by side (default: 8)")
    p.add_argument("--duration", type=float, default=20.0, help="simulated seconds per episode [s] (default: 20)")
    p.add_argument("--repeats", type=int, default=3, help="alternated repeats of each measurement (default: 3)")
    p.add_argument("--out", default="benchmarks/results/bench_studies.json", help="JSON output path")
    a = p.parse_args()
    cores = len(os.sched_getaffinity(0)) if hasattr(os, "sched_getaffinity") else (os.cpu_count() or 1)
    robot = builtin("superball-v1")
    sims = [Simulator(robot) for _ in range(a.episodes)]
    resets = ring_starts(sims[0], a.episodes, seed=0)
    wave = open_loop_targets(SineWaves(robot), sims[0].control_dt, a.duration)
    shift = [np.roll(wave, 7 * k, axis=0) for k in range(a.episodes)]  # each episode its own phase of the waves
    periods = len(wave) * a.episodes

    def raw() -> float:
        for s, r in zip(sims, resets, strict=True):
            s.reset(**r)
        src = BatchSimulator(sims, nthread=cores)
        for i in range(a.episodes):
            src.load(i)
        b = mujoco.batch.Batch(sims[0].model, a.episodes, nthread=cores)
        b.set_models([s.model for s in sims])
        for name in ("qpos", "qvel", "act", "qacc_warmstart", "time"):
            b.bind(name)[:] = src.batch.bind(name)
        ctrl, act, lay = b.bind("ctrl"), b.bind("act"), src.layout
        t0 = time.perf_counter()
        for k in range(len(wave)):
            tg = np.stack([w[k] for w in shift])
            rate = (tg - act[:, lay.motor_actadr]) / src.control_dt
            ctrl[:, lay.motor_act] = np.clip(rate, -lay.max_speed, lay.max_speed)
            b.step(nstep=src.n_sub)
        return time.perf_counter() - t0

    def batched() -> float:
        t0 = time.perf_counter()
        run_batch(sims, [OpenLoop(w, sims[0].control_dt) for w in shift], a.duration, resets, nthread=cores)
        return time.perf_counter() - t0

    def one_by_one() -> float:
        t0 = time.perf_counter()
        for s, w, r in zip(sims, shift, resets, strict=True):
            run_controller(s, OpenLoop(w, s.control_dt), a.duration, r)
        return time.perf_counter() - t0

    def table(side: bool) -> float:
        t0 = time.perf_counter()
        evaluate(sims[0], lambda k: stepwise_controller(robot, k), a.duration, a.episodes, batch=side, nthread=cores)
        return time.perf_counter() - t0

    stepwise_controller(robot, 0)  # the face classifier loaded before timing
    runs = {"raw": raw, "run_batch": batched, "one_by_one": one_by_one,
            "evaluate_stepwise_side_by_side": lambda: table(True), "evaluate_stepwise_one_by_one": lambda: table(False)}  # fmt: skip
    times: dict[str, list[float]] = {k: [] for k in runs}
    for _ in range(a.repeats):
        for k, fn in runs.items():
            times[k].append(fn())
    med = {k: statistics.median(v) for k, v in times.items()}
    share = med["raw"] / med["run_batch"]
    results = {"machine": machine(), "threads": cores, "episodes": a.episodes, "duration_s": a.duration,
               "wall_s_median": med, "wall_s_all": times, "run_batch_over_raw": share,
               "run_batch_speedup_over_one_by_one": med["one_by_one"] / med["run_batch"],
               "evaluate_speedup": med["evaluate_stepwise_one_by_one"] / med["evaluate_stepwise_side_by_side"]}  # fmt: skip
    per = 1e3 / periods
    rows = [
        (f"{a.episodes} x {a.duration:g} s, raw mujoco.batch, {cores} threads", f"{med['raw'] * per:.3f} ms per episode-period", "-"),
        (f"run_batch (controller cost excluded), {cores} threads", f"{med['run_batch'] * per:.3f} ms per episode-period; "
         f"share of raw {share:.2f}", ">= 0.85"),
        ("run_controller one by one, one core", f"{med['one_by_one'] * per:.3f} ms per episode-period; run_batch "
         f"{results['run_batch_speedup_over_one_by_one']:.2f}x faster", "-"),
        (f"evaluate, stepwise controller, {a.episodes} trials", f"side by side {med['evaluate_stepwise_side_by_side']:.2f} s, "
         f"one by one {med['evaluate_stepwise_one_by_one']:.2f} s ({results['evaluate_speedup']:.2f}x)", "-"),
    ]  # fmt: skip
    report(rows, results, a.out, f"superball-v1, flat; medians of {a.repeats} alternated repeats")


if __name__ == "__main__":
    main()
