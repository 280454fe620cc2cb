"""The dynamic safety filter in closed loop: substeps above the safe tension, distance, and cost per control step.

    python benchmarks/probes/dynamic_filter.py [--duration 60] [--trials 2] [--policy POLICY.zip] [--search N]

superball-v1 on flat ground. Controllers: the packaged rolling gait (``rolling``, state detection), and with
``--policy`` an RL policy from ``superball rl train`` (10 % input noise). Each runs unfiltered and behind
:class:`superball.control.safety.dynamic.DynamicFilter` from the true state, then from a state with Gaussian
error: every rod displaced by ``sigma`` [m] and its velocity by ``10 sigma`` [m/s] (no rotation error), at
margins 0 and 20 N. Prints per row: distance [m], share of physics substeps in which a motor cable pulled above
its 250 N safe tension, the peak [N], the share of commands replaced, the filter's wall time per control
step [ms] (one thread; the plant's own step excluded), and the share of steps where no candidate was predicted
safe (the least unsafe one was sent). With ``--search N`` the rows are the filter from the true state and from a
1 cm error, each without and with N rounds of its cross-entropy search.
"""

from __future__ import annotations

import argparse
import time
from types import SimpleNamespace

import numpy as np
from threadpoolctl import threadpool_limits

from superball.control.episode import ring_starts, run_controller
from superball.control.policies import load_rl_controller
from superball.control.registry import make_controller
from superball.control.safety.dynamic import DynamicFilter
from superball.model import get_robot
from superball.physics.mujoco_sim import Simulator


class _Noisy:
    """The filter fed an erroneous state: every rod's position off by N(0, sigma) [m] and velocity by 10 sigma."""

    open_loop = False

    def __init__(self, filt: DynamicFilter, sigma: float, sim: Simulator, seed: int):
        self.filt, self.sigma, self.rng = filt, sigma, np.random.default_rng(seed)
        self.qadr = np.array([sim.model.jnt_qposadr[sim.model.body_jntadr[b]] for b in _rod_bodies(sim)])
        self.vadr = np.array([sim.model.jnt_dofadr[sim.model.body_jntadr[b]] for b in _rod_bodies(sim)])
        self.wall = 0.0

    def reset(self, seed=None):
        self.filt.reset(seed)

    def __call__(self, t, state):
        targets = self.filt.controller(t, state)
        q, v = state.qpos, state.qvel
        for a in self.qadr:
            q[a : a + 3] += self.rng.normal(0.0, self.sigma, 3)
        for a in self.vadr:
            v[a : a + 3] += self.rng.normal(0.0, 10 * self.sigma, 3)
        seen = SimpleNamespace(time=state.time, qpos=q, qvel=v, act=state.act)
        t0 = time.perf_counter()
        out, replaced = self.filt.filter(targets, seen)
        self.wall += time.perf_counter() - t0
        self.filt.calls += 1
        self.filt.replaced += int(replaced)
        return out


def _rod_bodies(sim: Simulator) -> list[int]:
    return [sim.model.body(rod.name).id for rod in sim.robot.rods]


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--duration", type=float, default=60.0, help="trial length [s] (default 60)")
    ap.add_argument("--trials", type=int, default=2, help="trials per row, from the ring faces in turn (default 2)")
    ap.add_argument("--policy", default=None, help="an RL policy.zip to add (default: the rolling gait only)")
    ap.add_argument("--search", type=int, default=0, help="compare the filter without and with N search rounds")
    args = ap.parse_args()
    robot = get_robot("superball-v1")
    sim = Simulator(robot)
    makers = {"rolling gait": lambda k: make_controller("rolling:detect=state", robot)}
    if args.policy:
        makers["RL policy"] = lambda k: load_rl_controller(args.policy, robot, noise=0.1, seed=k)
    rows = [("unfiltered", None, 0.0, 0), ("filter, true state", 0.0, 0.0, 0), ("filter, 1 cm error", 0.01, 0.0, 0),
            ("filter, 1 cm error, 20 N margin", 0.01, 20.0, 0), ("filter, 3 cm error, 20 N margin", 0.03, 20.0, 0)]  # fmt: skip
    if args.search:
        n = args.search
        rows = [("filter, true state", 0.0, 0.0, 0), (f"filter, true state, search {n}", 0.0, 0.0, n),
                ("filter, 1 cm error", 0.01, 0.0, 0), (f"filter, 1 cm error, search {n}", 0.01, 0.0, n)]  # fmt: skip
    substeps = int(round(args.duration / sim.world.physics_dt))
    print(f"{'controller':14s} {'row':34s} {'distance [m]':>13s} {'>250 N':>8s} {'peak [N]':>9s} "
          f"{'replaced':>9s} {'filter [ms/step]':>17s} {'none safe':>9s}")  # fmt: skip
    with threadpool_limits(1):
        for name, make in makers.items():
            for label, sigma, margin, search in rows:
                dist, over, peak, repl, cost, none = [], [], [], [], [], []
                for k, reset in enumerate(ring_starts(sim, args.trials, 0)):
                    ctrl = make(k)
                    if sigma is None:
                        r = run_controller(sim, ctrl, args.duration, reset)
                    else:
                        filt = DynamicFilter(ctrl, sim, margin=margin, search=search, seed=k)
                        wrapped = _Noisy(filt, sigma, sim, k)
                        r = run_controller(sim, wrapped, args.duration, reset)
                        repl.append(filt.replaced / max(filt.calls, 1))
                        none.append(filt.predicted_over / max(filt.calls, 1))
                        cost.append(wrapped.wall / max(filt.calls, 1) * 1e3)
                    dist.append(r.distance)
                    over.append(r.safe_limit.get("substeps_over", 0) / substeps)
                    peak.append(r.peak_tension)
                fmt = ", ".join
                print(f"{name:14s} {label:34s} {fmt(f'{d:.1f}' for d in dist):>13s} "
                      f"{fmt(f'{o:.1%}' for o in over):>8s} {fmt(f'{p:.0f}' for p in peak):>9s} "
                      f"{fmt(f'{x:.0%}' for x in repl) or '-':>9s} {fmt(f'{c:.1f}' for c in cost) or '-':>17s} "
                      f"{fmt(f'{x:.0%}' for x in none) or '-':>9s}")  # fmt: skip


if __name__ == "__main__":
    main()
