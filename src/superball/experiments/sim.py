"""One simulation run into a run folder: config, summary, MCAP log, figure, optional video."""

from __future__ import annotations

import sys
import time
from dataclasses import asdict, dataclass, fields
from pathlib import Path

import numpy as np
from tqdm.auto import tqdm

from superball.control import make_controller
from superball.control.safety import safe_wrapper
from superball.control.safety.dynamic import DynamicFilter
from superball.experiments.configs import RunConfig
from superball.io.figures import pyplot
from superball.io.live import LiveView
from superball.io.mcap_log import RunLog
from superball.io.runfolder import meta, write_json
from superball.io.video import VideoWriter
from superball.model import Tensegrity
from superball.physics.mjcf import Variant, World
from superball.physics.mujoco_sim import SimulationUnstable, Simulator
from superball.physics.terrain import Terrain


def simulate(robot: Tensegrity, terrain: Terrain, world: World, variant: Variant, cfg: RunConfig,
             out: str | Path, progress: bool = True, live_port: int | None = None) -> SimSummary:  # fmt: skip
    """Run ``cfg.controller`` (None: ``roll`` on a robot with a ring pattern, else ``hold``) on ``robot`` for
    ``cfg.duration`` s; write the run folder; return the summary. With ``live_port`` the run is streamed to
    Foxglove on that port (:class:`~superball.io.live.LiveView`) and paced to real time.

    On Ctrl-C the files written so far are closed properly and the summary says ``interrupted``.
    """

    sim = Simulator(robot, terrain, world, variant)
    spec = cfg.controller or ("roll" if robot.ring else "hold")
    controller = make_controller(spec, sim.robot)
    if cfg.safety:
        controller = safe_wrapper(controller, sim.robot, cfg.safety)
    if cfg.dynamic_filter is not None:
        controller = DynamicFilter(controller, sim, margin=cfg.dynamic_filter)
    out = Path(out)  # made once the inputs are known good
    out.mkdir(parents=True, exist_ok=True)
    config = {"robot": robot.name, "robot_source": robot.source, "terrain": repr(terrain), "world": asdict(world),
              "variant": asdict(variant), "run": {**{f.name: getattr(cfg, f.name) for f in fields(RunConfig)}, "controller": spec}}  # fmt: skip
    write_json(out / "config.json", config, indent=2)
    state = sim.reset(seed=cfg.seed, face=cfg.start_face, yaw=cfg.yaw_rad)
    n_steps = int(round(cfg.duration / sim.control_dt))
    coms, faces, peak, error, interrupted = [state.com], [state.bottom_face], 0.0, None, False
    video = None
    if cfg.video:
        video = VideoWriter(out / "video.mp4", sim, fps=int(round(1 / sim.control_dt)))
    live = None
    if live_port is not None:
        live = LiveView(sim.robot, sim.cable_ends, sim.terrain, port=live_port)
        print(f"live view: open {live.url} in Foxglove (Open connection -> Foxglove WebSocket)", file=sys.stderr)
    t0 = time.perf_counter()
    with RunLog(out / "log.mcap", sim) as log:
        targets = controller(0.0, state)
        log.write(state, targets)
        try:
            for _ in tqdm(range(n_steps), desc="sim", unit="step", disable=not progress, leave=False):
                targets = controller(sim.time, state)
                state = sim.step(targets)
                log.write(state, targets)
                if live is not None:
                    live.show(state.time, state.node_pos, state.payload_pos, state.cable_tension, state.com)
                    ahead = state.time - (time.perf_counter() - t0)
                    if ahead > 0:
                        time.sleep(ahead)
                if video:
                    video.capture()
                coms.append(state.com)
                peak = max(peak, float(state.cable_tension.max()))
                if state.bottom_face != faces[-1]:
                    faces.append(state.bottom_face)
        except SimulationUnstable as e:
            error = str(e)
        except KeyboardInterrupt:
            interrupted = True
        finally:
            if video:
                video.close()
            if live is not None:
                live.close()
    wall = time.perf_counter() - t0
    path = np.array(coms)
    summary = _summary(robot, sim, path, faces, peak, wall, error, interrupted)
    write_json(out / "summary.json", summary.to_json(), indent=2)
    write_json(out / "meta.json", {**meta(), "wall_time_s": wall}, indent=2)
    plot_com_path(path, out / "com_path.png", f"{robot.name} on {terrain.name}: {spec}")
    return summary


