"""What the hand-measured-anchor self-check of the calibration catches, and what it costs.

Usage: python benchmarks/probes/calibration_selfcheck.py [--seed N] [--shifts 0,1.0,0.3,0.1]
Records one 200 s calibration log (the default 3 cm range noise), then calibrates it with one hand-measured
anchor moved along x by each shift: prints whether the fit is trustworthy, its anchors' aligned RMS against the
truth and the self-check's warning; then times the calibration of the true log with the check and without it
(per-device delays and per-pair offsets, one process).
"""

import argparse
import tempfile
import time
from pathlib import Path

import superball.estimation.calibration as calibration
from superball.estimation.logs import calibrate_log
from superball.experiments.configs import RecordConfig
from superball.experiments.record import record
from superball.io.sensor_log import read_sensor_log
from superball.model import get_robot


def main() -> None:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--seed", type=int, default=1, help="recording seed (default: 1)")
    p.add_argument("--shifts", default="0,1.0,0.3,0.1", help="moves of anchor 1 [m] (default: 0,1.0,0.3,0.1)")
    args = p.parse_args()
    with tempfile.TemporaryDirectory() as tmp:
        path = Path(tmp) / "cal.mcap"
        record(path, RecordConfig(scenario="calibration", seed=args.seed), progress=False)
        robot = get_robot(read_sensor_log(path).setup["robot"])
        for shift in (float(x) for x in args.shifts.split(",")):
            log = read_sensor_log(path, topics=["/sensors/uwb"])
            m = log.setup["anchors_measured"]
            log.setup["anchors_measured"] = {**m, "1": [m["1"][0] + shift, m["1"][1], m["1"][2]]}
            cal = calibrate_log(log, robot)
            print(f"anchor 1 moved {shift:g} m: trustworthy {cal['trustworthy']}, anchors "
                  f"{cal['truth']['anchor_rms_aligned_m'] * 100:.1f} cm RMS vs truth; {cal['warnings'][:1]}")  # fmt: skip
        log = read_sensor_log(path, topics=["/sensors/uwb"])
        check = calibration._measured_check  # noqa: SLF001 - the probe switches the check off to time it
        for offsets in ("module", "pair"):
            walls = []
            for on in (True, False):
                calibration._measured_check = check if on else (lambda *a: [])  # noqa: SLF001
                t0 = time.perf_counter()
                calibrate_log(log, robot, offsets=offsets)
                walls.append(time.perf_counter() - t0)
            calibration._measured_check = check  # noqa: SLF001
            print(f"{offsets} offsets: {walls[0]:.1f} s with the self-check, {walls[1]:.1f} s without")


if __name__ == "__main__":
    main()
