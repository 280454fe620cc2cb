"""Does identification close the reality gap? A "hardware" SUPERball that differs from the model the way the
reality-gap study assumes (ground friction 0.7 instead of 1.0, rolling friction 0.06 m instead of 0.04, 10 %
heavier, motors at 80 % speed) is identified from two 30 s rolling logs; then controllers run on held-out starts
(other seeds and faces) on the hardware, the nominal model and the identified model, and the distances are
compared. Lag and packet loss of the reality-gap study are link effects, not the robot's, and are left out.

    python benchmarks/probes/sysid_reality_gap.py --trials 3 --duration 60 --out runs/sysid-gap

Writes gap.json into --out.
"""

from __future__ import annotations

import argparse
import json
from pathlib import Path

import numpy as np

from superball.control import make_controller
from superball.control.episode import run_controller
from superball.experiments.sysid import robot_size
from superball.model import builtin
from superball.physics.mjcf import World, stable_physics_dt
from superball.physics.mujoco_sim import Simulator
from superball.physics.terrain import Flat
from superball.sysid import Problem, apply, chunks, fit, parse_params, simulate
from superball.sysid.identify import prediction_error

SPEC = "friction,rolling_friction,mass,motor_speed"
TRUTH = np.array([0.7, 0.06, 1.1, 0.8])


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--trials", type=int, default=3, help="held-out trials per controller (default 3)")
    ap.add_argument("--duration", type=float, default=60.0, help="trial length [s] (default 60)")
    ap.add_argument(
        "--controllers", default="rolling,stepwise,roll", help="controllers (default rolling,stepwise,roll)"
    )
    ap.add_argument("--workers", type=int, default=2, help="worker processes of the fit (default 2)")
    ap.add_argument("--out", default="runs/sysid-gap", help="folder (default runs/sysid-gap)")
    args = ap.parse_args()
    robot, terrain = builtin("superball-v1"), Flat()
    world = World(physics_dt=stable_physics_dt(robot))
    params = parse_params(SPEC, robot, world)
    hw = apply(params, TRUTH, robot, world, terrain)
    ring = list(robot.ring.faces)
    logs = [simulate(Simulator(hw[0], hw[2], hw[1]), make_controller("rolling", robot), 30.0, seed=s,
                     face=ring[s % len(ring)]) for s in (1, 2)]  # fmt: skip
    problem = Problem(robot, world, terrain, params, tuple(logs), chunks(tuple(logs), 1.0))
    res = fit(problem, workers=args.workers)
    print("identified: " + ", ".join(f"{p.name} {p.value:.4g} (true {t:.4g}, {p.status})"
                                     for p, t in zip(res.params, TRUTH)))  # fmt: skip
    ident = apply(params, res.values, robot, world, terrain)
    models = {"hardware": hw, "nominal": (robot, world, terrain), "identified": ident}
    held = [simulate(Simulator(hw[0], hw[2], hw[1]), make_controller("stepwise", robot), 20.0, seed=50)]
    hp = Problem(robot, world, terrain, params, tuple(held), chunks(tuple(held), 1.0))
    size = robot_size(robot)
    fit_err = {k: prediction_error(hp, v) / size
               for k, v in (("nominal", problem.nominal), ("identified", res.values))}  # fmt: skip
    rows: dict = {}
    for name in args.controllers.split(","):
        rows[name] = {}
        for model, (r, w, t) in models.items():
            dist = []
            for k in range(args.trials):
                seed = 100 + k
                ep = run_controller(Simulator(r, t, w), make_controller(name, robot), args.duration,
                                    {"seed": seed, "face": ring[seed % len(ring)]})  # fmt: skip
                dist.append(ep.distance)
            rows[name][model] = dist
        d = rows[name]
        gap = {m: float(np.mean(np.abs(np.array(d[m]) - np.array(d["hardware"])))) for m in ("nominal", "identified")}
        rows[name]["gap_m"] = gap
        print(f"{name}: hardware {np.mean(d['hardware']):.2f} m, nominal {np.mean(d['nominal']):.2f} m, identified "
              f"{np.mean(d['identified']):.2f} m per {args.duration:g} s; mean |model - hardware| "
              f"{gap['nominal']:.2f} -> {gap['identified']:.2f} m")  # fmt: skip
    print(f"held-out stepwise log, RMS node error over 1 s chunks: {fit_err['nominal']:.2%} -> "
          f"{fit_err['identified']:.2%} of the robot's diameter")  # fmt: skip
    out = Path(args.out)
    out.mkdir(parents=True, exist_ok=True)
    (out / "gap.json").write_text(json.dumps({"settings": vars(args), "truth": TRUTH.tolist(), "fit": res.as_dict(),
                                              "distances": rows, "heldout_share": fit_err}, indent=1))  # fmt: skip


if __name__ == "__main__":
    main()
