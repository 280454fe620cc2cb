"""CLI of state estimation (§5): ``superball record``, ``calibrate``, ``estimate``, ``estimation-study``."""

from __future__ import annotations

import json
import sys
import time
from pathlib import Path

import numpy as np

from superball.errors import UserError
from superball.estimation.calibration import ANCHOR_TARGET
from superball.estimation.logs import calibrate_log, load_calibration, save_calibration, truth_calibration
from superball.estimation.settings import FilterSettings
from superball.experiments.configs import (
    CalibrateConfig,
    EstimateConfig,
    EstimationStudyConfig,
    RecordConfig,
    RecordingConfig,
)
from superball.experiments.estimation_study import (
    plot_global,
    plot_local,
    plot_overview,
    run_filter,
    run_study,
    write_estimate,
)
from superball.experiments.record import record
from superball.io.runfolder import write_json
from superball.io.sensor_log import read_sensor_log
from superball.model import get_robot
from superball.settings import settings_of


def load_anchors(path: str) -> np.ndarray:
    """Anchor positions (A, 3) [m] from a JSON list of [x, y, z] or a CSV with x,y,z per line."""
    p = Path(path)
    if not p.is_file():
        raise FileNotFoundError(f"--anchors {path}: no such file")
    try:
        a = np.array(json.loads(p.read_text()), float) if p.suffix == ".json" else np.loadtxt(p, delimiter=",", ndmin=2)
    except (ValueError, json.JSONDecodeError) as e:
        raise UserError(
            f"--anchors {path}: expected [[x, y, z], ...] (JSON) or x,y,z lines (CSV) in metres ({e})"
        ) from None
    if a.ndim != 2 or a.shape[1] != 3 or len(a) < 4 or not np.isfinite(a).all():
        raise UserError(f"--anchors {path}: got shape {a.shape}; need at least 4 finite anchors of 3 coordinates [m]")
    return a


def cmd_record(args: RecordingConfig) -> int:
    cfg = settings_of(args, RecordConfig)
    out = Path(args.out) / f"{args.scenario}.mcap"
    out.parent.mkdir(parents=True, exist_ok=True)
    t0 = time.perf_counter()
    try:
        s = record(out, cfg, load_anchors(args.anchors) if args.anchors else None, progress=not args.quiet)
    except KeyboardInterrupt:
        print(f"\ninterrupted: {out} is incomplete; rerun the command to record it again")
        return 130
    print(f"{s['robot']}: {s['scenario']} run of {s['duration_s']:g} s ({s['segments']} segment(s), "
          f"{s['face_changes']} face changes) -> {out}\n  {s['imu_samples']} IMU samples, {s['uwb_messages']} UWB "
          f"messages with {s['ranges']} ranges (sigma {s['sigma_m']:g} m, {s['rejection']:.0%} of packets rejected); "
          f"{time.perf_counter() - t0:.1f} s")  # fmt: skip
    return 0


def cmd_calibrate(args: CalibrateConfig) -> int:
    log = read_sensor_log(args.log, topics=["/sensors/uwb"])
    robot = get_robot(args.robot or log.setup["robot"])
    cal = calibrate_log(log, robot, args.period, not args.no_measured, args.max_iter, args.loss, args.offsets,
                        progress=not args.quiet)  # fmt: skip
    out = Path(args.out or Path(args.log).parent) / (Path(args.log).stem + ".calibration.json")
    save_calibration(cal, out)
    for w in cal["warnings"]:
        print(f"warning: {w}")
    print(f"{robot.name}: calibrated {len(cal['anchors'])} anchors and {np.size(cal['anchor_offsets'])} anchor "
          f"offsets from {cal['samples']} samples ({cal['used_ranges']} ranges; hand-measured anchors "
          f"{cal['measured_anchors'] or 'none'}) in {cal['iterations']} iterations, {cal['wall_s']:.1f} s; "
          f"residual RMS {cal['residual_rms_m'] * 100:.1f} cm (robust {cal['robust_residual_m'] * 100:.1f} cm), largest "
          f"anchor standard error {max(cal['anchor_std_m']) * 100:.1f} cm -> {out}")  # fmt: skip
    if "truth" in cal:
        t = cal["truth"]
        print(f"  vs truth: anchors {t['anchor_rms_aligned_m'] * 100:.1f} cm RMS after alignment "
              f"(max {t['anchor_max_aligned_m'] * 100:.1f} cm; target <= {ANCHOR_TARGET * 100:g} cm), anchor offsets "
              f"{t['anchor_offset_rms_m'] * 100:.1f} cm RMS, module offsets {t['robot_offset_rms_m'] * 100:.1f} cm RMS; "
              f"thesis: self-calibrated anchors ~20 cm from tape measurements")  # fmt: skip
    if not cal["trustworthy"]:
        print("error: this calibration is not trustworthy (see the warnings above); it is written with "
              "'trustworthy': false", file=sys.stderr)  # fmt: skip
        return 4
    return 0


