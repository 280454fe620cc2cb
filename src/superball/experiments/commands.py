"""The commands that are not studies: robots, export-mjcf, sim, view.

Each takes its config (:mod:`superball.experiments.configs`) and returns the exit code.
"""

from __future__ import annotations

import os
import sys
from pathlib import Path

from superball.errors import UserError
from superball.experiments.configs import ExportMjcfConfig, RobotsConfig, SimConfig, ViewConfig
from superball.experiments.sim import simulate
from superball.io.runfolder import write_text
from superball.model import REGISTRY, get_robot, to_yaml
from superball.physics.mjcf import Variant, World, build_mjcf, stable_physics_dt
from superball.physics.mujoco_sim import SafeLimitRecord, Simulator
from superball.physics.terrain import terrain_from_spec


def _build(args):
    """Robot, terrain, world and variant of the shared robot options."""

    params = {} if args.rod_length is None else {"rod_length": args.rod_length}
    robot = get_robot(args.robot, **params)
    terrain = terrain_from_spec(args.terrain)
    dt = stable_physics_dt(robot) if args.physics_dt is None else args.physics_dt
    world = World(gravity_scale=args.gravity_scale, physics_dt=dt, integrator=args.integrator)
    dead = {}
    for item in args.dead_motor:
        name, eq, mode = item.partition("=")
        if not eq:
            raise UserError(f"--dead-motor {item!r}: expected CABLE=MODE, e.g. c4=held")
        dead[name] = mode
    variant = Variant(args.mass_scale, dead, tuple(args.failed_end_cap))
    return robot, terrain, world, variant


def robots(args: RobotsConfig) -> int:
    """``superball robots``: the table of built-ins, or one as YAML."""

    if args.yaml:
        sys.stdout.write(to_yaml(get_robot(args.yaml)))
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


def export_mjcf(args: ExportMjcfConfig) -> int:
    """``superball export-mjcf``: DIR/model.xml (written whole or not at all), or stdout."""

    robot, terrain, world, variant = _build(args)
    xml = build_mjcf(robot, terrain, world, variant)
    if args.out == "-":
        sys.stdout.write(xml)
        return 0
    out = Path(args.out)
    out.mkdir(parents=True, exist_ok=True)
    write_text(out / "model.xml", xml)  # never a partial file where a good one was
    print(f"wrote {out / 'model.xml'} ({robot.name} on {terrain.name})")
    return 0


def _times(factor: float | None) -> str:
    """A real-time factor as people read it: 240x, 3.2x, 0.41x; "-" when not measured."""
    if not factor:
        return "-"
    return f"{factor:.0f}x" if factor >= 10 else f"{factor:.2g}x"


def sim(args: SimConfig) -> int:
    """``superball sim``: a run folder; exit 3 when the simulation became unstable, 130 on Ctrl-C."""
    robot, terrain, world, variant = _build(args)
    controller = args.controller or ("roll" if robot.ring else "hold")
    out = Path(args.out)
    s = simulate(robot, terrain, world, variant, args, out, progress=not args.quiet, live_port=args.live)
    print(f"{s.robot} on {s.terrain}, controller {controller}: {s.simulated_time_s:.1f} s simulated "
          f"in {s.wall_time_s:.2f} s ({_times(s.real_time_factor)} real time)")  # fmt: skip
    print(f"  distance {s.distance_m:.2f} m ({s.speed_m_per_min:.2f} m/min), {s.face_changes} face changes, "
          f"peak cable tension {max(s.peak_tension_N, (s.safe_limit or {}).get('largest_N') or 0):.0f} N (safe limit "
          f"{'none' if s.safe_tension_N is None else format(s.safe_tension_N, 'g') + ' N'})")  # fmt: skip
    files = ["summary.json", "config.json", "meta.json", "log.mcap", "com_path.png"] + (
        ["video.mp4"] if args.video else []
    )
    print(f"  files in {out}/: {', '.join(files)}  (open log.mcap in Foxglove to replay)")
    warning = SafeLimitRecord.warning(s.safe_limit, f"{s.robot}, controller {controller}")
    if warning:
        print(warning, file=sys.stderr)
    if s.unstable:
        print(f"  UNSTABLE: {s.unstable}", file=sys.stderr)
        return 3
    return 130 if s.interrupted else 0


def view(args: ViewConfig) -> int:
    """``superball view``: the interactive MuJoCo viewer."""
    if not (os.environ.get("DISPLAY") or os.environ.get("WAYLAND_DISPLAY")):
        print("error: superball view needs a display (DISPLAY is not set); use `superball sim --video` "
              "for an offscreen MP4 instead", file=sys.stderr)  # fmt: skip
        return 2
    os.environ.pop("MUJOCO_GL", None)
    import mujoco.viewer  # after MUJOCO_GL is unset: the viewer opens a window

    robot, terrain, world, variant = _build(args)
    sim = Simulator(robot, terrain, world, variant)
    sim.reset()
    mujoco.viewer.launch(sim.model, sim.data)
    return 0
