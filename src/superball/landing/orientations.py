"""Landing-orientation maps (thesis §3.5, Fig. 3.8).

Orientations are drawn uniformly over SO(3) (Haar measure, `scipy.spatial.transform.Rotation.random`
with an explicit seed). Each one is dropped at the impact speed (`drop_test`); the result is its
peak payload G load and whether the landing is safe (< 25 G and no payload collision). On flat
ground with a vertical impact the outcome depends only on which body-frame direction points down,
so the map is drawn over the sphere of *landing directions* ``d = R^T (0, 0, -1)`` in the probe's
design frame (yaw about the vertical does not matter, up to contact-friction anisotropy).

Drops run on all cores (or a Ray cluster) through `superball.parallel.run_tasks`; each finished
orientation is appended to ``results.jsonl`` so an interrupted map resumes without recomputing.
"""

from __future__ import annotations

import csv
import json
import math
from dataclasses import asdict, dataclass
from pathlib import Path

import numpy as np
from scipy.spatial.transform import Rotation

from superball.errors import UserError
from superball.io.figures import pyplot
from superball.io.runfolder import GUARD, guard, write_json
from superball.landing.drop import DropConfig, drop_test
from superball.model.structure import Tensegrity
from superball.model.topology import faces
from superball.parallel import run_tasks
from superball.thesis import HUYGENS_G


def sample_orientations(n: int, seed: int = 0) -> np.ndarray:
    """``n`` rotations uniform over SO(3) as (w, x, y, z) quaternions, shape (n, 3+1)."""
    if n < 1:
        raise UserError(f"orientations: count = {n}; allowed >= 1")
    q = Rotation.random(n, random_state=np.random.default_rng(seed)).as_quat()  # (x, y, z, w)
    return q[:, [3, 0, 1, 2]]


def landing_direction(quat_wxyz: np.ndarray) -> np.ndarray:
    """Body-frame unit vector(s) pointing down at impact, shape (..., 3)."""
    q = np.atleast_2d(quat_wxyz)
    rot = Rotation.from_quat(q[:, [1, 2, 3, 0]])
    return rot.inv().apply(np.array([0.0, 0.0, -1.0]))


def first_contact_kind(robot: Tensegrity, quat_wxyz) -> str:
    """The hull feature the landing direction is nearest to: ``vertex``, ``edge`` or
    ``face:equilateral`` / ``face:isosceles`` (largest cosine between the body-frame down direction
    and the directions of the nodes, hull-edge midpoints and face centroids from the centre)."""
    d = landing_direction(np.asarray(quat_wxyz, float))[0]
    best, kind = -2.0, "vertex"
    for name, dirs in _feature_directions(robot):
        c = float((dirs @ d).max()) if len(dirs) else -2.0
        if c > best:
            best, kind = c, name
    return kind


def _feature_directions(robot: Tensegrity):
    pos = robot.node_positions - robot.node_positions.mean(axis=0)
    fs = faces(robot)
    edges = sorted({tuple(sorted(e)) for f in fs for e in ((f.nodes[0], f.nodes[1]), (f.nodes[1], f.nodes[2]),
                                                             (f.nodes[0], f.nodes[2]))})  # fmt: skip
    groups = [("vertex", pos), ("edge", np.array([(pos[i] + pos[j]) / 2 for i, j in edges]).reshape(-1, 3))]
    for kind in ("equilateral", "isosceles"):
        cen = [pos[list(f.nodes)].mean(axis=0) for f in fs if f.kind == kind]
        groups.append((f"face:{kind}", np.array(cen).reshape(-1, 3)))
    return [(k, v / np.linalg.norm(v, axis=1, keepdims=True)) for k, v in groups if len(v)]


def _drop_task(robot: Tensegrity, quat: tuple, cfg: DropConfig) -> dict:
    """One orientation (runs in a worker process)."""
    r = drop_test(robot, np.asarray(quat), cfg)
    d = landing_direction(np.asarray(quat))[0]
    out = r.to_dict()
    out.update(quat=[float(x) for x in quat], down=[float(x) for x in d], first_contact=first_contact_kind(robot, quat))
    return out


