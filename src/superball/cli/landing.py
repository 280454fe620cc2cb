"""`superball landing` commands."""

from __future__ import annotations

import argparse

from superball.cli.common import lazy
from superball.thesis import SAFE_G

EPILOG = (
    "All quantities are SI (m, kg, s, N); accelerations in G = 9.81 m/s^2. The G load is the payload's "
    "specific force |a - g| (what an accelerometer in it reads), SAE J211 CFC-filtered."
)


def _common(p: argparse.ArgumentParser, out: str, speed: float = 15.0, rod_length: float = 1.5,
            physics_dt: float = 2.5e-4, contact_timeconst: float = 1e-3) -> None:  # fmt: skip
    p.add_argument(
        "--robot", default="probe", help="built-in probe or a probe YAML file with a payload (default: probe)"
    )
    p.add_argument(
        "--rod-length", type=float, default=rod_length, help=f"probe rod length [m] (default: {rod_length:g})"
    )
    p.add_argument("--outer-pretension", type=float, default=2000.0,
                   help="probe outer-cable pretension [N] (not in the thesis; default: 2000)")  # fmt: skip
    p.add_argument("--payload-pretension", type=float, default=500.0,
                   help="probe payload-cable pretension [N] (not in the thesis; default: 500)")  # fmt: skip
    p.add_argument("--speed", type=float, default=speed, help=f"impact speed [m/s] (default: {speed:g})")
    p.add_argument("--gravity", type=float, default=1.0, help="gravity as a multiple of 9.81 m/s^2 (default: 1.0)")
    p.add_argument("--physics-dt", type=float, default=physics_dt, help=f"MuJoCo step [s] (default: {physics_dt:g})")
    p.add_argument("--contact-timeconst", type=float, default=contact_timeconst,
                   help=f"ground contact time constant [s], >= 2 x physics-dt (default: {contact_timeconst:g})")  # fmt: skip
    p.add_argument("--friction", type=float, default=1.0, help="ground friction coefficient (default: 1.0)")
    p.add_argument("--cfc", type=float, default=60.0,
                   help="SAE J211 channel frequency class of the acceleration filter [Hz], 0 = raw (default: 60)")  # fmt: skip
    p.add_argument("--g-limit", type=float, default=SAFE_G, help=f"safe peak G load (default: {SAFE_G:g})")
    p.add_argument("--max-duration", type=float, default=0.6, help="longest simulated time per drop [s] (default: 0.6)")
    p.add_argument("--out", default=out, help=f"run folder (default: {out})")


def add_parser(sub) -> None:
    land = sub.add_parser("landing", help="landing studies: E-L cross-validation, drop tests, rod sweep, orientation "
                          "map (thesis ch. 3)", epilog=EPILOG)  # fmt: skip
    ls = land.add_subparsers(dest="landing_command", required=True)
    from superball.thesis import XVAL_ROD_LENGTH, XVAL_SPEED

    x = ls.add_parser("xval", help="MuJoCo vs Euler-Lagrange payload trajectories at impact (Figs 3.4-3.6)",
                      epilog=EPILOG)  # fmt: skip
    _common(x, "runs/landing-xval", XVAL_SPEED, XVAL_ROD_LENGTH, 5e-5, 2e-4)
    x.add_argument("--el-dt", type=float, default=5e-5, help="Euler-Lagrange RK4 step [s] (default: 5e-05)")
    x.set_defaults(func=lazy("superball.experiments.landing", "cmd_xval"))
    d = ls.add_parser("drop", help="one drop test: G load, cable forces, payload collisions (§3.4)", epilog=EPILOG)
    _common(d, "runs/landing-drop")
    d.add_argument("--orientation", default="35,45",
                   help="DEGX,DEGZ (rotate the design geometry about X, then about Z; thesis 35,45), 'face', or "
                   "quat:w,x,y,z (default: 35,45)")  # fmt: skip
    d.set_defaults(func=lazy("superball.experiments.landing", "cmd_drop"))
    r = ls.add_parser("rods", help="peak G and cable force vs rod length (Fig. 3.7)", epilog=EPILOG)
    _common(r, "runs/landing-rods")
    r.add_argument("--orientation", default="35,45", help="as for `landing drop` (default: 35,45)")
    r.add_argument("--min", type=float, default=1.0, help="shortest rod [m] (default: 1.0)")
    r.add_argument("--max", type=float, default=4.0, help="longest rod [m] (default: 4.0)")
    r.add_argument("--step", type=float, default=0.25, help="rod-length step [m] (default: 0.25)")
    r.add_argument("--lengths", default=None, help="explicit comma-separated rod lengths [m] (overrides min/max/step)")
    r.add_argument("--quiet", action="store_true", help="no progress bar")
    r.set_defaults(func=lazy("superball.experiments.landing", "cmd_rods"))
    o = ls.add_parser("orientations", help="landing-orientation map over SO(3) (Fig. 3.8); resumable", epilog=EPILOG)
    _common(o, "runs/landing-orientations", rod_length=4.0)
    o.add_argument("--count", type=int, default=2000, help="orientations, uniform over SO(3) (default: 2000)")
    o.add_argument("--seed", type=int, default=0, help="sampling seed (default: 0)")
    o.add_argument("--workers", type=int, default=None, help="local worker processes (default: all cores)")
    o.add_argument("--ray", default=None, metavar="ADDRESS",
                   help="run on a Ray cluster: 'auto', 'local' or ray://HOST:PORT (needs superball[cluster])")  # fmt: skip
    o.add_argument("--quiet", action="store_true", help="no progress bar")
    o.set_defaults(func=lazy("superball.experiments.landing", "cmd_orientations"))
