"""State-estimation benchmarks (`make bench`): UKF updates per second on one core, calibration time.

Prints a table and writes benchmarks/results/bench_estimation.json. Medians of repeated runs on a
shared, noisy machine: compare ratios, not single numbers.

Targets (issue #4): >= 200 filter updates per second on one core with 145 sigma points and 5 ms
internal steps (one update = the spring-mass prediction over one 0.1 s message, 20 internal steps
for all 145 sigma points, plus the measurement update with that message's ranges and IMU strut
axes); self-calibration of 400 samples in <= 10 s; (issue #28) >= 200 messages per second end to end in steady state,
the IMU preprocessing included (the one-off compile reported beside it). The process is pinned to one CPU.
"""

from __future__ import annotations

import argparse
import os
import statistics
import tempfile
import time
from pathlib import Path

import numpy as np

from report import machine, report
from superball.estimation.logs import calibrate_log, truth_calibration
from superball.estimation.tracker import FilterSettings
from superball.experiments.estimation_study import run_filter
from superball.experiments.record import RecordConfig, record
from superball.io.sensor_log import IMU, UWB, read_sensor_log
from superball.model import get_robot
from superball.sensors.imu import madgwick, triad


def ukf_rate(log, robot, repeats: int, **kw) -> dict:
    """Messages filtered per second (steady state: the first messages, which compile, are left out)."""
    rates, err = [], None
    for _ in range(repeats):
        est, ev = run_filter(log, robot, truth_calibration(log), FilterSettings(**kw))
        w = est["wall_per_update_s"][10:]
        rates.append(1.0 / float(np.median(w)))
        err = ev["endcap_rmse_m"]
    return {"updates_per_s": statistics.median(rates), "runs": rates, "endcap_rmse_m": err}


def ahrs_loop(t, acc, gyro, mag, gain=0.1):
    """The reference IMU preprocessing: every IMU through ``ahrs``'s Madgwick filter, sample by sample."""
    from ahrs.filters import Madgwick

    T, n, _ = acc.shape
    out = np.full((T, n, 4), np.nan)
    for i in range(n):
        filt, q, last = Madgwick(gain=gain, frequency=100.0), triad(acc[0, i], mag[0, i]), t[0]
        for k in range(T):
            q = filt.updateMARG(q, gyro[k, i], acc[k, i], mag[k, i], dt=max(t[k] - last, 1e-4))
            last = t[k]
            out[k, i] = q
    return out


