"""The robot runtime on loopback (`make bench`): command latency controller -> end cap, and the CPU of the 12
end-cap nodes with the plant, over repeated ``superball runtime up`` runs of the stepwise controller (every node its
own process, 100 Hz IMU, 10 Hz control, no injected loss or latency), with and without the estimator node (whose
UKF shares the two cores), the two alternating.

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
    runs: dict[str, list[dict]] = {"none": [], "truth": []}
    for k in range(args.runs):
        for estimator in runs:
            with tempfile.TemporaryDirectory() as tmp:
                out = Path(tmp) / "rt"
                code = superball(["runtime", "up", "--quiet", "--duration", str(args.duration), "--seed", str(k),
                                  "--estimator", estimator, "--out", str(out)])  # fmt: skip
                if code:
                    raise SystemExit(f"superball runtime up failed (exit {code})")
                s = json.loads((out / "summary.json").read_text())
            runs[estimator].append({
                "median_ms": s["command_latency_ms"]["median"], "p99_ms": s["command_latency_ms"]["p99"],
                "cores": s["cpu_cores"]["plant_and_end_caps"], "plant_cores": s["cpu_cores"]["plant"],
                "distance_m": s["distance_m"], "late_ticks": s["plant_late_ticks"], "ticks": s["plant_ticks"],
                "estimate_rmse_m": (s.get("estimate") or {}).get("rmse_median_m")})  # fmt: skip
    med = {e: {key: (float(np.median([r[key] for r in rs])) if rs[0][key] is not None else None) for key in rs[0]}
           for e, rs in runs.items()}  # fmt: skip
    rows = []
    for e, label in (("none", "without estimator"), ("truth", "with estimator")):
        m = med[e]
        rows += [
            (f"{label}: command latency, median of run medians", f"{m['median_ms']:.2f} ms",
             f"<= {TARGETS['median_ms']} ms"),
            (f"{label}: command latency, median of run p99s", f"{m['p99_ms']:.2f} ms", f"<= {TARGETS['p99_ms']} ms"),
            (f"{label}: plant + 12 end caps, CPU", f"{m['cores']:.2f} cores", f"<= {TARGETS['cores']} core"),
            (f"{label}: plant ticks behind real time", f"{m['late_ticks']:.0f} of {m['ticks']:.0f}", "-"),
        ]  # fmt: skip
    rows.append(("estimate node RMSE, median of runs", f"{med['truth']['estimate_rmse_m'] * 100:.1f} cm", "<= 5 cm"))
    report(rows, {"machine": machine(), "runs": runs, "median": med, "targets": TARGETS,
                  "duration_s": args.duration}, args.out)  # fmt: skip
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
