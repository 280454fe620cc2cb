"""The safe-action database: safe motor-position vectors built in parallel (checkpointed, resumable), stored as
``.npy`` chunks plus a ``database.json`` manifest, and read back checked against the robot."""

from __future__ import annotations

import json
import math
import time
from pathlib import Path

import numpy as np

from superball.choices import SAFETY_STATICS
from superball.control.safety.check import SafetyModel, boundary_samples
from superball.control.safety.modes import parse_safety
from superball.errors import UserError
from superball.io.runfolder import file_digest, guard, write_json
from superball.model.structure import Tensegrity
from superball.parallel import run_tasks
from superball.physics.springnet import G


def _chunk_task(robot: Tensegrity, check: dict, n: int, seed: int, folder: str, stem: str) -> dict:
    model = SafetyModel(robot, check["limit_N"], check["statics"], check["gravity_m_s2"])
    t0 = time.perf_counter()
    pts, tens = boundary_samples(model, n, seed)
    path = Path(folder) / f"{stem}.npy"
    np.save(path, pts.astype(np.float32))
    return {"file": path.name, "count": int(len(pts)), "max_tension_N": float(tens.max()) if len(tens) else None,
            "rays": n, "wall_s": time.perf_counter() - t0}  # fmt: skip


def build_database(robot: Tensegrity, out: str | Path, rays: int, chunk: int = 2000, seed: int = 0,
                   limit: float | None = None, workers: int | None = None, ray_address: str | None = None,
                   progress: bool = True, statics: str = "ground", gravity: float = G) -> dict:  # fmt: skip
    """Build a safe-action database of about ``2 rays`` vectors into ``out`` (resumable); returns the manifest.
    ``rays`` are sampled exactly: chunks of ``chunk`` rays, the last one with the rest. ``statics``, ``gravity``
    [m/s^2]: the exact check's (:class:`SafetyModel`), recorded in the manifest."""

    model = SafetyModel(robot, limit, statics, gravity)
    ident = {"robot": robot.name, **model.identity, "seed": seed, "chunk": chunk}
    out = guard(out, ident, "a safety database", "use another --out")
    n_chunks = max(1, math.ceil(rays / chunk))
    sizes = [min(chunk, rays - i * chunk) for i in range(n_chunks)]
    names = [f"chunk-{seed * 100003 + i}" + ("" if n == chunk else f"-{n}") for i, n in enumerate(sizes)]
    tasks = [(name, (robot, model.identity, n, seed * 100003 + i, str(out), name))
             for i, (name, n) in enumerate(zip(names, sizes))]  # fmt: skip
    t0 = time.perf_counter()
    res, fails = run_tasks(_chunk_task, tasks, workers=workers, ray_address=ray_address,
                           checkpoint=out / "chunks.jsonl", progress="safety database" if progress else None)  # fmt: skip
    wall = time.perf_counter() - t0
    if fails:
        raise RuntimeError(f"{len(fails)} database chunks failed; first: {fails[0].error}")
    chunks = [res[k] for k, _ in tasks]
    count = sum(c["count"] for c in chunks)
    manifest = {**ident, "motors": [c.name for c in robot.motors], "units": "motor position = cable reeled in [m]",
                "files": [c["file"] for c in chunks], "sha256": [file_digest(out / c["file"]) for c in chunks],
                "count": count, "rays": sum(sizes),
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
    spec ``ray:FOLDER``, see :func:`parse_safety`), checked against its manifest: a finite limit, each
    chunk's SHA-256, the count, finite entries; with ``robot``: its name, its motors in the same order and every
    entry within their travel."""
    folder, _ = parse_safety(folder)
    mf = manifest_file(folder)
    where = f"safety database {folder}"
    try:
        manifest = json.loads(mf.read_text())
        if not isinstance(manifest, dict):
            raise UserError(f"{where}: database.json holds {type(manifest).__name__}, not the manifest")
        files, digests = manifest["files"], manifest.get("sha256")
        if digests is not None and (not isinstance(digests, list) or len(digests) != len(files)):
            raise UserError(f"{where}: database.json lists {len(files)} files but not one SHA-256 for each")
        for k, f in enumerate(files):
            if digests is not None and file_digest(folder / f) != digests[k]:
                raise UserError(f"{where}: {f} does not match its SHA-256 in database.json; the file changed "
                                "after it was built (rebuild the database)")  # fmt: skip
        data = np.concatenate([np.load(folder / f, allow_pickle=False) for f in files])
    except UserError:
        raise
    except (json.JSONDecodeError, KeyError, TypeError, OSError, EOFError, ValueError) as e:
        raise UserError(f"{where}: unreadable ({type(e).__name__}: {e})") from None
    limit = manifest.get("limit_N")
    if isinstance(limit, bool) or not isinstance(limit, (int, float)) or not (math.isfinite(limit) and limit > 0):
        raise UserError(f"{where}: database.json field 'limit_N' = {limit!r}: must be a tension > 0 [N]")
    statics, gravity = manifest.get("statics", "free"), manifest.get("gravity_m_s2", G)
    if statics not in SAFETY_STATICS:
        raise UserError(f"{where}: database.json field 'statics' = {statics!r}: allowed {', '.join(SAFETY_STATICS)}")
    if (
        isinstance(gravity, bool)
        or not isinstance(gravity, (int, float))
        or not (math.isfinite(gravity) and gravity > 0)
    ):
        raise UserError(
            f"{where}: database.json field 'gravity_m_s2' = {gravity!r}: must be an acceleration > 0 [m/s^2]"
        )
    motors = manifest.get("motors")
    if not isinstance(motors, list) or data.ndim != 2 or data.shape[1] != len(motors):
        raise UserError(f"{where}: data shape {data.shape} does not match the motors {motors!r} of database.json")
    if manifest.get("count") != len(data):
        raise UserError(f"{where}: database.json says {manifest.get('count')!r} entries, the files hold {len(data)}")
    if not np.isfinite(data).all():
        raise UserError(f"{where}: {int((~np.isfinite(data)).any(axis=1).sum())} entries are not finite numbers")
    if robot is not None:
        if manifest.get("robot") != robot.name:
            raise UserError(f"{where} is for {manifest.get('robot')}, not {robot.name}")
        names = [c.name for c in robot.motors]
        if motors != names:
            raise UserError(f"{where}: its motors {motors} are not {robot.name}'s, in order {names}")
        lo = -np.array([c.drive.extension for c in robot.motors]) - 1e-6
        hi = np.array([c.drive.stroke for c in robot.motors]) + 1e-6
        out = ((data < lo) | (data > hi)).any(axis=1)
        if out.any():
            raise UserError(f"{where}: {int(out.sum())} entries put a motor outside its travel (-extension..stroke)")
    return data, manifest
