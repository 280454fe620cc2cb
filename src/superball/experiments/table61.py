"""Table 6.1: distance per 1-minute trial across terrains, gravities and robot failures.

The conditions are ours where the thesis does not define them (slopes ±5°, rocky ground 5 cm RMS
with 0.5 m features, heavy robot = twice the mass, end-cap failure = one MTR's motor dead and
locked at its nominal length); every other setting stays as in normal conditions. Normal conditions
are the thesis's training conditions, which include 10 % input noise (N(0, 10 % of each
observation's range) on the learned policies' inputs, ``NORMAL_INPUT_NOISE``): every row but the
two input-noise rows (0 % and 20 %) runs the learned columns with it. Trials differ by
seed: the start ring face, the heading (the roll starts towards +x, up or down the slope, within
±0.2 rad), the start position (rocky ground) and the sensor noise.

Controllers: ``stepwise`` (the hand-engineered column: the stepwise controller of §6.2 with the
packaged configurations); ``rolling`` (ours, not in the thesis: the face-triggered rolling gait of
:mod:`superball.control.rolling`, the MDGPS seed); ``mdgps_full_6``, ``mdgps_limited_6``, ``mdgps_limited_1`` when a policy
file from ``superball mdgps train`` is given for them (``policies``); ``open_loop_mean``: the
actions of the ``open_loop_policy`` recorded closed loop in normal conditions from the trial's
start, replayed open loop in the trial's condition; ``rl`` (ours): a Stable-Baselines3 policy of ``superball rl
train`` (``policy.zip``), with the same input noise and safety layer as the MDGPS columns. Columns without a policy
are reported missing.
"""

from __future__ import annotations

import hashlib
from dataclasses import asdict, dataclass, field, replace
from pathlib import Path

import numpy as np

from superball.control.episode import run_controller
from superball.control.packaged import resolve
from superball.control.policies import OpenLoop, load_policy_controller, load_rl_controller
from superball.control.rolling import RollingController, load_rolling
from superball.control.safety import index_tag, load_database, parse_safety
from superball.control.stepwise import StepwiseController, load_configs, load_timing
from superball.errors import UserError
from superball.estimation.faces import default_classifier
from superball.experiments.signals import signals_figure
from superball.io.figures import paths_figure
from superball.io.runfolder import write_json, write_text
from superball.model import get_robot
from superball.model.topology import require_ring
from superball.parallel import run_tasks
from superball.physics.mjcf import Variant, default_world
from superball.physics.mujoco_sim import SafeLimitRecord, Simulator
from superball.physics.terrain import terrain_from_spec
from superball.thesis import TABLE_6_1

COLUMNS = ("mdgps_full_6", "mdgps_limited_6", "mdgps_limited_1", "open_loop_mean", "stepwise", "rolling", "rl")
AVAILABLE = ("stepwise", "rolling")
#: columns that are not learned: they run without the safety layer and have no input-noise rows
FIXED = ("stepwise", "rolling")


#: input noise of the learned columns in normal conditions, share of each observation's range (thesis
#: §6.3.3: "Normal Conditions are the training conditions, which are flat terrain, 100% gravity, 10%
#: added noise to the input, and normal robot parameters")
NORMAL_INPUT_NOISE = 0.1


@dataclass(frozen=True)
class Condition:
    """One row: terrain spec, gravity multiple, mass multiple, dead end caps, input noise of the learned
    columns (fraction of the range; the fixed controllers have no such input)."""

    terrain: str = "flat"
    gravity: float = 1.0
    mass_scale: float = 1.0
    failed_end_caps: tuple[str, ...] = ()
    input_noise: float = NORMAL_INPUT_NOISE  # only for controllers with inputs (MDGPS)

    @property
    def noise_row(self) -> bool:
        """A row that varies the input noise: the open-loop and fixed controllers have none to vary."""
        return self.input_noise != NORMAL_INPUT_NOISE

    random_position: float = 0.0  # half-size of the square of start positions [m]


CONDITIONS = {
    "normal": Condition(),
    "rocky": Condition(terrain="rocky:roughness=0.05,feature_size=0.5,seed=0", random_position=5.0),
    "uphill": Condition(terrain="uphill:angle=5"),
    "downhill": Condition(terrain="downhill:angle=5"),
    "gravity 10 %": Condition(gravity=0.1),
    "gravity 50 %": Condition(gravity=0.5),
    "gravity 200 %": Condition(gravity=2.0),
    "heavy robot": Condition(mass_scale=2.0),
    "end-cap failure": Condition(failed_end_caps=("n0",)),
    "input noise 0 %": Condition(input_noise=0.0),
    "input noise 20 %": Condition(input_noise=0.2),
}


