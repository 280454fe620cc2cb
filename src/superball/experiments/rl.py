"""``superball rl train | distill | eval``: Stable-Baselines3 baselines on ``superball/Roll-v1`` against MDGPS."""

from __future__ import annotations

import time
from pathlib import Path

from superball.control.evaluation import evaluate_policy
from superball.control.packaged import default_folder
from superball.experiments.configs import RlDistillConfig, RlEvalConfig, RlTrainConfig
from superball.io.runfolder import write_json
from superball.learning.distill import Distiller
from superball.learning.rl import Trainer
from superball.learning.settings import DistillSettings, RLSettings
from superball.settings import settings_of
from superball.thesis import MDGPS_FULL_M, MDGPS_LIMITED_M


def cmd_train(args: RlTrainConfig) -> int:
    s = settings_of(args, RLSettings)
    r = Trainer(s, args.out).run(progress=not args.quiet)
    out = Path(args.out)
    print(f"{args.algo.upper()} ({args.obs_mode}): {r['steps']} environment steps, {r['episodes']} episodes, "
          f"{r['wall_s']:.0f} s; last mean episode return {r['final_mean_return_m']:.2f} m per {args.episode_s:g} s "
          f"(thesis MDGPS: full {MDGPS_FULL_M:.1f}, limited {MDGPS_LIMITED_M:.1f} m/min)")  # fmt: skip
    print(f"  files in {out}/: policy.zip, policy.json, curve.csv, curve.png, checkpoint.zip, summary.json")
    print(f"  evaluate it: superball rl eval {out / 'policy.zip'}")
    if "best_eval" in r:
        b = r["best_eval"]
        print(f"  best in-run evaluation: {b['mean_m']:.2f} +- {b['std_m']:.2f} m per {args.episode_s:g} s at "
              f"{b['steps']} steps (peak tension {b['peak_tension_N']:.0f} N) -> {r['best_policy']}")  # fmt: skip
    if r["interrupted"]:
        print("interrupted; the checkpoint is saved - rerun the same command to continue")
        return 130
    return 0


def cmd_distill(args: RlDistillConfig) -> int:
    s = settings_of(args, DistillSettings)
    r = Distiller(s, args.out).run(progress=not args.quiet)
    out = Path(args.out)
    print(f"DAgger student ({args.obs_mode}, history {args.history}) of {args.teacher}: {r['iterations']} iterations, "
          f"{r['samples']} labels, {r['wall_s']:.0f} s")  # fmt: skip
    if "best_eval" in r:
        b = r["best_eval"]
        print(f"  best evaluation: {b['mean_m']:.2f} +- {b['std_m']:.2f} m per {args.episode_s:g} s after {b['steps']} "
              f"environment steps (peak tension {b['peak_tension_N']:.0f} N) -> {r['best_policy']} (thesis MDGPS: "
              f"limited {MDGPS_LIMITED_M:.1f} m/min)")  # fmt: skip
    print(
        f"  files in {out}/: policy.zip, policy.json, best_policy.zip, curve.csv, curve.png, checkpoint.zip, "
        "dataset.npz, summary.json"
    )
    if r["interrupted"]:
        print("interrupted; the last whole iteration is saved - rerun the same command to continue")
        return 130
    return 0


def cmd_eval(args: RlEvalConfig) -> int:
    t0 = time.perf_counter()
    folder = Path(args.out) if args.out else default_folder(args.policy)
    video = folder / "video.mp4" if args.video else None
    res = evaluate_policy(args.policy, args.robot, args.duration, args.trials, terrain=args.terrain, noise=args.noise,
                          seed=args.seed, safety=args.safety, kind="rl", video=video,
                          dynamic_filter=args.dynamic_filter, starts=args.starts)  # fmt: skip
    folder.mkdir(parents=True, exist_ok=True)
    write_json(folder / "eval.json", res, indent=2)
    peak = max(t["peak_tension_N"] for t in res["trials"])
    layer = args.safety or "no safety layer"
    if args.dynamic_filter is not None:
        layer += f", dynamic filter (margin {args.dynamic_filter:g} N)"
    print(f"{args.policy} ({args.terrain}, input noise {args.noise:.0%}, observations {res['observation_set']}, "
          f"{args.starts} starts, {layer}): {res['mean_m']:.2f} +- {res['std_m']:.2f} m "
          f"per {args.duration:g} s = {res['mean_m_per_min']:.1f} m/min over {args.trials} trials (standard error "
          f"{res['se_m']:.2f}, median {res['median_m']:.2f} m); peak tension "
          f"{peak:.0f} N; {time.perf_counter() - t0:.0f} s (thesis MDGPS: full {MDGPS_FULL_M:.1f}, limited "
          f"{MDGPS_LIMITED_M:.1f} m/min) -> {folder / 'eval.json'}")  # fmt: skip
    if video is not None:
        print(f"  video of trial 1: {video}")
    return 0
