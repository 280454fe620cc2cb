"""Do the 95 % intervals of ``superball sysid`` contain the truth? Perturbed "hardware" robots (stiffness of the
passive and the actuated cables, damping, end-cap mass share, each drawn at random), a rolling log of each,
node positions and velocities with sensor noise, the fit; counts how often each interval holds the truth, and
how far each value lies from it. Also the prediction error on a held-out log of the same robot before and after.

    python benchmarks/probes/sysid_coverage.py --robots 20 --duration 30 --noise 0.005 --out runs/sysid-coverage

Writes coverage.json and coverage.png into --out.
"""

from __future__ import annotations

import argparse
import json
import time
from pathlib import Path

import numpy as np

from superball.control import make_controller
from superball.experiments.sysid import robot_size
from superball.io.figures import pyplot
from superball.model import builtin
from superball.physics.mjcf import World, stable_physics_dt
from superball.physics.mujoco_sim import Simulator
from superball.physics.terrain import Flat
from superball.sysid import Problem, apply, chunks, fit, parse_params, simulate
from superball.sysid.identify import prediction_error

SPEC = "stiffness:passive,stiffness:actuated,damping,end_mass_fraction"
#: the range each true value is drawn from (uniform)
TRUTH = {"stiffness:passive": (0.7, 1.3), "stiffness:actuated": (0.7, 1.3), "damping": (1.0, 3.0),
         "end_mass_fraction": (0.6, 0.9)}  # fmt: skip


def one(k: int, args) -> dict:
    robot, terrain = builtin("superball-v1"), Flat()
    world = World(physics_dt=stable_physics_dt(robot))
    params = parse_params(SPEC, robot, world)
    rng = np.random.default_rng(1000 + k)
    truth = np.array([rng.uniform(*TRUTH[p.name]) for p in params])
    hw_robot, hw_world, hw_terrain = apply(params, truth, robot, world, terrain)
    ring = list(robot.ring.faces)
    recs = []
    for seed in (2 * k, 2 * k + 1):
        sim = Simulator(hw_robot, hw_terrain, hw_world)
        rec = simulate(sim, make_controller("roll", robot), args.duration, seed=seed, face=ring[seed % len(ring)])
        recs.append(rec.with_noise(args.noise, args.velocity_noise, seed) if args.noise > 0 else rec)
    window = args.start_window
    vel = args.velocity_noise if args.noise > 0 else 0.0
    problem = Problem(robot, world, terrain, params, (recs[0],), chunks((recs[0],), 1.0), window, vel, seed=k)
    held = Problem(robot, world, terrain, params, (recs[1],), chunks((recs[1],), 1.0), window, vel, seed=k)
    res = fit(problem, workers=args.workers)
    size = robot_size(robot)
    hb, ha = (prediction_error(held, v) for v in (problem.nominal, res.values))
    rows = []
    for p, t in zip(res.params, truth):
        inside = None if p.interval is None else bool(p.interval[0] <= t <= p.interval[1])
        rows.append({"name": p.name, "truth": float(t), "value": p.value, "interval": p.interval, "status": p.status,
                     "inside": inside, "error": p.value - float(t)})  # fmt: skip
    return {"robot": k, "params": rows, "chi2_after": res.chi2_after, "wall_s": res.wall_s,
            "residual_rms_after_m": res.residual_rms_after, "heldout_before_m": hb, "heldout_after_m": ha,
            "heldout_before_share": hb / size, "heldout_after_share": ha / size}  # fmt: skip


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--robots", type=int, default=20, help="perturbed robots (default 20)")
    ap.add_argument("--duration", type=float, default=30.0, help="length of each log [s] (default 30)")
    ap.add_argument("--noise", type=float, default=0.005, help="node-position noise, 1 sigma [m] (default 0.005)")
    ap.add_argument("--velocity-noise", type=float, default=0.01, help="node-velocity noise [m/s] (default 0.01)")
    ap.add_argument("--start-window", type=int, default=1, help="start smoothing samples (default 1: none)")
    ap.add_argument("--workers", type=int, default=2, help="worker processes (default 2)")
    ap.add_argument("--out", default="runs/sysid-coverage", help="folder (default runs/sysid-coverage)")
    args = ap.parse_args()
    out = Path(args.out)
    out.mkdir(parents=True, exist_ok=True)
    t0 = time.perf_counter()
    runs = []
    for k in range(args.robots):
        runs.append(one(k, args))
        r = runs[-1]
        print(f"robot {k}: " + ", ".join(f"{p['name']} {p['truth']:.3f}->{p['value']:.3f}"
                                         f"{'' if p['inside'] else (' (out)' if p['inside'] is False else ' (held)')}"
                                         for p in r["params"]) + f"; held out {r['heldout_before_share']:.2%} -> "
              f"{r['heldout_after_share']:.2%}, {r['wall_s']:.0f} s", flush=True)  # fmt: skip
    names = [p["name"] for p in runs[0]["params"]]

    def share(flags):
        flags = [f for f in flags if f is not None]
        return float(np.mean(flags)) if flags else None

    cover = {n: share([r["params"][i]["inside"] for r in runs]) for i, n in enumerate(names)}
    held_back = {n: sum(r["params"][i]["inside"] is None for r in runs) for i, n in enumerate(names)}
    allp = share([p["inside"] for r in runs for p in r["params"]])
    summary = {"settings": vars(args), "coverage": cover, "coverage_all": allp, "not_identifiable": held_back,
               "abs_error_median": {n: float(np.median([abs(r["params"][i]["error"]) for r in runs]))
                                    for i, n in enumerate(names)},
               "heldout_after_share_median": float(np.median([r["heldout_after_share"] for r in runs])),
               "heldout_before_share_median": float(np.median([r["heldout_before_share"] for r in runs])),
               "wall_s_median": float(np.median([r["wall_s"] for r in runs])), "runs": runs,
               "total_s": time.perf_counter() - t0}  # fmt: skip
    (out / "coverage.json").write_text(json.dumps(summary, indent=1))
    plt = pyplot()
    fig, axes = plt.subplots(1, len(names), figsize=(3.2 * len(names), 3.6))
    for i, (ax, n) in enumerate(zip(axes, names)):
        for j, r in enumerate(runs):
            p = r["params"][i]
            lo, hi = p["interval"] or (p["value"], p["value"])
            colour = {True: "tab:blue", False: "tab:red", None: "0.6"}[p["inside"]]
            ax.plot([lo - p["truth"], hi - p["truth"]], [j, j], color=colour, lw=2)
            ax.plot(p["value"] - p["truth"], j, "o", color=colour, ms=3)
        ax.axvline(0, color="k", lw=0.8)
        ax.set_title(
            f"{n}: " + ("held back" if cover[n] is None else f"{cover[n]:.0%} cover") + f" ({held_back[n]} held)",
            fontsize=9,
        )
        ax.set_xlabel("identified - true")
        ax.set_ylabel("robot")
    fig.suptitle(
        f"95 % intervals against the truth, {len(runs)} perturbed robots (blue: contains it, red: not, "
        "grey: held back as not identifiable)"
    )
    fig.tight_layout()
    fig.savefig(out / "coverage.png", dpi=100)
    print(f"coverage per parameter {cover} (held back: {held_back}); all {allp}; held-out error median "
          f"{summary['heldout_before_share_median']:.2%} -> {summary['heldout_after_share_median']:.2%} of the "
          f"robot's size; {summary['total_s']:.0f} s -> {out}/coverage.json, coverage.png")  # fmt: skip


if __name__ == "__main__":
    main()
