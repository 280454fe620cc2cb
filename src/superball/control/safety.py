"""Safety layer (§6.3.3): only motor commands whose static cable tensions stay below a limit reach the motors.

* :class:`SafetyModel` — the exact check: the spring-net equilibrium without gravity or ground
  for a vector of motor positions (:mod:`superball.physics.springnet`), max tension < 250 N by
  default (v1's safe limit).
* :func:`build_database` — safe motor-position vectors, built in parallel with the study executor
  (:func:`superball.parallel.run_tasks`, checkpointed, resumable), stored as ``.npy`` chunks plus
  a ``database.json`` manifest. Uniform samples of the motor box are almost all unsafe for v1
  (0.85 % of 2000 were safe), so each sample ``x`` defines a ray from the nominal posture: a
  batched bisection finds the largest safe scale ``t* x`` and the database keeps that boundary
  point and one uniform point ``u t* x`` inside, both checked exactly.
* :class:`SafeActionIndex` — the nearest safe action by L1 distance: faiss inverted-file index
  with the L1 metric (exact flat scan for small databases), with measured recall against exact
  search (``faiss.IndexFlat`` with ``METRIC_L1``).
* :class:`SafeController` — wraps any controller: a command that passes the exact check goes
  through, otherwise the nearest safe database action is sent.
"""

from __future__ import annotations

import json
import math
import time
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from superball.control.base import CommandAware, as_controller, nominal_rest
from superball.errors import UserError
from superball.extras import require
from superball.io.runfolder import guard, write_json
from superball.model.structure import Tensegrity
from superball.parallel import ProcessCache, run_tasks
from superball.physics.springnet import SpringNet

#: A check starts from a previous equilibrium only where no motor moved farther than this [m] since (else
#: from the design geometry: a far start can take more Newton iterations than the design).
WARM_RADIUS = 0.05


class SafetyModel:
    """Exact static-tension check of motor positions for ``robot``.

    Args:
        robot: the robot; limit: tension limit [N] (default: :attr:`Tensegrity.safe_limit`).
    """

    def __init__(self, robot: Tensegrity, limit: float | None = None):
        self.robot = robot
        self.net = SpringNet(robot)
        motors = robot.motors
        self.limit = robot.safe_limit if limit is None else float(limit)
        if not (math.isfinite(self.limit) and self.limit > 0):
            raise UserError(f"safety limit = {self.limit} N: must be a finite tension > 0")
        self.lo = np.array([-c.motor.extension for c in motors])  # motor position = cable reeled in [m]
        self.hi = np.array([c.motor.stroke for c in motors])
        self.nominal = nominal_rest(robot)

    @property
    def n_motors(self) -> int:
        return len(self.lo)

    def max_tension(self, motor_position: np.ndarray, X0=None) -> tuple[np.ndarray, np.ndarray]:
        """(largest cable tension [N] (B,), equilibrium node positions (B, n, 3)) of motor positions (B, n_motors) [m]."""
        mp = np.atleast_2d(np.asarray(motor_position, float))
        rest = self.net.rest_lengths(mp)
        eq = self.net.equilibrium(rest, X0)
        T, X = eq.tension.max(axis=1), eq.nodes
        if X0 is not None and not eq.converged.all():  # a warm start can be poor: retry from the design
            bad = np.flatnonzero(~eq.converged)
            again = self.net.equilibrium(rest[bad])
            T[bad], X[bad] = again.tension.max(axis=1), again.nodes
            eq.converged[bad] = again.converged
        if not eq.converged.all():
            bad = np.flatnonzero(~eq.converged)
            raise RuntimeError(
                f"spring-net equilibrium did not converge for {len(bad)} configurations (first {mp[bad[0]]})"
            )
        return T, X

    def check(self, motor_position: np.ndarray, X0=None) -> tuple[np.ndarray, np.ndarray]:
        """Exact check of motor positions (B, n_motors) [m]: ((B,) bools, within the motor ranges and every
        static tension below the limit; the equilibrium node positions (B, n, 3) [m], a later check's start).
        ``X0``: starting node positions (B, n, 3) [m] (a nearby configuration's equilibrium: a few Newton
        iterations instead of a solve from the design geometry)."""
        mp = np.atleast_2d(np.asarray(motor_position, float))
        inside = np.all((mp >= self.lo - 1e-12) & (mp <= self.hi + 1e-12), axis=1)
        T, X = self.max_tension(np.clip(mp, self.lo, self.hi), X0)
        return inside & (T < self.limit), X

    def is_safe(self, motor_position: np.ndarray) -> np.ndarray:
        """Exact check, (B,) bools: within the motor ranges and every static tension below the limit."""
        return self.check(motor_position)[0]

    def warm_start(self, motor_position: np.ndarray, warm) -> np.ndarray | None:
        """Starting node positions (B, n, 3) [m] for solving motor positions (B, n_motors) [m] (clipped):
        ``warm`` = (earlier motor positions, their equilibria) row by row, used where no motor moved more
        than :data:`WARM_RADIUS`, the design geometry elsewhere; None without ``warm`` or for another batch."""
        if warm is None or warm[0].shape != np.shape(motor_position):
            return None
        X0 = np.array(warm[1])
        X0[np.abs(motor_position - warm[0]).max(axis=1) > WARM_RADIUS] = self.robot.node_positions
        return X0


