"""Time to load and validate a robot file (default: the 12-bar prism example): median of repeated loads.

Usage: python benchmarks/probes/load_time.py [ROBOT.yaml] [--repeat N]
"""

import argparse
import statistics
import time
from pathlib import Path

from superball.model import load_robot

ROOT = Path(__file__).resolve().parents[2]


def main() -> None:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("robot", nargs="?", default=str(ROOT / "examples" / "prism-12bar.yaml"), help="robot YAML file")
    p.add_argument("--repeat", type=int, default=20, help="loads to time (default: 20)")
    args = p.parse_args()
    load_robot(args.robot)  # imports and first-use costs out of the timing
    times = []
    for _ in range(args.repeat):
        t0 = time.perf_counter()
        robot = load_robot(args.robot)
        times.append(time.perf_counter() - t0)
    print(f"{robot.name}: {len(robot.rods)} rods, {len(robot.cables)} cables; load + validate median "
          f"{statistics.median(times) * 1e3:.1f} ms, max {max(times) * 1e3:.1f} ms over {args.repeat} loads")  # fmt: skip


if __name__ == "__main__":
    main()