@dataclass(frozen=True)
class TrialSpec:
    """One trial (picklable for the executor)."""

    condition: str
    controller: str
    seed: int
    duration: float = 60.0
    heading: tuple[float, float] = field(default=(1.0, 0.0))
    policy: str | None = None  # policy file of an MDGPS column (or the open-loop column's source)
    safety: str | None = None  # safety database folder: the learned columns run behind the safety layer


def run_trial(spec: TrialSpec) -> dict:
    """Run one trial; returns distance [m], progress along the roll [m], peak tension [N], path every 1 s."""

    if spec.controller not in AVAILABLE and spec.policy is None:
        raise UserError(f"controller {spec.controller!r} needs a policy file; available without one: {AVAILABLE}")
    cond = CONDITIONS[spec.condition]
    robot = get_robot("superball-v1")
    world = replace(default_world(robot), gravity_scale=cond.gravity)
    variant = Variant(mass_scale=cond.mass_scale, failed_end_caps=cond.failed_end_caps)
    sim = Simulator(robot, terrain_from_spec(cond.terrain), world, variant)
    rng = np.random.default_rng(spec.seed)
    ring = list(require_ring(robot, "table61").faces)
    # the roll starts towards +x (up the slope for uphill, down for downhill), within +-0.2 rad
    reset: dict[str, object] = {"face": int(rng.choice(ring)), "yaw": float(rng.uniform(-0.2, 0.2)), "seed": spec.seed}
    if cond.random_position:
        reset["position"] = tuple(rng.uniform(-cond.random_position, cond.random_position, 2))
    if spec.controller == "stepwise":
        ctrl = stepwise_controller(robot, spec.seed)
    elif spec.controller == "rolling":
        ctrl = rolling_controller(robot, spec.seed)
    else:
        load = load_rl_controller if spec.controller == "rl" else load_policy_controller
        assert spec.policy is not None, f"column {spec.controller} runs a policy file"
        ctrl = load(spec.policy, robot, noise=cond.input_noise, seed=spec.seed, safety=spec.safety)
        if spec.controller == "open_loop_mean":  # the policy's actions in normal conditions, replayed
            ctrl = OpenLoop.record(ctrl, Simulator(robot), spec.duration, reset)
    res = run_controller(sim, ctrl, spec.duration, reset)
    return {"distance_m": res.distance, "peak_tension_N": res.peak_tension, "error": res.error,
            "path": np.round(res.path[::10, :2], 3).tolist(), "safe_limit": res.safe_limit}  # fmt: skip


def stepwise_controller(robot, seed: int):
    """The hand-engineered column: the stepwise controller with the packaged configurations and the
    default face classifier (trained once per process)."""

    return StepwiseController(robot, load_configs(None, robot), default_classifier(robot), **load_timing(), seed=seed)


def rolling_controller(robot, seed: int):
    """Our extra column: the face-triggered rolling gait (packaged configurations, the same classifier)."""

    return RollingController(robot, load_rolling(None, robot), default_classifier(robot), seed=seed)


