"""The safety check on the ground against MuJoCo, and what it costs.

    python benchmarks/probes/ground_statics.py [--configs 24] [--seed 3]

superball-v1. Configurations on the free-floating check's boundary (the thesis's check, just under 250 N) and
inside it are driven to in MuJoCo from a random resting face (6 s: the motors reach them, the robot comes to
rest), then held 2 s; the mean tension of those 2 s is compared with the frictionless ground statics of the
face the robot ends on (:meth:`superball.physics.springnet.SpringNet.resting`). Prints, per configuration,
the free-floating, the ground statics' and MuJoCo's largest tension; then the errors, how the free-floating
boundary fares on the ground over every face, the cost of each check per configuration (one thread), the
nominal lengths on every face, the packaged rolling gait under both checks, and the database search's time
for 100 rays with each.
"""

from __future__ import annotations

import argparse
import time

import numpy as np
from threadpoolctl import threadpool_limits

from superball.control.rolling import load_rolling
from superball.control.safety import SafetyModel, boundary_samples
from superball.model import get_robot
from superball.physics.mujoco_sim import Simulator
from superball.physics.springnet import G, Support


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--configs", type=int, default=24, help="configurations compared with MuJoCo (default 24)")
    ap.add_argument("--seed", type=int, default=3, help="seed of the rays (default 3)")
    args = ap.parse_args()
    robot = get_robot("superball-v1")
    free, ground = SafetyModel(robot, statics="free"), SafetyModel(robot)
    net = free.net
    pts, tens = boundary_samples(free, args.configs, seed=args.seed)
    half = args.configs // 2
    edge, inner = pts[: len(pts) // 2][:half], pts[len(pts) // 2 :][: args.configs - half]
    configs = np.vstack([edge, inner])
    rest = net.rest_lengths(configs)
    eq = net.equilibrium(rest)
    res = net.resting(rest, eq.nodes, Support(G), max_iter=400)
    sim, rng = Simulator(robot), np.random.default_rng(args.seed)
    err, cable_err, rows = [], [], []
    print(f"{'config':>6} {'free [N]':>9} {'statics on its face [N]':>24} {'MuJoCo [N]':>11}  face")
    for b in range(len(configs)):
        sim.reset(face=int(rng.integers(len(sim.faces))))
        target = rest[b, net.motor_index]
        for _ in range(60):
            state = sim.step(target)
        tension = np.mean([sim.step(target).cable_tension for _ in range(20)], axis=0)
        down = {int(c[1:]) for c in state.contacts if c.startswith("n")}
        match = [
            m for m in np.flatnonzero(res.config == b) if set(res.face[m]) == down and res.equilibrium.converged[m]
        ]
        if not match:
            print(f"{b:6d} {eq.tension[b].max():9.1f} {'(no resting solution for that support)':>24} "
                  f"{tension.max():11.1f}  {sorted(down)}")  # fmt: skip
            continue
        m = match[0]
        st = res.equilibrium.tension[m]
        err.append(st.max() - tension.max())
        cable_err.append(np.abs(st - tension).max())
        rows.append((eq.tension[b].max(), st.max(), tension.max()))
        print(f"{b:6d} {eq.tension[b].max():9.1f} {st.max():24.1f} {tension.max():11.1f}  {sorted(down)}")
    err, cable_err = np.array(err), np.array(cable_err)
    print(f"\nlargest tension, statics - MuJoCo over {len(err)} configurations: median {np.median(err):+.1f} N, "
          f"range {err.min():+.1f} .. {err.max():+.1f} N; single cables: largest |difference| median "
          f"{np.median(cable_err):.1f} N, max {cable_err.max():.1f} N")  # fmt: skip
    on_edge = np.array([r for r in rows if r[0] > 249.0])
    if len(on_edge):
        print(f"configurations at the free-floating limit (> 249 N, {len(on_edge)}): MuJoCo on its face "
              f"{on_edge[:, 2].min():.1f} .. {on_edge[:, 2].max():.1f} N")  # fmt: skip
    edge_all = pts[: len(pts) // 2][tens[: len(pts) // 2] > 249.0]
    with threadpool_limits(1):
        t0 = time.perf_counter()
        T_free, _ = free.max_tension(edge_all)
        t_free = (time.perf_counter() - t0) / len(edge_all)
        t0 = time.perf_counter()
        T_ground, _ = ground.max_tension(edge_all)
        t_ground = (time.perf_counter() - t0) / len(edge_all)
        t0 = time.perf_counter()
        for x in edge_all[:8]:
            ground.max_tension(x[None])
        t_one = (time.perf_counter() - t0) / 8
    print(f"free-floating boundary ({len(edge_all)} configurations at 249-250 N): on the ground, worst face "
          f"{T_ground.min():.1f} .. {T_ground.max():.1f} N (median {np.median(T_ground):.1f}); "
          f"{(T_ground >= 250).mean():.0%} fail the ground check")  # fmt: skip
    print(f"cost per configuration, one thread: free-floating {t_free * 1e3:.2f} ms, ground (every face) "
          f"{t_ground * 1e3:.1f} ms batched, {t_one * 1e3:.1f} ms one at a time")  # fmt: skip
    nominal = net.resting(net.rest[None], net.equilibrium(net.rest).nodes, Support(G))
    top = nominal.equilibrium.tension.max(axis=1)
    print(
        f"nominal lengths on each of {len(nominal.face)} faces: largest tension {top.min():.1f} .. {top.max():.1f} N; "
        f"ground forces sum to {nominal.ground_force.sum(axis=1).min():.2f} N (weight {robot.total_mass * G:.2f} N)"
    )
    gait = np.array(list(load_rolling(None, robot, "state").values()))
    print(f"packaged rolling gait ({len(gait)} configurations): free-floating {free.max_tension(gait)[0].min():.0f} .. "
          f"{free.max_tension(gait)[0].max():.0f} N, on the ground {ground.max_tension(gait)[0].min():.0f} .. "
          f"{ground.max_tension(gait)[0].max():.0f} N")  # fmt: skip
    with threadpool_limits(1):
        for model in (free, ground):
            t0 = time.perf_counter()
            boundary_samples(model, 100, seed=1)
            print(f"boundary_samples, 100 rays, {model.statics} statics: {time.perf_counter() - t0:.2f} s")


if __name__ == "__main__":
    main()
