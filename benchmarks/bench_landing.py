"""Landing benchmarks (`make bench`): orientation-map wall time and Euler-Lagrange step rate.

Prints a table and writes benchmarks/results/bench_landing.json. Medians of repeated runs on a
shared, noisy machine: compare ratios, not single numbers.

Targets (issue #3): a 1000-orientation map (4 m probe, 15 m/s) in <= 10 min on 2 cores; E-L steps
per second reported (no target).
"""

from __future__ import annotations

import argparse
import statistics
import tempfile
import time

import numpy as np

from report import machine, report
from superball.landing.drop import DropConfig, drop_test
from superball.landing.orientations import orientation_map
from superball.model import builtin
from superball.physics.lagrange import LagrangeModel


def el_rate(repeats: int, steps: int = 2000) -> dict:
    """RK4 steps per second of the E-L model of the 1.5 m probe (4 derivative calls per step)."""
    robot = builtin("probe", rod_length=1.5)
    m = LagrangeModel(robot)
    rng = np.random.default_rng(0)
    y0 = m.state_from_nodes(robot.node_positions, rng.normal(0, 1, (12, 3)), None, rng.normal(0, 1, (1, 3)))
    dt = 5e-5
    rates = []
    for _ in range(repeats):
        t0 = time.perf_counter()
        m.integrate(y0, steps * dt, dt=dt, record_dt=dt * 100)
        rates.append(steps / (time.perf_counter() - t0))
    return {"rk4_steps_per_s_median": statistics.median(rates), "min": min(rates), "max": max(rates),
            "simulated_s_per_wall_s_at_50us": statistics.median(rates) * dt}  # fmt: skip


def drop_rate(repeats: int) -> dict:
    robot = builtin("probe", rod_length=4.0)
    walls = []
    for _ in range(repeats):
        t0 = time.perf_counter()
        r = drop_test(robot, (35, 45), DropConfig())
        walls.append(time.perf_counter() - t0)
    return {"drop_wall_s_median": statistics.median(walls), "simulated_s": r.duration}


def map_wall(count: int, workers: int, repeats: int) -> dict:
    robot = builtin("probe", rod_length=4.0)
    walls, safe = [], None
    for _ in range(repeats):
        with tempfile.TemporaryDirectory() as tmp:
            t0 = time.perf_counter()
            res = orientation_map(robot, n=count, seed=0, workers=workers, out=tmp, progress=True)
            walls.append(time.perf_counter() - t0)
        safe = res.summary()["safe_fraction"]
    return {"count": count, "workers": workers, "wall_s_median": statistics.median(walls), "wall_s_all": walls,
            "safe_fraction": safe}  # fmt: skip


def main() -> None:
    p = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("--count", type=int, default=1000, help="orientations in the map benchmark (default: 1000)")
    p.add_argument("--workers", type=int, default=2, help="worker processes for the map (default: 2)")
    p.add_argument("--repeats", type=int, default=3, help="repeats of each measurement (default: 3)")
    p.add_argument("--out", default="benchmarks/results/bench_landing.json", help="JSON output path")
    a = p.parse_args()
    results = {"machine": machine()}
    results["el"] = el = el_rate(max(a.repeats, 5))
    results["drop"] = dr = drop_rate(max(a.repeats, 5))
    results["map"] = mp = map_wall(a.count, a.workers, a.repeats)
    rows = [
        ("E-L model, 1.5 m probe, RK4 (4 derivative calls/step)",
         f"{el['rk4_steps_per_s_median']:.0f} steps/s (min {el['min']:.0f}, max {el['max']:.0f}); "
         f"{el['simulated_s_per_wall_s_at_50us']:.2f} simulated s per s at 50 us", "reported"),
        ("one drop, 4 m probe, 0.25 ms MuJoCo step",
         f"{dr['drop_wall_s_median'] * 1e3:.0f} ms for {dr['simulated_s'] * 1e3:.0f} ms simulated", "reported"),
        (f"orientation map, {mp['count']} orientations, {mp['workers']} workers",
         f"{mp['wall_s_median']:.1f} s wall (median of {len(mp['wall_s_all'])}), safe {mp['safe_fraction'] * 100:.1f} %",
         "<= 600 s"),
    ]  # fmt: skip
    report(rows, results, a.out)


if __name__ == "__main__":
    main()
