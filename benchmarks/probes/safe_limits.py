"""Safe-limit exceedances of each packaged controller: SUPERball v1, flat ground, 60 s from each ring face.

Usage: python benchmarks/probes/safe_limits.py [--duration S] [--controllers a,b,...]
Prints, per controller, the physics substeps above the motors' 250 N safe tension and the largest tension.
"""

import argparse

from superball.control import make_controller
from superball.control.episode import ring_starts, run_controller
from superball.model import builtin
from superball.physics.mujoco_sim import SafeLimitRecord, Simulator

CONTROLLERS = "roll,stepwise,rolling,sines,hold"


def main() -> None:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--duration", type=float, default=60.0, help="seconds per run (default: 60)")
    p.add_argument("--controllers", default=CONTROLLERS, help=f"controller specs (default: {CONTROLLERS})")
    p.add_argument("--starts", type=int, default=6, help="runs, one per ring face (default: 6)")
    args = p.parse_args()
    robot = builtin("superball-v1")
    sim = Simulator(robot)
    print(f"{'controller':10} {'runs over':>9} {'substeps over':>13} {'largest [N]':>11}  peak over the runs [N]")
    for spec in args.controllers.split(","):
        records, peaks = [], []
        for reset in ring_starts(sim, args.starts):
            start = {"start": robot.ring.faces.index(reset["face"])} if spec == "roll" else {}
            ctrl = make_controller(spec + (f":start={start['start']}" if start else ""), robot)
            r = run_controller(sim, ctrl, args.duration, reset)
            records.append(r.safe_limit)
            peaks.append(r.peak_tension)
        m = SafeLimitRecord.merge(records)
        largest = f"{m['largest_N']:.0f}" if m["largest_N"] is not None else "-"
        print(f"{spec:10} {m['runs_over']:>5} of {m['runs']} {m['substeps_over']:>13} {largest:>11}  {max(peaks):.0f}")


if __name__ == "__main__":
    main()
