"""Safety-layer and MDGPS benchmarks (`make bench`): database build rate, lookup time and recall,
MDGPS learning time.

Prints a table and writes benchmarks/results/bench_mdgps.json. Medians of repeated runs on a shared,
noisy machine: compare ratios, not single numbers.

Targets (issue #6): safe-action lookup <= 20 us per single query with recall >= 0.99 against exact
L1 search (thesis: ~200 us with FLANN); database build rate reported in configurations per second;
MDGPS learned with <= 0.6 M environment steps in <= 2 h on 2 cores. The learning time is measured
on the training configuration (limited observation, 6 chains x 6 local policies, 5 samples x 30
steps) for enough iterations that the GMM dynamics priors hold their full 1200 tuples (their
refit is the part that grows), and the steady-state iteration time is projected to the step
budget (each run also records its own wall time per iteration and phase in state.json).
"""

from __future__ import annotations

import argparse
import statistics
import tempfile
import time
from pathlib import Path

import numpy as np

from report import machine, report
from superball.control.safety import SafeActionIndex, SafetyModel, build_database, load_database
from superball.experiments.safety import time_queries
from superball.learning.mdgps.train import TrainConfig, train
from superball.model import get_robot

#: commands of the Table 6.1 policies that failed the exact check (``superball safety queries``, see
#: the .json beside it): the lookups the safety layer makes in use
POLICY_QUERIES = Path(__file__).parent / "data" / "policy_queries_v1.npy"
#: index settings timed: the default (recall >= 0.99 on every query set), and wider graphs searched
#: less deeply (faster, lower recall on the synthetic sets)
INDEXES = {"hnsw": {"kind": "hnsw"},
           "hnsw-M32-ef32": {"kind": "hnsw", "M": 32, "ef": 32, "ef_construction": 400},
           "hnsw-M32-ef24": {"kind": "hnsw", "M": 32, "ef": 24, "ef_construction": 400},
           "ivf": {"kind": "ivf"}}  # fmt: skip


def lookup(data: np.ndarray, model: SafetyModel, settings: dict, queries: int, repeats: int, seed: int = 0) -> dict:
    """Median single-query time [us] (one thread) and recall against exact search, on commands near
    the safe set, uniform in the box and (when packaged) the policies' recorded unsafe commands."""
    import faiss

    faiss.omp_set_num_threads(1)
    index = SafeActionIndex(data, **settings)
    rng = np.random.default_rng(seed)
    sets = {"near": np.clip(data[rng.integers(0, len(data), queries)] + rng.normal(0, 0.05, (queries, model.n_motors)),
                            model.lo, model.hi),
            "uniform": rng.uniform(model.lo, model.hi, (queries, model.n_motors))}  # fmt: skip
    if POLICY_QUERIES.exists():
        sets["policy"] = np.load(POLICY_QUERIES)
    out = {"settings": settings}
    for name, Q in sets.items():
        runs = [time_queries(index, Q) * 1e6 for _ in range(repeats)]
        out[f"query_us_{name}"] = statistics.median(runs)
        out[f"runs_us_{name}"] = runs
        out[f"recall_{name}"] = index.recall(Q)
        out[f"queries_{name}"] = len(Q)
    return out


def learning(iterations: int, obs: str) -> dict:
    """Wall time of ``iterations`` MDGPS iterations of the 6-chain training configuration."""
    cfg = TrainConfig(obs_mode=obs, chains=6, epochs=300, iterations=iterations)
    with tempfile.TemporaryDirectory() as tmp:
        t0 = time.perf_counter()
        s = train(cfg, tmp, progress=False)
        total = time.perf_counter() - t0
    h = s["history"]
    it_s = [r["wall_s"] for r in h]
    steady = it_s[-3:] if len(it_s) >= 6 else it_s
    steps = sum(r["env_steps"] for r in h)
    phases = {k: statistics.median(r["phase_s"].get(k, 0.0) for r in h[-len(steady) :]) for k in h[0]["phase_s"]}
    return {"config": {"obs_mode": obs, "chains": 6, "conditions": cfg.conditions, "T": cfg.T,
                       "samples": cfg.samples, "epochs": cfg.epochs},
            "iterations": len(h), "env_steps": steps, "iteration_s": it_s, "setup_s": total - sum(it_s),
            "first_iteration_s": it_s[0], "steady_iteration_s": statistics.median(steady),
            "env_steps_per_iteration": h[0]["env_steps"], "phase_s": phases, "prior_tuples": cfg.prior_tuples}  # fmt: skip


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--rays", type=int, default=20000, help="rays of the safe-action database (default: 20000)")
    ap.add_argument("--queries", type=int, default=2000, help="lookup queries (default: 2000)")
    ap.add_argument("--repeats", type=int, default=3, help="repeats of the lookup timing (default: 3)")
    ap.add_argument("--iterations", type=int, default=10,
                    help="MDGPS iterations timed; the last 3 give the steady state (default: 10)")  # fmt: skip
    ap.add_argument("--budget", type=int, default=600_000, help="environment-step budget (default: 600000)")
    ap.add_argument("--out", default="benchmarks/results/bench_mdgps.json", help="JSON output")
    args = ap.parse_args()
    robot = get_robot("superball-v1")
    model = SafetyModel(robot)
    with tempfile.TemporaryDirectory() as tmp:
        t0 = time.perf_counter()
        manifest = build_database(robot, Path(tmp) / "db", rays=args.rays, progress=False)
        build_s = time.perf_counter() - t0
        data, _ = load_database(Path(tmp) / "db", robot)
    build = {"entries": int(manifest["count"]), "wall_s": build_s, "per_s": manifest["count"] / build_s}
    look = {k: lookup(data, model, v, args.queries, args.repeats) for k, v in INDEXES.items()}
    learn = learning(args.iterations, "limited")
    per_step = learn["steady_iteration_s"] / learn["env_steps_per_iteration"]
    budget_h = (args.budget * per_step + learn["setup_s"]) / 3600
    rows = [(f"safe-action database, {build['entries']} entries (all cores)", f"{build['per_s']:.0f} configurations/s",
             "reported")]  # fmt: skip
    for k, r in look.items():
        sets = [n for n in ("near", "uniform", "policy") if f"recall_{n}" in r]
        rows.append((f"nearest safe action, {k} (L1), {len(data)} entries, 1 thread; " + " / ".join(sets),
                     " / ".join(f"{r[f'query_us_{n}']:.0f} us, recall {r[f'recall_{n}']:.3f}" for n in sets),
                     "<= 20 us, recall >= 0.99; thesis ~200 us"))  # fmt: skip
    ph = ", ".join(f"{k} {v:.1f}" for k, v in learn["phase_s"].items())
    rows += [
        (f"MDGPS iteration, limited obs, 6 chains x 6 local policies, {learn['env_steps_per_iteration']} env steps",
         f"first {learn['first_iteration_s']:.1f} s, steady {learn['steady_iteration_s']:.1f} s ({ph} s)", "reported"),
        (f"MDGPS projected to the {args.budget} env-step budget", f"{budget_h:.2f} h", "<= 2 h on 2 cores"),
    ]  # fmt: skip
    report(rows, {"machine": machine(), "database": build, "lookup": look, "learning": learn,
                  "projected_budget_h": budget_h, "budget_env_steps": args.budget}, args.out,
           footer=f"lookup: medians over {args.repeats} runs of the median single-query time ({args.queries} near and "
                  f"uniform queries, the packaged policy queries); MDGPS: {learn['iterations']} "
                  f"iterations, steady state = median of the last 3 (setup {learn['setup_s']:.0f} s)")  # fmt: skip
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
