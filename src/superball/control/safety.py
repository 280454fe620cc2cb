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

from superball.control.base import as_controller, nominal_rest
from superball.errors import UserError
from superball.extras import require
from superball.io.runfolder import guard, write_json
from superball.model.structure import Tensegrity
from superball.parallel import ProcessCache, run_tasks
from superball.physics.springnet import SpringNet


class SafetyModel:
    """Exact static-tension check of motor positions for ``robot``.

    Args:
        robot: the robot; limit: tension limit [N] (default: the motors' smallest safe tension).
    """

    def __init__(self, robot: Tensegrity, limit: float | None = None):
        self.robot = robot
        self.net = SpringNet(robot)
        motors = robot.motors
        self.limit = float(min(c.motor.safe_tension for c in motors)) if limit is None else float(limit)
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

    def is_safe(self, motor_position: np.ndarray) -> np.ndarray:
        """Exact check, (B,) bools: within the motor ranges and every static tension below the limit."""
        mp = np.atleast_2d(np.asarray(motor_position, float))
        inside = np.all((mp >= self.lo - 1e-12) & (mp <= self.hi + 1e-12), axis=1)
        return inside & (self.max_tension(np.clip(mp, self.lo, self.hi))[0] < self.limit)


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


SAFETY_MODES = ("nearest", "ray", "reach")
#: Control period [s] that the ``reach`` mode assumes between commands (the simulator's 10 Hz).
REACH_PERIOD = 0.1


def parse_safety(spec) -> tuple[Path, str]:
    """A safety-layer spec: ``DIR`` (a database folder; unsafe commands replaced by the nearest
    safe database action, the thesis's layer), ``ray:DIR`` (replaced by the command scaled
    towards nominal until it is safe, the database only as a fallback) or ``reach:DIR`` (each command
    first cut to what the motors reach in one control period, then checked as ``ray``). Returns
    (folder, mode)."""
    text = str(spec)
    mode, sep, rest = text.partition(":")
    if sep and mode in SAFETY_MODES:
        return Path(rest), mode
    return Path(text), "nearest"


class SafeController:
    """Wrap a controller ``controller(t, state) -> rest-length targets [m]`` so that only safe
    commands reach the motors. ``replaced`` counts the commands that were swapped, ``moved_l1``
    sums how far (L1, motor positions [m]) the replacements were from the commands.

    ``mode``: ``"nearest"`` — an unsafe command is replaced by the nearest (L1) safe database
    action (the thesis's layer: FLANN over ~100 M entries); ``"ray"`` — by the command scaled
    towards the nominal lengths, ``nominal + s (command - nominal)`` with the largest safe ``s`` on a
    grid of 1/64 (two batched exact checks of 8 scales each; nominal itself carries only the
    pretension), falling back to the database if no scale is safe. In 12-D a database of any
    practical size is sparse: on the Table 6.1 policies' unsafe commands the nearest of 40 000
    entries lay a median 0.61 m (L1) away, the ray's safe point 0.04 m.

    ``"reach"`` — each command is first cut to the motor positions the rate-limited motors reach by
    the next command (each motor within ``max_speed`` x :data:`REACH_PERIOD` of where it is, from the
    state), which moves the motors exactly as the command would have over that period; that reachable
    command is then checked and, if unsafe, replaced as in ``"ray"``. So the motors only ever hold a
    setpoint that is statically safe and one period away, and a far setpoint that the motors would not
    reach before the next command is not judged as if they would (a policy that commands the ends of
    the stroke to move at full speed). Without a state (open loop) it is ``"ray"``."""

    def __init__(self, controller, model: SafetyModel, index: SafeActionIndex, mode: str = "nearest"):
        if mode not in SAFETY_MODES:
            raise UserError(f"safety mode = {mode!r}: allowed {SAFETY_MODES}")
        # controller None: a layer that only filters given commands (safe_targets / safe_batch)
        self.controller = None if controller is None else as_controller(controller)
        self.model, self.index, self.mode = model, index, mode
        self.speed = np.array([c.motor.max_speed for c in model.robot.motors])  # [m/s], for ``reach``
        self.replaced = self.calls = 0
        self.moved_l1 = 0.0
        self.open_loop = False

    def reset(self, seed: int | None = None) -> None:
        """Reset the wrapped controller and the counters."""
        if self.controller is not None:
            self.controller.reset(seed)
        self.replaced = self.calls = 0
        self.moved_l1 = 0.0

    def ray_safe(self, mp: np.ndarray) -> np.ndarray | None:
        """The largest exactly checked safe ``s mp``, s on a 1/64 grid in [0, 1), for motor positions
        ``mp`` (n_motors,) [m]; None if not even the nominal lengths (s = 0) are safe."""
        lo = 0.0
        for grid in (np.arange(1, 8) / 8, np.arange(1, 8) / 64):
            s = lo + grid
            ok = self.model.is_safe(s[:, None] * mp[None])
            if ok.any():
                lo = float(s[ok].max())
        if lo == 0.0 and not self.model.is_safe(np.zeros((1, len(mp))))[0]:
            return None
        return lo * mp

    def safe_targets(self, targets: np.ndarray) -> np.ndarray:
        """Rest-length targets (n_motors,) [m] -> the same if their static tensions are safe, else the
        replacement of ``mode``."""
        self.calls += 1
        mp = np.clip(self.model.nominal - np.asarray(targets, float), self.model.lo, self.model.hi)
        if self.model.is_safe(mp)[0]:
            return self.model.nominal - mp
        self.replaced += 1
        safe = self.ray_safe(mp) if self.mode != "nearest" else None
        if safe is None:
            safe = self.index.query(mp)[0][0].astype(float)
        self.moved_l1 += float(np.abs(safe - mp).sum())
        return self.model.nominal - safe

    def safe_batch(self, targets: np.ndarray) -> np.ndarray:
        """:meth:`safe_targets` for many rest-length targets (n, n_motors) [m] at once (one batched
        exact check; the counters are not touched): e.g. the regression targets of a policy trained
        behind the layer."""
        mp = np.clip(self.model.nominal - np.asarray(targets, float), self.model.lo, self.model.hi)
        for i in np.flatnonzero(~self.model.is_safe(mp)):
            safe = self.ray_safe(mp[i]) if self.mode != "nearest" else None
            mp[i] = self.index.query(mp[i])[0][0].astype(float) if safe is None else safe
        return self.model.nominal - mp

    def reachable(self, targets: np.ndarray, motor_position: np.ndarray, period: float = REACH_PERIOD) -> np.ndarray:
        """Rest-length targets (..., n_motors) [m] cut to what the motors reach in one control period
        ``period`` [s] from ``motor_position`` (..., n_motors) [m] (``reach`` mode; other modes: unchanged)."""
        if self.mode != "reach":
            return np.asarray(targets, float)
        now, step = np.asarray(motor_position, float), self.speed * period
        mp = np.clip(self.model.nominal - np.asarray(targets, float), now - step, now + step)
        return self.model.nominal - mp

    def __call__(self, t: float, state=None) -> np.ndarray:
        targets = self.controller(t, state)
        if state is not None:
            targets = self.reachable(targets, state.motor_position)
        return self.safe_targets(targets)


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
