"""CLI of the locomotion studies: ``superball faces train|eval``, ``stepwise``, ``rolling``, ``steer``, ``crater``, ``coevolve``.

Every command writes a run folder with ``config.json``, results, figures and ``summary.json``,
and prints our numbers beside the thesis's.
"""

from __future__ import annotations

import json
import time
from dataclasses import asdict
from pathlib import Path

import numpy as np

from superball.io.figures import pyplot as _plt

EPILOG = "All quantities are SI (m, s, N). Same seed, same result; studies resume from their run folder."
THESIS_STEPWISE = 10.3  # m/min (Table 6.1, hand-engineered)


def _begin(args, **extra) -> Path:
    out = Path(args.out)
    out.mkdir(parents=True, exist_ok=True)
    cfg = {k: v for k, v in vars(args).items() if k != "func"}
    (out / "config.json").write_text(json.dumps({**cfg, **extra}, indent=1, default=str))
    return out


def _write(out: Path, name: str, obj) -> None:
    (out / name).write_text(json.dumps(obj, indent=1, default=float))


def _classifier(args, robot):
    from superball.control.faces import FaceClassifier, train

    if getattr(args, "classifier", None):
        return FaceClassifier.load(args.classifier, robot)
    return train(robot, samples_per_face=20, seed=0, progress=not args.quiet)


