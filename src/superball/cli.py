"""``superball`` command line: robots, export-mjcf, sim, view, landing, locomotion, safety, state estimation."""

from __future__ import annotations

import argparse
import os
import sys
from pathlib import Path

os.environ.setdefault("MUJOCO_GL", "egl")  # before mujoco is imported, for offscreen video

EPILOG = "All quantities are SI (m, kg, s, N). Errors name the file, field and value."


def float_list(text: str, option: str, example: str) -> list[float]:
    """Comma-separated numbers of a command-line option, or a clear error naming it."""
    try:
        return [float(v) for v in text.split(",")]
    except ValueError:
        raise ValueError(f"{option} {text!r}: give comma-separated numbers, e.g. {example}") from None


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
            raise ValueError(f"--dead-motor {item!r}: expected CABLE=MODE, e.g. c4=held")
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
    if args.output == "-":
        sys.stdout.write(xml)
    else:
        Path(args.output).write_text(xml)
        print(f"wrote {args.output} ({robot.name} on {terrain.name})")
    return 0


def cmd_sim(args) -> int:
    from superball.run import RunConfig, simulate

    robot, terrain, world, variant = _build(args)
    face = args.face if args.face in (None, "random") else int(args.face)
    cfg = RunConfig(args.controller, args.duration, args.seed, face, args.yaw, args.video, args.safety)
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


def parser() -> argparse.ArgumentParser:
    p = argparse.ArgumentParser(prog="superball", description="SUPERball tensegrity toolkit.", epilog=EPILOG)
    sub = p.add_subparsers(dest="command", required=True)
    r = sub.add_parser("robots", help="table of built-in robots with key parameters", epilog=EPILOG)
    r.add_argument("--yaml", metavar="NAME", help="print the explicit YAML description of built-in NAME instead")
    r.set_defaults(func=cmd_robots)
    e = sub.add_parser("export-mjcf", help="write the MuJoCo MJCF model of a robot on a terrain", epilog=EPILOG)
    _robot_args(e)
    e.add_argument("-o", "--output", default="-", help="output XML file, '-' for stdout (default: -)")
    e.set_defaults(func=cmd_export)
    s = sub.add_parser("sim", help="simulate a controller and write a run folder", epilog=EPILOG)
    _robot_args(s)
    s.add_argument(
        "--controller",
        default="roll",
        help="roll[:amount=M,move_time=S,relax_time=S,start=K] (open-loop flops along the v1 ring; "
        "defaults 0.35 m, 2 s, 2 s, 0); flop[:cable=NAME,amount=M,start=S] (single flop); "
        "sines[:amplitude=M,frequency=HZ]; stepwise[:move_time=S,relax_time=S,steer=M,steer_face=K] (closed-loop "
        "v1 stepwise controller, packaged configurations); rolling[:seed=N,configs=FILE] (face-triggered "
        "rolling gait, superball rolling); gait:FILE (a saved open-loop policy, e.g. best_gait.json "
        "from superball coevolve); policy:FILE (a learned MDGPS policy.npz from superball mdgps train); hold "
        "(default: roll)",
    )
    s.add_argument("--duration", type=float, default=30.0, help="simulated time [s] (default: 30)")
    s.add_argument("--seed", type=int, default=0, help="seed for random reset choices (default: 0)")
    s.add_argument("--face", default=None, help="starting face index or 'random' (default: robot's default face)")
    s.add_argument("--yaw", type=float, default=0.0, help="heading offset at reset [rad] (default: 0)")
    s.add_argument("--out", default="runs/sim", help="run folder (default: runs/sim)")
    s.add_argument("--video", action="store_true", help="also render video.mp4 offscreen (needs EGL or OSMesa)")
    s.add_argument("--safety", default=None, metavar="DIR",
                   help="safety database (superball safety build): only commands with static cable tensions below "
                        "its limit reach the motors; DIR: unsafe commands replaced by the nearest safe database action (the thesis's layer); ray:DIR: by the command scaled towards nominal until safe (default: none)")  # fmt: skip
    s.add_argument("--quiet", action="store_true", help="no progress bar")
    s.set_defaults(func=cmd_sim)
    v = sub.add_parser("view", help="open the interactive MuJoCo viewer (needs a display)", epilog=EPILOG)
    _robot_args(v)
    v.set_defaults(func=cmd_view)
    from superball.landing.study import add_parser as add_landing

    add_landing(sub)
    from superball.learning.study import add_parser as add_locomotion

    add_locomotion(sub)
    from superball.control.safety_cli import add_parser as add_safety

    add_safety(sub)
    from superball.estimation.cli import add_parser as add_estimation

    add_estimation(sub)
    from superball.learning.mdgps.cli import add_parser as add_mdgps

    add_mdgps(sub)
    return p


def main(argv: list[str] | None = None) -> int:
    args = parser().parse_args(argv)
    from superball.model import TensegrityError
    from superball.physics.mujoco_sim import SimulationUnstable
    from superball.physics.terrain import TerrainError

    try:
        return args.func(args)
    except (TensegrityError, TerrainError, ValueError, KeyError, FileNotFoundError) as e:
        msg = e.args[0] if isinstance(e, KeyError) and e.args else e
        print(f"error: {msg}", file=sys.stderr)
        return 2
    except SimulationUnstable as e:
        print(f"error: {e}", file=sys.stderr)
        return 3


if __name__ == "__main__":
    sys.exit(main())
