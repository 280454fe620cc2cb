"""``superball safety build | query | bench``: the safe-action database of §6.3.3."""

from __future__ import annotations

import json
import time
from pathlib import Path

import numpy as np

EPILOG = "Motor position = cable reeled in from nominal [m]; tensions in N. The check is the static equilibrium " \
         "of the spring-net without gravity or ground."  # fmt: skip


def cmd_build(args) -> int:
    from ..model import get_robot
    from .safety import build_database

    robot = get_robot(args.robot)
    try:
        m = build_database(robot, args.out, args.rays, args.chunk, args.seed, args.limit, args.workers, args.ray,
                           progress=not args.quiet)  # fmt: skip
    except KeyboardInterrupt:
        print(f"\ninterrupted; finished chunks are in {args.out}/chunks.jsonl - rerun the same command to resume")
        return 130
    print(f"{robot.name}: {m['count']} safe motor-position vectors (max static tension < {m['limit_N']:g} N) from "
          f"{m['rays']} rays in {m['build_wall_s']:.1f} s = {m['configurations_per_s']:.0f} configurations/s; "
          f"database in {args.out}/ (database.json + .npy chunks)")  # fmt: skip
    return 0


def _load(args):
    from ..model import get_robot
    from .safety import SafeActionIndex, SafetyModel, load_database

    robot = get_robot(args.robot)
    data, manifest = load_database(args.database, robot)
    return (
        SafetyModel(robot, manifest["limit_N"]),
        SafeActionIndex(data, nprobe=args.nprobe, kind=args.index, ef=args.ef),
        data,
    )


def cmd_query(args) -> int:
    model, index, _ = _load(args)
    try:
        x = np.array([float(v) for v in args.motor_position.split(",")])
    except ValueError:
        raise ValueError(
            f"--motor-position {args.motor_position!r}: expected {model.n_motors} comma-separated metres"
        ) from None
    if x.shape != (model.n_motors,):
        raise ValueError(f"--motor-position: expected {model.n_motors} values, got {len(x)}")
    T, _ = model.max_tension(np.clip(x, model.lo, model.hi))
    near, d = index.query(x)
    Tn, _ = model.max_tension(near.astype(float))
    print(
        f"command: max static tension {T[0]:.1f} N ({'safe' if T[0] < model.limit else 'UNSAFE'}, limit {model.limit:g} N)"
    )
    print(f"nearest safe action (L1 {d[0]:.3f} m): {np.round(near[0].astype(float), 3).tolist()} -> {Tn[0]:.1f} N")
    return 0


def cmd_bench(args) -> int:
    import faiss

    faiss.omp_set_num_threads(1)  # single queries, as the controller makes them at 10 Hz
    model, index, data = _load(args)
    rng = np.random.default_rng(args.seed)
    near = np.clip(data[rng.integers(0, len(data), args.queries)] + rng.normal(0, 0.05, (args.queries, model.n_motors)),
                   model.lo, model.hi)  # fmt: skip
    uniform = rng.uniform(model.lo, model.hi, (args.queries, model.n_motors))
    t0 = time.perf_counter()
    for q in near:
        index.query(q)
    per_query = (time.perf_counter() - t0) / args.queries
    s = {"entries": len(data), "queries": args.queries, "query_us": per_query * 1e6,
         "recall_near": index.recall(near), "recall_uniform": index.recall(uniform), "nprobe": args.nprobe, "index": args.index, "ef": args.ef,
         "thesis_query_us": 200.0, "target_query_us": 20.0, "target_recall": 0.99}  # fmt: skip
    print(f"{len(data)} safe actions: {s['query_us']:.0f} us per single query (target <= 20 us; thesis FLANN ~200 us), "
          f"recall {s['recall_near']:.3f} for commands near the safe set, {s['recall_uniform']:.3f} for uniform "
          f"commands (target >= 0.99)")  # fmt: skip
    if args.out:
        Path(args.out).write_text(json.dumps(s, indent=1))
    return 0


def add_parser(sub) -> None:
    p = sub.add_parser("safety", help="safe-action database and nearest-safe-action lookup (§6.3.3)", epilog=EPILOG)
    ps = p.add_subparsers(dest="safety_command", required=True)
    b = ps.add_parser("build", help="build a safe-action database in parallel (resumable)", epilog=EPILOG)
    b.add_argument("--robot", default="superball-v1", help="built-in robot or YAML file (default: superball-v1)")
    b.add_argument("--out", default="runs/safety", help="database folder (default: runs/safety)")
    b.add_argument("--rays", type=int, default=20000, help="sampled rays, ~2 safe vectors each (default: 20000)")
    b.add_argument("--chunk", type=int, default=2000, help="rays per task / .npy chunk (default: 2000)")
    b.add_argument(
        "--limit", type=float, default=None, help="tension limit [N] (default: the motors' safe tension, 250)"
    )
    b.add_argument("--seed", type=int, default=0, help="random seed (default: 0)")
    b.add_argument("--workers", type=int, default=None, help="local worker processes (default: all cores)")
    b.add_argument("--ray", default=None, metavar="ADDRESS", help="build on Ray: 'auto', 'local' or an address")
    b.add_argument("--quiet", action="store_true", help="no progress bar")
    b.set_defaults(func=cmd_build)
    for name, fn, hlp in (("query", cmd_query, "check one command and print its nearest safe action"),
                          ("bench", cmd_bench, "lookup time and recall against exact L1 search")):  # fmt: skip
        q = ps.add_parser(name, help=hlp, epilog=EPILOG)
        q.add_argument("--robot", default="superball-v1", help="robot of the database (default: superball-v1)")
        q.add_argument("--database", default="runs/safety", help="database folder (default: runs/safety)")
        q.add_argument("--index", default="hnsw", choices=["hnsw", "ivf"],
                       help="hnsw: L1 small-world graph; ivf: L1 inverted file (default: hnsw)")  # fmt: skip
        q.add_argument("--ef", type=int, default=80, help="HNSW candidates per search (default: 80)")
        q.add_argument("--nprobe", type=int, default=64, help="IVF cells scanned per query (default: 64)")
        if name == "query":
            q.add_argument("--motor-position", required=True, help="comma-separated motor positions [m]")
        else:
            q.add_argument("--queries", type=int, default=1000, help="test queries (default: 1000)")
            q.add_argument("--seed", type=int, default=0, help="random seed (default: 0)")
            q.add_argument("--out", default=None, help="write the numbers to this JSON file")
        q.set_defaults(func=fn)
