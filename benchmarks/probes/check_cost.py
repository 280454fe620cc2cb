"""Cost of the per-step checks (safe-limit record, instability with the energy balance) against the physics.

Usage: python benchmarks/probes/check_cost.py [--repeat N]
Times, in one process, the median of repeated blocks: one MuJoCo substep, the safe-limit record of a period's
substeps (the resting robot's forces), the stability check and the energy balance, and reports the checks' share
of one 10 Hz control period.
"""

import argparse
import statistics
import timeit

import mujoco
import numpy as np

from superball.model import builtin
from superball.physics.mujoco_sim import ENERGY_EVERY, Simulator


def main() -> None:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--repeat", type=int, default=15, help="timed blocks of 1000 calls (default: 15)")
    args = p.parse_args()
    sim = Simulator(builtin("superball-v1"))
    sim.reset()
    d, m = sim.data, sim.model
    sim._energy_due = lambda: False  # the stability check without the energy balance, timed apart
    force = np.repeat(d.actuator_force[None], sim.n_sub, axis=0)  # a period's substeps of the resting robot
    calls = {"mj_step": lambda: mujoco.mj_step(m, d), "safe-limit record": lambda: sim.record_safe(force, d.time),
             "check_stable (no energy)": sim.check_stable, "energy balance": sim.energy_excess}  # fmt: skip
    t = {k: statistics.median(timeit.repeat(f, number=1000, repeat=args.repeat)) * 1e3 for k, f in calls.items()}
    step = sim.n_sub * t["mj_step"]
    checks = t["safe-limit record"] + t["check_stable (no energy)"] + t["energy balance"] / ENERGY_EVERY
    for k, v in t.items():
        print(f"{k:26s} {v:7.2f} us per call")
    print(
        f"per control period ({sim.n_sub} substeps): physics {step:.0f} us, checks {checks:.0f} us "
        f"({checks / step:.0%} of the physics)"
    )


if __name__ == "__main__":
    main()
