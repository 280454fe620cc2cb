"""Run folders: the one guard against mixing studies, atomic JSON files, and the run's metadata.

Every study writes into one folder (``--out DIR``). :func:`guard` records what the folder holds
(``study.json``) and refuses a rerun with other settings, so a resumed study never mixes results of
two; :func:`write_json` replaces a file only once its new content is complete (a temporary file, then
a rename, :func:`atomic_write` for any writer), so a good file is never left half-written; :func:`run_lock`
keeps a second run out of a folder another run is writing; :func:`meta` is the run's provenance.
"""

from __future__ import annotations

import dataclasses
import hashlib
import json
import os
import platform
import subprocess
import time
from collections.abc import Callable, Iterator, Mapping
from contextlib import contextmanager
from pathlib import Path

try:
    import fcntl
except ImportError:  # not POSIX: runs are not locked
    fcntl = None  # type: ignore[assignment]

from superball.errors import UserError

GUARD = "study.json"
#: the lock file a running command holds in its run folder (:func:`run_lock`)
LOCK = ".superball.lock"


@contextmanager
def run_lock(out: str | Path, command: str) -> Iterator[Path]:
    """Make the run folder ``out`` and hold an exclusive lock on it while the block runs: a second run into the
    same folder is refused (a :class:`UserError` naming the run that holds it) instead of both doing all the work
    and mixing their files. The lock is the kernel's (``flock``), so a killed run leaves nothing held. A folder
    this call made and nothing else was written to is removed again.

    Args:
        command: the running command line, recorded for the message of a refused second run.
    """
    out = Path(out)
    created = not out.exists()
    out.mkdir(parents=True, exist_ok=True)
    path = out / LOCK
    if fcntl is None:
        yield out
        return
    fd = os.open(path, os.O_RDWR | os.O_CREAT, 0o644)
    try:
        fcntl.flock(fd, fcntl.LOCK_EX | fcntl.LOCK_NB)
    except BlockingIOError:
        holder = os.read(fd, 1000).decode(errors="replace").strip() or "another process"
        os.close(fd)
        raise UserError(f"{out}: another run is writing to this folder ({holder}); wait for it to end, "
                        "or choose another --out") from None  # fmt: skip
    try:
        os.ftruncate(fd, 0)
        os.write(fd, f"pid {os.getpid()}: {command}, since {time.strftime('%Y-%m-%d %H:%M:%S')}".encode())
        yield out
    finally:
        if created and os.listdir(out) == [LOCK]:  # nothing written: leave nothing behind
            path.unlink()
            os.close(fd)
            out.rmdir()
        else:
            os.close(fd)


def atomic_write(path: str | Path, write) -> Path:
    """Call ``write(tmp)`` on a temporary file beside ``path``, then rename it to ``path``: the file is
    whole or not there (a failed or killed write never leaves a partial file where a good one was).

    The temporary file keeps ``path``'s suffix (``.zip``, ``.npz``, ``.png``, ``.mp4``), so writers that choose
    their format by it (Stable-Baselines3, NumPy, matplotlib, ffmpeg) write the same bytes as to ``path``.
    """
    path = Path(path)
    tmp = path.with_name(f".{path.stem}.{os.getpid()}.tmp{path.suffix}")
    try:
        write(tmp)
        tmp.replace(path)
    finally:
        tmp.unlink(missing_ok=True)
    return path


def file_digest(path: str | Path) -> str:
    """The SHA-256 of a file's bytes (hex)."""
    h = hashlib.sha256()
    with open(path, "rb") as fh:
        for block in iter(lambda: fh.read(1 << 20), b""):
            h.update(block)
    return h.hexdigest()


#: the field of a written JSON file (a gait, a calibration) or of a policy's metadata that holds the SHA-256 of
#: the rest of its content, so that a number changed after writing is found on reading
DIGEST_FIELD = "sha256"


def content_digest(obj: Mapping) -> str:
    """The SHA-256 (hex) of a JSON mapping's content without its :data:`DIGEST_FIELD`, as JSON with sorted keys
    (of the content as read back: NumPy values as the numbers and lists they are written as)."""
    body = json.loads(json.dumps({k: v for k, v in obj.items() if k != DIGEST_FIELD}, default=_plain))
    return hashlib.sha256(json.dumps(body, sort_keys=True, separators=(",", ":")).encode()).hexdigest()


def with_digest(obj: Mapping) -> dict:
    """``obj`` with its :func:`content_digest` in :data:`DIGEST_FIELD`."""
    return {**{k: v for k, v in obj.items() if k != DIGEST_FIELD}, DIGEST_FIELD: content_digest(obj)}


def check_digest(obj: Mapping, what: str) -> None:
    """Refuse a mapping read from ``what`` whose content does not match its :data:`DIGEST_FIELD` (a
    :class:`UserError`); one without the field (written before files carried one) passes."""
    want = obj.get(DIGEST_FIELD)
    if want is not None and want != content_digest(obj):
        raise UserError(f"{what}: its content does not match its {DIGEST_FIELD} (changed after it was written); "
                        "write it again with the command that made it")  # fmt: skip


def _next(path: Path) -> Path:
    return path.with_name(f"{path.stem}.next{path.suffix}")


def commit_checkpoint(meta_path: Path, meta: dict, files: Mapping[Path, Callable[[Path], object]]) -> None:
    """Write a checkpoint of several files so that a kill at any moment leaves the last whole one.

    Each data file is written (by its writer, given a temporary path) beside its final name as ``NAME.next``;
    then the metadata file, with the SHA-256 of each data file, replaces the old one atomically: that is the
    moment of commit; then the data files take their names. :func:`open_checkpoint` finishes a commit a kill
    interrupted, or drops data files of one that never committed.
    """
    digests = {}
    for path, writer in files.items():
        atomic_write(_next(path), writer)
        digests[path.name] = file_digest(_next(path))
    write_json(meta_path, {**meta, "files_sha256": digests})
    for path in files:
        os.replace(_next(path), path)


