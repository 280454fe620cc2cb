"""Wall time of ``superball COMMAND --help`` for every command of the registry (median of 3 runs each),
beside ``python -c "import numpy"``.

    python benchmarks/probes/help_times.py
"""

from __future__ import annotations

import statistics
import subprocess
import sys
import time

from superball.experiments.registry import ENTRIES


def wall(argv: list[str], repeats: int = 3) -> float:
    times = []
    for _ in range(repeats):
        t0 = time.perf_counter()
        subprocess.run(argv, capture_output=True, check=True)
        times.append(time.perf_counter() - t0)
    return statistics.median(times)


if __name__ == "__main__":
    cli = [sys.executable, "-m", "superball.cli.main"]
    times = {" ".join(e.command): wall([*cli, *e.command, "--help"]) for e in ENTRIES}
    worst = max(times, key=times.get)
    print(f"--help of {len(times)} commands: median {statistics.median(times.values()):.3f} s, "
          f"max {times[worst]:.3f} s ({worst}); python -c 'import numpy': "
          f"{wall([sys.executable, '-c', 'import numpy']):.3f} s")  # fmt: skip
