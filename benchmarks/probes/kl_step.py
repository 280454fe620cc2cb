"""Probe: what one MDGPS KL step does on SUPERball (issue 6 notes, sixth session).

Builds the rolling-state seed's local policies along one chain (limited observation, 10 % training
noise), takes ``--samples`` rollouts of a condition, fits the dynamics with the GMM prior and takes
the KL-bounded LQR step for each epsilon. For each new policy it prints the predicted (Laplace)
cost, the realised cost over 10 new rollouts, the largest feedback gain and the mean change of the
mean commands [m]. With ``--pi2`` it instead runs 4 model-free steps (each step's mean command moved
to the cost-to-go-weighted mean of the samples, weights at KL 0.5 from uniform) for comparison.

    python benchmarks/probes/kl_step.py [--samples 5] [--conditions 0,2] [--pi2]
"""

from __future__ import annotations

import argparse

import numpy as np
from threadpoolctl import threadpool_limits

from superball.learning.mdgps.algorithm import collect, fit_local_dynamics, initial_state_distribution
from superball.learning.mdgps.lqr import LinearGaussianPolicy, expected_cost, kl_bounded_update
from superball.learning.mdgps.train import SuperballMDGPSEnv, TrainConfig, _initial


def chain_env():
    cfg = TrainConfig(obs_mode="limited", init="rolling-state", chains=1, kl_step=20)
    env = SuperballMDGPSEnv(cfg.robot, cfg.obs_mode, T=cfg.T, noise=cfg.noise, dropout=cfg.dropout)
    ring = list(env.conditions)
    env.conditions = tuple(range(cfg.total))
    env.faces = dict.fromkeys(env.conditions, ring[0])
    return cfg, env, _initial(env, cfg)


def pi2_weights(ctg: np.ndarray, kl: float) -> np.ndarray:
    """Softmax weights of the samples' costs-to-go (N,) whose KL to uniform is ``kl`` (bisection on log temperature)."""
    lo, hi = -20.0, 20.0
    for _ in range(60):
        mid = 0.5 * (lo + hi)
        w = np.exp(-(ctg - ctg.min()) / np.exp(mid))
        w /= w.sum()
        lo, hi = (mid, hi) if np.sum(w * np.log(len(w) * w + 1e-300)) > kl else (lo, mid)
    return w


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--samples", type=int, default=5, help="rollouts per step (default: 5)")
    ap.add_argument("--conditions", default="0,2", help="conditions of the chain (default: 0,2)")
    ap.add_argument("--pi2", action="store_true", help="4 model-free steps instead of the KL-bounded LQR step")
    args = ap.parse_args()
    cfg, env, states = chain_env()
    rng = np.random.default_rng(0)
    with threadpool_limits(1):
        for c in (int(v) for v in args.conditions.split(",")):
            pol = states[c].policy
            if args.pi2:
                line = [f"condition {c}: sampled cost {collect(env, c, pol, 10, rng).mean_cost:.3f}"]
                for _ in range(4):
                    s = collect(env, c, pol, args.samples, rng)
                    ctg = np.cumsum(s.L[:, ::-1], axis=1)[:, ::-1]
                    dk = np.array([pi2_weights(ctg[:, t], 0.5) @ (s.U[:, t] - pol.k[t]) for t in range(cfg.T)])
                    pol = LinearGaussianPolicy(pol.K, pol.k + dk, pol.Sigma)
                    line.append(f"{collect(env, c, pol, 10, rng).mean_cost:.3f}")
                print(" -> ".join(line), flush=True)
                continue
            cs = states[c]
            s = collect(env, c, pol, args.samples, rng)
            fit_local_dynamics(cs, s)
            mu0, S0 = initial_state_distribution(env, s)
            q = env.quadratic_cost()
            print(
                f"condition {c}: samples' cost {s.mean_cost:.3f}, Laplace {expected_cost(cs.dynamics, pol, q, mu0, S0):.3f}"
            )
            for eps in (0.5, 2.0, 20.0):
                st = kl_bounded_update(cs.dynamics, q, pol, eps, mu0, S0)
                pred = expected_cost(cs.dynamics, st.policy, q, mu0, S0)
                real = collect(env, c, st.policy, 10, rng).mean_cost
                print(f"  epsilon {eps:g}: predicted {pred:.3f}, realised {real:.3f} (10 rollouts), "
                      f"max |K| {np.abs(st.policy.K).max():.3g}, mean |change of k| "
                      f"{np.abs(st.policy.k - pol.k).mean() * 1e3:.1f} mm", flush=True)  # fmt: skip


if __name__ == "__main__":
    main()