def open_checkpoint(meta_path: Path, files: tuple[Path, ...]) -> dict | None:
    """The metadata of the last committed checkpoint (:func:`commit_checkpoint`), its data files in place under
    their names; None when there is none. ``files``: every data file a checkpoint may hold; one it does not record
    may be absent. A recorded file that is missing or does not match its SHA-256 (changed after it was written)
    is a :class:`UserError` naming it."""
    if not meta_path.exists():
        for path in files:
            _next(path).unlink(missing_ok=True)
        return None
    try:
        meta = json.loads(meta_path.read_text())
    except (OSError, UnicodeDecodeError, json.JSONDecodeError) as e:
        raise UserError(f"{meta_path}: unreadable checkpoint ({type(e).__name__}: {e}); use another --out") from None
    if not isinstance(meta, dict):
        raise UserError(f"{meta_path}: not a checkpoint; use another --out")
    digests = meta.get("files_sha256") or {}
    for path in files:
        want, nxt = digests.get(path.name), _next(path)
        if nxt.exists():  # committed but not yet renamed, or written but never committed
            if want is not None and file_digest(nxt) == want:
                os.replace(nxt, path)
            else:
                nxt.unlink()
        if not path.exists():
            if want is None:
                continue  # not part of this checkpoint
            raise UserError(f"{path}: missing from the checkpoint {meta_path.name}; use another --out, or delete "
                            f"{meta_path.name} to start over")  # fmt: skip
        if want is not None and file_digest(path) != want:
            raise UserError(f"{path}: does not match the checkpoint {meta_path.name} (its SHA-256 differs: the file "
                            "changed after it was written); use another --out, or delete both to start over")  # fmt: skip
    return meta


def write_json(path: str | Path, obj, indent: int | None = 1) -> Path:
    """Write ``obj`` as JSON to ``path`` atomically (NumPy scalars and arrays become numbers and lists)."""
    text = json.dumps(obj, indent=indent, default=_plain)
    return atomic_write(path, lambda tmp: tmp.write_text(text))


def write_text(path: str | Path, text: str) -> Path:
    """Write ``text`` to ``path`` whole or not at all (a temporary file, then a rename)."""
    return atomic_write(path, lambda tmp: tmp.write_text(text))


def _plain(v):
    """JSON for what ``json`` cannot write: arrays as lists, other scalars (NumPy numbers) as floats, else text."""
    if getattr(v, "ndim", 0) > 0:
        return v.tolist()
    try:
        return float(v)
    except (TypeError, ValueError):
        return str(v)


def begin(out: str | Path, config, **extra) -> Path:
    """Make the run folder ``out`` and write ``config.json`` (the config dataclass's fields and ``extra``)."""
    out = Path(out)
    out.mkdir(parents=True, exist_ok=True)
    fields = (
        dataclasses.asdict(config)
        if dataclasses.is_dataclass(config) and not isinstance(config, type)
        else dict(config)
    )
    write_json(out / "config.json", {**fields, **extra})
    return out


def complete(out: str | Path, config, command: str, exit_code: int, wall_s: float) -> None:
    """Keep the run-folder promise after a command ran into ``out``: ``config.json`` (its options) and
    ``summary.json`` are there. A command that wrote its own keeps them; otherwise ``summary.json`` records the
    command line, its exit code, its wall time [s] and the files it wrote. Nothing is written where the command
    wrote nothing (no folder, or only the run lock: :func:`run_lock` then removes the folder it made)."""
    out = Path(out)
    if not out.is_dir() or all(p.name == LOCK for p in out.iterdir()):
        return
    if not (out / "config.json").exists():
        begin(out, config)
    if not (out / "summary.json").exists():
        files = sorted(str(p.relative_to(out)) for p in out.rglob("*") if p.is_file() and p.name != LOCK)
        write_json(out / "summary.json", {"command": command, "exit_code": exit_code, "wall_s": wall_s,
                                          "files": files})  # fmt: skip


def guard(out: str | Path, ident: dict, what: str, hint: str = "use a new --out folder or the same options") -> Path:
    """Make ``out`` and record ``ident`` in its ``study.json``; refuse a folder that holds a study with other settings.

    Args:
        out: the run folder.
        ident: what makes the study the same (its name and every setting its results depend on).
        what: the study in words, for the message ("a crater study").
        hint: what the user should do instead.

    Raises:
        UserError: naming the folder, the settings that differ (theirs, yours) and ``hint``.
    """
    out = Path(out)
    out.mkdir(parents=True, exist_ok=True)
    path = out / GUARD
    if path.exists():
        try:
            old = json.loads(path.read_text())
        except json.JSONDecodeError:
            raise UserError(f"{path}: not a study record (corrupt JSON); {hint}") from None
        if old != json.loads(json.dumps(ident, default=_plain)):
            diff = {k: (old.get(k), v) for k, v in ident.items() if old.get(k) != v}
            raise UserError(f"{out} holds {what} with other settings {diff} (theirs, yours); {hint}")
    write_json(path, ident)
    return out


def meta() -> dict:
    """Provenance of a run: git SHA of the source tree (when there is one), library versions."""
    import mujoco
    import numpy as np

    try:
        sha = subprocess.run(["git", "rev-parse", "HEAD"], capture_output=True, text=True, timeout=5,
                             cwd=Path(__file__).parent).stdout.strip()  # fmt: skip
    except (OSError, subprocess.SubprocessError):
        sha = ""
    return {"git_sha": sha, "mujoco": mujoco.__version__, "numpy": np.__version__, "python": platform.python_version()}
