"""CLI of state estimation (§5): ``superball record``, ``calibrate``, ``estimate``, ``estimation-study``."""

from __future__ import annotations

import json
import time
from pathlib import Path

import numpy as np

EPILOG = ("All quantities are SI (m, s, rad; magnetometer in uT). Sensor logs are MCAP (schema "
          "superball.sensors/1, see superball.io.sensor_log). Same seed, same result.")  # fmt: skip


def _pair(text: str, name: str) -> tuple[float, float]:
    try:
        x, y = (float(v) for v in text.split(","))
    except ValueError:
        raise ValueError(f"{name} {text!r}: expected X,Y in metres, e.g. -3,-3") from None
    return x, y


def load_anchors(path: str) -> np.ndarray:
    """Anchor positions (A, 3) [m] from a JSON list of [x, y, z] or a CSV with x,y,z per line."""
    p = Path(path)
    if not p.is_file():
        raise FileNotFoundError(f"--anchors {path}: no such file")
    try:
        a = np.array(json.loads(p.read_text()), float) if p.suffix == ".json" else np.loadtxt(p, delimiter=",", ndmin=2)
    except (ValueError, json.JSONDecodeError) as e:
        raise ValueError(
            f"--anchors {path}: expected [[x, y, z], ...] (JSON) or x,y,z lines (CSV) in metres ({e})"
        ) from None
    if a.ndim != 2 or a.shape[1] != 3 or len(a) < 4 or not np.isfinite(a).all():
        raise ValueError(f"--anchors {path}: got shape {a.shape}; need at least 4 finite anchors of 3 coordinates [m]")
    return a


def cmd_record(args) -> int:
    from superball.estimation.record import RecordConfig, record

    cfg = RecordConfig(robot=args.robot, scenario=args.scenario, duration=args.duration, seed=args.seed,
                       hardware_seed=args.hardware_seed, ranging=args.ranging, rate=args.rate, sigma=args.sigma,
                       rejection=args.rejection, start=_pair(args.start, "--start"), segment=args.segment,
                       failed_imus=tuple(args.failed_imu))  # fmt: skip
    out = Path(args.out or f"runs/record/{args.scenario}.mcap")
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


def cmd_calibrate(args) -> int:
    from superball.estimation.logs import calibrate_log, save_calibration
    from superball.io.sensor_log import read_sensor_log
    from superball.model import get_robot

    log = read_sensor_log(args.log, topics=["/sensors/uwb"])
    robot = get_robot(args.robot or log.setup["robot"])
    cal = calibrate_log(log, robot, args.period, not args.no_measured, args.max_iter, args.loss, args.offsets)
    out = Path(args.out or Path(args.log).with_suffix(".calibration.json"))
    save_calibration(cal, out)
    for w in cal["warnings"]:
        print(f"warning: {w}")
    print(f"{robot.name}: calibrated {len(cal['anchors'])} anchors and {np.size(cal['anchor_offsets'])} anchor "
          f"offsets from {cal['samples']} samples ({cal['used_ranges']} ranges; hand-measured anchors "
          f"{cal['measured_anchors'] or 'none'}) in {cal['iterations']} iterations, {cal['wall_s']:.1f} s; "
          f"residual RMS {cal['residual_rms_m'] * 100:.1f} cm -> {out}")  # fmt: skip
    if "truth" in cal:
        t = cal["truth"]
        print(f"  vs truth: anchors {t['anchor_rms_aligned_m'] * 100:.1f} cm RMS after alignment "
              f"(max {t['anchor_max_aligned_m'] * 100:.1f} cm; target <= 5 cm), anchor offsets "
              f"{t['anchor_offset_rms_m'] * 100:.1f} cm RMS, module offsets {t['robot_offset_rms_m'] * 100:.1f} cm RMS; "
              f"thesis: self-calibrated anchors ~20 cm from tape measurements")  # fmt: skip
    return 0


def _settings(args, n_anchors: int):
    from superball.estimation.tracker import FilterSettings
    from superball.estimation.ukf import UKFParams

    kw = dict(sigma_range=args.sigma_range, sigma_axis=args.sigma_axis, q_pos=args.q_pos, q_vel=args.q_vel,
              gate=None if args.gate <= 0 else args.gate, internal_dt=args.internal_dt, backend=args.backend,
              ukf=UKFParams(args.alpha, args.beta, args.kappa), init=args.init, per_cycle=not args.per_message)  # fmt: skip
    return FilterSettings.named(args.setting, n_anchors, **kw)


