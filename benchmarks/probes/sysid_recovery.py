"""The recover-the-truth table of ``superball sysid``: logs simulated from perturbed robots, fitted back; for each
case and parameter the truth, the fitted value, the 95 % interval, the error and the status.

    python benchmarks/probes/sysid_recovery.py --out runs/sysid-recovery

Cases: (A) stiffness +30 % / -30 %, damping x3, end caps 60 % of the mass, exact logs; (B) the same with 5 mm
position and 1 cm/s velocity noise, start states fitted; (C) 20 N routing friction on the actuated cables with
damping x2 and stiffness +20 %; (D) ground friction 0.6 and rolling friction 0.08 m on a robot at rest (hold):
neither identifiable; (E) mass with every stiffness and damping: confounded; (F) motors at half speed and 30 % more mass
with only friction fitted: an effect the model lacks. Writes recovery.json into --out.
"""

from __future__ import annotations

import argparse
import json
from dataclasses import replace
from pathlib import Path

import numpy as np

from superball.control import make_controller
from superball.model import builtin
from superball.physics.mjcf import World, stable_physics_dt
from superball.physics.mujoco_sim import Simulator
from superball.physics.terrain import Flat
from superball.sysid import Problem, apply, chunks, fit, parse_params, simulate

CASES = [
    ("A exact logs", "stiffness:passive,stiffness:actuated,damping,end_mass_fraction", [1.3, 0.7, 3.0, 0.6], None,
     "roll", 15.0, 0.0),
    ("B 5 mm / 1 cm/s noise", "stiffness:passive,stiffness:actuated,damping,end_mass_fraction", [1.3, 0.7, 3.0, 0.6],
     None, "roll", 60.0, 0.005),
    ("C routing friction", "routing_friction:actuated,damping,stiffness:actuated", [20.0, 2.0, 1.2], None, "roll",
     15.0, 0.0),
    ("D at rest", "friction,rolling_friction", [0.6, 0.08], None, "hold", 3.0, 0.0),
    ("E force scale", "stiffness,damping,mass", [1.2, 1.5, 1.1], None, "roll", 6.0, 0.0),
    ("F lacks an effect", "motor_speed,mass", [0.5, 1.3], "friction", "roll", 6.0, 0.0),
]  # fmt: skip


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--workers", type=int, default=2, help="worker processes (default 2)")
    ap.add_argument("--out", default="runs/sysid-recovery", help="folder (default runs/sysid-recovery)")
    args = ap.parse_args()
    robot, terrain = builtin("superball-v1"), Flat()
    world = World(physics_dt=stable_physics_dt(robot))
    table = []
    for name, spec, truth, fitted, controller, duration, noise in CASES:
        params = parse_params(spec, robot, world)
        hw = apply(params, np.array(truth), robot, world, terrain)
        rec = simulate(Simulator(hw[0], hw[2], hw[1]), make_controller(controller, robot), duration, seed=1)
        if noise:
            rec = rec.with_noise(noise, 2 * noise, 3)
            problem_kw = {"velocity_std": 2 * noise}
        else:
            rec = replace(rec, position_std=np.full(rec.position_std.shape, 0.001))
            problem_kw = {"velocity_std": 0.002, "fit_starts": False}
        fit_params = params if fitted is None else parse_params(fitted, robot, world)
        res = fit(Problem(robot, world, terrain, fit_params, (rec,), chunks((rec,), 1.0), **problem_kw),
                  workers=args.workers)  # fmt: skip
        truths = dict(zip([p.name for p in params], truth))
        print(f"{name}: {len(rec.time) - 1} steps, chi2 {res.chi2_after:.3g}, lacks an effect {res.lacks_effect}, "
              f"unexplained {res.unexplained:.1%}, {res.wall_s:.0f} s")  # fmt: skip
        for p in res.params:
            t = truths.get(p.name)
            ci = "-" if p.interval is None else f"{p.interval[0]:.4g} .. {p.interval[1]:.4g}"
            err = "" if t is None else f"{p.value - t:+.4g}"
            inside = None if (p.interval is None or t is None) else bool(p.interval[0] <= t <= p.interval[1])
            print(f"  {p.name:26s} true {t if t is not None else '-':>6} fit {p.value:.4g} [{ci}] error {err} "
                  f"{p.status}{' (contains truth)' if inside else (' (misses truth)' if inside is False else '')}"
                  f"{' confounded with ' + ', '.join(p.confounded) if p.confounded else ''}")  # fmt: skip
            table.append({"case": name, **p.as_dict(), "truth": t, "contains_truth": inside})
        for n, t in truths.items():
            if n not in [p.name for p in res.params]:
                print(f"  {n:26s} true {t} (in the hardware, not in the fitted model)")
    out = Path(args.out)
    out.mkdir(parents=True, exist_ok=True)
    (out / "recovery.json").write_text(json.dumps(table, indent=1))


if __name__ == "__main__":
    main()