def madgwick_per_message(log, repeats: int) -> dict:
    """Seconds of IMU preprocessing per UWB message (the samples between two messages), each backend after its
    first call (JAX compiles once per recording length), and the ahrs loop on the first 200 samples."""
    t, acc, gyro, mag = log.times(IMU), log.array(IMU, "acc"), log.array(IMU, "gyro"), log.array(IMU, "mag")
    per_msg = len(t) / len(log.topic(UWB))
    out = {"samples_per_message": per_msg}
    for backend in ("jax", "numpy"):
        t0 = time.perf_counter()
        madgwick(t, acc, gyro, mag, backend=backend)
        first = time.perf_counter() - t0
        walls = []
        for _ in range(repeats):
            t0 = time.perf_counter()
            madgwick(t, acc, gyro, mag, backend=backend)
            walls.append(time.perf_counter() - t0)
        out[backend] = {"s_per_message": statistics.median(walls) / len(t) * per_msg, "first_call_s": first}
    k = min(200, len(t))
    t0 = time.perf_counter()
    ahrs_loop(t[:k], acc[:k], gyro[:k], mag[:k])
    out["ahrs"] = {"s_per_message": (time.perf_counter() - t0) / k * per_msg}
    return out


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--repeats", type=int, default=3, help="repeats of each measurement (default: 3)")
    ap.add_argument("--duration", type=float, default=20.0, help="global run filtered [s] (default: 20)")
    ap.add_argument("--out", default="benchmarks/results/bench_estimation.json", help="JSON output")
    args = ap.parse_args()
    os.sched_setaffinity(0, {sorted(os.sched_getaffinity(0))[0]})  # one core
    robot = get_robot("superball-v1")
    with tempfile.TemporaryDirectory() as tmp:
        g, c = Path(tmp) / "global.mcap", Path(tmp) / "cal.mcap"
        record(g, RecordConfig(duration=args.duration, seed=3), progress=False)
        record(c, RecordConfig(scenario="calibration", duration=200.0, seed=1), progress=False)
        log = read_sensor_log(g)
        mg = madgwick_per_message(log, args.repeats)  # first: its compile is the process's first JAX work
        res = {
            "jax_per_message": ukf_rate(log, robot, args.repeats, per_cycle=False),
            "jax_per_cycle": ukf_rate(log, robot, args.repeats),
            "numpy_per_message": ukf_rate(log, robot, 1, per_cycle=False, backend="numpy"),
        }
        cal_log = read_sensor_log(c, topics=["/sensors/uwb"])
        cal = {}
        for model in ("module", "pair"):
            walls, last = [], None
            for _ in range(args.repeats):
                t0 = time.perf_counter()
                last = calibrate_log(cal_log, robot, offsets=model)
                walls.append(time.perf_counter() - t0)
            cal[model] = {"wall_s": statistics.median(walls), "runs": walls, "samples": last["samples"],
                          "anchor_rms_m": last["truth"]["anchor_rms_aligned_m"], "iterations": last["iterations"]}  # fmt: skip
    pm, pc, nm = res["jax_per_message"], res["jax_per_cycle"], res["numpy_per_message"]
    rows = [
        ("UKF, 145 sigma points, 5 ms steps, one 0.1 s message per update (JAX, 1 core)",
         f"{pm['updates_per_s']:.0f} updates/s (end caps {pm['endcap_rmse_m'] * 100:.1f} cm)", ">= 200 /s"),
        ("same, NumPy spring-mass", f"{nm['updates_per_s']:.0f} updates/s", "JAX / NumPy = "
         f"{pm['updates_per_s'] / nm['updates_per_s']:.1f}x"),
        ("UKF, one update per ranging cycle (default)",
         f"{pc['updates_per_s']:.0f} messages/s (end caps {pc['endcap_rmse_m'] * 100:.1f} cm)", "real time = 10 /s"),
        (f"IMU preprocessing: Madgwick of 12 IMUs, {mg['samples_per_message']:.0f} samples per message (JAX scan)",
         f"{mg['jax']['s_per_message'] * 1e3:.3f} ms per message (first call {mg['jax']['first_call_s']:.2f} s: JAX start and compile)",
         f"NumPy loop {mg['numpy']['s_per_message'] * 1e3:.2f} ms; ahrs {mg['ahrs']['s_per_message'] * 1e3:.1f} ms"),
        ("estimation end to end, steady state: IMU preprocessing + UKF per message",
         f"{1 / (mg['jax']['s_per_message'] + 1 / pm['updates_per_s']):.0f} messages/s",
         f">= 200 /s (with ahrs: {1 / (mg['ahrs']['s_per_message'] + 1 / pm['updates_per_s']):.0f} /s)"),
        (f"self-calibration, {cal['module']['samples']} samples, per-device delays",
         f"{cal['module']['wall_s']:.1f} s (anchors {cal['module']['anchor_rms_m'] * 100:.1f} cm)", "<= 10 s"),
        (f"self-calibration, {cal['pair']['samples']} samples, per-pair offsets",
         f"{cal['pair']['wall_s']:.1f} s (anchors {cal['pair']['anchor_rms_m'] * 100:.1f} cm)", "<= 10 s"),
    ]  # fmt: skip
    report(rows, {"machine": machine(), "one_core": True, "ukf": res, "madgwick": mg, "calibration": cal}, args.out,
           footer=f"medians of {args.repeats} runs, one CPU")  # fmt: skip
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
