"""``superball`` command line: robots, export-mjcf, sim, view, landing, locomotion, safety, state estimation."""

from __future__ import annotations

import argparse
import importlib
import math
import os
import sys
from pathlib import Path

from superball.cli.common import EPILOG, out_option, quiet_option, seed_option
from superball.errors import UserError


def _robot_args(p: argparse.ArgumentParser) -> None:
    p.add_argument(
        "--robot",
        default="superball-v1",
        help="built-in robot name (see `superball robots`) or a robot YAML file (default: superball-v1)",
    )
    p.add_argument(
        "--rod-length", type=float, default=None, help="rod length [m] for the built-in 'probe' (default: 1.5)"
    )
    p.add_argument(
        "--terrain",
        default="flat",
        help="terrain spec NAME[:key=value,...]: flat; uphill:angle=DEG / downhill:angle=DEG "
        "(default 5 deg); slope:angle=DEG (+ rises along +x); rocky:roughness=M,feature_size=M,"
        "seed=N,extent=M (defaults 0.05 m, 0.5 m, 0, 25 m); crater:radius=M,depth=M,wall_angle=DEG "
        "(defaults 5 m, 1 m, 20 deg) (default: flat)",
    )
    p.add_argument("--gravity", type=float, default=1.0, help="gravity as a multiple of 9.81 m/s^2 (default: 1.0)")
    p.add_argument(
        "--physics-dt",
        type=float,
        default=0.01,
        help="physics step [s]; must divide the 0.1 s control period (default: 0.01)",
    )
    p.add_argument(
        "--integrator",
        default="Euler",
        choices=["Euler", "implicitfast", "implicit", "RK4"],
        help="MuJoCo integrator (default: Euler)",
    )
    p.add_argument("--mass-scale", type=float, default=1.0, help="multiply all masses, 'heavy robot' (default: 1.0)")
    p.add_argument(
        "--dead-motor",
        action="append",
        default=[],
        metavar="CABLE=MODE",
        help="make a motor dead: MODE held (locked at reset position), passive (nominal rest length) "
        "or slack (cable carries no tension); repeatable",
    )
    p.add_argument(
        "--failed-end-cap",
        action="append",
        default=[],
        metavar="NODE",
        help="end cap whose MTR failed (its motor goes passive); repeatable",
    )


def _build(args):
    from superball.model import get_robot
    from superball.physics.mjcf import Variant, World
    from superball.physics.terrain import terrain_from_spec

    params = {} if args.rod_length is None else {"rod_length": args.rod_length}
    robot = get_robot(args.robot, **params)
    terrain = terrain_from_spec(args.terrain)
    world = World(gravity_scale=args.gravity, physics_dt=args.physics_dt, integrator=args.integrator)
    dead = {}
    for item in args.dead_motor:
        name, eq, mode = item.partition("=")
        if not eq:
            raise UserError(f"--dead-motor {item!r}: expected CABLE=MODE, e.g. c4=held")
        dead[name] = mode
    variant = Variant(args.mass_scale, dead, tuple(args.failed_end_cap))
    return robot, terrain, world, variant


def cmd_robots(args) -> int:
    from superball.model import REGISTRY, builtin, to_yaml

    if args.yaml:
        sys.stdout.write(to_yaml(builtin(args.yaml)))
        return 0
    rows = [("name", "struts", "rod [m]", "mass [kg]", "motors", "k pass/act [N/m]", "pretension [N]",
             "stroke [m]", "speed [m/s]", "safe T [N]")]  # fmt: skip
    for name, entry in REGISTRY.items():
        t = entry.build()
        passive = [c.stiffness for c in t.cables if not c.actuated and c.ends[0] in t.node_names]
        act = [c for c in t.cables if c.actuated]
        pre = sorted({round(t.cable_pretension(c)) for c in t.cables if c.ends[0] in t.node_names})
        m = act[0].motor if act else None
        rows.append((
            name, str(len(t.rods)), f"{t.rod_length(t.rods[0]):.2f}", f"{t.total_mass:.1f}", str(len(act)),
            f"{passive[0] if passive else '-'}/{act[0].stiffness if act else '-'}", "/".join(map(str, pre)),
            f"{m.stroke:.2f}" if m else "-", f"{m.max_speed:.2f}" if m else "-", f"{m.safe_tension:g}" if m else "-",
        ))  # fmt: skip
    widths = [max(len(r[i]) for r in rows) for i in range(len(rows[0]))]
    for k, r in enumerate(rows):
        print("  ".join(c.ljust(w) for c, w in zip(r, widths)))
        if k == 0:
            print("  ".join("-" * w for w in widths))
    for name, entry in REGISTRY.items():
        print(f"{name}: {entry.summary}")
    print("Bare names (superball-v1, superball-v2, probe) give the newest revision.")
    return 0