def boundary_samples(model: SafetyModel, n: int, seed: int, bisections: int = 10) -> tuple[np.ndarray, np.ndarray]:
    """``n`` rays from the nominal posture through uniform samples of the motor box; per ray the
    largest safe point found by bisection and a uniform point inside it. Returns
    (safe motor positions (m, n_motors) [m], their max tensions (m,) [N]), every one checked."""
    rng = np.random.default_rng(seed)
    x = rng.uniform(model.lo, model.hi, (n, model.n_motors))
    T1, X1 = model.max_tension(x)
    lo_t, hi_t = np.zeros(n), np.ones(n)
    safe1 = T1 < model.limit
    lo_t[safe1] = 1.0
    best_T = np.where(safe1, T1, 0.0)
    X = X1.copy()
    todo = ~safe1
    for _ in range(bisections):
        if not todo.any():
            break
        ia = np.flatnonzero(todo)
        mid = 0.5 * (lo_t[ia] + hi_t[ia])
        T, Xm = model.max_tension(mid[:, None] * x[ia], X[ia])
        ok = T < model.limit
        lo_t[ia[ok]], best_T[ia[ok]] = mid[ok], T[ok]
        hi_t[ia[~ok]] = mid[~ok]
        X[ia] = Xm
    edge = lo_t[:, None] * x
    inner_t = lo_t * rng.uniform(0.0, 1.0, n)
    inner = inner_t[:, None] * x
    T_in, _ = model.max_tension(inner)
    pts = np.vstack([edge[lo_t > 0], inner[T_in < model.limit]])
    tens = np.concatenate([best_T[lo_t > 0], T_in[T_in < model.limit]])
    return pts, tens


def _chunk_task(robot: Tensegrity, limit: float, n: int, seed: int, folder: str) -> dict:
    model = SafetyModel(robot, limit)
    t0 = time.perf_counter()
    pts, tens = boundary_samples(model, n, seed)
    path = Path(folder) / f"chunk-{seed}.npy"
    np.save(path, pts.astype(np.float32))
    return {"file": path.name, "count": int(len(pts)), "max_tension_N": float(tens.max()) if len(tens) else None,
            "rays": n, "wall_s": time.perf_counter() - t0}  # fmt: skip


