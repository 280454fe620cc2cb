"""How far fresh PPO policies move SUPERball: independent Gaussian action noise against gSDE.

    python benchmarks/probes/rl_exploration.py [full|limited]

32 robots of the batched ``superball/Roll-v1`` (random starts, 10 % input noise), 20 s each, sampled actions
of an untrained SB3 PPO policy; prints the distance travelled along +x per setting. Needs superball[rl].
"""

from __future__ import annotations

import sys

import numpy as np
import stable_baselines3 as sb3
import torch

from superball.learning.rl import RLSettings, make_env

NET = [128, 128]
SETTINGS = {
    "Gaussian, log_std -0.5": dict(use_sde=False, log_std=-0.5),
    "Gaussian, log_std 0": dict(use_sde=False, log_std=0.0),
    "gSDE every 4 steps, log_std -2": dict(use_sde=True, sde_sample_freq=4, log_std=-2.0),
    "gSDE every 4 steps, log_std -1": dict(use_sde=True, sde_sample_freq=4, log_std=-1.0),
}


def main() -> None:
    s = RLSettings(envs=32, episode_s=20.0, noise=0.1, obs_mode=sys.argv[1] if len(sys.argv) > 1 else "full")
    for name, kw in SETTINGS.items():
        env = make_env(s)
        freq = kw.get("sde_sample_freq", -1)
        model = sb3.PPO("MlpPolicy", env, n_steps=200, seed=0, device="cpu", use_sde=kw["use_sde"],
                        sde_sample_freq=freq, policy_kwargs={"net_arch": NET, "log_std_init": kw["log_std"]})  # fmt: skip
        obs, total, saturated = env.reset(), np.zeros(env.num_envs), []
        for k in range(200):
            if kw["use_sde"] and k % freq == 0:
                model.policy.reset_noise(env.num_envs)
            with torch.no_grad():
                a = np.clip(model.policy(torch.as_tensor(obs))[0].numpy(), -1, 1)
            saturated.append(np.abs(a) >= 1)
            obs, r, _, _ = env.step(a)
            total += r
        print(f"{name:32s} |distance| mean {np.abs(total).mean():.3f} m, largest {total.max():.3f} m, "
              f"actions at the ends {np.mean(saturated):.0%}")  # fmt: skip


if __name__ == "__main__":
    main()