# ---- faces -------------------------------------------------------------------------------------
def cmd_faces_train(args) -> int:
    from superball.control.faces import ImuNoise, collect, train
    from superball.model import get_robot

    robot = get_robot(args.robot)
    out = _begin(args)
    noise = ImuNoise(args.noise, args.bias)
    clf = train(robot, args.samples, args.seed, args.k, noise, args.motor_jitter, progress=not args.quiet)
    path = clf.save(out / "faces.npz")
    X, y = collect(robot, max(2, args.samples // 2), args.seed + 1, None, args.motor_jitter, noise, progress=False)
    acc = clf.accuracy(X, y)
    s = {"robot": robot.name, "faces": int(len(set(clf.y))), "training_samples": len(clf.y),
         "heldout_samples": len(y), "heldout_accuracy": acc, "thesis_accuracy_flat": 1.0, "model": str(path)}  # fmt: skip
    _write(out, "summary.json", s)
    print(f"{robot.name}: trained on {len(clf.y)} poses over {s['faces']} faces; held-out flat-ground accuracy "
          f"{acc:.1%} ({len(y)} poses; thesis: 100 %)\n  model: {path}")  # fmt: skip
    return 0


def cmd_faces_eval(args) -> int:
    from superball.control.faces import FaceClassifier, ImuNoise, collect
    from superball.model import get_robot
    from superball.physics.terrain import terrain_from_spec

    robot = get_robot(args.robot)
    clf = FaceClassifier.load(args.model, robot)
    terrain = terrain_from_spec(args.terrain)
    out = _begin(args)
    X, y = collect(robot, args.samples, args.seed, terrain, 0.05, ImuNoise(args.noise, args.bias),
                   position_range=args.position_range if terrain.name != "flat" else 0.0, progress=not args.quiet)  # fmt: skip
    pred = clf.predict(X)
    acc = float(np.mean(pred == y))
    confused = sorted({(int(a), int(b)) for a, b in zip(y, pred) if a != b})
    s = {"robot": robot.name, "terrain": repr(terrain), "samples": len(y), "accuracy": acc, "confusions": confused,
         "thesis_accuracy_flat": 1.0}  # fmt: skip
    _write(out, "summary.json", s)
    print(f"{robot.name} on {terrain.name}: face accuracy {acc:.1%} over {len(y)} poses (thesis, flat: 100 %)")
    if confused:
        print(f"  confused (true, predicted): {confused[:10]}")
    return 0


# ---- stepwise / steering ----------------------------------------------------------------------
def _stepwise_setup(args, robot, out):
    from superball.control.stepwise import SearchSettings, choose_timing, load_configs, load_timing, search_all

    if args.search:
        res = search_all(robot, SearchSettings(seed=args.seed), progress=not args.quiet)
        configs = {int(c["face"]): np.asarray(c["retraction"]) for c in res["configurations"]}
        clf = _classifier(args, robot)
        tim = choose_timing(robot, configs, clf, progress=not args.quiet)
        res["timing"] = {k: tim[k] for k in ("move_time", "relax_time", "within_limit")}
        res["timing_grid"] = tim["grid"]
        _write(out, "configurations.json", res)
        return configs, res["timing"], clf, res
    configs = load_configs(args.configs, robot)
    timing = load_timing(args.configs)
    return configs, timing, _classifier(args, robot), None


def _plot_paths(paths: dict, path: Path, title: str) -> None:
    plt = _plt()
    fig, ax = plt.subplots(figsize=(7, 6))
    for label, p in paths.items():
        ax.plot(p[:, 0], p[:, 1], label=label)
        ax.plot(p[-1, 0], p[-1, 1], "o", ms=4)
    ax.set_aspect("equal")
    ax.set_xlabel("x [m]")
    ax.set_ylabel("y [m]")
    ax.set_title(title)
    ax.grid(alpha=0.3)
    ax.legend()
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)


def cmd_stepwise(args) -> int:
    from superball.control.stepwise import StepwiseController, run_controller
    from superball.model import get_robot
    from superball.physics.mujoco_sim import Simulator

    robot = get_robot(args.robot)
    out = _begin(args)
    configs, timing, clf, search = _stepwise_setup(args, robot, out)
    move = args.move_time if args.move_time is not None else timing["move_time"]
    relax = args.relax_time if args.relax_time is not None else timing["relax_time"]
    sim = Simulator(robot)
    ctrl = StepwiseController(robot, configs, clf, move, relax, seed=args.seed)
    res = run_controller(sim, ctrl, args.duration)
    limit = min(c.motor.safe_tension for c in robot.motors)
    stroke = max(float(np.max(u)) for u in configs.values())
    s = {"robot": robot.name, "move_time_s": move, "relax_time_s": relax, "duration_s": res["duration"],
         "distance_m": res["distance"], "speed_m_per_min": res["speed_m_per_min"], "thesis_m_per_min": THESIS_STEPWISE,
         "peak_tension_N": res["peak_tension"], "tension_limit_N": limit, "largest_retraction_m": stroke,
         "detections": len(ctrl.log), "moves": sum(1 for e in ctrl.log if e[2] >= 0),
         "waits_off_ring": sum(1 for e in ctrl.log if e[2] < 0), "face_changes": len(res["faces"]) - 1,
         "unstable": res["error"]}  # fmt: skip
    if search:
        s["search"] = [{k: c[k] for k in ("face", "target", "tip_time", "peak_tension", "evaluations", "success")}
                       for c in search["configurations"]]  # fmt: skip
    _write(out, "summary.json", s)
    np.savetxt(out / "com_path.csv", res["path"], delimiter=",", header="x_m,y_m,z_m", comments="")
    _plot_paths({"stepwise": res["path"]}, out / "com_path.png",
                f"{robot.name} stepwise: {res['speed_m_per_min']:.2f} m/min")  # fmt: skip
    print(f"{robot.name} stepwise controller (move {move:g} s, relax {relax:g} s): {res['distance']:.2f} m in "
          f"{res['duration']:.0f} s = {res['speed_m_per_min']:.2f} m/min (thesis hand-engineered: {THESIS_STEPWISE} m/min)")  # fmt: skip
    print(f"  peak cable tension {res['peak_tension']:.0f} N (limit {limit:g} N), largest retraction {stroke:.2f} m "
          f"(stroke 0.4 m); {s['moves']} moves, {s['waits_off_ring']} waits off the ring")  # fmt: skip
    print(f"  files in {out}/: config.json, summary.json, com_path.csv, com_path.png"
          + (", configurations.json" if search else ""))  # fmt: skip
    return 3 if res["error"] else 0


def cmd_rolling(args) -> int:
    from superball.control.rolling import RollingController, RollingSearch, load_rolling, save_search, search_rolling
    from superball.control.stepwise import run_controller
    from superball.model import get_robot
    from superball.physics.mujoco_sim import Simulator

    robot = get_robot(args.robot)
    out = _begin(args)
    search = None
    if args.search:
        settings = RollingSearch(duration=args.search_duration, popsize=args.popsize, generations=args.generations,
                                 seed=args.seed, detect=args.detect)  # fmt: skip
        ckpt = out / "search_state.pkl"
        if ckpt.exists() and not args.resume:
            ckpt.unlink()
        t0 = time.perf_counter()
        x0 = load_rolling(args.configs, robot) if args.configs else None  # default: the stepwise ones
        search = search_rolling(robot, settings, x0, workers=args.workers, checkpoint=ckpt, progress=not args.quiet)
        search["wall_s"] = time.perf_counter() - t0
        save_search(search, out / "configurations.json")
        configs = {int(c["face"]): np.asarray(c["retraction"]) for c in search["configurations"]}
    else:
        configs = load_rolling(args.configs, robot, args.detect)
    clf = _classifier(args, robot) if args.detect == "classifier" else None
    sim = Simulator(robot)
    ring = robot.meta["ring"]
    runs = [run_controller(sim, RollingController(robot, configs, clf, seed=args.seed + i), args.duration,
                           reset={"face": int(f)}) for i, f in enumerate(ring)]  # fmt: skip
    speeds = [0.0 if r["error"] else r["speed_m_per_min"] for r in runs]
    s = {"robot": robot.name, "detect": args.detect, "duration_s": args.duration, "start_faces": list(map(int, ring)),
         "speed_m_per_min": speeds, "mean_m_per_min": float(np.mean(speeds)), "std_m_per_min": float(np.std(speeds)),
         "peak_tension_N": max(r["peak_tension"] for r in runs), "unstable": [r["error"] for r in runs if r["error"]],
         "thesis_stepwise_m_per_min": THESIS_STEPWISE, "thesis_mdgps_limited_m_per_min": 24.141}  # fmt: skip
    if search:
        s["search"] = {k: search[k] for k in ("best_m_per_min", "best_speeds_m_per_min", "settings", "wall_s")}
    _write(out, "summary.json", s)
    _plot_paths({f"start face {f}": r["path"] for f, r in zip(ring, runs)}, out / "com_path.png",
                f"{robot.name} face-triggered rolling: {s['mean_m_per_min']:.2f} m/min")  # fmt: skip
    if search:
        print(f"search: {len(search['history'])} generations x {search['settings']['popsize']} candidates, "
              f"{search['wall_s']:.0f} s; best {search['best_m_per_min']:.2f} m/min over "
              f"{search['settings']['duration']:g} s rolls")  # fmt: skip
    print(f"{robot.name} face-triggered rolling ({args.detect}), {args.duration:g} s from each of the {len(ring)} ring faces: "
          f"{s['mean_m_per_min']:.2f} ± {s['std_m_per_min']:.2f} m/min (stepwise thesis {THESIS_STEPWISE}, "
          f"MDGPS limited thesis 24.1)")  # fmt: skip
    print(f"  peak cable tension {s['peak_tension_N']:.0f} N (dynamic; every configuration statically < 250 N)")
    print(f"  files in {out}/: config.json, summary.json, com_path.png" + (", configurations.json" if search else ""))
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


def cmd_steer(args) -> int:
    from superball.control.stepwise import StepwiseController, run_controller, steering_sides
    from superball.model import get_robot
    from superball.physics.mujoco_sim import Simulator

    robot = get_robot(args.robot)
    out = _begin(args)
    configs, timing, clf, _ = _stepwise_setup(args, robot, out)
    sim = Simulator(robot)

    def mk(face=None, amt=0.0):
        return StepwiseController(
            robot, configs, clf, timing["move_time"], timing["relax_time"], steer=amt, steer_face=face, seed=args.seed
        )

    straight = run_controller(sim, mk(), args.duration)
    # left/right relative to the straight roll's own heading
    p = straight["path"]
    heading = (p[-1] - p[0])[:2]
    heading /= np.linalg.norm(heading)
    sides = steering_sides(sim, sim.default_face(), heading)
    left, right = sides["left"], sides["right"]
    runs = {"straight": straight, "left": run_controller(sim, mk(left, args.squeeze), args.duration),
            "right": run_controller(sim, mk(right, args.squeeze), args.duration)}  # fmt: skip
    s = {"robot": robot.name, "squeeze_m": args.squeeze, "left_flank_face": left, "right_flank_face": right}
    for k, r in runs.items():
        dpsi, per_m = heading_change(r["path"])
        end = (r["path"][-1] - r["path"][0])[:2]
        s[k] = {"distance_m": r["distance"], "heading_change_deg": dpsi, "heading_change_deg_per_m": per_m,
                "left_of_straight_m": float(heading[0] * end[1] - heading[1] * end[0]),
                "peak_tension_N": r["peak_tension"], "unstable": r["error"]}  # fmt: skip
    _write(out, "summary.json", s)
    _plot_paths({k: r["path"] for k, r in runs.items()}, out / "steering.png",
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
def cmd_crater(args) -> int:
    from superball.learning.crater import THESIS, CraterConfig, run_study

    cfg = CraterConfig(args.robot, args.radius, args.depth, args.wall_angle, args.escape, args.duration, args.gen0,
                       args.perturbations, args.spread, args.compare, 0.5, args.cma_popsize, args.cma_budget, args.seed)  # fmt: skip
    out = _begin(args, crater=asdict(cfg))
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
          f"(thesis {pct(THESIS['gen0_success'])})")  # fmt: skip
    print(f"  generation 1: {s['gen1']['successes']}/{s['gen1']['episodes']} = {pct(s['gen1']['success_rate'])} "
          f"(thesis {pct(THESIS['gen1_success'])})")  # fmt: skip
    print(f"  all actuators: {pct(s['compare_full']['success_rate'])} vs half dead: {pct(s['compare_half']['success_rate'])}"
          f" (thesis {pct(THESIS['full_success'])} vs {pct(THESIS['half_success'])})")  # fmt: skip
    c, m = s["cma"], s["two_stage"]
    print(f"  CMA-ES: {c['successes']}/{c['episodes']} = {pct(c['success_rate'])} successful episodes, first at episode "
          f"{c['first_success_episode']}, best {c['best_distance_m']:.1f} m; two-stage MC: {m['successes']}/{m['episodes']}"
          f" = {pct(m['success_rate'])}, first at {m['first_success_episode']}")  # fmt: skip
    print(f"  two-stage wall time {s['wall_time_s']['two_stage']:.0f} s (thesis: < 40 min on a quad-core i7); "
          f"files in {out}/: summary.json, crater.png, episodes.jsonl, best_policy.json")  # fmt: skip
    return 0


def cmd_coevolve(args) -> int:
    from superball.learning.coevolution import THESIS_DISTANCE, CoevoConfig, run

    cfg = CoevoConfig(args.robot, args.n_sub, args.period, args.population, args.replace, args.evaluations,
                      args.generations, args.duration, args.mutation, not args.sampled_peak, args.seed)  # fmt: skip
    out = _begin(args, coevolve=asdict(cfg))
    try:
        s = run(cfg, out, resume=args.resume, workers=args.workers, ray_address=args.ray, progress=not args.quiet)
    except KeyboardInterrupt:
        print(f"\ninterrupted; state saved after the last generation in {out}/state.json - rerun with --resume")
        return 130
    first, last = s["first_generation"], s["last_generation"]
    print(f"co-evolution ({cfg.robot}, n = {cfg.n_sub}, period {cfg.period:g} s): {s['generations_run']} generations, "
          f"{s['episodes']} episodes, {s['wall_time_s']:.0f} s")  # fmt: skip
    print(f"  best gait {s['best_distance_m']:.1f} m in {cfg.duration:g} s (generation {s['best_generation']}; thesis "
          f"> {THESIS_DISTANCE:g} m); generation 0 best {first['best_m']:.1f} m / mean {first['mean_m']:.1f} m, last "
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


def cmd_table61(args) -> int:
    from superball.learning.table61 import AVAILABLE, run_table

    policies = {"mdgps_full_6": args.policy_full, "mdgps_limited_6": args.policy_limited,
                "mdgps_limited_1": args.policy_limited_1, "open_loop_mean": args.open_loop_policy}  # fmt: skip
    given = [k for k, v in policies.items() if v]
    ctls = [c for c in args.controllers.split(",") if c] if args.controllers else [*AVAILABLE, *given]
    conds = [c.strip() for c in args.conditions.split(",")] if args.conditions else None
    out = _begin(args)
    try:
        s = run_table(out, ctls, conds, args.trials, args.duration, args.workers, args.ray, progress=not args.quiet,
                      policies=policies, safety=args.safety)  # fmt: skip
    except KeyboardInterrupt:
        print(f"\ninterrupted; finished trials are in {out}/trials.jsonl - rerun the same command to resume")
        return 130
    print((out / "table61.md").read_text())
    missing = s["missing_columns"]
    if missing:
        print(f"columns without a policy (pass --policy-full / --policy-limited / --policy-limited-1 / "
              f"--open-loop-policy FILE from superball mdgps train): {', '.join(missing)}")  # fmt: skip
    figs = sorted(p.name for p in out.glob("fig6_11_*.png"))
    print(f"files in {out}/: table61.md, table61.json, paths.png, trials.jsonl" + "".join(f", {f}" for f in figs))
    return 0


# ---- parser -------------------------------------------------------------------------------------------
def _common(p, out: str, robot: str = "superball-v1", seed: bool = True) -> None:
    p.add_argument("--robot", default=robot, help=f"built-in robot or YAML file (default: {robot})")
    p.add_argument("--out", default=out, help=f"run folder (default: {out})")
    if seed:
        p.add_argument("--seed", type=int, default=0, help="random seed (default: 0)")
    p.add_argument("--quiet", action="store_true", help="no progress bars")


def _parallel(p) -> None:
    p.add_argument("--workers", type=int, default=None, help="local worker processes (default: all cores)")
    p.add_argument("--ray", default=None, metavar="ADDRESS",
                   help="run episodes on Ray: 'auto' (a running cluster), 'local' or an address (default: local pool)")  # fmt: skip


def _stepwise_args(p) -> None:
    p.add_argument("--configs", default=None, help="stepwise configuration file (default: the packaged v1 data)")
    p.add_argument("--search", action="store_true", help="search the configurations and timing anew (CMA-ES, ~25 s)")
    p.add_argument("--classifier", default=None, help="face classifier .npz (default: train one, ~4 s)")
    p.add_argument("--duration", type=float, default=60.0, help="simulated time [s] (default: 60)")


def add_parser(sub) -> None:
    f = sub.add_parser("faces", help="k-NN face detection from IMU data (§6.2)", epilog=EPILOG)
    fs = f.add_subparsers(dest="faces_command", required=True)
    t = fs.add_parser("train", help="train on simulated data for every face; report held-out accuracy", epilog=EPILOG)
    _common(t, "runs/faces")
    t.add_argument("--samples", type=int, default=20, help="poses per face (default: 20)")
    t.add_argument("--k", type=int, default=3, help="neighbours (default: 3)")
    for q in (t,):
        q.add_argument(
            "--motor-jitter", type=float, default=0.05, help="random motor retraction at rest [m] (default: 0.05)"
        )
    e = fs.add_parser("eval", help="accuracy of a trained model on flat or rocky ground", epilog=EPILOG)
    _common(e, "runs/faces-eval", seed=False)
    e.add_argument("--seed", type=int, default=7, help="random seed of the test poses (default: 7)")
    e.add_argument("--model", default="runs/faces/faces.npz", help="model file (default: runs/faces/faces.npz)")
    e.add_argument("--terrain", default="rocky", help="terrain spec, e.g. flat, rocky:roughness=0.1 (default: rocky)")
    e.add_argument("--samples", type=int, default=10, help="poses per face (default: 10)")
    e.add_argument("--position-range", type=float, default=8.0,
                   help="half-size of the square of random start positions on non-flat ground [m] (default: 8)")  # fmt: skip
    for q in (t, e):
        q.add_argument("--noise", type=float, default=0.04, help="accelerometer white noise [m/s^2] (default: 0.04)")
        q.add_argument("--bias", type=float, default=0.1, help="accelerometer bias std [m/s^2] (default: 0.1)")
    t.set_defaults(func=cmd_faces_train)
    e.set_defaults(func=cmd_faces_eval)

    s = sub.add_parser(
        "stepwise", help="the stepwise detect-move/relax controller on flat ground (§6.2)", epilog=EPILOG
    )
    _common(s, "runs/stepwise")
    _stepwise_args(s)
    s.add_argument(
        "--move-time", type=float, default=None, help="detect-and-move state [s] (default: from the configs)"
    )
    s.add_argument("--relax-time", type=float, default=None, help="relax state [s] (default: from the configs)")
    s.set_defaults(func=cmd_stepwise)

    r = sub.add_parser("rolling", help="face-triggered rolling: ring-face configurations switched on landing, "
                       "no relax; CMA-ES search for speed under the static 250 N limit", epilog=EPILOG)  # fmt: skip
    _common(r, "runs/rolling")
    r.add_argument("--configs", default=None, help="rolling configuration file to run, or with --search to start the "
                   "search from (default: the packaged v1 data; the search starts from the stepwise configurations)")  # fmt: skip
    r.add_argument("--search", action="store_true", help="search the configurations anew (CMA-ES from the stepwise "
                   "ones or --configs; with the defaults ~5 min on 2 cores, ~1.5 min with --detect state)")  # fmt: skip
    r.add_argument("--generations", type=int, default=50, help="CMA-ES generations (default: 50)")
    r.add_argument("--popsize", type=int, default=16, help="CMA-ES candidates per generation (default: 16)")
    r.add_argument("--search-duration", type=float, default=20.0,
                   help="simulated time of each candidate's rolls (from ring faces 0 and 3) [s] (default: 20)")  # fmt: skip
    r.add_argument("--detect", default="classifier", choices=["classifier", "state"],
                   help="bottom face from the accelerometer classifier (as deployed) or from the simulator's true "
                        "state (privileged: the MDGPS seed --init rolling-state) (default: classifier)")  # fmt: skip
    r.add_argument("--resume", action="store_true", help="continue the search saved in --out")
    r.add_argument("--workers", type=int, default=None, help="processes for the search (default: all cores)")
    r.add_argument("--classifier", default=None, help="face classifier .npz (default: train one, ~4 s)")
    r.add_argument(
        "--duration", type=float, default=60.0, help="simulated time of each evaluation roll [s] (default: 60)"
    )
    r.set_defaults(func=cmd_rolling)

    st = sub.add_parser("steer", help="left / straight / right rolls by squeezing a flank face (§6.1.2)", epilog=EPILOG)
    _common(st, "runs/steer")
    _stepwise_args(st)
    st.add_argument("--squeeze", type=float, default=0.1, help="retraction of the 3 flank motors [m] (default: 0.1)")
    st.set_defaults(func=cmd_steer)

    c = sub.add_parser("crater", help="crater escape: two-stage Monte Carlo, half actuators, CMA-ES (§6.3.1); resumable",
                       epilog=EPILOG)  # fmt: skip
    _common(c, "runs/crater", robot="superball-v2")
    _parallel(c)
    c.add_argument("--radius", type=float, default=5.0, help="crater rim radius [m] (default: 5)")
    c.add_argument("--depth", type=float, default=0.5, help="crater depth [m] (default: 0.5)")
    c.add_argument("--wall-angle", type=float, default=10.0, help="wall slope [deg] (default: 10)")
    c.add_argument(
        "--escape", type=float, default=25.0, help="success distance from the start [m] (default: 25, thesis)"
    )
    c.add_argument("--duration", type=float, default=60.0, help="episode length [s] (default: 60)")
    c.add_argument("--gen0", type=int, default=1000, help="random policies in generation 0 (default: 1000)")
    c.add_argument("--perturbations", type=int, default=10, help="generation-1 policies per success (default: 10)")
    c.add_argument("--spread", type=float, default=0.005, help="relative perturbation of each value (default: 0.005)")
    c.add_argument("--compare", type=int, default=100, help="policies in the full vs half comparison (default: 100)")
    c.add_argument("--cma-popsize", type=int, default=16, help="CMA-ES population, 0 skips CMA-ES (default: 16)")
    c.add_argument("--cma-budget", type=int, default=None, help="CMA-ES episodes (default: as many as the two stages)")
    c.set_defaults(func=cmd_crater)

    v = sub.add_parser("coevolve", help="cooperative co-evolution of periodic step gaits (§6.3.2, Alg. 1); resumable",
                       epilog=EPILOG)  # fmt: skip
    _common(v, "runs/coevolve", robot="superball-v2")
    _parallel(v)
    v.add_argument("--n-sub", type=int, default=5, help="sub-intervals per period (default: 5)")
    v.add_argument("--period", type=float, default=4.0, help="signal period [s] (default: 4)")
    v.add_argument("--population", type=int, default=10, help="agents per actuator (default: 10)")
    v.add_argument("--replace", type=int, default=5, help="agents replaced per generation (default: 5)")
    v.add_argument("--evaluations", type=int, default=50, help="teams evaluated per generation (default: 50)")
    v.add_argument("--generations", type=int, default=100, help="generations to run (default: 100)")
    v.add_argument("--duration", type=float, default=60.0, help="episode length [s] (default: 60)")
    v.add_argument("--mutation", type=float, default=0.1, help="mutation std as a fraction of the range (default: 0.1)")
    v.add_argument("--sampled-peak", action="store_true",
                   help="check tensions at the 10 Hz control rate only (faster; default: every physics step)")  # fmt: skip
    v.add_argument("--resume", action="store_true", help="continue the run in --out")
    v.set_defaults(func=cmd_coevolve)

    t = sub.add_parser("table61", help="Table 6.1: distance per 60 s trial across terrains, gravities, failures; resumable",
                       epilog=EPILOG)  # fmt: skip
    t.add_argument("--out", default="runs/table61", help="run folder (default: runs/table61)")
    t.add_argument("--controllers", default=None,
                   help="comma-separated columns: stepwise, rolling (ours: the face-triggered gait), mdgps_full_6, "
                        "mdgps_limited_6, mdgps_limited_1, open_loop_mean (default: stepwise, rolling and every "
                        "column given a policy)")  # fmt: skip
    for opt, col in (("--policy-full", "mdgps_full_6"), ("--policy-limited", "mdgps_limited_6"),
                     ("--policy-limited-1", "mdgps_limited_1")):  # fmt: skip
        t.add_argument(opt, default=None, metavar="FILE", help=f"policy.npz of column {col} (default: none)")
    t.add_argument("--open-loop-policy", default=None, metavar="FILE",
                   help="policy whose normal-condition actions are replayed open loop (column open_loop_mean)")  # fmt: skip
    t.add_argument("--safety", default=None, metavar="DIR",
                   help="safety database (superball safety build): the learned columns run behind the safety layer, "
                        "static cable tensions < its limit; DIR: unsafe commands replaced by the nearest safe database "
                        "action (the thesis's layer); ray:DIR: by the command scaled towards nominal until safe "
                        "(default: none)")  # fmt: skip
    t.add_argument("--conditions", default=None, help="comma-separated rows, e.g. 'normal,rocky' (default: all)")
    t.add_argument("--trials", type=int, default=5, help="trials per cell (default: 5)")
    t.add_argument("--duration", type=float, default=60.0, help="trial length [s] (default: 60)")
    t.add_argument("--quiet", action="store_true", help="no progress bar")
    _parallel(t)
    t.set_defaults(func=cmd_table61)
