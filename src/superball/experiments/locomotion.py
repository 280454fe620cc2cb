"""CLI of the locomotion studies: ``superball faces train|eval``, ``stepwise``, ``rolling``, ``steer``, ``crater``, ``coevolve``.

Every command writes a run folder with ``config.json``, results, figures and ``summary.json``,
and prints our numbers beside the thesis's.
"""

from __future__ import annotations

import sys
import time
from pathlib import Path
from typing import Any

import numpy as np

from superball.control.episode import run_controller
from superball.control.rolling import RollingController, load_rolling
from superball.control.stepwise import StepwiseController, load_configs, load_timing, steering_sides
from superball.estimation.faces import FaceClassifier, collect, train
from superball.experiments.configs import (
    CoevolveConfig,
    CraterStudyConfig,
    FacesEvalConfig,
    FacesTrainConfig,
    RollingConfig,
    SteerConfig,
    StepwiseConfig,
    Table61Config,
)
from superball.experiments.table61 import AVAILABLE, run_table
from superball.io.figures import pyplot as _plt
from superball.io.runfolder import begin, write_json
from superball.learning.coevolution import run
from superball.learning.crater import run_study
from superball.learning.rolling_search import save_search, search_rolling
from superball.learning.settings import CoevoConfig, CraterConfig
from superball.learning.stepwise_search import SearchSettings, choose_timing, search_all
from superball.model import get_robot
from superball.model.topology import require_ring
from superball.physics.mujoco_sim import SafeLimitRecord, Simulator
from superball.physics.terrain import terrain_from_spec
from superball.sensors.corrupt import ImuNoise
from superball.settings import settings_of
from superball.thesis import COEVOLUTION_M, CRATER, MDGPS_LIMITED_M, STEPWISE_M


def _classifier(args, robot):
    if args.classifier:
        return FaceClassifier.load(args.classifier, robot)
    return train(robot, samples_per_face=20, seed=0, progress=not args.quiet)