@dataclass(frozen=True)
class SimSummary:
    """The headline numbers of one ``superball sim`` run, written as ``summary.json``.

    Attributes:
        robot / terrain: their names.
        simulated_time_s: simulated time [s] (shorter than asked when the run stopped early).
        distance_m: centre-of-mass displacement in the ground plane, start to end [m].
        forward_m: its component along +x [m].
        speed_m_per_min: ``distance_m`` per minute of simulated time [m/min].
        faces_visited: bottom faces in the order the robot lay on them.
        face_changes: ``len(faces_visited) - 1``.
        peak_tension_N: largest cable tension at the 10 Hz control steps [N].
        safe_tension_N: the motors' safe tension [N] (None when the robot has no motor with one).
        safe_limit: the safe-limit exceedances over every physics substep (count, largest, when, which
            cable: :class:`~superball.physics.mujoco_sim.SafeLimitRecord`).
        wall_time_s: wall-clock time of the stepping loop [s]; real_time_factor: simulated / wall time.
        unstable: the instability message when the simulation became unstable, else None.
        interrupted: the run was stopped by Ctrl-C.
    """

    robot: str
    terrain: str
    simulated_time_s: float
    distance_m: float
    forward_m: float
    speed_m_per_min: float
    faces_visited: list[int]
    face_changes: int
    peak_tension_N: float
    safe_tension_N: float | None
    safe_limit: dict
    wall_time_s: float
    real_time_factor: float | None
    unstable: str | None
    interrupted: bool

    def to_json(self) -> dict:
        return asdict(self)


def _summary(robot, sim, coms, faces, peak, wall, error, interrupted) -> SimSummary:
    sim_time = (len(coms) - 1) * sim.control_dt
    distance = float(np.linalg.norm(coms[-1, :2] - coms[0, :2]))
    return SimSummary(
        robot=robot.name,
        terrain=sim.terrain.name,
        simulated_time_s=round(sim_time, 6),
        distance_m=distance,
        forward_m=float(coms[-1, 0] - coms[0, 0]),
        speed_m_per_min=distance / sim_time * 60 if sim_time > 0 else 0.0,
        faces_visited=faces,
        face_changes=len(faces) - 1,
        peak_tension_N=peak,
        safe_tension_N=robot.safe_limit if np.isfinite(robot.safe_limit) else None,
        safe_limit=sim.limits.as_dict(),
        wall_time_s=wall,
        real_time_factor=sim_time / wall if wall > 0 else None,
        unstable=error,
        interrupted=interrupted,
    )


def plot_com_path(coms: np.ndarray, path: Path, title: str) -> None:
    """PNG of the centre-of-mass path in the ground plane, (n, 3) [m]."""

    plt = pyplot()

    fig, ax = plt.subplots(figsize=(6, 4.5))
    (line,) = ax.plot(coms[:, 0], coms[:, 1], label="centre of mass")
    ax.plot(coms[0, 0], coms[0, 1], "s", ms=6, mfc="white", color=line.get_color(), label="start")
    ax.plot(coms[-1, 0], coms[-1, 1], "o", ms=6, color=line.get_color(), label="end")
    ax.set_xlabel("x [m]")
    ax.set_ylabel("y [m]")
    ax.set_aspect("equal", adjustable="datalim")
    ax.grid(alpha=0.3)
    ax.legend()
    ax.set_title(title, fontsize=9)
    fig.tight_layout()
    fig.savefig(path, dpi=120)
    plt.close(fig)
