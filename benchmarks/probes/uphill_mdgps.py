"""Probe (issue 32, the uphill gap for MDGPS): why the shipped full-observation MDGPS policy climbs the 5° slope of
Table 6.1 so much less than the thesis's (18.55 m per 60 s) while it outrolls it on flat ground.

Every arm runs Table 6.1's uphill protocol (``table61.run_trial``'s start: a ring face and a heading towards +x
within +-0.2 rad drawn from the trial's seed, 10 % input noise on the policy, 60 s), seeds 0..TRIALS-1, and reports
the centre of mass's distance and its progress up the slope (+x) [m]. The hypotheses and the arm that tests each:

- **the safety layer holds it back on the slope**: the policy without the layer;
- **the policy misreads the tilt** (its full observation holds each bar's elevation and azimuth against gravity;
  on a slope every bar reads tilted, inputs it never saw on flat ground): the policy given the angles it would read
  on flat ground, i.e. the end caps rotated about y by the slope angle into the slope's frame before the
  observation is formed; the physics is unchanged;
- **its commands cannot climb** (the physics): its own flat-ground commands from the same start, replayed open
  loop on the slope;
- **our slope is steeper than the thesis's** (the thesis gives no angle; ours is 5°): a sweep of the angle, with the
  hand-engineered stepwise controller beside it. The thesis's stepwise controller kept 79 % of its flat speed
  uphill (8.14 of 10.27 m); the angle at which ours keeps that share is the slope the thesis's numbers imply for
  our model.

    python benchmarks/probes/uphill_mdgps.py [TRIALS]    # default 6; writes benchmarks/results/uphill_mdgps.json
"""

from __future__ import annotations

import json
import math
import sys
from pathlib import Path

import numpy as np

from superball.control.episode import run_controller
from superball.control.policies import OpenLoop, load_policy_controller, policy_controller
from superball.control.safety import safe_wrapper
from superball.experiments.table61 import NORMAL_INPUT_NOISE, stepwise_controller
from superball.model import get_robot
from superball.model.topology import require_ring
from superball.parallel import run_tasks
from superball.physics.mujoco_sim import Simulator
from superball.physics.terrain import terrain_from_spec

POLICY = "packaged:mdgps-full-v1"
SAFETY = "ray:packaged:safety-free-v1"
DURATION = 60.0
ANGLES = (0.0, 1.0, 2.0, 3.0, 4.0, 5.0)  #: slope angles of the sweep [deg]
THESIS_STEPWISE_SHARE = 8.136 / 10.266  #: Table 6.1 hand-engineered uphill / normal
THESIS_FULL_SHARE = 18.547 / 25.307  #: Table 6.1 MDGPS full uphill / normal


class _SlopeFrameState:
    """A state whose end caps read as in the slope's frame (rotated about y by the slope angle): what the
    observation would be on flat ground. Everything else is the state's own."""

    def __init__(self, state, rot: np.ndarray):
        self._state, self._rot = state, rot

    def __getattr__(self, name):
        return getattr(self._state, name)

    @property
    def node_pos(self) -> np.ndarray:
        return self._state.node_pos @ self._rot.T


class SlopeFrame:
    """A controller that reads its state in the slope's frame (``_SlopeFrameState``)."""

    open_loop = False

    def __init__(self, controller, angle_deg: float):
        a = math.radians(angle_deg)
        self.controller = controller
        self.rot = np.array([[math.cos(a), 0.0, math.sin(a)], [0.0, 1.0, 0.0], [-math.sin(a), 0.0, math.cos(a)]])

    def reset(self, seed: int | None = None) -> None:
        self.controller.reset(seed)

    def __call__(self, t: float, state=None):
        return self.controller(t, None if state is None else _SlopeFrameState(state, self.rot))