@dataclass
class MapResult:
    """All orientations of one map (rows in sampling order) and the failures, if any."""

    rows: list[dict]
    failures: list
    robot: str
    config: DropConfig

    @property
    def peak_g(self) -> np.ndarray:
        return np.array([r["peak_g"] for r in self.rows])

    @property
    def safe(self) -> np.ndarray:
        return np.array([r["safe"] for r in self.rows], bool)

    def summary(self) -> dict:
        g, safe = self.peak_g, self.safe
        i_worst, i_best = int(np.argmax(g)), int(np.argmin(g))
        collide = np.array([r["payload_contact"] is not None for r in self.rows])
        by_kind = {}
        for kind in ("vertex", "edge", "face:equilateral", "face:isosceles"):
            sel = np.array([r["first_contact"] == kind for r in self.rows])
            if sel.any():
                by_kind[kind] = {"count": int(sel.sum()), "safe_fraction": float(safe[sel].mean()),
                                 "median_peak_g": float(np.median(g[sel]))}  # fmt: skip
        return {
            "robot": self.robot,
            "orientations": len(self.rows),
            "failed_runs": len(self.failures),
            "speed_m_s": self.config.speed,
            "g_limit": self.config.g_limit,
            "safe_fraction": float(safe.mean()),
            "collision_fraction": float(collide.mean()),
            "over_g_limit_fraction": float((g >= self.config.g_limit).mean()),
            "peak_g_percentiles": {p: float(np.percentile(g, p)) for p in (0, 5, 25, 50, 75, 95, 100)},
            "worst": _describe(self.rows[i_worst]),
            "best": _describe(self.rows[i_best]),
            "by_first_contact": by_kind,
        }


def _describe(row: dict) -> dict:
    keys = ("index", "quat", "down", "first_contact", "peak_g", "peak_tension", "payload_contact", "safe")
    return {k: row[k] for k in keys if k in row}


def orientation_map(robot: Tensegrity, n: int = 2000, seed: int = 0, config: DropConfig | None = None,
                    workers: int | None = None, ray_address: str | None = None, out: str | Path | None = None,
                    progress: bool = True) -> MapResult:  # fmt: skip
    """Drop ``robot`` in ``n`` uniformly random orientations (module docstring).

    Args:
        robot: probe with a payload (thesis: 4 m rods).
        n: number of orientations.
        seed: sampling seed (same seed, same orientations, same map).
        config: drop settings.
        workers: local processes (default all cores).
        ray_address: run on Ray (``auto``, ``local`` or an address) instead of local processes.
        out: folder for ``results.jsonl`` (checkpoint/resume) ; None keeps everything in memory.
        progress: show a progress bar.
    """
    cfg = config or DropConfig()
    quats = sample_orientations(n, seed)
    tasks = [(i, (robot, tuple(q), cfg)) for i, q in enumerate(quats)]
    ckpt = Path(out) / "results.jsonl" if out is not None else None
    if ckpt is not None:
        _check_resume(ckpt.parent, robot, n, seed, cfg)
    results, failures = run_tasks(_drop_task, tasks, workers=workers, ray_address=ray_address, checkpoint=ckpt,
                                  progress="orientations" if progress else None)  # fmt: skip
    rows = []
    for key, row in results.items():
        rows.append({"index": int(key), **row})
    rows.sort(key=lambda r: r["index"])
    return MapResult(rows, failures, robot.name, cfg)