def build_database(robot: Tensegrity, out: str | Path, rays: int, chunk: int = 2000, seed: int = 0,
                   limit: float | None = None, workers: int | None = None, ray_address: str | None = None,
                   progress: bool = True) -> dict:  # fmt: skip
    """Build a safe-action database of about ``2 rays`` vectors into ``out`` (resumable); returns the manifest."""

    model = SafetyModel(robot, limit)
    ident = {"robot": robot.name, "limit_N": model.limit, "seed": seed, "chunk": chunk}
    out = guard(out, ident, "a safety database", "use another --out")
    n_chunks = max(1, math.ceil(rays / chunk))
    tasks = [(f"chunk-{seed * 100003 + i}", (robot, model.limit, chunk, seed * 100003 + i, str(out)))
             for i in range(n_chunks)]  # fmt: skip
    t0 = time.perf_counter()
    res, fails = run_tasks(_chunk_task, tasks, workers=workers, ray_address=ray_address,
                           checkpoint=out / "chunks.jsonl", progress="safety database" if progress else None)  # fmt: skip
    wall = time.perf_counter() - t0
    if fails:
        raise RuntimeError(f"{len(fails)} database chunks failed; first: {fails[0].error}")
    chunks = [res[k] for k, _ in tasks]
    count = sum(c["count"] for c in chunks)
    manifest = {**ident, "motors": [c.name for c in robot.motors], "units": "motor position = cable reeled in [m]",
                "files": [c["file"] for c in chunks], "count": count, "rays": n_chunks * chunk,
                "build_wall_s": wall, "configurations_per_s": count / wall if wall > 0 else None}  # fmt: skip
    write_json((out / "database.json"), manifest, indent=1)
    return manifest


def manifest_file(folder: Path) -> Path:
    """``folder``/database.json, or a clear error when the folder holds no database."""
    mf = folder / "database.json"
    if not mf.exists():
        raise UserError(
            f"{folder} is not a safety database (no database.json); build one with `superball safety build`"
        )
    return mf


def load_database(folder: str | Path, robot: Tensegrity | None = None) -> tuple[np.ndarray, dict]:
    """(safe motor positions (N, n_motors) float32 [m], manifest) of a database folder (or a safety
    spec ``ray:FOLDER``, see :func:`parse_safety`)."""
    folder, _ = parse_safety(folder)
    mf = manifest_file(folder)
    try:
        manifest = json.loads(mf.read_text())
        data = np.concatenate([np.load(folder / f, allow_pickle=False) for f in manifest["files"]])
    except (json.JSONDecodeError, KeyError, OSError, EOFError, ValueError) as e:
        raise UserError(f"safety database {folder}: unreadable ({type(e).__name__}: {e})") from None
    if robot is not None and manifest.get("robot") != robot.name:
        raise UserError(f"safety database {folder} is for {manifest.get('robot')}, not {robot.name}")
    if data.ndim != 2 or data.shape[1] != len(manifest["motors"]):
        raise UserError(
            f"safety database {folder}: data shape {data.shape} does not match {len(manifest['motors'])} motors"
        )
    return data, manifest