def cmd_export(args) -> int:
    from superball.physics.mjcf import build_mjcf

    robot, terrain, world, variant = _build(args)
    xml = build_mjcf(robot, terrain, world, variant)
    if args.out == "-":
        sys.stdout.write(xml)
        return 0
    out = Path(args.out)
    out.mkdir(parents=True, exist_ok=True)
    tmp = out / "model.xml.tmp"
    tmp.write_text(xml)
    tmp.replace(out / "model.xml")  # never a partial file where a good one was
    print(f"wrote {out / 'model.xml'} ({robot.name} on {terrain.name})")
    return 0


def cmd_sim(args) -> int:
    from superball.experiments.sim import RunConfig, simulate

    robot, terrain, world, variant = _build(args)
    face = args.face if args.face in (None, "random") else int(args.face)
    cfg = RunConfig(args.controller, args.duration, args.seed, face, math.radians(args.yaw), args.video, args.safety)
    out = Path(args.out)
    s = simulate(robot, terrain, world, variant, cfg, out, progress=not args.quiet)
    print(f"{s['robot']} on {s['terrain']}, controller {args.controller}: {s['simulated_time_s']:.1f} s simulated "
          f"in {s['wall_time_s']:.2f} s ({s['real_time_factor']:.0f}x real time)")  # fmt: skip
    print(f"  distance {s['distance_m']:.2f} m ({s['speed_m_per_min']:.2f} m/min), {s['face_changes']} face changes, "
          f"peak cable tension {s['peak_tension_N']:.0f} N (safe limit {s['safe_tension_N']} N)")  # fmt: skip
    files = ["summary.json", "config.json", "meta.json", "log.mcap", "com_path.png"] + (
        ["video.mp4"] if args.video else []
    )
    print(f"  files in {out}/: {', '.join(files)}  (open log.mcap in Foxglove to replay)")
    if s["unstable"]:
        print(f"  UNSTABLE: {s['unstable']}", file=sys.stderr)
        return 3
    return 130 if s["interrupted"] else 0


def cmd_view(args) -> int:
    if not (os.environ.get("DISPLAY") or os.environ.get("WAYLAND_DISPLAY")):
        print("error: superball view needs a display (DISPLAY is not set); use `superball sim --video` "
              "for an offscreen MP4 instead", file=sys.stderr)  # fmt: skip
        return 2
    os.environ.pop("MUJOCO_GL", None)
    import mujoco.viewer

    from superball.physics.mujoco_sim import Simulator

    robot, terrain, world, variant = _build(args)
    sim = Simulator(robot, terrain, world, variant)
    sim.reset()
    mujoco.viewer.launch(sim.model, sim.data)
    return 0


#: command -> (module that adds its parser, one-line help); a command's module is imported only when it runs
COMMANDS: dict[str, tuple[str, str]] = {
    "robots": ("superball.cli.main", "table of built-in robots with key parameters"),
    "export-mjcf": ("superball.cli.main", "write the MuJoCo MJCF model of a robot on a terrain"),
    "sim": ("superball.cli.main", "simulate a controller and write a run folder"),
    "view": ("superball.cli.main", "open the interactive MuJoCo viewer (needs a display)"),
    "landing": ("superball.cli.landing", "landing studies: E-L cross-validation, drop tests, rod sweep, orientation map "
                "(thesis ch. 3)"),
    "faces": ("superball.cli.locomotion", "k-NN face detection from IMU data (§6.2)"),
    "stepwise": ("superball.cli.locomotion", "the stepwise detect-move/relax controller on flat ground (§6.2)"),
    "rolling": ("superball.cli.locomotion", "face-triggered rolling: ring-face configurations switched on landing, "
                "no relax; CMA-ES search for speed under the static 250 N limit"),
    "steer": ("superball.cli.locomotion", "left / straight / right rolls by squeezing a flank face (§6.1.2)"),
    "crater": ("superball.cli.locomotion", "crater escape: two-stage Monte Carlo, half actuators, CMA-ES (§6.3.1); "
               "resumable"),
    "coevolve": ("superball.cli.locomotion", "cooperative co-evolution of periodic step gaits (§6.3.2, Alg. 1); "
                 "resumable"),
    "table61": ("superball.cli.locomotion", "Table 6.1: distance per 60 s trial across terrains, gravities, failures; "
                "resumable"),
    "safety": ("superball.cli.safety", "safe-action database and nearest-safe-action lookup (§6.3.3)"),
    "record": ("superball.cli.estimation", "simulate a run and record all sensors to an MCAP sensor log (§5.1)"),
    "calibrate": ("superball.cli.estimation", "self-calibrate anchors and offsets from a sensor log (§5.1.3)"),
    "estimate": ("superball.cli.estimation", "UKF state estimation of a sensor log (§5.2); estimates back as MCAP"),
    "estimation-study": ("superball.cli.estimation", "the §5.3 evaluation: calibration, local and global tracking, "
                         "4 settings"),
    "mdgps": ("superball.cli.mdgps", "Mirror Descent Guided Policy Search (§6.3.3): train, evaluate, reality gap"),
}  # fmt: skip