def _check_resume(folder: Path, robot: Tensegrity, n: int, seed: int, cfg: DropConfig) -> None:
    """Refuse to mix results of a different study into an existing checkpoint. The count is not part of the
    study: orientation i is the same for every count > i (one random stream), so a larger ``--count`` extends a
    map and a smaller one reports its first orientations."""
    old = folder / GUARD
    if old.exists():  # a record that named its count: the same study at any count
        try:
            rec = json.loads(old.read_text())
        except (json.JSONDecodeError, UnicodeDecodeError):
            rec = None
        if isinstance(rec, dict) and "count" in rec:
            rec.pop("count")
            write_json(old, rec)
    ident = {"robot": robot.name, "robot_source": robot.source, "seed": seed, "drop": asdict(cfg)}
    guard(folder, ident, "a different study (landing orientations)", "use a new --out folder or the same options; "
          "--count may grow")  # fmt: skip


def write_csv(result: MapResult, path: str | Path) -> None:
    cols = ["index", "qw", "qx", "qy", "qz", "down_x", "down_y", "down_z", "first_contact", "peak_g", "peak_g_raw",
            "peak_decel_g", "t_peak", "peak_tension", "payload_contact", "contact_time", "ground_gap", "rod_gap",
            "stroke", "safe"]  # fmt: skip
    with open(path, "w", newline="") as f:
        w = csv.writer(f)
        w.writerow(cols)
        for r in result.rows:
            w.writerow([r["index"], *r["quat"], *r["down"]] + [r[c] for c in cols[8:]])


def plot_map(result: MapResult, path: str | Path, title: str = "") -> None:
    """Mollweide map of landing directions coloured by peak G (safe ones black) + G histogram."""

    plt = pyplot()
    from matplotlib.colors import LogNorm

    d = np.array([r["down"] for r in result.rows])
    lon, lat = np.arctan2(d[:, 1], d[:, 0]), np.arcsin(np.clip(d[:, 2], -1, 1))
    g, safe = result.peak_g, result.safe
    fig = plt.figure(figsize=(11, 4.8))
    ax = fig.add_subplot(1, 3, (1, 2), projection="mollweide")
    unsafe = ~safe
    size = max(4.0, 9000.0 / max(len(g), 1))
    sc = None
    if unsafe.any():
        sc = ax.scatter(lon[unsafe], lat[unsafe], c=g[unsafe], s=size, cmap="plasma", edgecolors="none",
                        norm=LogNorm(vmin=max(1.0, g.min()), vmax=max(g.max(), 2.0)))  # fmt: skip
        fig.colorbar(sc, ax=ax, shrink=0.7, label="peak payload G load (unsafe)")
    ax.scatter(lon[safe], lat[safe], c="k", s=size, edgecolors="none", label="safe")
    for key, marker in (("worst", "X"), ("best", "*")):
        i = int(np.argmax(g) if key == "worst" else np.argmin(g))
        ax.scatter(lon[i], lat[i], marker=marker, s=160, c="cyan", edgecolors="k", label=f"{key}: {g[i]:.1f} G")
    ax.grid(alpha=0.4)
    ax.set_title(f"landing direction (body frame): safe {safe.mean() * 100:.1f} % of {len(g)}", fontsize=10)
    ax.legend(loc="lower left", fontsize=7, bbox_to_anchor=(0.0, -0.25), ncol=3)
    ah = fig.add_subplot(1, 3, 3)
    bins = np.logspace(math.log10(max(g.min(), 1.0) * 0.9), math.log10(g.max() * 1.1 + 1), 40)
    ah.hist(g, bins=bins, color="0.4")
    ah.axvline(result.config.g_limit, color="r", label=f"{result.config.g_limit:g} G limit")
    ah.axvline(HUYGENS_G, color="orange", ls="--", label=f"Huygens {HUYGENS_G:g} G")
    ah.set_xscale("log")
    ah.set_xlabel("peak payload G load")
    ah.set_ylabel("orientations")
    ah.legend(fontsize=8)
    fig.suptitle(title or f"{result.robot}: landing at {result.config.speed:g} m/s", fontsize=11)
    fig.tight_layout()
    fig.savefig(path, dpi=130)
    plt.close(fig)