def cmd_estimate(args) -> int:
    from superball.estimation.logs import load_calibration, truth_calibration
    from superball.estimation.study import plot_global, plot_local, plot_overview, run_filter, write_estimate
    from superball.io.sensor_log import read_sensor_log
    from superball.model import get_robot

    log = read_sensor_log(args.log)
    robot = get_robot(args.robot or log.setup["robot"])
    n, na = robot.n_nodes, int(log.setup["n_anchors"])
    if args.calibration == "truth":
        calib = truth_calibration(log)
    else:
        cal_path = Path(args.calibration) if args.calibration else None
        if cal_path is None:
            raise ValueError(
                "--calibration FILE is required (from `superball calibrate LOG`), or 'truth' for a simulated log"
            )
        calib = load_calibration(cal_path, n, na)
    out = Path(args.out or Path("runs/estimate") / Path(args.log).stem)
    out.mkdir(parents=True, exist_ok=True)
    settings = _settings(args, na)
    est, ev = run_filter(log, robot, calib, settings, progress=not args.quiet)
    write_estimate(out / "estimate.mcap", log, est)
    wall = est["wall_per_update_s"]
    summary = {"log": str(args.log), "setting": args.setting, "messages": int(len(est["time"])),
               "wall_per_message_ms_median": float(np.median(wall) * 1e3),
               "ranges_used_mean": float(est["used"].mean()), "ranges_gated_mean": float(est["gated"].mean()),
               "accuracy": ev}  # fmt: skip
    (out / "summary.json").write_text(json.dumps(summary, indent=1, default=float))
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
              f"(target <= 10), converged after {ev['converge_s']:.1f} s, bottom face right {ev['bottom_face_correct']:.0%}")  # fmt: skip
    return 0


def cmd_study(args) -> int:
    from superball.estimation.study import run_study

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
                  f"{ev['com_error_max_m'] * 100:5.1f} cm {ev['converge_s']:7.1f} s {ev['bottom_face_correct']:7.0%}")  # fmt: skip
    print(f"global run: {s['global']['face_changes']} face changes. Targets (global, full): end caps <= 5 cm, CoM <= 10 cm. "
          f"Thesis: plots only (Figs 5.5-5.7). {time.perf_counter() - t0:.0f} s -> {args.out}/summary.json, fig5_*.png")  # fmt: skip
    return 0


def _filter_args(p) -> None:
    from superball.estimation.tracker import SETTINGS

    p.add_argument("--setting", default="full", choices=SETTINGS,
                   help="full; no_imu (ranges only); constant_offsets (every offset = their median); four_anchors "
                        "(anchors 0, 2, 4, 6 only) (default: full)")  # fmt: skip
    p.add_argument("--sigma-range", type=float, default=0.03, help="range noise std of the filter [m] (default: 0.03)")
    p.add_argument("--sigma-axis", type=float, default=0.05,
                   help="IMU strut-axis noise std (unit-vector components ~ rad) (default: 0.05)")  # fmt: skip
    p.add_argument("--q-pos", type=float, default=0.02,
                   help="process noise of positions [m/sqrt(s)]: covariance q^2 dt per prediction (default: 0.02)")  # fmt: skip
    p.add_argument("--q-vel", type=float, default=0.3, help="process noise of velocities [m/s/sqrt(s)] (default: 0.3)")
    p.add_argument("--gate", type=float, default=4.0,
                   help="drop a measurement whose innovation exceeds GATE predicted stds; <= 0 = no gating (default: 4)")  # fmt: skip
    p.add_argument("--internal-dt", type=float, default=0.005, help="spring-mass model step [s] (default: 0.005)")
    p.add_argument("--backend", default="jax", choices=["jax", "numpy"], help="spring-mass backend (default: jax)")
    p.add_argument("--alpha", type=float, default=0.0139, help="UKF sigma-point spread (default: 0.0139, thesis)")
    p.add_argument("--beta", type=float, default=2.0, help="UKF prior-distribution parameter (default: 2, thesis)")
    p.add_argument("--kappa", type=float, default=0.0, help="UKF secondary scaling (default: 0, thesis)")
    p.add_argument("--init", default="rigid", choices=["rigid", "design"],
                   help="initial state: rigid fit to the first anchor ranges, or the design shape at the origin "
                        "(a poor start) (default: rigid)")  # fmt: skip
    p.add_argument(
        "--per-message",
        action="store_true",
        help="one update per fused 10 Hz message instead of one per ranging cycle at its own time",
    )