def add_parser(sub) -> None:
    """The commands of this module: robots, export-mjcf, sim, view."""
    r = sub.add_parser("robots", help=COMMANDS["robots"][1], epilog=EPILOG)
    r.add_argument("--yaml", metavar="NAME", help="print the explicit YAML description of built-in NAME instead")
    r.set_defaults(func=cmd_robots)
    e = sub.add_parser("export-mjcf", help=COMMANDS["export-mjcf"][1], epilog=EPILOG)
    _robot_args(e)
    e.add_argument(
        "--out",
        default="runs/mjcf",
        metavar="DIR",
        help="run folder: writes DIR/model.xml; '-' prints the XML to stdout (default: runs/mjcf)",
    )
    e.set_defaults(func=cmd_export)
    s = sub.add_parser("sim", help=COMMANDS["sim"][1], epilog=EPILOG)
    _robot_args(s)
    s.add_argument(
        "--controller",
        default="roll",
        help="roll[:amount=M,move_time=S,relax_time=S,start=K] (open-loop flops along the v1 ring; "
        "defaults 0.35 m, 2 s, 2 s, 0); flop[:cable=NAME,amount=M,start=S] (single flop); "
        "sines[:amplitude=M,frequency=HZ]; stepwise[:move_time=S,relax_time=S,steer=M,steer_face=K] (closed-loop "
        "v1 stepwise controller, packaged configurations); rolling[:seed=N,configs=FILE,detect=classifier|state] "
        "(face-triggered rolling gait, superball rolling); gait:FILE (a saved open-loop policy, e.g. best_gait.json "
        "from superball coevolve); policy:FILE (a learned MDGPS policy.npz from superball mdgps train); hold "
        "(default: roll)",
    )
    s.add_argument("--duration", type=float, default=30.0, help="simulated time [s] (default: 30)")
    seed_option(s, what="seed for random reset choices")
    s.add_argument("--face", default=None, help="starting face index or 'random' (default: robot's default face)")
    s.add_argument("--yaw", type=float, default=0.0, help="heading offset at reset [deg] (default: 0)")
    out_option(s, "runs/sim")
    s.add_argument("--video", action="store_true", help="also render video.mp4 offscreen (needs EGL or OSMesa)")
    s.add_argument("--safety", default=None, metavar="DIR",
                   help="safety database (superball safety build): only commands with static cable tensions below "
                        "its limit reach the motors; DIR: unsafe commands replaced by the nearest safe database "
                        "action (the thesis's layer); ray:DIR: by the command scaled towards nominal until safe "
                        "(default: none)")  # fmt: skip
    quiet_option(s)
    s.set_defaults(func=cmd_sim)
    v = sub.add_parser("view", help=COMMANDS["view"][1], epilog=EPILOG)
    _robot_args(v)
    v.set_defaults(func=cmd_view)


def _version() -> str:
    from importlib.metadata import PackageNotFoundError, version

    try:
        return version("superball")
    except PackageNotFoundError:
        return "unknown (not installed)"


def parser(argv: list[str] | None = None, full: bool = False) -> argparse.ArgumentParser:
    """The command-line parser. Only the module of the command named in ``argv`` is imported (every
    other command gets a one-line stub), unless ``full`` (the documentation generator)."""
    p = argparse.ArgumentParser(prog="superball", description="SUPERball tensegrity toolkit.", epilog=EPILOG)
    p.add_argument("--version", action="version", version=f"superball {_version()}")
    sub = p.add_subparsers(dest="command", required=True, metavar="COMMAND")
    chosen = next((a for a in (argv or []) if not a.startswith("-")), None)
    modules = list(dict.fromkeys(m for m, _ in COMMANDS.values())) if full else [COMMANDS.get(chosen, (None,))[0]]
    loaded = set()
    for name, (module, hlp) in COMMANDS.items():
        if module in modules:
            if module not in loaded:
                importlib.import_module(module).add_parser(sub)
                loaded.add(module)
        else:
            sub.add_parser(name, help=hlp)
    return p


def main(argv: list[str] | None = None) -> int:
    """Run ``superball ARGV``; returns the exit code (0 ok, 2 bad input, 3 unstable simulation, 130 Ctrl-C)."""
    argv = list(sys.argv[1:] if argv is None else argv)
    args = parser(argv).parse_args(argv)
    if "func" not in args:  # a stub: the command's module was not loaded (cannot happen for a named command)
        raise RuntimeError(f"command {args.command!r} has no parser")
    os.environ.setdefault("MUJOCO_GL", "egl")  # before mujoco is imported, for offscreen video
    from superball.errors import UserError
    from superball.physics.mujoco_sim import SimulationUnstable

    try:
        return args.func(args)
    except (UserError, FileNotFoundError) as e:
        print(f"error: {e}", file=sys.stderr)
        return 2
    except SimulationUnstable as e:
        print(f"error: {e}", file=sys.stderr)
        return 3
    except KeyboardInterrupt:
        print("interrupted", file=sys.stderr)
        return 130


if __name__ == "__main__":
    sys.exit(main())