@dataclass
class SafeActionIndex:
    """Nearest safe action by L1 distance (faiss, ``METRIC_L1``).

    Up to ``exact_below`` entries: an exact flat scan. Above: ``kind="hnsw"`` (default) a
    hierarchical navigable small-world graph searched directly in L1 (``M`` links per node,
    ``ef`` candidates per search), or ``kind="ivf"`` an inverted-file index (IVF-Flat) with
    ``nlist`` L1 k-means cells (default 4 sqrt(N)), of which ``nprobe`` are scanned exactly.
    :meth:`recall` measures either against the exact scan. On 40 000 v1 entries, median single
    query, one thread (``superball safety bench --policy-queries``; near the safe set / uniform /
    the Table 6.1 policies' unsafe commands): HNSW M 16, ef 80 (default) 60 / 56 / 41 us at recall
    0.994 / 0.992 / 0.9985; M 32, ef 24, ``ef_construction`` 400: 30-35 / 28-29 / 19-20 us at
    0.983 / 0.938 / 0.994. Recall decides how close a replacement is, never whether it is safe.

    Args:
        data: safe motor positions (N, n_motors) [m].
    """

    data: np.ndarray
    nlist: int | None = None
    nprobe: int = 64
    exact_below: int = 2000
    seed: int = 0
    kind: str = "hnsw"
    M: int = 16
    ef: int = 80
    ef_construction: int = 200

    def __post_init__(self):
        faiss = require("faiss", "safety")

        self.data = np.ascontiguousarray(self.data, dtype=np.float32)
        for name in ("M", "ef", "ef_construction", "nprobe"):
            if int(getattr(self, name)) < 1:
                raise UserError(f"SafeActionIndex {name} = {getattr(self, name)}: must be >= 1")
        if self.data.ndim != 2 or len(self.data) == 0:
            raise UserError(f"SafeActionIndex: need a non-empty (N, n_motors) database, got shape {self.data.shape}")
        d = self.data.shape[1]
        self._d1, self._i1 = np.empty((1, 1), np.float32), np.empty((1, 1), np.int64)
        self._flat = faiss.IndexFlat(d, faiss.METRIC_L1)
        self._flat.add(self.data)
        if len(self.data) <= self.exact_below:
            self._index = self._flat
            return
        if self.kind == "hnsw":
            h = faiss.IndexHNSWFlat(d, self.M, faiss.METRIC_L1)
            h.hnsw.efConstruction = self.ef_construction
            h.add(self.data)
            h.hnsw.efSearch = self.ef
            self._index = h
            return
        if self.kind != "ivf":
            raise UserError(f"SafeActionIndex kind = {self.kind!r}: allowed 'hnsw', 'ivf'")
        nlist = self.nlist or max(16, int(4 * np.sqrt(len(self.data))))
        self._quantizer = faiss.IndexFlat(d, faiss.METRIC_L1)
        ivf = faiss.IndexIVFFlat(self._quantizer, d, nlist, faiss.METRIC_L1)
        ivf.cp.seed = self.seed
        ivf.train(self.data)
        ivf.add(self.data)
        ivf.nprobe = min(self.nprobe, nlist)
        self._index = ivf

    def query(self, x: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """(nearest safe actions (B, n_motors), their L1 distances (B,)) for queries (B, n_motors) [m]."""
        q = np.ascontiguousarray(np.atleast_2d(x), dtype=np.float32)
        if len(q) == 1:  # the controller's case: preallocated outputs save the wrapper's allocations
            self._index.search(q, 1, D=self._d1, I=self._i1)
            return self.data[self._i1[:, 0]], self._d1[:, 0].copy()
        d, i = self._index.search(q, 1)
        return self.data[i[:, 0]], d[:, 0]

    def exact(self, x: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """Exact L1 nearest neighbours (flat scan), for recall checks."""
        q = np.ascontiguousarray(np.atleast_2d(x), dtype=np.float32)
        d, i = self._flat.search(q, 1)
        return self.data[i[:, 0]], d[:, 0]

    def recall(self, queries: np.ndarray) -> float:
        """Share of queries whose answer is as close (L1) as the exact nearest neighbour."""
        _, da = self.query(queries)
        _, de = self.exact(queries)
        return float(np.mean(da <= de * (1 + 1e-6) + 1e-7))


SAFETY_MODES = ("nearest", "ray", "reach", "stop")
#: Bisections of the ``stop`` mode's way to an unsafe command (a resolution of 1/16 of one period's travel).
STOP_BISECTIONS = 4
#: Control period [s] that the ``reach`` and ``stop`` modes assume between commands (the simulator's 10 Hz).
REACH_PERIOD = 0.1


def parse_safety(spec) -> tuple[Path, str]:
    """A safety-layer spec: ``DIR`` (a database folder; unsafe commands replaced by the nearest
    safe database action, the thesis's layer), ``ray:DIR`` (replaced by the command scaled
    towards nominal until it is safe, the database only as a fallback), ``reach:DIR`` (each command
    first cut to what the motors reach in one control period, then checked as ``ray``) or ``stop:DIR``
    (cut as ``reach``; an unsafe one is replaced by the farthest safe point on the way to it from the
    motors' positions). Returns (folder, mode)."""
    text = str(spec)
    mode, sep, rest = text.partition(":")
    if sep and mode in SAFETY_MODES:
        text = rest
    if not text.strip():
        raise UserError(f"safety spec {str(spec)!r}: names no database folder (DIR, ray:DIR, reach:DIR or stop:DIR)")
    return Path(text), mode if sep and mode in SAFETY_MODES else "nearest"


class SafeController:
    """Wrap a controller ``controller(t, state) -> rest-length targets [m]`` so that only safe
    commands reach the motors. ``replaced`` counts the commands that were swapped, ``moved_l1``
    sums how far (L1, motor positions [m]) the replacements were from the commands. A wrapped
    :class:`~superball.control.base.CommandAware` controller is told the targets sent after each call.

    ``mode``: ``"nearest"`` — an unsafe command is replaced by the nearest (L1) safe database
    action (the thesis's layer: FLANN over ~100 M entries); ``"ray"`` — by the command scaled
    towards the nominal lengths, ``nominal + s (command - nominal)`` with the largest safe ``s`` on a
    grid of 1/64 (two batched exact checks of 7 scales each; nominal itself carries only the
    pretension), falling back to the database if no scale is safe. In 12-D a database of any
    practical size is sparse: on the Table 6.1 policies' unsafe commands the nearest of 40 000
    entries lay a median 0.61 m (L1) away, the ray's safe point 0.04 m.

    ``"reach"`` — each command is first cut to the motor positions the rate-limited motors reach by
    the next command (each motor within ``max_speed`` x :data:`REACH_PERIOD` of where it is, from the
    state), which moves the motors exactly as the command would have over that period; that reachable
    command is then checked and, if unsafe, replaced as in ``"ray"``. So the motors only ever hold a
    setpoint that is statically safe and one period away, and a far setpoint that the motors would not
    reach before the next command is not judged as if they would (a policy that commands the ends of
    the stroke to move at full speed). Without a state (open loop) it is ``"ray"``.

    ``"stop"`` — cut as ``"reach"``; an unsafe reachable command ``c`` is replaced by the farthest safe
    point ``p + s (c - p)`` of the way from the motor positions ``p`` to it (``s`` bisected to 1/16),
    ``p`` itself when none is found: the motors stop at the edge of the safe set instead of
    heading for the nominal lengths, so the replacement varies smoothly with the command. Where ``p``
    itself is unsafe (the motors not yet at a safe setpoint) it is ``"reach"``. Without a state it is
    ``"ray"``."""

    def __init__(self, controller, model: SafetyModel, index: SafeActionIndex, mode: str = "nearest"):
        if mode not in SAFETY_MODES:
            raise UserError(f"safety mode = {mode!r}: allowed {SAFETY_MODES}")
        # controller None: a layer that only filters given commands (safe_targets / safe_batch)
        self.controller = None if controller is None else as_controller(controller)
        self.model, self.index, self.mode = model, index, mode
        self.speed = np.array([c.motor.max_speed for c in model.robot.motors])  # [m/s], ``reach`` and ``stop``
        self.replaced = self.calls = 0
        self.moved_l1 = 0.0
        self.open_loop = False
        self._nominal_safe = None
        self._warm = None  # the last check's motor positions and equilibrium

    def reset(self, seed: int | None = None) -> None:
        """Reset the wrapped controller and the counters."""
        if self.controller is not None:
            self.controller.reset(seed)
        self.replaced = self.calls = 0
        self.moved_l1 = 0.0
        self._warm = None

    def ray_safe(self, mp: np.ndarray) -> np.ndarray:
        """The largest exactly checked safe ``s mp``, s on a 1/64 grid in [0, 1), for each row of motor
        positions ``mp`` (m, n_motors) [m] at once: two batched checks of 7 scales per row, the 1/8 grid from
        the design geometry, then the 1/64 steps above its largest safe scale, started from that scale's
        equilibrium. NaN rows where not even the nominal lengths (s = 0) are safe."""
        mp = np.atleast_2d(np.asarray(mp, float))
        m, n = mp.shape
        lo = np.zeros(m)
        best = np.broadcast_to(self.model.robot.node_positions, (m, *self.model.robot.node_positions.shape))
        for grid in (np.arange(1, 8) / 8, np.arange(1, 8) / 64):
            s = lo[:, None] + grid[None]
            start = None if lo.max() == 0.0 else np.repeat(best, len(grid), axis=0)
            ok, X = self.model.check((s[..., None] * mp[:, None]).reshape(-1, n), start)
            ok, X = ok.reshape(m, len(grid)), X.reshape(m, len(grid), *X.shape[1:])
            found = ok.any(axis=1)
            top = np.where(ok, s, 0.0).argmax(axis=1)
            lo = np.where(found, s[np.arange(m), top], lo)
            best = np.where(found[:, None, None], X[np.arange(m), top], best)
        out = lo[:, None] * mp
        if (lo == 0.0).any() and not self.nominal_safe:
            out[lo == 0.0] = np.nan
        return out

    def stop_safe(self, mp: np.ndarray, now: np.ndarray, X0=None) -> np.ndarray:
        """The farthest safe ``now + s (mp - now)`` found by bisection of ``s`` to 1/16 (four batched exact
        checks, each started from the last one's equilibria, first from ``X0`` (m, n, 3) [m]), for each row
        of motor positions ``mp`` and current positions ``now`` (m, n_motors) [m]; NaN rows where no
        ``s`` > 0 is found safe and ``now`` itself is not."""
        mp, now = np.atleast_2d(np.asarray(mp, float)), np.atleast_2d(np.asarray(now, float))
        lo, hi = np.zeros(len(mp)), np.ones(len(mp))
        X = X0
        for _ in range(STOP_BISECTIONS):
            mid = 0.5 * (lo + hi)
            ok, X = self.model.check(now + mid[:, None] * (mp - now), X)
            lo, hi = np.where(ok, mid, lo), np.where(ok, hi, mid)
        out = now + lo[:, None] * (mp - now)
        held = np.flatnonzero(lo == 0.0)
        if len(held):
            ok = self.model.check(now[held], X[held])[0]
            out[held[~ok]] = np.nan
        return out

    @property
    def nominal_safe(self) -> bool:
        """Whether the nominal lengths (every motor at 0) pass the exact check."""
        if self._nominal_safe is None:
            self._nominal_safe = bool(self.model.is_safe(np.zeros((1, self.model.n_motors)))[0])
        return self._nominal_safe

    def filter(self, targets: np.ndarray, warm=None, motor_position=None) -> tuple[np.ndarray, np.ndarray, tuple]:
        """Rest-length targets (m, n_motors) [m] -> (the same rows where their static tensions are safe, the
        replacements of ``mode`` elsewhere; replaced (m,) bools; ``warm`` for the next call). One batched
        exact check of all rows, then one batched search of the unsafe ones; the counters are not touched.

        ``warm``: (motor positions (m, n_motors) [m], their equilibria (m, n, 3) [m]) of the previous call, the
        checks' start where no motor moved more than :data:`WARM_RADIUS`. ``motor_position``: the motors'
        positions (m, n_motors) [m], for ``stop`` (without them ``stop`` is ``ray``). The targets of ``reach``
        and ``stop`` are expected cut already (:meth:`reachable`)."""
        mp = np.clip(self.model.nominal - np.atleast_2d(np.asarray(targets, float)), self.model.lo, self.model.hi)
        ok, X = self.model.check(mp, self.model.warm_start(mp, warm))
        warm = (mp.copy(), X)
        bad = np.flatnonzero(~ok)
        if len(bad):
            safe = np.full((len(bad), mp.shape[1]), np.nan)
            if self.mode == "stop" and motor_position is not None:
                now = np.clip(np.atleast_2d(np.asarray(motor_position, float))[bad], self.model.lo, self.model.hi)
                safe = self.stop_safe(mp[bad], now, X[bad])
            if self.mode != "nearest":
                ray = np.isnan(safe[:, 0])
                if ray.any():
                    safe[ray] = self.ray_safe(mp[bad[ray]])
            fall = np.isnan(safe[:, 0])
            if fall.any():
                safe[fall] = self.index.query(mp[bad[fall]])[0].astype(float)
            mp[bad] = safe
        return self.model.nominal - mp, ~ok, warm

    def safe_targets(self, targets: np.ndarray, motor_position: np.ndarray | None = None) -> np.ndarray:
        """Rest-length targets (n_motors,) [m] -> the same if their static tensions are safe, else the
        replacement of ``mode`` (``motor_position`` (n_motors,) [m]: where the motors are, for ``stop``)."""
        self.calls += 1
        now = None if motor_position is None else np.asarray(motor_position, float)[None]
        safe, replaced, self._warm = self.filter(np.asarray(targets, float)[None], self._warm, now)
        if replaced[0]:  # the warm state holds the clipped command's motor positions
            self.replaced += 1
            self.moved_l1 += float(np.abs((self.model.nominal - safe[0]) - self._warm[0][0]).sum())
        return safe[0]

    def safe_batch(self, targets: np.ndarray) -> np.ndarray:
        """:meth:`safe_targets` for many rest-length targets (n, n_motors) [m] at once (the counters are not
        touched): e.g. the regression targets of a policy trained behind the layer."""
        return self.filter(targets)[0]

    def reachable(self, targets: np.ndarray, motor_position: np.ndarray, period: float = REACH_PERIOD) -> np.ndarray:
        """Rest-length targets (..., n_motors) [m] cut to what the motors reach in one control period
        ``period`` [s] from ``motor_position`` (..., n_motors) [m] (``reach`` and ``stop``; other modes: unchanged)."""
        if self.mode not in ("reach", "stop"):
            return np.asarray(targets, float)
        now, step = np.asarray(motor_position, float), self.speed * period
        mp = np.clip(self.model.nominal - np.asarray(targets, float), now - step, now + step)
        return self.model.nominal - mp

    def __call__(self, t: float, state=None) -> np.ndarray:
        targets = self.controller(t, state)
        if state is None:
            out = self.safe_targets(targets)
        else:
            out = self.safe_targets(self.reachable(targets, state.motor_position), state.motor_position)
        if isinstance(self.controller, CommandAware):
            self.controller.commanded(out)
        return out


_LAYERS = ProcessCache("safety models and indexes")


#: index settings a database may record (``database.json`` field ``index``, ``superball safety bench --save``)
INDEX_SETTINGS = ("kind", "M", "ef", "ef_construction", "nprobe", "nlist", "exact_below")


def index_settings(folder: str | Path) -> dict:
    """The index settings recorded in a database folder (``database.json`` field ``index``; {} when
    none), checked: ``kind`` 'hnsw' or 'ivf', the others whole numbers >= 0."""
    folder, _ = parse_safety(folder)
    try:
        manifest = json.loads(manifest_file(folder).read_text())
    except (OSError, json.JSONDecodeError) as e:
        raise UserError(f"safety database {folder}: unreadable database.json ({type(e).__name__}: {e})") from None
    s = manifest.get("index", {})
    where = f"safety database {folder}/database.json: field 'index'"
    if not isinstance(s, dict) or set(s) - set(INDEX_SETTINGS):
        raise UserError(f"{where} = {s!r}: allowed keys {', '.join(INDEX_SETTINGS)}")
    for k, v in s.items():
        ok = v in ("hnsw", "ivf") if k == "kind" else isinstance(v, int) and not isinstance(v, bool) and v >= 0
        if not ok:
            raise UserError(f"{where}: {k} = {v!r}: " + ("allowed 'hnsw', 'ivf'" if k == "kind" else "must be a whole "
                             "number >= 0"))  # fmt: skip
    return dict(s)


def index_tag(folder: str | Path) -> str:
    """A trial-key suffix naming the database's recorded index ("" when it records none): results that
    ran with another index are not reused."""
    s = index_settings(folder)
    return f"|index{json.dumps(s, sort_keys=True, separators=(',', ':'))}" if s else ""


def safe_wrapper(controller, robot: Tensegrity, database: str | Path, **index_options) -> SafeController:
    """``controller`` behind the safety layer of ``database`` (a database folder built by ``superball
    safety build`` for ``robot``, or ``ray:FOLDER``, see :func:`parse_safety`); the model and index
    are built once per process. The index uses the settings the database records
    (:func:`index_settings`), overridden by ``index_options``."""
    folder, mode = parse_safety(database)
    options = {**index_settings(folder), **index_options}

    def build():
        data, manifest = load_database(folder, robot)
        return SafetyModel(robot, manifest["limit_N"]), SafeActionIndex(data, **options)

    model, index = _LAYERS.get((str(folder.resolve()), robot, tuple(sorted(options.items()))), build)
    return SafeController(controller, model, index, mode)