def add_parser(sub) -> None:
    from superball.estimation.record import SCENARIOS

    r = sub.add_parser(
        "record", help="simulate a run and record all sensors to an MCAP sensor log (§5.1)", epilog=EPILOG
    )
    r.add_argument("--robot", default="superball-v1", help="built-in robot or robot YAML file (default: superball-v1)")
    r.add_argument("--scenario", default="global", choices=SCENARIOS,
                   help="global: stepwise face rolls; local: robot still, two actuators on stepwise sines; "
                        "calibration: minutes of rolls across the anchor field (default: global)")  # fmt: skip
    r.add_argument("--duration", type=float, default=30.0, help="recording length [s] (default: 30)")
    r.add_argument("--seed", type=int, default=0, help="noise, packet losses and starts (default: 0)")
    r.add_argument("--hardware-seed", type=int, default=0,
                   help="module clocks and antenna-delay offsets, shared by all runs of one setup (default: 0)")  # fmt: skip
    r.add_argument(
        "--ranging", default="broadcast", choices=["broadcast", "pairwise"], help="UWB schedule (default: broadcast)"
    )
    r.add_argument("--rate", type=float, default=15.0, help="ranging cycle rate [Hz] (default: 15)")
    r.add_argument("--sigma", type=float, default=0.03, help="range noise std [m] (default: 0.03)")
    r.add_argument("--rejection", type=float, default=0.5, help="share of packets rejected, 0-0.9 (default: 0.5)")
    r.add_argument("--start", default="-3,-3", help="X,Y start of the global run [m] (default: -3,-3)")
    r.add_argument("--anchors", default=None, metavar="FILE",
                   help="anchor positions [m]: JSON [[x, y, z], ...] or CSV x,y,z lines (default: 8 anchors over 91 m^2 "
                        "at 0.2-2.5 m)")  # fmt: skip
    r.add_argument("--segment", type=float, default=20.0, help="length of each calibration segment [s] (default: 20)")
    r.add_argument(
        "--failed-imu", action="append", default=[], metavar="NODE", help="end cap whose IMU reads nothing; repeatable"
    )
    r.add_argument("--out", default=None, help="output .mcap (default: runs/record/SCENARIO.mcap)")
    r.add_argument("--quiet", action="store_true", help="no progress bar")
    r.set_defaults(func=cmd_record)

    c = sub.add_parser("calibrate", help="self-calibrate anchors and offsets from a sensor log (§5.1.3)", epilog=EPILOG)
    c.add_argument("log", help="sensor log (.mcap) with a few minutes of motion")
    c.add_argument("--robot", default=None, help="robot (default: the one named in the log)")
    c.add_argument(
        "--period", type=float, default=0.5, help="one ranging cycle per PERIOD seconds is used [s] (default: 0.5)"
    )
    c.add_argument(
        "--no-measured", action="store_true", help="ignore the log's hand-measured anchors (gauge from anchors 0-2)"
    )
    c.add_argument(
        "--loss",
        default="cauchy",
        choices=["cauchy", "soft_l1", "huber", "linear"],
        help="robust loss (default: cauchy)",
    )
    c.add_argument(
        "--max-iter", type=int, default=300, help="Levenberg-Marquardt iteration limit, all stages (default: 300)"
    )
    c.add_argument(
        "--offsets",
        default="module",
        choices=["module", "pair"],
        help="offset model: module (o_ja = d_j + d_a, one antenna delay per device) or pair (one free "
        "offset per module-anchor pair, as in the thesis) (default: module)",
    )
    c.add_argument("--out", default=None, help="calibration file (default: LOG with .calibration.json)")
    c.set_defaults(func=cmd_calibrate)

    e = sub.add_parser(
        "estimate", help="UKF state estimation of a sensor log (§5.2); estimates back as MCAP", epilog=EPILOG
    )
    e.add_argument("log", help="sensor log (.mcap)")
    e.add_argument("--calibration", default=None,
                   help="calibration file from `superball calibrate`, or 'truth' for a simulated log's true values")  # fmt: skip
    e.add_argument("--robot", default=None, help="robot (default: the one named in the log)")
    _filter_args(e)
    e.add_argument("--out", default=None, help="run folder (default: runs/estimate/LOGNAME)")
    e.add_argument("--quiet", action="store_true", help="no progress bar")
    e.set_defaults(func=cmd_estimate)

    s = sub.add_parser("estimation-study", help="the §5.3 evaluation: calibration, local and global tracking, 4 settings",
                       epilog=EPILOG)  # fmt: skip
    s.add_argument("--out", default="runs/estimation", help="run folder (default: runs/estimation)")
    s.add_argument("--seed", type=int, default=0, help="seed of the three recordings (default: 0)")
    s.add_argument(
        "--calibration-duration",
        type=float,
        default=200.0,
        help="calibration recording [s] (default: 200 = 400 samples)",
    )
    s.add_argument("--local-duration", type=float, default=30.0, help="local-tracking run [s] (default: 30)")
    s.add_argument("--global-duration", type=float, default=30.0, help="global-tracking run [s] (default: 30)")
    s.add_argument("--quiet", action="store_true", help="no progress bars")
    s.set_defaults(func=cmd_study)
