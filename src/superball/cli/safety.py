"""`superball safety` commands."""

from __future__ import annotations

from superball.cli.common import lazy

EPILOG = "Motor position = cable reeled in from nominal [m]; tensions in N. The check is the static equilibrium " \
         "of the spring-net without gravity or ground."  # fmt: skip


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
    b.set_defaults(func=lazy("superball.experiments.safety", "cmd_build"))
    for name, fn, hlp in (("query", lazy("superball.experiments.safety", "cmd_query"), "check one command and print its nearest safe action"),
                          ("bench", lazy("superball.experiments.safety", "cmd_bench"), "lookup time and recall against exact L1 search")):  # fmt: skip
        q = ps.add_parser(name, help=hlp, epilog=EPILOG)
        q.add_argument("--robot", default="superball-v1", help="robot of the database (default: superball-v1)")
        q.add_argument("--database", default="runs/safety", help="database folder (default: runs/safety)")
        q.add_argument("--index", default="hnsw", choices=["hnsw", "ivf"],
                       help="hnsw: L1 small-world graph; ivf: L1 inverted file (default: hnsw)")  # fmt: skip
        q.add_argument("--ef", type=int, default=80, help="HNSW candidates per search (default: 80)")
        q.add_argument("--M", type=int, default=16, help="HNSW links per node (default: 16)")
        q.add_argument("--ef-construction", type=int, default=200,
                       help="HNSW candidates while building the graph (default: 200)")  # fmt: skip
        q.add_argument("--nprobe", type=int, default=64, help="IVF cells scanned per query (default: 64)")
        if name == "query":
            q.add_argument("--motor-position", required=True, help="comma-separated motor positions [m]")
        else:
            q.add_argument("--queries", type=int, default=1000, help="test queries (default: 1000)")
            q.add_argument("--seed", type=int, default=0, help="random seed (default: 0)")
            q.add_argument("--out", default=None, help="write the numbers to this JSON file")
            q.add_argument("--policy-queries", default=None, metavar="NPY",
                           help="also time the commands recorded by superball safety queries (default: none)")  # fmt: skip
            q.add_argument("--save", action="store_true",
                           help="record these index settings in the database (database.json, field 'index'): the "
                                "safety layer of every --safety DIR then searches with them (default: off; without "
                                "a record the layer uses HNSW M 16, ef 80)")  # fmt: skip
        q.set_defaults(func=fn)
    r = ps.add_parser("queries", help="record the commands of learned policies that fail the exact check (the "
                      "lookups the safety layer makes in use), for safety bench --policy-queries", epilog=EPILOG)  # fmt: skip
    r.add_argument("policy", nargs="+", help="policy files (superball mdgps train)")
    r.add_argument("--robot", default="superball-v1", help="robot (default: superball-v1)")
    r.add_argument(
        "--database", default="runs/safety", help="database folder, for its tension limit (default: runs/safety)"
    )
    r.add_argument("--trials", type=int, default=6, help="trials per policy and noise level, from the ring faces in turn "
                   "(default: 6)")  # fmt: skip
    r.add_argument("--duration", type=float, default=60.0, help="seconds per trial [s] (default: 60)")
    r.add_argument("--noise", default="0.1,0.2", help="input noise levels, shares of the observation range (default: "
                   "0.1,0.2: Table 6.1's normal condition and its 20 %% row)")  # fmt: skip
    r.add_argument("--seed", type=int, default=0, help="random seed (default: 0)")
    r.add_argument(
        "--out", default="runs/safety/policy_queries.npy", help="output .npy (default: runs/safety/policy_queries.npy)"
    )
    r.set_defaults(func=lazy("superball.experiments.safety", "cmd_queries"))
