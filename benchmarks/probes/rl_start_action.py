"""How far fresh PPO policies move SUPERball behind the ``stop`` safety layer, by where their mean action starts.

    python benchmarks/probes/rl_start_action.py DATABASE

32 robots of the batched ``superball/Roll-v1`` (random starts, 10 % input noise) behind ``stop:DATABASE``,
20 s each, sampled gSDE actions (redrawn every 4 steps) of an untrained SB3 PPO policy whose mean action is
SB3's (``mid``: mid-stroke) or the nominal rest lengths (``nominal``, :func:`superball.learning.rl.start_at_nominal`);
prints the distance travelled along +x and the share of commands the layer replaced. Needs superball[rl].
"""

from __future__ import annotations

import sys

import numpy as np
import stable_baselines3 as sb3
import torch

from superball.learning.rl import RLSettings, make_env, start_at_nominal


def main() -> None:
    db = sys.argv[1]
    for start in ("mid", "nominal"):
        for log_std in (-2.0, -1.0):
            env = make_env(RLSettings(envs=32, episode_s=20.0, noise=0.1, safety=f"stop:{db}"))
            model = sb3.PPO("MlpPolicy", env, n_steps=200, seed=0, device="cpu", use_sde=True, sde_sample_freq=4,
                            policy_kwargs={"net_arch": [128, 128], "log_std_init": log_std})  # fmt: skip
            if start == "nominal":
                start_at_nominal(model, env.env.unwrapped)
            obs, total = env.reset(), np.zeros(env.num_envs)
            for k in range(200):
                if k % 4 == 0:
                    model.policy.reset_noise(env.num_envs)
                with torch.no_grad():
                    a = np.clip(model.policy(torch.as_tensor(obs))[0].numpy(), -1, 1)
                obs, r, _, _ = env.step(a)
                total += r
            print(f"start {start:8s} log_std {log_std:4.1f}: |distance| mean {np.abs(total).mean():.3f} m, largest "
                  f"{total.max():.3f} m; replaced {env.replaced / max(env.commands, 1):.0%}", flush=True)  # fmt: skip


if __name__ == "__main__":
    main()
