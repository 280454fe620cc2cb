"""Probe: how gravity slows SUPERball's face transitions in our model (issue 6 notes, sixth session).

For the packaged stepwise and rolling configurations: the time [s] from rest until the robot lies on
the next ring face, holding the configuration up to 15 s, at gravity x2, x1, x0.5, x0.1. Then the
stepwise controller at 10 % gravity with its tuned timing and with longer move / relax phases,
60 s from three ring faces.

    python benchmarks/probes/tip_times.py
"""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np

import superball.control as control
from superball.control.episode import run_controller
from superball.control.stepwise import StepwiseController, load_configs, load_timing
from superball.estimation.faces import default_classifier
from superball.learning.stepwise_search import SearchSettings, try_configuration
from superball.model import get_robot
from superball.physics.mjcf import World
from superball.physics.mujoco_sim import Simulator

DATA = Path(control.__file__).parent / "data"


def main() -> None:
    robot = get_robot("superball-v1")
    assert robot.ring is not None, "the robot needs a ring actuation pattern"
    ring = list(robot.ring.faces)
    for name in ("stepwise_v1", "rolling_v1"):
        configs = json.loads((DATA / f"{name}.json").read_text())["configurations"]
        for g in (2.0, 1.0, 0.5, 0.1):
            sim = Simulator(robot, None, World(gravity_scale=g))
            tips = []
            for c in configs:
                target = c.get("target", ring[(ring.index(c["face"]) + 1) % len(ring)])
                r = try_configuration(
                    sim, c["face"], target, np.array(c["retraction"]), SearchSettings(hold=15.0, settle=0.5)
                )
                tips.append(r["tip_time"])
            done = [t for t in tips if t is not None]
            print(f"{name}, gravity x{g:g}: tip times {[None if t is None else round(t, 1) for t in tips]} s, "
                  f"median {np.median(done) if done else float('nan'):.2f} s", flush=True)  # fmt: skip
    tuned = load_timing()
    clf, configs = default_classifier(robot), load_configs(None, robot)
    for move, relax in ((tuned["move_time"], tuned["relax_time"]), (4.5, 1.0), (4.5, 2.0)):
        dist = []
        for face in ring[:3]:
            ctrl = StepwiseController(robot, configs, clf, move_time=move, relax_time=relax, seed=0)
            res = run_controller(
                Simulator(robot, None, World(gravity_scale=0.1)), ctrl, 60.0, {"face": face, "seed": 0}
            )
            dist.append(round(res.distance, 2))
        print(f"stepwise at 10 % gravity, move {move:g} s, relax {relax:g} s: {dist} m per 60 s", flush=True)


if __name__ == "__main__":
    main()