# ---- faces -------------------------------------------------------------------------------------
def cmd_faces_train(args: FacesTrainConfig) -> int:
    robot = get_robot(args.robot)
    out = begin(args.out, args)
    noise = ImuNoise(args.noise, args.bias)
    clf = train(robot, args.samples, args.seed, args.k, noise, args.motor_jitter, progress=not args.quiet)
    path = clf.save(out / "faces.npz")
    X, y = collect(robot, max(2, args.samples // 2), args.seed + 1, None, args.motor_jitter, noise, progress=False)
    acc = clf.accuracy(X, y)
    s = {"robot": robot.name, "faces": int(len(set(clf.y))), "training_samples": len(clf.y),
         "heldout_samples": len(y), "heldout_accuracy": acc, "thesis_accuracy_flat": 1.0, "model": str(path)}  # fmt: skip
    write_json(out / "summary.json", s)
    print(f"{robot.name}: trained on {len(clf.y)} poses over {s['faces']} faces; held-out flat-ground accuracy "
          f"{acc:.1%} ({len(y)} poses; thesis: 100 %)\n  model: {path}")  # fmt: skip
    return 0


def cmd_faces_eval(args: FacesEvalConfig) -> int:
    robot = get_robot(args.robot)
    clf = FaceClassifier.load(args.model, robot)
    terrain = terrain_from_spec(args.terrain)
    out = begin(args.out, args)
    X, y = collect(robot, args.samples, args.seed, terrain, 0.05, ImuNoise(args.noise, args.bias),
                   position_range=args.position_range if terrain.name != "flat" else 0.0, progress=not args.quiet)  # fmt: skip
    pred = clf.predict(X)
    acc = float(np.mean(pred == y))
    confused = sorted({(int(a), int(b)) for a, b in zip(y, pred) if a != b})
    s = {"robot": robot.name, "terrain": repr(terrain), "samples": len(y), "accuracy": acc, "confusions": confused,
         "thesis_accuracy_flat": 1.0}  # fmt: skip
    write_json(out / "summary.json", s)
    print(f"{robot.name} on {terrain.name}: face accuracy {acc:.1%} over {len(y)} poses (thesis, flat: 100 %)")
    if confused:
        print(f"  confused (true, predicted): {confused[:10]}")
    return 0


# ---- stepwise / steering ----------------------------------------------------------------------
def _stepwise_setup(args, robot, out):
    if args.search:
        res = search_all(robot, SearchSettings(seed=args.seed), progress=not args.quiet)
        configs = {int(c["face"]): np.asarray(c["retraction"]) for c in res["configurations"]}
        clf = _classifier(args, robot)
        tim = choose_timing(robot, configs, clf, progress=not args.quiet)
        res["timing"] = {k: tim[k] for k in ("move_time", "relax_time", "within_limit")}
        res["timing_grid"] = tim["grid"]
        write_json(out / "configurations.json", res)
        return configs, res["timing"], clf, res
    configs = load_configs(args.configs, robot)
    timing = load_timing(args.configs)
    return configs, timing, _classifier(args, robot), None


def _plot_paths(paths: dict, path: Path, title: str) -> None:
    plt = _plt()
    fig, ax = plt.subplots(figsize=(7, 6))
    for k, (label, p) in enumerate(paths.items()):
        (line,) = ax.plot(p[:, 0], p[:, 1], label=label)
        ax.plot(p[0, 0], p[0, 1], "s", ms=6, mfc="white", color=line.get_color(), label="start" if k == 0 else None)
        ax.plot(p[-1, 0], p[-1, 1], "o", ms=6, color=line.get_color(), label="end" if k == 0 else None)
    ax.set_aspect("equal")
    ax.set_xlabel("x [m]")
    ax.set_ylabel("y [m]")
    ax.set_title(title)
    ax.grid(alpha=0.3)
    ax.legend()
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)


def cmd_stepwise(args: StepwiseConfig) -> int:
    robot = get_robot(args.robot)
    out = begin(args.out, args)
    configs, timing, clf, search = _stepwise_setup(args, robot, out)
    move = args.move_time if args.move_time is not None else timing["move_time"]
    relax = args.relax_time if args.relax_time is not None else timing["relax_time"]
    sim = Simulator(robot)
    ctrl = StepwiseController(robot, configs, clf, move, relax, seed=args.seed)
    res = run_controller(sim, ctrl, args.duration)
    limit = robot.safe_limit
    stroke = max(float(np.max(u)) for u in configs.values())
    s = {"robot": robot.name, "move_time_s": move, "relax_time_s": relax, "duration_s": res.duration,
         "distance_m": res.distance, "speed_m_per_min": res.speed_m_per_min, "thesis_m_per_min": STEPWISE_M,
         "peak_tension_N": res.peak_tension, "tension_limit_N": limit, "largest_retraction_m": stroke,
         "detections": len(ctrl.log), "moves": sum(1 for e in ctrl.log if e[2] >= 0),
         "waits_off_ring": sum(1 for e in ctrl.log if e[2] < 0), "face_changes": len(res.faces) - 1,
         "unstable": res.error, "safe_limit": res.safe_limit}  # fmt: skip
    if search:
        s["search"] = [{k: c[k] for k in ("face", "target", "tip_time", "peak_tension", "evaluations", "success")}
                       for c in search["configurations"]]  # fmt: skip
    write_json(out / "summary.json", s)
    np.savetxt(out / "com_path.csv", res.path, delimiter=",", header="x_m,y_m,z_m", comments="")
    _plot_paths({"stepwise": res.path}, out / "com_path.png",
                f"{robot.name} stepwise: {res.speed_m_per_min:.2f} m/min")  # fmt: skip
    print(f"{robot.name} stepwise controller (move {move:g} s, relax {relax:g} s): {res.distance:.2f} m in "
          f"{res.duration:.0f} s = {res.speed_m_per_min:.2f} m/min (thesis hand-engineered: {STEPWISE_M} m/min)")  # fmt: skip
    print(f"  peak cable tension {res.peak_tension:.0f} N (limit {limit:g} N), largest retraction {stroke:.2f} m "
          f"(stroke 0.4 m); {s['moves']} moves, {s['waits_off_ring']} waits off the ring")  # fmt: skip
    print(f"  files in {out}/: config.json, summary.json, com_path.csv, com_path.png"
          + (", configurations.json" if search else ""))  # fmt: skip
    _warn(SafeLimitRecord.warning(res.safe_limit, f"{robot.name} stepwise"))
    return 3 if res.error else 0


def cmd_rolling(args: RollingConfig) -> int:
    robot = get_robot(args.robot)
    out = begin(args.out, args)
    search = None
    if args.search:
        ckpt = out / "search_state.pkl"
        if ckpt.exists() and not args.resume:
            ckpt.unlink()
        t0 = time.perf_counter()
        x0 = load_rolling(args.configs, robot) if args.configs else None  # default: the stepwise ones
        search = search_rolling(robot, args, x0, workers=args.workers, checkpoint=ckpt, progress=not args.quiet)
        search["wall_s"] = time.perf_counter() - t0
        save_search(search, out / "configurations.json")
        configs = {int(c["face"]): np.asarray(c["retraction"]) for c in search["configurations"]}
    else:
        configs = load_rolling(args.configs, robot, args.detect)
    clf = _classifier(args, robot) if args.detect == "classifier" else None
    sim = Simulator(robot)
    ring = require_ring(robot, "this study").faces
    runs = [run_controller(sim, RollingController(robot, configs, clf, seed=args.seed + i), args.duration,
                           reset={"face": int(f)}) for i, f in enumerate(ring)]  # fmt: skip
    speeds = [0.0 if r.error else r.speed_m_per_min for r in runs]
    s: dict[str, Any] = {"robot": robot.name, "detect": args.detect, "duration_s": args.duration, "start_faces": list(map(int, ring)),
         "speed_m_per_min": speeds, "mean_m_per_min": float(np.mean(speeds)), "std_m_per_min": float(np.std(speeds)),
         "peak_tension_N": max(r.peak_tension for r in runs), "unstable": [r.error for r in runs if r.error],
         "thesis_stepwise_m_per_min": STEPWISE_M, "thesis_mdgps_limited_m_per_min": MDGPS_LIMITED_M,
         "safe_limit": SafeLimitRecord.merge(r.safe_limit for r in runs)}  # fmt: skip
    if search:
        s["search"] = {k: search[k] for k in ("best_m_per_min", "best_speeds_m_per_min", "settings", "wall_s")}
    write_json(out / "summary.json", s)
    _plot_paths({f"start face {f}": r.path for f, r in zip(ring, runs)}, out / "com_path.png",
                f"{robot.name} face-triggered rolling: {s['mean_m_per_min']:.2f} m/min")  # fmt: skip
    if search:
        print(f"search: {len(search['history'])} generations x {search['settings']['popsize']} candidates, "
              f"{search['wall_s']:.0f} s; best {search['best_m_per_min']:.2f} m/min over "
              f"{search['settings']['duration']:g} s rolls")  # fmt: skip
    print(f"{robot.name} face-triggered rolling ({args.detect}), {args.duration:g} s from each of the {len(ring)} ring faces: "
          f"{s['mean_m_per_min']:.2f} ± {s['std_m_per_min']:.2f} m/min (stepwise thesis {STEPWISE_M}, "
          f"MDGPS limited thesis {MDGPS_LIMITED_M})")  # fmt: skip
    print(f"  peak cable tension {s['peak_tension_N']:.0f} N (dynamic; every configuration statically < 250 N)")
    print(f"  files in {out}/: config.json, summary.json, com_path.png" + (", configurations.json" if search else ""))
    _warn(SafeLimitRecord.warning(s["safe_limit"], f"{robot.name} face-triggered rolling"))
    return 3 if s["unstable"] else 0


def heading_change(path: np.ndarray, window: float = 2.0) -> tuple[float, float]:
    """(heading change [deg], per metre of path [deg/m]) between the first and the last ``window`` metres."""
    p = np.asarray(path)[:, :2]
    s = np.concatenate([[0.0], np.cumsum(np.linalg.norm(np.diff(p, axis=0), axis=1))])
    if s[-1] < 2 * window:
        return 0.0, 0.0
    i0 = int(np.searchsorted(s, window))
    i1 = int(np.searchsorted(s, s[-1] - window))
    a0 = np.arctan2(*(p[i0] - p[0])[::-1])
    a1 = np.arctan2(*(p[-1] - p[i1])[::-1])
    d = float(np.degrees((a1 - a0 + np.pi) % (2 * np.pi) - np.pi))
    return d, d / (s[-1] - window)


def cmd_steer(args: SteerConfig) -> int:
    robot = get_robot(args.robot)
    out = begin(args.out, args)
    configs, timing, clf, _ = _stepwise_setup(args, robot, out)
    sim = Simulator(robot)

    def mk(face=None, amt=0.0):
        return StepwiseController(
            robot, configs, clf, timing["move_time"], timing["relax_time"], steer=amt, steer_face=face, seed=args.seed
        )

    straight = run_controller(sim, mk(), args.duration)
    # left/right relative to the straight roll's own heading
    p = straight.path
    heading = (p[-1] - p[0])[:2]
    heading /= np.linalg.norm(heading)
    sides = steering_sides(sim, sim.default_face(), heading)
    left, right = sides["left"], sides["right"]
    runs = {"straight": straight, "left": run_controller(sim, mk(left, args.squeeze), args.duration),
            "right": run_controller(sim, mk(right, args.squeeze), args.duration)}  # fmt: skip
    s: dict[str, Any] = {"robot": robot.name, "squeeze_m": args.squeeze, "left_flank_face": left,
                         "right_flank_face": right}  # fmt: skip
    for k, r in runs.items():
        dpsi, per_m = heading_change(r.path)
        end = (r.path[-1] - r.path[0])[:2]
        s[k] = {"distance_m": r.distance, "heading_change_deg": dpsi, "heading_change_deg_per_m": per_m,
                "left_of_straight_m": float(heading[0] * end[1] - heading[1] * end[0]),
                "peak_tension_N": r.peak_tension, "unstable": r.error}  # fmt: skip
    write_json(out / "summary.json", s)
    _plot_paths({k: r.path for k, r in runs.items()}, out / "steering.png",
                f"{robot.name}: flank squeeze {args.squeeze:g} m (Fig. 6.4)")  # fmt: skip
    print(
        f"{robot.name} steering, flank squeeze {args.squeeze:g} m over {args.duration:g} s (heading change, + = left):"
    )
    for k in runs:
        print(f"  {k:8s} {s[k]['distance_m']:6.2f} m, {s[k]['heading_change_deg']:+7.1f} deg "
              f"({s[k]['heading_change_deg_per_m']:+.2f} deg/m), end {s[k]['left_of_straight_m']:+.2f} m left of the "
              f"straight roll's line, peak {s[k]['peak_tension_N']:.0f} N")  # fmt: skip
    print(f"  figure: {out}/steering.png (thesis Fig. 6.4: wide left/right turns, a bias to one side)")
    return 0


# ---- crater / co-evolution ----------------------------------------------------------------------------
def cmd_crater(args: CraterStudyConfig) -> int:
    cfg = settings_of(args, CraterConfig)
    out = begin(args.out, args)
    t0 = time.perf_counter()
    try:
        s = run_study(cfg, out, workers=args.workers, ray_address=args.ray, progress=not args.quiet)
    except KeyboardInterrupt:
        print(f"\ninterrupted; finished episodes are in {out}/episodes.jsonl - rerun the same command to resume")
        return 130

    def pct(x):
        return "n/a" if x is None else f"{100 * x:.1f} %"

    print(f"crater escape ({cfg.robot}, crater r {cfg.radius:g} m, depth {cfg.depth:g} m, {cfg.wall_angle:g} deg; "
          f"success = {cfg.escape:g} m in {cfg.duration:g} s), {time.perf_counter() - t0:.0f} s:")  # fmt: skip
    print(f"  generation 0: {s['gen0']['successes']}/{s['gen0']['episodes']} = {pct(s['gen0']['success_rate'])} "
          f"(thesis {pct(CRATER['gen0_success'])})")  # fmt: skip
    print(f"  generation 1: {s['gen1']['successes']}/{s['gen1']['episodes']} = {pct(s['gen1']['success_rate'])} "
          f"(thesis {pct(CRATER['gen1_success'])})")  # fmt: skip
    print(f"  all actuators: {pct(s['compare_full']['success_rate'])} vs half dead: {pct(s['compare_half']['success_rate'])}"
          f" (thesis {pct(CRATER['full_success'])} vs {pct(CRATER['half_success'])})")  # fmt: skip
    c, m = s["cma"], s["two_stage"]
    print(f"  CMA-ES: {c['successes']}/{c['episodes']} = {pct(c['success_rate'])} successful episodes, first at episode "
          f"{c['first_success_episode']}, best {c['best_distance_m']:.1f} m; two-stage MC: {m['successes']}/{m['episodes']}"
          f" = {pct(m['success_rate'])}, first at {m['first_success_episode']}")  # fmt: skip
    print(f"  two-stage wall time {s['wall_time_s']['two_stage']:.0f} s (thesis: < 40 min on a quad-core i7); "
          f"files in {out}/: summary.json, crater.png, episodes.jsonl, best_policy.json")  # fmt: skip
    return 0


def cmd_coevolve(args: CoevolveConfig) -> int:
    cfg = settings_of(args, CoevoConfig)
    out = begin(args.out, args)
    try:
        resume = args.resume or (out / "state.json").exists()  # a rerun continues (same settings, or refused)
        s = run(cfg, out, resume=resume, workers=args.workers, ray_address=args.ray, progress=not args.quiet)
    except KeyboardInterrupt:
        print(
            f"\ninterrupted; state saved after the last generation in {out}/state.json - rerun the same command "
            "to continue"
        )
        return 130
    first, last = s["first_generation"], s["last_generation"]
    print(f"co-evolution ({cfg.robot}, n = {cfg.n_sub}, period {cfg.period:g} s): {s['generations_run']} generations, "
          f"{s['episodes']} episodes, {s['wall_time_s']:.0f} s")  # fmt: skip
    print(f"  best gait {s['best_distance_m']:.1f} m in {cfg.duration:g} s (generation {s['best_generation']}; thesis "
          f"> {COEVOLUTION_M:g} m); generation 0 best {first['best_m']:.1f} m / mean {first['mean_m']:.1f} m, last "
          f"best {last['best_m']:.1f} / mean {last['mean_m']:.1f} m")  # fmt: skip
    print(f"  infeasible policies: {first['infeasible_rate']:.0%} in generation 0, {last['infeasible_rate']:.0%} in the "
          f"last (thesis: falls to 0 %)")  # fmt: skip
    h = s["best_gait_random_headings_m"]
    if h:
        print(
            f"  best gait from {len(h['all'])} random start headings: {h['mean']:.1f} +- {h['std']:.1f} m "
            "(the fitness used one fixed start, as in the thesis)"
        )
    r30 = s["reached_30m"]
    print("  30 m first reached: " + (f"generation {r30['generation']} after {r30['wall_s']:.0f} s" if r30 else "no"))
    print(
        f"  replay: superball sim --robot {cfg.robot} --controller gait:{out}/best_gait.json --duration {cfg.duration:g}"
    )
    return 0


def cmd_table61(args: Table61Config) -> int:
    policies = {"mdgps_full_6": args.policy_full, "mdgps_limited_6": args.policy_limited,
                "mdgps_limited_1": args.policy_limited_1, "open_loop_mean": args.open_loop_policy,
                "rl": args.policy_rl}  # fmt: skip
    given = [k for k, v in policies.items() if v]
    ctls = [c for c in args.controllers.split(",") if c] if args.controllers else [*AVAILABLE, *given]
    conds = [c.strip() for c in args.conditions.split(",")] if args.conditions else None
    out = begin(args.out, args)
    try:
        s = run_table(out, ctls, conds, args.trials, args.duration, args.workers, args.ray, progress=not args.quiet,
                      policies=policies, safety=args.safety, seed=args.seed)  # fmt: skip
    except KeyboardInterrupt:
        print(f"\ninterrupted; finished trials are in {out}/trials.jsonl - rerun the same command to resume")
        return 130
    print((out / "table61.md").read_text())
    missing = s["missing_columns"]
    if missing:
        print(f"columns without a policy (pass --policy-full / --policy-limited / --policy-limited-1 / "
              f"--open-loop-policy FILE from superball mdgps train, --policy-rl FILE from superball rl train): "
              f"{', '.join(missing)}")  # fmt: skip
    figs = sorted(p.name for p in out.glob("fig6_11_*.png"))
    print(f"files in {out}/: table61.md, table61.json, paths.png, trials.jsonl" + "".join(f", {f}" for f in figs))
    for ctl in dict.fromkeys(c for row in s["table"].values() for c in row):
        record = SafeLimitRecord.merge(row[ctl].get("safe_limit") for row in s["table"].values() if row.get(ctl))
        _warn(SafeLimitRecord.warning(record, f"Table 6.1 column {ctl}"))
    return 0


# ---- parser -------------------------------------------------------------------------------------------


def _warn(message: str | None) -> None:
    if message:
        print(message, file=sys.stderr)
