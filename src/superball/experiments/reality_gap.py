"""Reality-gap check (§6.3.3, "hardware"): a learned policy and its open-loop mean on a perturbed robot.

The thesis ran its limited-observation policy on the real SUPERball: 12, 9 and 8 m in 100 s
trials (12 m was the range of the network), while the open-loop mean actions produced no useful
motion. No hardware here, so the "real" robot is the simulator with what differs on hardware
changed at once (:class:`Perturbation`): ground friction, the caps' rolling friction, mass,
cable speed, a command latency, a lossy 10 Hz link (each sensor reading and each motor command
lost with ``packet_loss``; a lost reading holds its last value, a motor whose command is lost
keeps its last target) and extra sensor noise. Controllers, each ``trials`` x ``duration``:

* ``policy``: the learned policy closed loop on the perturbed robot (through the link);
* ``open_loop``: the policy's actions recorded closed loop on the *nominal* robot from the same
  start, replayed open loop on the perturbed robot (through the link);
* ``stepwise``: the hand-engineered stepwise controller on the perturbed robot (through the link);
* ``policy_nominal``: the learned policy on the nominal robot (the simulator result, for scale).
"""

from __future__ import annotations

import json
from dataclasses import asdict, dataclass
from pathlib import Path

import numpy as np

from superball.choices import GAP_CONTROLLERS
from superball.control.base import Controller, as_controller
from superball.control.episode import EpisodeResult, run_controller
from superball.control.packaged import resolve
from superball.control.policies import OpenLoop, load_policy_controller
from superball.control.safety import index_tag
from superball.errors import UserError
from superball.experiments.configs import Perturbation
from superball.experiments.table61 import stepwise_controller
from superball.io.figures import paths_figure
from superball.io.runfolder import write_json
from superball.model import get_robot
from superball.parallel import run_tasks
from superball.physics.mjcf import Variant, World
from superball.physics.mujoco_sim import Simulator
from superball.physics.terrain import Flat
from superball.sensors.corrupt import CommandLink
from superball.thesis import HARDWARE_M

CONTROLLERS = GAP_CONTROLLERS


class Link:
    """The 10 Hz command link: commands of ``controller`` reach the motors ``lag_steps`` periods late,
    and each motor's command is lost with probability ``loss`` (that motor keeps its last target).

    Args:
        controller: ``(t, state) -> rest-length targets (n_motors,) [m]``; initial: the targets the
            motors hold before the first command arrives [m]; seed: of the losses.
    """

    open_loop = False  # what arrives depends on the losses, and on the state when the controller reads it

    def __init__(self, controller: Controller, initial: np.ndarray, lag_steps: int, loss: float, seed: int):
        self.controller = as_controller(controller)
        self.channel = CommandLink(initial, lag_steps, loss, seed)

    def reset(self, seed: int | None = None) -> None:
        self.controller.reset(seed)
        self.channel.reset()

    @property
    def lost(self) -> int:
        return self.channel.lost

    @property
    def sent(self) -> int:
        return self.channel.sent

    @property
    def last(self) -> np.ndarray:
        """The targets the motors hold [m]."""
        return self.channel.last

    def __call__(self, t: float, state) -> np.ndarray:
        return self.channel(self.controller(t, state)).copy()


@dataclass(frozen=True)
class GapTrial:
    """One trial (picklable)."""

    controller: str
    seed: int
    policy: str
    duration: float = 100.0
    perturbation: Perturbation = Perturbation()
    safety: str | None = None
    robot: str = "superball-v1"


def _simulator(robot, p: Perturbation | None):
    if p is None:
        return Simulator(robot)
    world = World(cap_friction=p.friction, rolling_friction=p.rolling_friction)  # MuJoCo takes the larger coefficient
    return Simulator(
        robot, Flat(friction=p.friction), world, Variant(mass_scale=p.mass_scale, motor_speed=p.motor_speed)
    )


def run_gap_trial(spec: GapTrial) -> dict:
    """Distance [m], path every 1 s, peak tension [N] and lost commands of one trial."""

    if spec.controller not in CONTROLLERS:
        raise UserError(f"reality-gap controller {spec.controller!r}: allowed {CONTROLLERS}")
    robot = get_robot(spec.robot)
    p = spec.perturbation
    ring = list(robot.ring.faces if robot.ring else [0])
    reset = {"face": ring[spec.seed % len(ring)], "seed": spec.seed}
    nominal = _simulator(robot, None)
    if spec.controller == "policy_nominal":
        ctrl = load_policy_controller(spec.policy, robot, seed=spec.seed, safety=spec.safety)
        r = run_controller(nominal, ctrl, spec.duration, reset)
        return _result(r, None)
    sim = _simulator(robot, p)
    if spec.controller == "policy":
        ctrl = load_policy_controller(spec.policy, robot, noise=p.sensor_noise, seed=spec.seed, dropout=p.packet_loss,
                                      safety=spec.safety)  # fmt: skip
    elif spec.controller == "open_loop":
        src = load_policy_controller(spec.policy, robot, seed=spec.seed, safety=spec.safety)
        ctrl = OpenLoop.record(src, nominal, spec.duration, reset)
    else:
        ctrl = stepwise_controller(robot, spec.seed)
    link = Link(ctrl, sim.nominal_rest, round(p.lag / sim.control_dt), p.packet_loss, spec.seed + 1000)
    r = run_controller(sim, link, spec.duration, reset)
    return _result(r, link)


