"""Cost of the safety layer and of the static-tension penalty in the batched env (training's view).

    python benchmarks/probes/safety_cost.py DATABASE

32 robots of ``superball/Roll-v1``, random actions, 20 steps each way: milliseconds per step without the
layer, behind ``DATABASE`` (nearest), ``ray:DATABASE``, ``reach:DATABASE`` and ``stop:DATABASE``, and with
:class:`superball.envs.StaticTensionPenalty`. Needs superball[rl] and a database (``superball safety build``).
"""

from __future__ import annotations

import sys
import time

import numpy as np

from superball.learning.rl import RLSettings, make_env


def main() -> None:
    db = sys.argv[1]
    cases = {"no layer": {}, "nearest": {"safety": db}, "ray": {"safety": f"ray:{db}"},
             "reach": {"safety": f"reach:{db}"}, "stop": {"safety": f"stop:{db}"},
             "static penalty": {"static_penalty": 3e-4}}  # fmt: skip
    for name, kw in cases.items():
        env = make_env(RLSettings(envs=32, **kw))
        env.reset()
        rng = np.random.default_rng(0)
        t0 = time.perf_counter()
        for _ in range(20):
            env.step_async(np.clip(rng.normal(0, 0.5, (32, 12)), -1, 1).astype(np.float32))
            env.step_wait()
        dt = (time.perf_counter() - t0) / 20
        print(f"{name:15s} {dt * 1e3:7.1f} ms per step of 32 robots = {32 / dt:6.0f} env-steps/s; "
              f"replaced {env.replaced / max(env.commands, 1):.0%}")  # fmt: skip


if __name__ == "__main__":
    main()
