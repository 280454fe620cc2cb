"""A drop test with a compiled simulator per drop against one reused per process, and against raw MuJoCo.

    python benchmarks/probes/drop_reuse.py [--repeats 7]

The built-in ``probe`` at 15 m/s (the default drop), orientations varied. Per repeat, alternating in one process:
10 drops with a fresh simulator each (the cache emptied before each), 10 with the cached one, and the same drops as
bare ``mj_step`` loops from the same start, as many steps as each drop took. Prints medians [ms per drop] and the shares of raw.
"""

from __future__ import annotations

import argparse
import statistics
import time

import mujoco

from superball.landing import drop as drop_module
from superball.landing.settings import DropConfig
from superball.model import get_robot


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--repeats", type=int, default=7, help="alternated repeats (default 7)")
    args = ap.parse_args()
    robot, cfg = get_robot("probe"), DropConfig()
    orientations = [(7.0 * k, 45.0) for k in range(10)]
    drop_module.drop_test(robot, orientations[0], cfg)  # imports and first-call costs out of the way
    fresh, reused, raw = [], [], []
    for _ in range(args.repeats):
        t0 = time.perf_counter()
        for o in orientations:
            drop_module.DROP_SIMULATORS.items.clear()
            drop_module.drop_test(robot, o, cfg)
        fresh.append((time.perf_counter() - t0) / len(orientations))
        t0 = time.perf_counter()
        for o in orientations:
            drop_module.drop_test(robot, o, cfg)
        reused.append((time.perf_counter() - t0) / len(orientations))
        sim = next(iter(drop_module.DROP_SIMULATORS.items.values()))
        total = 0.0
        for o in orientations:  # the same drops, stepped bare from the same start
            sim.reset(orientation=drop_module.orientation_matrix(o), velocity=(0.0, 0.0, -cfg.speed), height=0.0,
                      settle=False)  # fmt: skip
            n = round(drop_module.drop_test(robot, o, cfg).duration / cfg.physics_dt)
            sim.reset(orientation=drop_module.orientation_matrix(o), velocity=(0.0, 0.0, -cfg.speed), height=0.0,
                      settle=False)  # fmt: skip
            m, d = sim.model, sim.data
            t0 = time.perf_counter()
            for _ in range(n):
                mujoco.mj_step(m, d)
            total += time.perf_counter() - t0
        raw.append(total / len(orientations))
    f, r, w = (statistics.median(x) * 1e3 for x in (fresh, reused, raw))
    print(f"per drop (median of {args.repeats}): fresh simulator {f:.1f} ms, reused {r:.1f} ms, raw mj_step {w:.1f} ms")
    print(f"share of raw: fresh {w / f:.2f}, reused {w / r:.2f}")


if __name__ == "__main__":
    main()
