"""Self-calibration over hardware seeds: record a calibration run per seed, calibrate it, compare with the truth.

Usage: python benchmarks/probes/calibration_sweep.py [--duration S] [--workers N] SEED [SEED ...]
Prints per hardware seed: the largest and RMS anchor error after alignment [m], calibrate's exit code,
whether the fit called itself trustworthy, and the largest anchor standard error it reported [m].
"""

import argparse
import json
import subprocess
import sys
import tempfile
from concurrent.futures import ProcessPoolExecutor
from pathlib import Path

SUPERBALL = [sys.executable, "-m", "superball.cli"]


def one(args: tuple[int, float, str]) -> tuple:
    hw, duration, root = args
    out = Path(root) / f"hw{hw}"
    subprocess.run([*SUPERBALL, "record", "--scenario", "calibration", "--seed", str(hw + 100), "--hardware-seed",
                    str(hw), "--duration", str(duration), "--out", str(out), "--quiet"], check=True, capture_output=True)  # fmt: skip
    r = subprocess.run([*SUPERBALL, "calibrate", str(out / "calibration.mcap")], capture_output=True, text=True)
    cal = json.loads((out / "calibration.calibration.json").read_text())
    t = cal["truth"]
    return (
        hw,
        t["anchor_max_aligned_m"],
        t["anchor_rms_aligned_m"],
        r.returncode,
        cal["trustworthy"],
        max(cal["anchor_std_m"]),
    )


def main() -> None:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("seeds", nargs="+", type=int, help="hardware seeds")
    p.add_argument("--duration", type=float, default=200.0, help="recording length [s] (default: 200)")
    p.add_argument("--workers", type=int, default=2, help="parallel recordings (default: 2)")
    args = p.parse_args()
    print("hw  max [m]  rms [m]  exit  trustworthy  largest std [m]")
    with tempfile.TemporaryDirectory() as root, ProcessPoolExecutor(args.workers) as ex:
        for hw, mx, rms, code, ok, std in ex.map(one, [(s, args.duration, root) for s in args.seeds]):
            print(f"{hw:<3} {mx:7.3f}  {rms:7.3f}  {code:4d}  {ok!s:11}  {std:.3f}", flush=True)


if __name__ == "__main__":
    main()
