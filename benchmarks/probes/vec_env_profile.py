"""Where a step of the batched Roll-v1 spends its time, and how close the batch's energy is to MuJoCo's.

Usage: python benchmarks/probes/vec_env_profile.py [--envs N] [--steps N]
Profiles ``--steps`` steps of ``--envs`` robots (cProfile, the functions by own time) and prints each one's
share; then compares :meth:`BatchSimulator.mechanical_energy` with :meth:`Simulator.mechanical_energy`
(after a forward pass) for v2 robots of randomised mass after a few steps.
"""

import argparse
import cProfile
import pstats

import mujoco
import numpy as np

from superball.envs import SuperballRollVecEnv


def profile(n: int, steps: int) -> None:
    env = SuperballRollVecEnv(n, nthread=2)
    env.reset(seed=0)
    actions = np.random.default_rng(0).uniform(-1, 1, (steps, *env.action_space.shape)).astype(np.float32)
    prof = cProfile.Profile()
    prof.enable()
    for a in actions:
        env.step(a)
    prof.disable()
    stats = pstats.Stats(prof)
    total = sum(v[2] for v in stats.stats.values())  # own times
    rows = sorted(((v[2], f"{k[2]} ({k[0].split('/')[-1]}:{k[1]})") for k, v in stats.stats.items()), reverse=True)
    print(f"{n} robots, {steps} steps: {total:.2f} s profiled")
    for own, name in rows[:8]:
        print(f"  {100 * own / total:5.1f} %  {name}")


def energy() -> None:
    env = SuperballRollVecEnv(2, robot="superball-v2", randomize={"mass_scale": (0.7, 1.3)})
    env.reset(seed=0)
    for _ in range(7):
        env.step(np.random.default_rng(1).uniform(-1, 1, env.action_space.shape).astype(np.float32))
    batch = env.batch
    mine = batch.mechanical_energy()
    for i, s in enumerate(batch.sims):
        batch.batch.get_data(i, s.data)
        mujoco.mj_forward(s.model, s.data)
        theirs = s.mechanical_energy()
        print(f"robot {i}: batch {mine[i]:.9f} J, simulator {theirs:.9f} J, relative {abs(mine[i] / theirs - 1):.1e}")


def main() -> None:
    p = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("--envs", type=int, default=128, help="robots (default: 128)")
    p.add_argument("--steps", type=int, default=40, help="steps profiled (default: 40)")
    a = p.parse_args()
    profile(a.envs, a.steps)
    energy()


if __name__ == "__main__":
    main()