def cmd_estimate(args: EstimateConfig) -> int:
    log = read_sensor_log(args.log)
    robot = get_robot(args.robot or log.setup["robot"])
    n, na = robot.n_nodes, int(log.setup["n_anchors"])
    if args.calibration == "truth":
        calib = truth_calibration(log)
    else:
        cal_path = Path(args.calibration) if args.calibration else None
        if cal_path is None:
            raise UserError(
                "--calibration FILE is required (from `superball calibrate LOG`), or 'truth' for a simulated log"
            )
        calib = load_calibration(cal_path, n, na)
    out = Path(args.out or Path("runs/estimate") / Path(args.log).stem)
    out.mkdir(parents=True, exist_ok=True)
    settings = settings_of(args, FilterSettings).preset(args.setting, na)
    est, ev = run_filter(log, robot, calib, settings, progress=not args.quiet)
    write_estimate(out / "estimate.mcap", log, est)
    wall = est["wall_per_update_s"]
    summary = {"log": str(args.log), "setting": args.setting, "messages": int(len(est["time"])),
               "wall_per_message_ms_median": float(np.median(wall) * 1e3),
               "ranges_used_mean": float(est["used"].mean()), "ranges_gated_mean": float(est["gated"].mean()),
               "accuracy": ev}  # fmt: skip
    write_json(out / "summary.json", summary)
    figs = []
    if ev is not None:
        plot_overview(out / "overview.png", log, calib, est)
        if log.setup.get("scenario") == "local":
            plot_local(out / "local.png", log, est)
            figs = ["overview.png", "local.png"]
        else:
            plot_global(out / "global.png", log, {args.setting: est})
            figs = ["overview.png", "global.png", "global_endcap.png"]
    print(f"{robot.name}: UKF ({args.setting}) over {len(est['time'])} messages, {summary['wall_per_message_ms_median']:.1f} ms "
          f"per message; {summary['ranges_used_mean']:.0f} measurements used and {summary['ranges_gated_mean']:.1f} gated "
          f"per message -> {out}/estimate.mcap, summary.json {' '.join(figs)}")  # fmt: skip
    if ev is not None:
        print(f"  vs truth (after {ev['settle_s']:g} s): end caps {ev['endcap_rmse_m'] * 100:.1f} cm RMSE (target <= 5), "
              f"centre of mass {ev['com_error_mean_m'] * 100:.1f} cm mean / {ev['com_error_max_m'] * 100:.1f} cm max "
              f"(target <= 10), {_converged(ev['converge_s'])}, bottom face right {ev['bottom_face_correct']:.0%}")  # fmt: skip
    return 0


def cmd_study(args: EstimationStudyConfig) -> int:
    t0 = time.perf_counter()
    try:
        s = run_study(Path(args.out), args.seed, args.calibration_duration, args.local_duration, args.global_duration,
                      progress=not args.quiet)  # fmt: skip
    except KeyboardInterrupt:
        print(f"\ninterrupted; finished recordings in {args.out} are reused - rerun the same command to resume")
        return 130
    c = s["calibration"]
    print(f"calibration: {c['samples']} samples, {c['wall_s']:.1f} s, residual {c['residual_rms_m'] * 100:.1f} cm; anchors "
          f"{c['truth']['anchor_rms_aligned_m'] * 100:.1f} cm RMS after alignment (target <= 5 cm; thesis ~20 cm vs tape)")  # fmt: skip
    print(
        f"{'run':7s} {'setting':18s} {'end caps RMSE':>14s} {'CoM mean':>9s} {'CoM max':>8s} {'converge':>9s} {'face ok':>8s}"
    )
    for run in ("local", "global"):
        for name, ev in s[run].items():
            if not isinstance(ev, dict):
                continue
            print(f"{run:7s} {name:18s} {ev['endcap_rmse_m'] * 100:11.1f} cm {ev['com_error_mean_m'] * 100:6.1f} cm "
                  f"{ev['com_error_max_m'] * 100:5.1f} cm {_conv_cell(ev['converge_s'])} {ev['bottom_face_correct']:7.0%}")  # fmt: skip
    print(f"global run: {s['global']['face_changes']} face changes. Targets (global, full): end caps <= 5 cm, CoM <= 10 cm. "
          f"Thesis: plots only (Figs 5.5-5.7). {time.perf_counter() - t0:.0f} s -> {args.out}/summary.json, fig5_*.png")  # fmt: skip
    return 0


def _converged(t: float | None) -> str:
    return "never converged" if t is None else f"converged after {t:.1f} s"


def _conv_cell(t: float | None) -> str:
    return "  never" if t is None else f"{t:7.1f} s"
