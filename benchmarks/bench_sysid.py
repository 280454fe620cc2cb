"""System identification at scale (`make bench`): 20 parameters fitted to 60 s of logs on the machine's cores.

A perturbed "hardware" SUPERball (passive and actuated stiffness, damping, end-cap mass share, ground friction,
rolling friction, contact time constant, motor speed, and a rest-length offset on each of the 12 passive cables)
rolls for 60 s; its run log, node positions exact, is fitted back from the model's values with
:func:`superball.sysid.fit` (1 s chunks). Reports the wall time against the 2-minute target, each parameter's
truth, value, interval and status, and the prediction error on a held-out 20 s log before and after. Writes
benchmarks/results/bench_sysid.json.
"""

from __future__ import annotations

import argparse
import os

import numpy as np

from report import machine, report
from superball.control import make_controller
from superball.experiments.sysid import robot_size
from superball.model import builtin
from superball.physics.mjcf import World, stable_physics_dt
from superball.physics.mujoco_sim import Simulator
from superball.physics.terrain import Flat
from superball.sysid import Problem, apply, chunks, fit, parse_params, simulate
from superball.sysid.identify import prediction_error

TARGET_S = 120.0


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__)
    ap.add_argument("--duration", type=float, default=60.0, help="length of the fitted log [s] (default 60)")
    ap.add_argument("--workers", type=int, default=os.cpu_count() or 1, help="worker processes (default: all cores)")
    ap.add_argument("--out", default="benchmarks/results/bench_sysid.json")
    args = ap.parse_args()
    robot, world, terrain = (
        builtin("superball-v1"),
        World(physics_dt=stable_physics_dt(builtin("superball-v1"))),
        Flat(),
    )
    passive = [c.name for c in robot.cables if not c.actuated]
    spec = ",".join(["stiffness:passive", "stiffness:actuated", "damping", "end_mass_fraction", "friction",
                     "rolling_friction", "contact_timeconst", "motor_speed", *(f"rest_offset:{c}" for c in passive)])  # fmt: skip
    params = parse_params(spec, robot, world)
    rng = np.random.default_rng(7)
    truth = np.array([1.2, 0.85, 2.5, 0.65, 0.7, 0.06, 0.03, 0.8, *rng.uniform(-0.01, 0.01, len(passive))])
    hw = apply(params, truth, robot, world, terrain)
    ring = list(robot.ring.faces)

    def log(seconds: float, seed: int):
        sim = Simulator(hw[0], hw[2], hw[1])
        return simulate(sim, make_controller("roll", robot), seconds, seed=seed, face=ring[seed % len(ring)])

    fitted, held = log(args.duration, 1), log(20.0, 2)
    problem = Problem(robot, world, terrain, params, (fitted,), chunks((fitted,), 1.0))
    held_problem = Problem(robot, world, terrain, params, (held,), chunks((held,), 1.0))
    res = fit(problem, workers=args.workers)
    size = robot_size(robot)
    hb, ha = (prediction_error(held_problem, v) for v in (problem.nominal, res.values))
    rows = [(f"fit {len(params)} parameters to {args.duration:g} s ({res.chunks} chunks), {args.workers} workers",
             f"{res.wall_s:.0f} s", f"<= {TARGET_S:.0f} s: {'met' if res.wall_s <= TARGET_S else 'NOT met'}")]  # fmt: skip
    for p, t in zip(res.params, truth):
        ci = "-" if p.interval is None else f"{p.interval[0]:.4g} .. {p.interval[1]:.4g}"
        rows.append((f"  {p.name}", f"{p.value:.4g} (true {t:.4g})", f"{ci}, {p.status}"))
    rows.append(("held-out 20 s: RMS node error, model -> identified", f"{hb * 100:.2f} -> {ha * 100:.2f} cm",
                 f"{hb / size:.2%} -> {ha / size:.2%} of the diameter (NTRT hand-tuned: 1.3 %)"))  # fmt: skip
    report(rows, {"machine": machine(), "params": [p.as_dict() for p in res.params], "truth": truth.tolist(),
                  "fit": res.as_dict(), "heldout_before_m": hb, "heldout_after_m": ha, "robot_size_m": size,
                  "target_s": TARGET_S, "workers": args.workers, "duration_s": args.duration}, args.out,
           footer=f"one run; {res.evaluations} residual evaluations, {res.iterations} iterations")  # fmt: skip
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
