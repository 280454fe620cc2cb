"""``superball safety build | query | bench``: the safe-action database of §6.3.3."""

from __future__ import annotations

import json
import time
from pathlib import Path

import numpy as np

from superball.control.policies import policy_controller
from superball.control.safety import (
    SafeActionIndex,
    SafetyModel,
    build_database,
    load_database,
    manifest_file,
    parse_safety,
)
from superball.errors import UserError
from superball.experiments.configs import SafetyBenchConfig, SafetyBuildConfig, SafetyQueriesConfig, SafetyQueryConfig
from superball.extras import require
from superball.io.runfolder import atomic_write, write_json
from superball.model import get_robot
from superball.physics.mujoco_sim import Simulator
from superball.physics.springnet import G
from superball.specs import float_list


def cmd_build(args: SafetyBuildConfig) -> int:
    robot = get_robot(args.robot)
    try:
        m = build_database(robot, args.out, args.rays, args.chunk, args.seed, args.limit, args.workers, args.ray,
                           progress=not args.quiet, statics=args.statics, gravity=args.gravity * G)  # fmt: skip
    except KeyboardInterrupt:
        print(f"\ninterrupted; finished chunks are in {args.out}/chunks.jsonl - rerun the same command to resume")
        return 130
    where = "on the ground on every face and free-floating" if m["statics"] == "ground" else "free-floating"
    print(f"{robot.name}: {m['count']} safe motor-position vectors (max static tension {where} < {m['limit_N']:g} N) from "
          f"{m['rays']} rays in {m['build_wall_s']:.1f} s = {m['configurations_per_s']:.0f} configurations/s; "
          f"database in {args.out}/ (database.json + .npy chunks)")  # fmt: skip
    return 0


def _load(args):
    robot = get_robot(args.robot)
    data, manifest = load_database(args.database, robot)
    return (
        SafetyModel.of_database(robot, manifest),
        SafeActionIndex(
            data, nprobe=args.nprobe, kind=args.index, ef=args.ef, M=args.M, ef_construction=args.ef_construction
        ),
        data,
    )


def cmd_query(args: SafetyQueryConfig) -> int:
    model, index, _ = _load(args)
    if args.motor_position is None:
        raise UserError("--motor-position: give the comma-separated motor positions [m] to check")
    try:
        x = np.array([float(v) for v in args.motor_position.split(",")])
    except ValueError:
        raise UserError(
            f"--motor-position {args.motor_position!r}: expected {model.n_motors} comma-separated metres"
        ) from None
    if x.shape != (model.n_motors,):
        raise UserError(f"--motor-position: expected {model.n_motors} values, got {len(x)}")
    T, _ = model.max_tension(np.clip(x, model.lo, model.hi))
    near, d = index.query(x)
    Tn, _ = model.max_tension(near.astype(float))
    print(
        f"command: max static tension {T[0]:.1f} N ({'safe' if T[0] < model.limit else 'UNSAFE'}, limit {model.limit:g} N)"
    )
    print(f"nearest safe action (L1 {d[0]:.3f} m): {np.round(near[0].astype(float), 3).tolist()} -> {Tn[0]:.1f} N")
    return 0


def time_queries(index, Q: np.ndarray) -> float:
    """Median seconds per single query over ``Q`` (n, n_motors), each query timed alone."""
    t = np.empty(len(Q))
    for k, q in enumerate(Q):
        t0 = time.perf_counter()
        index.query(q)
        t[k] = time.perf_counter() - t0
    return float(np.median(t))


def load_queries(path, n_motors: int) -> np.ndarray:
    """Recorded safety-layer queries (``superball safety queries``): motor positions (n, n_motors) [m]."""
    try:
        Q = np.load(path, allow_pickle=False)
    except (OSError, ValueError) as e:
        raise UserError(f"--policy-queries {path}: not a .npy array of motor positions ({e})") from None
    if Q.ndim != 2 or Q.shape[1] != n_motors or len(Q) == 0 or not np.isfinite(Q).all():
        raise UserError(f"--policy-queries {path}: expected a finite (n, {n_motors}) array of motor positions [m], "
                         f"got shape {Q.shape}")  # fmt: skip
    return Q


