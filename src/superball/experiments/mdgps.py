"""``superball mdgps train | eval``: Mirror Descent Guided Policy Search on SUPERball (§6.3.3)."""

from __future__ import annotations

import time
from pathlib import Path

import numpy as np

from superball.control.evaluation import evaluate_policy
from superball.control.packaged import PREFIX, default_folder, is_packaged
from superball.experiments.configs import MdgpsEvalConfig, MdgpsRealityGapConfig, MdgpsTrainConfig
from superball.experiments.reality_gap import Perturbation, format_summary, run_reality_gap
from superball.experiments.signals import signals_figure
from superball.io.runfolder import write_json
from superball.learning.mdgps.train import train
from superball.learning.settings import TrainConfig
from superball.settings import settings_of
from superball.thesis import MDGPS_FULL_M, MDGPS_LIMITED_M, TABLE_6_1


def cmd_train(args: MdgpsTrainConfig) -> int:
    cfg = settings_of(args, TrainConfig)
    out = Path(args.out)
    resume = args.resume or (out / "state.json").exists()  # a rerun continues the run (same settings, or refused)
    try:
        s = train(cfg, out, resume=resume, progress=not args.quiet)
    except KeyboardInterrupt:
        print(f"\ninterrupted; the last finished iteration is saved in {out} - rerun the same command to continue")
        return 130
    h = s["history"]
    if h:
        best = max(h, key=lambda r: r["chain_speed_m_per_min"])
        print(f"MDGPS ({args.obs_mode}): {len(h)} iterations, {s['env_steps']} environment steps "
              f"(budget {args.max_env_steps}), {sum(r['wall_s'] for r in h):.0f} s; local-policy chain "
              f"{h[0]['chain_speed_m_per_min']:.1f} -> {h[-1]['chain_speed_m_per_min']:.1f} m/min (best "
              f"{best['chain_speed_m_per_min']:.1f} at iteration {best['iteration']}); policy -> {s['policy']}")  # fmt: skip
        if s.get("best_eval"):
            b = s["best_eval"]
            print(f"best evaluated global policy: iteration {b['iteration']}, {b['m_per_60s']:.2f} m per 60 s "
                  f"-> {b['policy']} ({s['eval_env_steps']} evaluation steps, not in the budget)")  # fmt: skip
        print(
            f"evaluate it: superball mdgps eval {s['policy']}   (thesis: limited {MDGPS_LIMITED_M:.1f}, full {MDGPS_FULL_M:.1f} m/min)"
        )
    return 0


def cmd_eval(args: MdgpsEvalConfig) -> int:
    t0 = time.perf_counter()
    res = evaluate_policy(args.policy, args.robot, args.duration, args.trials, terrain=args.terrain,
                          gravity=args.gravity, noise=args.noise, open_loop=args.open_loop, seed=args.seed,
                          safety=args.safety)  # fmt: skip
    folder = Path(args.out) if args.out else default_folder(args.policy)
    if args.out:
        folder.mkdir(parents=True, exist_ok=True)
        write_json(folder / "eval.json", res)
    stem = str(args.policy)[len(PREFIX) :] if is_packaged(args.policy) else Path(args.policy).stem
    fig = Path(args.figure) if args.figure else folder / (stem + "_signals.png")
    signals_figure(args.policy, args.robot, fig, safety=args.safety, seed=args.seed)
    mode = "open-loop mean actions" if args.open_loop else "closed loop"
    print(f"{args.policy} ({mode}, {args.terrain}, gravity x{args.gravity:g}, input noise {args.noise:.0%}): "
          f"{res['mean_m']:.2f} +- {res['std_m']:.2f} m per {args.duration:g} s = {res['mean_m_per_min']:.1f} m/min over "
          f"{args.trials} trials; peak tension {max(t['peak_tension_N'] for t in res['trials']):.0f} N; "
          + (f"safety layer replaced {np.mean([t['replaced'] for t in res['trials']]):.1%} of the commands, moving "
             f"them {np.mean([t['mean_shift_l1_m'] for t in res['trials']]):.2f} m (L1) on average; "
             if args.safety else "")
          + f"{time.perf_counter() - t0:.0f} s. {_thesis_line(args.noise)}")  # fmt: skip
    print(f"motor commands against accelerometer readings (Fig. 6.11): {fig}")
    return 0


def _thesis_line(noise: float) -> str:
    """The thesis's Table 6.1 numbers at this input noise (normal conditions include 10 %)."""
    rows = {0.1: ("normal", "normal (10 % input noise)"), 0.0: ("input noise 0 %", "input noise 0 %"),
            0.2: ("input noise 20 %", "input noise 20 %")}  # fmt: skip
    if noise not in rows:
        return "Thesis Table 6.1 has input noise 0, 10 (normal) and 20 %."
    row, name = rows[noise]
    lim, full = TABLE_6_1[row]["mdgps_limited_6"], TABLE_6_1[row]["mdgps_full_6"]
    return f"Thesis, {name}: limited {lim:.1f}, full {full:.1f} m/min"


def cmd_gap(args: MdgpsRealityGapConfig) -> int:
    p = Perturbation(args.friction, args.rolling_friction, args.mass_scale, args.motor_speed, args.lag,
                     args.packet_loss, args.sensor_noise)  # fmt: skip
    ctls = [c.strip() for c in args.controllers.split(",") if c.strip()]
    t0 = time.perf_counter()
    try:
        s = run_reality_gap(args.policy, args.out, args.trials, args.duration, p, ctls, args.safety, args.workers,
                            progress=not args.quiet, seed=args.seed, identify=args.identify,
                            identify_logs=args.identify_logs, identify_duration=args.identify_duration)  # fmt: skip
    except KeyboardInterrupt:
        print(f"\ninterrupted; finished trials are in {args.out}/trials.jsonl - rerun the same command to resume")
        return 130
    print(format_summary(s))
    print(
        f"{time.perf_counter() - t0:.0f} s; files in {args.out}/: reality_gap.json, reality_gap_paths.png, trials.jsonl"
        + (", identify.json, identified_robot.yaml" if args.identify else "")
    )
    return 0
