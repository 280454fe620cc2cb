"""What the simulator's stepping paths cost against raw MuJoCo, side by side in one process.

Usage: python benchmarks/probes/step_share.py [--periods 300] [--repeats 7]
v1 on flat ground, all 12 motors following sine waves, one core. Times, per 0.1 s control period: raw
`mujoco.mj_step` x n_sub on the simulator's own model and data (the motors' controls set as `advance` sets
them); `Simulator.advance`; `Simulator.step` (the state built, nothing of it read); `step` with its centre
of mass and bottom face read; `step` with what an episode reads (centre of mass, bottom face, cable
tensions). Alternates the five, `--repeats` times, and prints medians and each path's share
of raw. Also the median time of `Simulator.state()` alone.
"""

import argparse
import os
import statistics
import time

import mujoco
import numpy as np

from superball.control.base import open_loop_targets
from superball.control.flop import SineWaves
from superball.model import builtin
from superball.physics.mujoco_sim import Simulator


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--periods", type=int, default=300, help="control periods per run (default: 300 = 30 s)")
    ap.add_argument("--repeats", type=int, default=7, help="alternated runs of each path (default: 7)")
    args = ap.parse_args()
    if hasattr(os, "sched_setaffinity"):
        os.sched_setaffinity(0, {sorted(os.sched_getaffinity(0))[0]})
    robot = builtin("superball-v1")
    sim = Simulator(robot)
    targets = open_loop_targets(SineWaves(robot), sim.control_dt, args.periods * sim.control_dt)
    m, d = sim.model, sim.data

    def raw():
        for tg in targets:
            sim.apply(tg)
            for _ in range(sim.n_sub):
                mujoco.mj_step(m, d)

    def advance():
        for tg in targets:
            sim.advance(tg)

    def step():
        for tg in targets:
            sim.step(tg)

    def step_read():
        for tg in targets:
            s = sim.step(tg)
            s.com, s.bottom_face  # noqa: B018 (read: computed on first access)

    def episode_read():  # what run_controller reads of every state
        for tg in targets:
            s = sim.step(tg)
            s.com, s.bottom_face, s.cable_tension  # noqa: B018

    paths = {"raw mj_step": raw, "advance": advance, "step": step, "step + com, bottom face": step_read,
             "step + com, face, tensions": episode_read}  # fmt: skip
    times: dict[str, list[float]] = {k: [] for k in paths}
    for _ in range(args.repeats):
        for name, fn in paths.items():
            sim.reset(seed=0)
            t0 = time.perf_counter()
            fn()
            times[name].append((time.perf_counter() - t0) / args.periods)
    sim.reset(seed=0)
    st = []
    for _ in range(2000):
        t0 = time.perf_counter()
        sim.state()
        st.append(time.perf_counter() - t0)
    base = statistics.median(times["raw mj_step"])
    print(f"v1, {sim.n_sub} physics steps per control period, one core, medians of {args.repeats} alternated runs")
    for name, ts in times.items():
        med = statistics.median(ts)
        print(f"  {name:28s} {med * 1e3:7.3f} ms per period   share of raw {base / med:5.2f}")
    print(f"  Simulator.state() alone      {np.median(st) * 1e6:7.1f} us")


if __name__ == "__main__":
    main()
