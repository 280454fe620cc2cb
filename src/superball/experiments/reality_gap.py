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

With ``identify`` (a :mod:`superball.sysid` parameter spec) the robot is first identified, as a lab would before
trusting its simulator: the policy runs ``identify_logs`` times on the perturbed robot, through the same link and
with the same sensor noise, from seeds apart from every evaluation trial's (:data:`IDENTIFY_SEED`); those logs are
fitted (:func:`superball.sysid.fit`, 1 s chunks). Then ``policy`` also runs, from the evaluation trials' starts and
through the same link, on the nominal model (``policy@nominal``: the prediction before identification) and on the
identified one (``policy@identified``: after it); the summary gives each prediction's gap to the perturbed
robot's distances, per trial and in the mean.
"""

from __future__ import annotations

import json
from dataclasses import asdict, dataclass, replace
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
from superball.io.runfolder import atomic_write, write_json
from superball.model import get_robot, to_yaml
from superball.parallel import run_tasks
from superball.physics.mjcf import Variant, default_world
from superball.physics.mujoco_sim import Simulator
from superball.physics.terrain import Flat
from superball.sensors.corrupt import CommandLink
from superball.sysid import FitResult, Problem, apply, chunks, fit, parse_params, simulate
from superball.thesis import HARDWARE_M

CONTROLLERS = GAP_CONTROLLERS
#: the parameters ``--identify`` names in its help: those the perturbation changes on the robot and the ground
IDENTIFY_EXAMPLE = "friction,rolling_friction,mass,motor_speed"
#: the first seed of the identification runs; evaluation trial k uses seed + k, far below it
IDENTIFY_SEED = 10_000
#: the shooting interval of the identification [s]
IDENTIFY_CHUNK = 1.0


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
class Model:
    """A model that a ``policy`` trial runs on instead of the perturbed robot (picklable): ``nominal``, or
    ``identified`` with the :mod:`superball.sysid` parameter spec and the identified values (their units)."""

    name: str
    params: str = ""
    values: tuple[float, ...] = ()

    def simulator(self, robot) -> Simulator:
        if self.name == "nominal":
            return Simulator(robot)
        world = default_world(robot)
        r, w, t = apply(parse_params(self.params, robot, world), np.array(self.values), robot, world, Flat())
        return Simulator(r, t, w)


@dataclass(frozen=True)
class GapTrial:
    """One trial (picklable). ``model``: run on it instead of the perturbed robot (``policy`` only)."""

    controller: str
    seed: int
    policy: str
    duration: float = 100.0
    perturbation: Perturbation = Perturbation()
    safety: str | None = None
    robot: str = "superball-v1"
    model: Model | None = None


def _simulator(robot, p: Perturbation | None):
    if p is None:
        return Simulator(robot)
    world = replace(
        default_world(robot), cap_friction=p.friction, rolling_friction=p.rolling_friction
    )  # MuJoCo takes the larger coefficient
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
    sim = _simulator(robot, p) if spec.model is None else spec.model.simulator(robot)
    if spec.model is not None and spec.controller != "policy":
        raise UserError(f"reality-gap controller {spec.controller!r} on a model: only policy runs on one")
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


def hardware_logs(policy: str, perturbation: Perturbation, count: int, duration: float, safety: str | None,
                  robot: str = "superball-v1") -> tuple:  # fmt: skip
    """``count`` recordings (:class:`superball.sysid.Recording`) of ``policy`` driving the perturbed robot for
    ``duration`` [s] each, through the link and with the sensor noise of ``perturbation``, from seeds
    :data:`IDENTIFY_SEED` + k and the ring faces in turn: the logs a lab has of its robot."""
    r = get_robot(robot)
    ring = list(r.ring.faces if r.ring else [0])
    p, logs = perturbation, []
    for k in range(count):
        seed = IDENTIFY_SEED + k
        sim = _simulator(r, p)
        ctrl = load_policy_controller(policy, r, noise=p.sensor_noise, seed=seed, dropout=p.packet_loss, safety=safety)
        link = Link(ctrl, sim.nominal_rest, round(p.lag / sim.control_dt), p.packet_loss, seed + 1000)
        link.reset(seed)
        logs.append(simulate(sim, link, duration, seed=seed, face=ring[k % len(ring)], source=f"hardware run {k}"))
    return tuple(logs)


def identify_hardware(policy: str, spec: str, perturbation: Perturbation, count: int, duration: float,
                      safety: str | None, workers: int | None, progress: bool) -> FitResult:  # fmt: skip
    """The perturbed robot identified from :func:`hardware_logs` (the parameters of ``spec``, from the nominal
    model, 1 s chunks)."""
    robot = get_robot("superball-v1")
    world = default_world(robot)
    params = parse_params(spec, robot, world)
    logs = hardware_logs(policy, perturbation, count, duration, safety)
    parts = chunks(logs, IDENTIFY_CHUNK)
    if not parts:
        raise UserError(f"--identify-duration {duration:g} s: no {IDENTIFY_CHUNK:g} s chunk fits; give longer runs")
    say = (lambda line: print(f"  identify: {line}", flush=True)) if progress else None
    return fit(Problem(robot, world, Flat(), params, logs, parts), workers=workers, progress=say)


def _identified(out: Path, policy: str, spec: str, perturbation: Perturbation, count: int, duration: float,
                safety: str | None, workers: int | None, progress: bool) -> dict:  # fmt: skip
    """The identification of this run folder (``identify.json``, reused when its settings match), fitting it first
    when there is none; the identified robot is written as ``identified_robot.yaml``."""
    tag = {"policy": policy, "params": spec, "perturbation": asdict(perturbation), "logs": count,
           "log_duration_s": duration, "safety": safety, "seed": IDENTIFY_SEED, "chunk_s": IDENTIFY_CHUNK}  # fmt: skip
    path = out / "identify.json"
    if path.exists():
        try:
            old = json.loads(path.read_text())
        except (OSError, ValueError):
            old = {}
        if old.get("settings") == tag:
            return old
    res = identify_hardware(policy, spec, perturbation, count, duration, safety, workers, progress)
    robot = get_robot("superball-v1")
    world = default_world(robot)
    fitted = apply(parse_params(spec, robot, world), res.values, robot, world, Flat())[0]
    atomic_write(out / "identified_robot.yaml", lambda f: f.write_text(to_yaml(fitted)))
    entry = {"settings": tag, "values": [float(v) for v in res.values], "fit": res.as_dict()}
    write_json(path, entry, indent=1)
    return entry


def _result(r: EpisodeResult, link: Link | None) -> dict:
    return {"distance_m": r.distance, "peak_tension_N": r.peak_tension, "error": r.error,
            "faces": len(r.faces) - 1, "path": np.round(r.path[::10, :2], 3).tolist(),
            "commands_lost": (link.lost / link.sent) if link and link.sent else 0.0, "safe_limit": r.safe_limit}  # fmt: skip


def run_reality_gap(policy: str | Path, out: str | Path, trials: int = 3, duration: float = 100.0,
                    perturbation: Perturbation = Perturbation(), controllers=CONTROLLERS, safety=None,
                    workers: int | None = None, progress: bool = True, seed: int = 0, identify: str | None = None,
                    identify_logs: int = 2, identify_duration: float = 30.0) -> dict:  # fmt: skip
    """Every (controller, trial) into ``out`` (resumable: ``trials.jsonl``; the identification: ``identify.json``);
    returns the summary. ``identify``: a :mod:`superball.sysid` parameter spec (see the module docstring)."""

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
    if identify is not None:
        v1 = get_robot("superball-v1")
        try:  # a bad spec is refused before anything runs, naming this command's option
            parse_params(identify, v1, default_world(v1))
        except UserError as e:
            raise UserError(str(e).replace("--params", "--identify", 1)) from None
        if identify_logs < 1 or not identify_duration > 0:
            raise UserError(f"--identify-logs {identify_logs}, --identify-duration {identify_duration} s: need >= 1 "
                            "run of > 0 s")  # fmt: skip
        if "policy" not in controllers:
            raise UserError("--identify compares the policy's predicted distances with the perturbed robot's: "
                            "--controllers must include policy")  # fmt: skip
    out = Path(out)
    out.mkdir(parents=True, exist_ok=True)
    safe = None if safety is None else str(safety)
    models: dict[str, Model] = {}
    ident = None
    if identify is not None:
        ident = _identified(out, str(policy), identify, perturbation, identify_logs, identify_duration, safe, workers,
                            progress)  # fmt: skip
        models = {"policy@nominal": Model("nominal"),
                  "policy@identified": Model("identified", identify, tuple(ident["values"]))}  # fmt: skip

    tag = json.dumps([str(policy), asdict(perturbation), duration, str(safety)], sort_keys=True)
    tag += index_tag(safety) if safety is not None else ""  # the layer's recorded index, if any
    tasks = [(f"{c}|{s}|{tag}", (GapTrial(c, s, str(policy), duration, perturbation, safe),))
             for c in controllers for s in range(seed, seed + trials)]  # fmt: skip
    tasks += [(f"{name}|{s}|{tag}|{json.dumps(asdict(m), sort_keys=True)}",
               (GapTrial("policy", s, str(policy), duration, perturbation, safe, model=m),))
              for name, m in models.items() for s in range(seed, seed + trials)]  # fmt: skip
    rows_of = [*controllers, *models]
    res, fails = run_tasks(run_gap_trial, tasks, workers=workers, checkpoint=out / "trials.jsonl",
                           progress="reality-gap trials" if progress else None)  # fmt: skip
    rows = {}
    for c in rows_of:
        rs = [res[k] for k, _ in tasks if k.startswith(c + "|") and k in res]
        d = [r["distance_m"] for r in rs]
        rows[c] = {"distances_m": d, "mean_m": float(np.mean(d)) if d else None, "std_m": float(np.std(d)) if d else None,
                   "peak_tension_N": max((r["peak_tension_N"] for r in rs), default=None),
                   "commands_lost": float(np.mean([r["commands_lost"] for r in rs])) if rs else None,
                   "errors": [r["error"] for r in rs if r["error"]]}  # fmt: skip
    summary = {"policy": str(policy), "perturbation": asdict(perturbation), "duration_s": duration, "trials": trials,
               "safety": None if safety is None else str(safety), "results": rows,
               "thesis_hardware_m": list(HARDWARE_M), "failures": [f.error for f in fails]}  # fmt: skip
    if ident is not None:
        summary["identification"] = {**ident, "gap": _gaps(rows)}
    write_json((out / "reality_gap.json"), summary, indent=1)
    paths_figure({c: [res[k]["path"] for k, _ in tasks if k.startswith(c + "|") and k in res] for c in rows_of},
                 out / "reality_gap_paths.png", f"Reality-gap check: centre-of-mass paths over {duration:g} s trials",
                 cols=min(len(rows_of), 3))  # fmt: skip
    return summary


def _gaps(rows: dict) -> dict:
    """Each model's prediction of the perturbed robot's distances: mean |model - robot| per trial and
    |mean model - mean robot| [m]."""
    hw = np.array(rows["policy"]["distances_m"])
    out = {}
    for name in ("policy@nominal", "policy@identified"):
        d = np.array(rows[name]["distances_m"])
        if len(d) != len(hw) or not len(d):
            continue
        out[name.split("@")[1]] = {"per_trial_m": float(np.mean(np.abs(d - hw))),
                                   "of_means_m": float(abs(d.mean() - hw.mean()))}  # fmt: skip
    return out


def format_summary(s: dict) -> str:
    lines = [f"{'controller':18s} {'distance per trial [m]':32s} {'mean +- std':>14s} {'peak N':>7s}"]
    for c, r in s["results"].items():
        if r["mean_m"] is None:
            continue
        per = ", ".join(f"{d:.1f}" for d in r["distances_m"])
        lines.append(f"{c:18s} {per:32s} {r['mean_m']:6.2f} +- {r['std_m']:4.2f} {r['peak_tension_N']:7.0f}")
    ident = s.get("identification")
    if ident:
        f = ident["fit"]
        lines.append("identified from " + f"{ident['settings']['logs']} runs of {ident['settings']['log_duration_s']:g} s: "
                     + ", ".join(f"{q['name']} {q['value']:.4g} ({q['status']})" for q in f["params"])
                     + f"; RMS node error {f['residual_rms_before_m'] * 100:.1f} -> {f['residual_rms_after_m'] * 100:.1f} cm")  # fmt: skip
        for name, g in ident["gap"].items():
            lines.append(f"prediction on the {name} model: mean |model - robot| {g['per_trial_m']:.2f} m per trial, "
                         f"of the means {g['of_means_m']:.2f} m")  # fmt: skip
    th = ", ".join(f"{d:g}" for d in s["thesis_hardware_m"])
    lines.append(
        f"thesis hardware ({s['duration_s']:g} s trials): limited-observation policy {th} m; open loop: no useful motion"
    )
    return "\n".join(lines)
