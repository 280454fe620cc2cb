"""What a whole-run checkpoint of `rl train` costs: time and size, PPO and SAC.

Usage: python benchmarks/probes/rl_checkpoint_cost.py [--envs 16] [--repeats 5]
Trains PPO for 2 048 and SAC for 4 000 environment steps (past SAC's 2 000-step warm-up) into a temporary folder,
then times `Trainer.checkpoint` (the learner, the env's whole state, the random generators and, for SAC, the replay
buffer's filled rows) `--repeats` times and prints the median and the size of each checkpoint file.
"""

import argparse
import statistics
import tempfile
import time
from pathlib import Path

from superball.learning.rl import Trainer
from superball.learning.settings import RLSettings


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--envs", type=int, default=16, help="robots stepped together (default: 16, rl train's)")
    ap.add_argument("--repeats", type=int, default=5, help="checkpoints timed per learner (default: 5)")
    args = ap.parse_args()
    with tempfile.TemporaryDirectory() as tmp:
        for algo, steps in (("ppo", 2048), ("sac", 4000)):
            out = Path(tmp) / algo
            run = Trainer(RLSettings(algo=algo, steps=steps, checkpoint_every=10**9, envs=args.envs), out)
            run.run(progress=False)
            times = []
            for _ in range(args.repeats):
                t0 = time.perf_counter()
                run.checkpoint(steps)
                times.append(time.perf_counter() - t0)
            sizes = ", ".join(f"{f.name} {f.stat().st_size / 1e6:.2f} MB" for f in sorted(out.iterdir())
                              if f.name.startswith(("checkpoint", "replay")))  # fmt: skip
            print(f"{algo.upper()} at {steps} steps, {args.envs} robots: checkpoint {statistics.median(times) * 1e3:.0f} ms "
                  f"(median of {args.repeats}); {sizes}")  # fmt: skip


if __name__ == "__main__":
    main()