def _result(r: EpisodeResult, link: Link | None) -> dict:
    return {"distance_m": r.distance, "peak_tension_N": r.peak_tension, "error": r.error,
            "faces": len(r.faces) - 1, "path": np.round(r.path[::10, :2], 3).tolist(),
            "commands_lost": (link.lost / link.sent) if link and link.sent else 0.0, "safe_limit": r.safe_limit}  # fmt: skip


def run_reality_gap(policy: str | Path, out: str | Path, trials: int = 3, duration: float = 100.0,
                    perturbation: Perturbation = Perturbation(), controllers=CONTROLLERS, safety=None,
                    workers: int | None = None, progress: bool = True, seed: int = 0) -> dict:  # fmt: skip
    """Every (controller, trial) into ``out`` (resumable: ``trials.jsonl``); returns the summary."""

    if not resolve(policy).is_file():
        raise FileNotFoundError(f"policy file {policy}: no such file")
    load_policy_controller(policy, get_robot("superball-v1"), safety=safety)  # clear errors before the workers
    bad = [c for c in controllers if c not in CONTROLLERS]
    if not controllers:
        raise UserError(f"reality-gap controllers: none given; choose from {CONTROLLERS}")
    if bad:
        raise UserError(f"unknown reality-gap controllers {bad}; allowed {CONTROLLERS}")
    if trials < 1 or not duration > 0:
        raise UserError(f"trials = {trials}, duration = {duration} s: need >= 1 trial of > 0 s")
    out = Path(out)
    out.mkdir(parents=True, exist_ok=True)

    tag = json.dumps([str(policy), asdict(perturbation), duration, str(safety)], sort_keys=True)
    tag += index_tag(safety) if safety is not None else ""  # the layer's recorded index, if any
    tasks = [(f"{c}|{s}|{tag}", (GapTrial(c, s, str(policy), duration, perturbation, None if safety is None else str(safety)),))
             for c in controllers for s in range(seed, seed + trials)]  # fmt: skip
    res, fails = run_tasks(run_gap_trial, tasks, workers=workers, checkpoint=out / "trials.jsonl",
                           progress="reality-gap trials" if progress else None)  # fmt: skip
    rows = {}
    for c in controllers:
        rs = [res[k] for k, _ in tasks if k.startswith(c + "|") and k in res]
        d = [r["distance_m"] for r in rs]
        rows[c] = {"distances_m": d, "mean_m": float(np.mean(d)) if d else None, "std_m": float(np.std(d)) if d else None,
                   "peak_tension_N": max((r["peak_tension_N"] for r in rs), default=None),
                   "commands_lost": float(np.mean([r["commands_lost"] for r in rs])) if rs else None,
                   "errors": [r["error"] for r in rs if r["error"]]}  # fmt: skip
    summary = {"policy": str(policy), "perturbation": asdict(perturbation), "duration_s": duration, "trials": trials,
               "safety": None if safety is None else str(safety), "results": rows,
               "thesis_hardware_m": list(HARDWARE_M), "failures": [f.error for f in fails]}  # fmt: skip
    write_json((out / "reality_gap.json"), summary, indent=1)
    paths_figure({c: [res[k]["path"] for k, _ in tasks if k.startswith(c + "|") and k in res] for c in controllers},
                 out / "reality_gap_paths.png", f"Reality-gap check: centre-of-mass paths over {duration:g} s trials",
                 cols=len(controllers))  # fmt: skip
    return summary


def format_summary(s: dict) -> str:
    lines = [f"{'controller':16s} {'distance per trial [m]':32s} {'mean +- std':>14s} {'peak N':>7s}"]
    for c, r in s["results"].items():
        if r["mean_m"] is None:
            continue
        per = ", ".join(f"{d:.1f}" for d in r["distances_m"])
        lines.append(f"{c:16s} {per:32s} {r['mean_m']:6.2f} +- {r['std_m']:4.2f} {r['peak_tension_N']:7.0f}")
    th = ", ".join(f"{d:g}" for d in s["thesis_hardware_m"])
    lines.append(
        f"thesis hardware ({s['duration_s']:g} s trials): limited-observation policy {th} m; open loop: no useful motion"
    )
    return "\n".join(lines)
