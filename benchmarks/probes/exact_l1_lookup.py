"""Exact nearest safe action in L1, by a tree or a pruned scan, against the default HNSW index.

Usage: python benchmarks/probes/exact_l1_lookup.py [--database runs/safety] [--cells 64,256,1024]
One thread. On three query sets (2000 commands near the safe set, 2000 uniform, the packaged unsafe commands
of the Table 6.1 policies): median single-query time of `SafeActionIndex.query` (HNSW, its recall), of
SciPy's `cKDTree.query(p=1)` (exact), of faiss's flat L1 scan (exact), and of a cell-pruned exact scan: k-means
cells, each with its L1 radius; cells are scanned in the order of their lower bound |q - c|_1 - r until the
bound exceeds the best distance found (the scan counts the cells it opened).
"""

import argparse
import time
from pathlib import Path

import faiss
import numpy as np
from scipy.spatial import cKDTree

from superball.control.safety import SafeActionIndex, SafetyModel, load_database
from superball.experiments.safety import load_queries
from superball.model import get_robot

QUERIES = Path(__file__).parents[1] / "data" / "policy_queries_v1.npy"


def median_us(fn, queries) -> float:
    ts = []
    for q in queries[:500]:
        t0 = time.perf_counter()
        fn(q)
        ts.append(time.perf_counter() - t0)
    return float(np.median(ts) * 1e6)


def pruned_scan(data: np.ndarray, cells: int):
    """An exact L1 nearest-neighbour query over k-means cells with radius bounds; returns query(q) -> (d, opened)."""
    km = faiss.Kmeans(data.shape[1], cells, niter=20, seed=0)
    km.train(data)
    assign = km.index.search(data, 1)[1][:, 0]
    order = np.argsort(assign, kind="stable")
    starts = np.searchsorted(assign[order], np.arange(cells + 1))
    pts, cent = data[order], km.centroids
    rad = np.array([np.abs(pts[starts[k] : starts[k + 1]] - cent[k]).sum(1).max() if starts[k + 1] > starts[k] else 0.0
                    for k in range(cells)])  # fmt: skip

    def query(q):
        lb = np.abs(cent - q).sum(1) - rad
        best, opened = np.inf, 0
        for k in np.argsort(lb):
            if lb[k] >= best:
                break
            d = np.abs(pts[starts[k] : starts[k + 1]] - q).sum(1)
            best, opened = min(best, float(d.min())), opened + 1
        return best, opened

    return query


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--database", default="runs/safety", help="database folder (default: runs/safety)")
    ap.add_argument("--cells", default="64,256,1024", help="k-means cells of the pruned scan (default: 64,256,1024)")
    args = ap.parse_args()
    faiss.omp_set_num_threads(1)
    robot = get_robot("superball-v1")
    data, _ = load_database(args.database, robot)
    data = np.ascontiguousarray(data, np.float32)
    model, rng = SafetyModel(robot), np.random.default_rng(0)
    sets = {"near": np.clip(data[rng.integers(0, len(data), 2000)] + rng.normal(0, 0.05, (2000, 12)), model.lo, model.hi),
            "uniform": rng.uniform(model.lo, model.hi, (2000, 12)), "policy": load_queries(QUERIES, 12)}  # fmt: skip
    index, tree = SafeActionIndex(data), cKDTree(data.astype(np.float64), leafsize=16)
    scans = {c: pruned_scan(data, c) for c in (int(v) for v in args.cells.split(","))}
    print(f"{len(data)} safe vectors; median us per single query, one thread")
    for name, Q in sets.items():
        Q32 = np.asarray(Q, np.float32)
        exact = index.exact(Q32)[1]
        kd = tree.query(np.asarray(Q, float), k=1, p=1)[0]
        row = [f"HNSW {median_us(index.query, Q32):.0f} (recall {index.recall(Q32):.4f})",
               f"cKDTree {median_us(lambda q: tree.query(q, k=1, p=1), Q):.0f} (exact {np.mean(np.abs(kd - exact) <= 1e-4 * (1 + exact)):.3f})",
               f"flat {median_us(index.exact, Q32):.0f}"]  # fmt: skip
        for c, scan in scans.items():
            opened = [scan(q)[1] for q in Q32[:200]]
            row.append(f"pruned/{c} {median_us(scan, Q32):.0f} ({np.median(opened):.0f} cells)")
        print(f"  {name:8s} " + "; ".join(row))


if __name__ == "__main__":
    main()
