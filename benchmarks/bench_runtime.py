"""The robot runtime on loopback (`make bench`): command latency controller -> end cap, and the CPU of the 12
end-cap nodes with the plant, over repeated ``superball runtime up`` runs of the stepwise controller (every node its
own process, 100 Hz IMU, 10 Hz control, no injected loss or latency).

Latency: the source timestamp in each command's attachment to its arrival at the end cap's subscription (system
clock, one machine). CPU: each node's own process time over the run, divided by the run's wall time. Reports the
median over the runs of each run's median and 99th percentile, and of the CPU. Writes
benchmarks/results/bench_runtime.json.
"""

from __future__ import annotations

import argparse
import json
import tempfile
from pathlib import Path

import numpy as np

from report import machine, report
from superball.cli.main import main as superball

TARGETS = {"median_ms": 1.0, "p99_ms": 5.0, "cores": 1.0}


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__)
    ap.add_argument("--runs", type=int, default=3, help="repeated runs (default 3)")
    ap.add_argument("--duration", type=float, default=30.0, help="length of each run [s] (default 30)")
    ap.add_argument("--out", default="benchmarks/results/bench_runtime.json")
    args = ap.parse_args()
    runs = []
    for k in range(args.runs):
        with tempfile.TemporaryDirectory() as tmp:
            out = Path(tmp) / "rt"
            code = superball(["runtime", "up", "--quiet", "--duration", str(args.duration), "--seed", str(k),
                              "--out", str(out)])  # fmt: skip
            if code:
                raise SystemExit(f"superball runtime up failed (exit {code})")
            s = json.loads((out / "summary.json").read_text())
        runs.append({"median_ms": s["command_latency_ms"]["median"], "p99_ms": s["command_latency_ms"]["p99"],
                     "cores": s["cpu_cores"]["plant_and_end_caps"], "plant_cores": s["cpu_cores"]["plant"],
                     "distance_m": s["distance_m"], "late_ticks": s["plant_late_ticks"],
                     "ticks": s["plant_ticks"]})  # fmt: skip
    med = {key: float(np.median([r[key] for r in runs])) for key in runs[0]}
    rows = [
        ("command latency, median of run medians", f"{med['median_ms']:.2f} ms", f"<= {TARGETS['median_ms']} ms"),
        ("command latency, median of run p99s", f"{med['p99_ms']:.2f} ms", f"<= {TARGETS['p99_ms']} ms"),
        ("plant + 12 end caps, CPU", f"{med['cores']:.2f} cores", f"<= {TARGETS['cores']} core"),
        ("  of which the plant", f"{med['plant_cores']:.2f} cores", "-"),
        ("plant ticks behind real time", f"{med['late_ticks']:.0f} of {med['ticks']:.0f}", "-"),
    ]
    report(rows, {"machine": machine(), "runs": runs, "median": med, "targets": TARGETS,
                  "duration_s": args.duration}, args.out)  # fmt: skip
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
