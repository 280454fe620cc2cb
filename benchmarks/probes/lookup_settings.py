"""Probe: single-query time and recall of faiss HNSW (L1) settings on a safety database (issue 6
notes, sixth session): median µs per query and recall against exact L1 search on 2000 commands near
the safe set, 2000 uniform ones and the packaged unsafe commands of the Table 6.1 policies.

    python benchmarks/probes/lookup_settings.py [--database runs/safety] [--graphs 16,200 32,400 64,800]
"""

from __future__ import annotations

import argparse
from pathlib import Path

import faiss
import numpy as np

from superball.control.safety import SafeActionIndex, SafetyModel, load_database
from superball.experiments.safety import load_queries, time_queries
from superball.model import get_robot

QUERIES = Path(__file__).parents[1] / "data" / "policy_queries_v1.npy"


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--database", default="runs/safety", help="database folder (default: runs/safety)")
    ap.add_argument("--graphs", nargs="+", default=["16,200", "32,400", "64,800"],
                    help="HNSW M,efConstruction pairs (default: 16,200 32,400 64,800)")  # fmt: skip
    ap.add_argument("--ef", default="12,16,24,32", help="search depths (default: 12,16,24,32)")
    args = ap.parse_args()
    faiss.omp_set_num_threads(1)
    robot = get_robot("superball-v1")
    data, _ = load_database(args.database, robot)
    model, rng = SafetyModel(robot), np.random.default_rng(0)
    sets = {"near": np.clip(data[rng.integers(0, len(data), 2000)] + rng.normal(0, 0.05, (2000, 12)), model.lo, model.hi),
            "uniform": rng.uniform(model.lo, model.hi, (2000, 12)), "policy": load_queries(QUERIES, 12)}  # fmt: skip
    for graph in args.graphs:
        M, efc = (int(v) for v in graph.split(","))
        index = SafeActionIndex(data, M=M, ef_construction=efc)
        for ef in (int(v) for v in args.ef.split(",")):
            index._index.hnsw.efSearch = ef
            cells = [f"{k} {time_queries(index, Q) * 1e6:.1f} us {index.recall(Q):.3f}" for k, Q in sets.items()]
            print(f"M {M} efConstruction {efc} ef {ef}: " + " | ".join(cells), flush=True)


if __name__ == "__main__":
    main()
