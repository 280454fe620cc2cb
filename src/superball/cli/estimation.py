"""`superball estimation` commands."""

from __future__ import annotations

from superball.cli.common import lazy

EPILOG = ("All quantities are SI (m, s, rad; magnetometer in uT). Sensor logs are MCAP (schema "
          "superball.sensors/1, see superball.io.sensor_log). Same seed, same result.")  # fmt: skip


def _filter_args(p) -> None:
    from superball.choices import TRACKER_SETTINGS as SETTINGS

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
    from superball.choices import RECORD_SCENARIOS as SCENARIOS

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
    r.set_defaults(func=lazy("superball.experiments.estimation", "cmd_record"))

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
    c.set_defaults(func=lazy("superball.experiments.estimation", "cmd_calibrate"))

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
    e.set_defaults(func=lazy("superball.experiments.estimation", "cmd_estimate"))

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
    s.set_defaults(func=lazy("superball.experiments.estimation", "cmd_study"))