def run_table(out: str | Path, controllers=AVAILABLE, conditions=None, trials: int = 5, duration: float = 60.0,
              workers: int | None = None, ray_address: str | None = None, progress: bool = True,
              policies: dict | None = None, safety: str | Path | None = None, seed: int = 0) -> dict:  # fmt: skip
    """Run every (condition, controller, trial) into ``out`` (resumable); returns the table.

    ``policies``: column -> policy file for the MDGPS columns and ``open_loop_mean``; ``safety``: a
    database folder from ``superball safety build``: the learned columns (and the open-loop replay
    of their actions) run behind the safety layer."""

    if safety is not None:
        load_database(safety)  # a clear error now rather than in every worker
        safety = str(safety)
    policies = {k: str(v) for k, v in (policies or {}).items() if v}
    for k, v in policies.items():
        if k not in COLUMNS or k in FIXED:
            raise UserError(f"policy for column {k!r}: allowed {[c for c in COLUMNS if c not in FIXED]}")
        if not resolve(v).is_file():
            raise FileNotFoundError(f"policy file {v} (column {k}): no such file")
    available = set(AVAILABLE) | set(policies)
    # a trial's key names its policy file's content: a resumed folder never mixes two policies
    digests = {k: hashlib.sha1(resolve(v).read_bytes()).hexdigest()[:10] for k, v in policies.items()}
    out = Path(out)
    out.mkdir(parents=True, exist_ok=True)
    conditions = list(conditions or CONDITIONS)
    unknown = [c for c in conditions if c not in CONDITIONS]
    if unknown:
        raise UserError(f"unknown conditions {unknown}; choose from {list(CONDITIONS)}")
    bad = [c for c in controllers if c not in COLUMNS]
    if bad:
        raise UserError(f"unknown controllers {bad}; Table 6.1 columns: {COLUMNS}")
    tasks = []
    itag = index_tag(safety) if safety is not None else ""  # the layer's recorded index, if any
    for cond in conditions:
        for ctl in controllers:
            if ctl not in available or (ctl in (*FIXED, "open_loop_mean") and CONDITIONS[cond].noise_row):
                continue
            for s in range(seed, seed + trials):  # trial seeds (the keys of seed 0 are those of every run)
                safe = safety if ctl not in FIXED else None
                key = f"{cond}|{ctl}|{s}" + ("|safe" if safe else "") + (f"|{digests[ctl]}" if ctl in digests else "")
                mode = parse_safety(safe)[1] if safe else "nearest"
                if mode != "nearest":  # the replacement rule it ran with
                    key += f"|{mode}"
                if safe:
                    key += itag
                if ctl not in FIXED:  # the input noise it ran with (keys before it was named had none)
                    key += f"|noise{CONDITIONS[cond].input_noise:g}"
                tasks.append((key, (TrialSpec(cond, ctl, s, duration, policy=policies.get(ctl), safety=safe),)))
    res, fails = run_tasks(run_trial, tasks, workers=workers, ray_address=ray_address,
                           checkpoint=out / "trials.jsonl", progress="Table 6.1 trials" if progress else None)  # fmt: skip
    table = {}
    for cond in conditions:
        row = {}
        for ctl in COLUMNS:
            keys = [k for k, _ in tasks if k.startswith(f"{cond}|{ctl}|") and k in res]
            d = [res[k]["distance_m"] for k in keys]
            row[ctl] = {"mean_m": float(np.mean(d)), "std_m": float(np.std(d)), "trials": len(d),
                        "peak_tension_N": max(res[k]["peak_tension_N"] for k in keys),
                        "safe_limit": SafeLimitRecord.merge(res[k].get("safe_limit") for k in keys)} if d else None  # fmt: skip
            row[ctl] = {**(row[ctl] or {}), "thesis_m": TABLE_6_1[cond].get(ctl)}  # none for our columns
        table[cond] = row
    summary = {"table": table, "conditions": {k: asdict(CONDITIONS[k]) for k in conditions}, "trials": trials,
               "duration_s": duration, "failures": [f.error for f in fails],
               "missing_columns": [c for c in COLUMNS if c not in available], "policies": policies,
               "safety": safety}  # fmt: skip
    write_json(out / "table61.json", summary, indent=1)
    note = (
        f"The learned columns ran with {NORMAL_INPUT_NOISE:.0%} input noise (the thesis's normal conditions) "
        "except in the input-noise rows.\n"
    )
    note += f"The learned columns ran behind the safety layer of {safety}.\n" if safety else ""
    write_text(out / "table61.md", format_table(table, duration) + note)
    _plot_paths(res, tasks, out / "paths.png")

    for col, pol in policies.items():  # Fig. 6.11 for each learned column
        if col not in ("open_loop_mean", "rl") and col in controllers:  # MDGPS policies
            signals_figure(pol, "superball-v1", out / f"fig6_11_{col}.png", safety=safety)
    return summary


def format_table(table: dict, duration: float = 60.0) -> str:
    """Markdown table: ours (mean ± std over trials of ``duration`` [s]) / thesis (per 60 s) per column."""
    head = "| condition | " + " | ".join(COLUMNS) + " |\n|---|" + "---|" * len(COLUMNS) + "\n"
    rows = []
    for cond, row in table.items():
        cells = []
        for c in COLUMNS:
            r = row[c]
            ours = f"{r['mean_m']:.2f} ± {r['std_m']:.2f}" if "mean_m" in r else "–"
            th = "–" if r["thesis_m"] is None else f"{r['thesis_m']:.2f}"
            cells.append(f"{ours} / {th}")
        rows.append(f"| {cond} | " + " | ".join(cells) + " |")
    per = (
        "m per 60 s) / thesis."
        if duration == 60.0
        else f"m per {duration:g} s trial) / thesis (m per 60 s trial: not comparable at another trial length)."
    )
    return head + "\n".join(rows) + f"\n\nEach cell: ours (mean ± std over the trials, {per}\n"


def _plot_paths(res: dict, tasks, path: Path) -> None:
    conds = sorted({k.split("|")[0] for k, _ in tasks}, key=list(CONDITIONS).index)
    groups = {c: [res[k]["path"] for k, _ in tasks if k.startswith(c + "|") and k in res] for c in conds}
    paths_figure(groups, path, "Table 6.1 conditions: centre-of-mass paths from the start (m)")