def trial(arm: str, angle: float, seed: int) -> dict:
    robot = get_robot("superball-v1")
    terrain = "flat" if angle == 0 else f"slope:angle={angle:g}"
    sim = Simulator(robot, terrain_from_spec(terrain))
    rng = np.random.default_rng(seed)  # table61.run_trial's draw of the start
    ring = list(require_ring(robot, "probe").faces)
    reset = {"face": int(rng.choice(ring)), "yaw": float(rng.uniform(-0.2, 0.2)), "seed": seed}
    if arm == "stepwise":
        ctrl = stepwise_controller(robot, seed)
    elif arm == "mdgps":
        ctrl = load_policy_controller(POLICY, robot, noise=NORMAL_INPUT_NOISE, seed=seed, safety=SAFETY)
    elif arm == "mdgps, no layer":
        ctrl = load_policy_controller(POLICY, robot, noise=NORMAL_INPUT_NOISE, seed=seed)
    elif arm == "mdgps, slope-frame angles":
        inner = policy_controller(POLICY, robot, NORMAL_INPUT_NOISE, seed, 0.0)
        ctrl = safe_wrapper(SlopeFrame(inner, angle), robot, SAFETY)
    elif arm == "mdgps, flat commands open loop":
        flat = load_policy_controller(POLICY, robot, noise=NORMAL_INPUT_NOISE, seed=seed, safety=SAFETY)
        ctrl = OpenLoop.record(flat, Simulator(robot), DURATION, reset)
    else:
        raise ValueError(arm)
    res = run_controller(sim, ctrl, DURATION, reset)
    return {"distance_m": res.distance, "progress_x_m": float(res.path[-1, 0] - res.path[0, 0]),
            "faces": len(res.faces), "error": res.error}  # fmt: skip


def main(trials: int) -> dict:
    arms = [("mdgps", a) for a in ANGLES] + [("stepwise", a) for a in ANGLES]
    arms += [("mdgps, no layer", 5.0), ("mdgps, slope-frame angles", 5.0), ("mdgps, flat commands open loop", 5.0)]
    tasks = [(f"{arm}|{angle:g}|{s}", (arm, angle, s)) for arm, angle in arms for s in range(trials)]
    res, fails = run_tasks(trial, tasks, workers=2, progress="uphill probe")
    if fails:
        raise SystemExit(f"{len(fails)} trials failed; first: {fails[0].error}")
    out: dict = {"trials": trials, "duration_s": DURATION, "policy": POLICY, "safety": SAFETY, "arms": {}}
    print(f"{'arm':34s} {'slope':>5s} {'distance [m]':>15s} {'up +x [m]':>15s} {'faces':>6s}")
    for arm, angle in arms:
        rows = [res[f"{arm}|{angle:g}|{s}"] for s in range(trials)]
        d, x, f = (np.array([r[k] for r in rows]) for k in ("distance_m", "progress_x_m", "faces"))
        out["arms"][f"{arm}|{angle:g}"] = {"arm": arm, "angle_deg": angle, "distance_m": d.tolist(),
                                            "progress_x_m": x.tolist(), "faces": f.tolist(),
                                            "errors": [r["error"] for r in rows if r["error"]]}  # fmt: skip
        print(f"{arm:34s} {angle:5g} {d.mean():7.2f} ± {d.std():5.2f} {x.mean():7.2f} ± {x.std():5.2f} "
              f"{np.median(f):6.0f}")  # fmt: skip
    share = {}
    for arm in ("stepwise", "mdgps"):
        flat = np.mean(out["arms"][f"{arm}|0"]["distance_m"])
        share[arm] = {f"{a:g}": float(np.mean(out["arms"][f"{arm}|{a:g}"]["distance_m"]) / flat) for a in ANGLES}
    out["share_of_flat"] = share
    out["thesis_share"] = {"stepwise": THESIS_STEPWISE_SHARE, "mdgps": THESIS_FULL_SHARE}
    print("share of the flat-ground distance by slope:",
          {k: {a: round(v, 2) for a, v in s.items()} for k, s in share.items()},
          f"(thesis at its slope: stepwise {THESIS_STEPWISE_SHARE:.2f}, MDGPS full {THESIS_FULL_SHARE:.2f})")  # fmt: skip
    path = Path(__file__).resolve().parents[1] / "results" / "uphill_mdgps.json"
    path.parent.mkdir(exist_ok=True)
    path.write_text(json.dumps(out, indent=1))
    return out


if __name__ == "__main__":
    main(int(sys.argv[1]) if len(sys.argv) > 1 else 6)