def cmd_bench(args: SafetyBenchConfig) -> int:
    faiss = require("faiss", "safety")
    faiss.omp_set_num_threads(1)  # single queries, as the controller makes them at 10 Hz
    model, index, data = _load(args)
    rng = np.random.default_rng(args.seed)
    sets = {
        "near": np.clip(data[rng.integers(0, len(data), args.queries)] + rng.normal(0, 0.05, (args.queries, model.n_motors)),
                        model.lo, model.hi),
        "uniform": rng.uniform(model.lo, model.hi, (args.queries, model.n_motors)),
    }  # fmt: skip
    if args.policy_queries:
        sets["policy"] = load_queries(args.policy_queries, model.n_motors)
    s = {"entries": len(data), "queries": {k: len(v) for k, v in sets.items()}, "index": args.index, "ef": args.ef,
         "M": args.M, "ef_construction": args.ef_construction, "nprobe": args.nprobe,
         "thesis_query_us": 200.0, "target_query_us": 20.0, "target_recall": 0.99}  # fmt: skip
    for k, Q in sets.items():
        s[f"query_us_{k}"] = time_queries(index, Q) * 1e6
        s[f"recall_{k}"] = index.recall(Q)
    s["query_us"] = s["query_us_near"]
    print(f"{len(data)} safe actions, {args.index}" + (f" M {args.M} ef {args.ef}" if args.index == "hnsw" else
          f" nprobe {args.nprobe}") + "; median time per single query and recall against exact L1 search "
          "(targets <= 20 us, >= 0.99; thesis FLANN ~200 us):")  # fmt: skip
    what = {"near": "commands near the safe set", "uniform": "uniform commands",
            "policy": f"the policies' unsafe commands ({args.policy_queries})"}  # fmt: skip
    for k, Q in sets.items():
        print(f"  {s[f'query_us_{k}']:5.1f} us, recall {s[f'recall_{k}']:.4f}: {len(Q)} {what[k]}")
    if args.out:
        Path(args.out).mkdir(parents=True, exist_ok=True)
        write_json(Path(args.out) / "bench.json", s)
    if args.save:
        if "packaged:" in str(args.database):
            raise UserError(
                f"--save with --database {args.database}: a shipped database is read-only; copy its "
                "folder (superball.control.packaged.resolve) and --save into the copy"
            )
        mf = manifest_file(parse_safety(args.database)[0])
        manifest = json.loads(mf.read_text())
        manifest["index"] = ({"kind": "hnsw", "M": args.M, "ef": args.ef, "ef_construction": args.ef_construction}
                             if args.index == "hnsw" else {"kind": "ivf", "nprobe": args.nprobe})  # fmt: skip
        write_json(mf, manifest, indent=1)
        print(f"recorded in {mf}: index {manifest['index']} (used by every --safety {args.database} from now on)")
    return 0


def cmd_queries(args: SafetyQueriesConfig) -> int:
    """Record what the safety layer is asked in use: each policy's commands that fail the exact check."""
    from threadpoolctl import threadpool_limits

    robot = get_robot(args.robot)
    _, manifest = load_database(args.database, robot)
    model = SafetyModel.of_database(robot, manifest)

    noises = float_list(args.noise, "--noise", "0.1,0.2 (shares of the observation range)")
    sim, ring = Simulator(robot), list(robot.ring.faces if robot.ring else [None])
    Q, total = [], 0
    t0 = time.perf_counter()
    with threadpool_limits(1):
        for pol in args.policy:
            for noise in noises:
                for k in range(args.trials):
                    ctrl = policy_controller(pol, robot, noise, args.seed + k, 0.0)
                    ctrl.reset()
                    state = sim.reset(face=ring[k % len(ring)], seed=args.seed + k)
                    rows = []
                    for _ in range(int(round(args.duration / sim.control_dt))):
                        u = ctrl(sim.time, state)
                        rows.append(np.clip(model.nominal - u, model.lo, model.hi))
                        state = sim.step(u)
                    M = np.array(rows)
                    total += len(M)
                    Q.append(M[~model.is_safe(M)])
    unsafe = np.concatenate(Q)
    path = Path(args.out) / "policy_queries.npy"
    path.parent.mkdir(parents=True, exist_ok=True)
    atomic_write(path, lambda tmp: np.save(tmp, unsafe))
    print(f"{len(unsafe)} of {total} commands ({len(unsafe) / max(total, 1):.1%}) of {len(args.policy)} policies at input noise "
          f"{noises} failed the exact check; saved to {path} ({time.perf_counter() - t0:.0f} s). "
          f"Time the lookup on them: superball safety bench --policy-queries {path}")  # fmt: skip
    return 0
