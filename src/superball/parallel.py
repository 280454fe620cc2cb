"""One executor for studies made of many independent, deterministic tasks.

`run_tasks` evaluates ``fn(*args)`` for every task, on a local process pool over all cores by
default or on a Ray cluster (``ray_address="auto"`` or ``"ray://host:10001"``). Each task's result
is appended to a JSON-lines checkpoint as soon as it finishes, so an interrupted study (Ctrl-C, a
killed job, a lost node) resumes where it stopped without recomputing finished tasks. A task that
raises is recorded with its key and arguments and does not stop the study. Tasks are pure
functions of their arguments (explicit seeds), so results do not depend on where they ran.

Checkpoint format (one JSON object per line)::

    {"key": "17", "result": {...}}              finished task
    {"key": "18", "error": "ValueError: ...", "args": "..."}   failed task
"""

from __future__ import annotations

import ctypes
import hashlib
import json
import os
import pickle
import select
import signal
import socket
import threading
import time
import traceback
from collections.abc import Callable, Hashable, Sequence
from concurrent.futures import FIRST_COMPLETED, ProcessPoolExecutor, wait
from dataclasses import dataclass
from pathlib import Path

from tqdm.auto import tqdm

from superball.errors import UserError
from superball.extras import require


@dataclass(frozen=True)
class TaskFailure:
    """A task that raised: its key, the error line and the traceback."""

    key: str
    error: str
    detail: str = ""


class Checkpoint:
    """Append-only JSON-lines store of finished tasks (see the module docstring)."""

    def __init__(self, path: str | os.PathLike):
        self.path = Path(path)

    def load(self) -> dict[str, dict]:
        """Finished entries by key; a torn last line (killed mid-write) is ignored."""
        done: dict[str, dict] = {}
        if not self.path.exists():
            return done
        with self.path.open() as f:
            for line in f:
                try:
                    entry = json.loads(line)
                except json.JSONDecodeError:
                    continue
                if isinstance(entry, dict) and "key" in entry:
                    done[str(entry["key"])] = entry
        return done

    def append(self, entry: dict) -> None:
        """Add one whole line (one write, then fsync). A torn last line (a run killed or out of disk mid-write) is
        cut off first, so it cannot swallow the line written after it."""
        self.path.parent.mkdir(parents=True, exist_ok=True)
        line = (json.dumps(entry, separators=(",", ":")) + "\n").encode()
        with self.path.open("ab+") as f:
            size = f.seek(0, os.SEEK_END)
            if size:
                f.seek(max(0, size - 65536))
                tail = f.read()
                if not tail.endswith(b"\n"):
                    cut = tail.rfind(b"\n")
                    f.truncate(size - len(tail) + cut + 1 if cut >= 0 else (0 if size <= 65536 else size))
            f.seek(0, os.SEEK_END)
            f.write(line)
            f.flush()
            os.fsync(f.fileno())


PR_SET_PDEATHSIG = 1  #: prctl(2) option: the signal a child gets when its parent dies


def die_with_parent() -> None:  # pragma: no cover - runs in the child between fork and exec
    """``preexec_fn`` of a child process: it is killed when its parent dies (Linux; elsewhere nothing), and it leads
    its own process group, so that Ctrl-C in the terminal reaches the parent only and the parent stops its children
    in order."""
    try:
        ctypes.CDLL("libc.so.6", use_errno=True).prctl(PR_SET_PDEATHSIG, signal.SIGKILL)
    except OSError:
        pass
    os.setpgrp()


def _call(fn, key, args) -> tuple[str, object, tuple[str, str] | None]:
    try:
        return key, fn(*args), None
    except Exception as e:  # a failing task is reported, not fatal
        return key, None, (f"{type(e).__name__}: {e}", traceback.format_exc())


def run_tasks(fn: Callable, tasks: Sequence[tuple[Hashable, tuple]], workers: int | None = None,
              ray_address: str | None = None, checkpoint: str | os.PathLike | None = None,
              progress: str | None = "tasks", retry_failed: bool = False) -> tuple[dict, list[TaskFailure]]:  # fmt: skip
    """Run ``fn(*args)`` for each ``(key, args)`` and return ``(results by key, failures)``.

    Args:
        fn: a picklable module-level function returning a JSON-serialisable result.
        tasks: ``(key, args)`` pairs; keys must be unique (they are stored as strings).
        workers: local processes (default: all cores; 1 runs in this process).
        ray_address: run on Ray instead (``"auto"``, ``"local"`` for a fresh local Ray, or an address).
        checkpoint: JSON-lines file; finished keys found there are not recomputed.
        progress: progress-bar label, or None for no bar.
        retry_failed: recompute tasks recorded as failed in the checkpoint.
    """
    keys = [str(k) for k, _ in tasks]
    if len(set(keys)) != len(keys):
        raise UserError("run_tasks: task keys must be unique")
    store = Checkpoint(checkpoint) if checkpoint is not None else None
    results: dict[str, object] = {}
    failures: dict[str, TaskFailure] = {}
    if store is not None:
        wanted = set(keys)
        for key, entry in store.load().items():
            if key not in wanted:  # an entry of a task that is not part of this call
                continue
            if "result" in entry:
                results[key] = entry["result"]
            elif not retry_failed:
                failures[key] = TaskFailure(key, entry.get("error", "?"), entry.get("detail", ""))
    todo = [(str(k), a) for k, a in tasks if str(k) not in results and str(k) not in failures]
    bar = tqdm(total=len(tasks), initial=len(tasks) - len(todo), desc=progress, disable=progress is None,
               unit="task", dynamic_ncols=True)  # fmt: skip

    def record(key, result, err, args):
        if err is None:
            results[key] = result
            entry = {"key": key, "result": result}
        else:
            failures[key] = TaskFailure(key, err[0], err[1])
            entry = {"key": key, "error": err[0], "detail": err[1], "args": repr(args)[:2000]}
        if store is not None:
            store.append(entry)
        bar.update(1)
        if failures:
            bar.set_postfix(failed=len(failures))

    try:
        if todo and ray_address is not None:
            _run_ray(fn, todo, ray_address, record)
        elif todo and ((workers or os.cpu_count() or 1) <= 1 or len(todo) == 1):
            for key, args in todo:
                record(*_call(fn, key, args), args)
        elif todo:
            _run_pool(fn, todo, workers or os.cpu_count() or 1, record)
    finally:
        bar.close()
    return {k: results[k] for k in keys if k in results}, list(failures.values())


def pool_context(*preload: str):
    """Start method of the worker pools: ``forkserver`` on POSIX. Plain ``fork`` would copy the
    threads of JAX (MDGPS) or BLAS into the workers and can deadlock them; the fork server is one
    clean, single-threaded process that workers fork from, with NumPy and the modules ``preload`` names (the
    callers' task modules, so that each worker does not import them anew) already imported."""
    import multiprocessing as mp

    if "forkserver" not in mp.get_all_start_methods():
        return mp.get_context("spawn")
    ctx = mp.get_context("forkserver")
    ctx.set_forkserver_preload(["numpy", *preload])
    return ctx


def worker_pool(workers: int, module: str, initializer: Callable | None = None, initargs: tuple = ()):
    """A process pool of ``workers`` (:func:`pool_context`, ``module`` preloaded) whose workers end with the
    process that made it, also when that one is killed (SIGKILL: nothing of it runs). Without this a killed
    study would leave its workers waiting for tasks and the fork server waiting for them, for ever.
    ``initializer(*initargs)`` runs in each worker after that."""
    return ProcessPoolExecutor(workers, mp_context=pool_context(module), initializer=_start_worker,
                               initargs=(os.getpid(), initializer, initargs))  # fmt: skip


def _start_worker(parent: int, initializer: Callable | None, initargs: tuple) -> None:
    threading.Thread(target=_exit_with, args=(parent,), daemon=True, name="superball-exit-with-parent").start()
    if initializer is not None:
        initializer(*initargs)


def _exit_with(pid: int) -> None:
    """End this worker as soon as process ``pid`` has ended (Linux: a pidfd; else polled every second)."""
    try:
        fd = os.pidfd_open(pid)
    except (AttributeError, OSError):  # not Linux >= 5.3: poll
        while True:
            time.sleep(1.0)
            try:
                os.kill(pid, 0)
            except ProcessLookupError:
                break
            except PermissionError:
                continue
    else:
        select.select([fd], [], [])
    os._exit(1)


def _run_pool(fn, todo, workers, record) -> None:
    args_of = dict(todo)
    pending = set()
    it = iter(todo)
    # the task function's module preloaded
    with worker_pool(min(workers, len(todo)), getattr(fn, "__module__", "superball.parallel")) as pool:
        try:
            for key, args in it:  # keep a bounded queue so Ctrl-C stops quickly
                pending.add(pool.submit(_call, fn, key, args))
                if len(pending) >= 4 * workers:
                    break
            while pending:
                done, pending = wait(pending, return_when=FIRST_COMPLETED)
                for fut in done:
                    key, result, err = fut.result()
                    record(key, result, err, args_of[key])
                    nxt = next(it, None)
                    if nxt is not None:
                        pending.add(pool.submit(_call, fn, *nxt))
        except BaseException:
            for fut in pending:
                fut.cancel()
            raise


#: seconds to wait for a Ray cluster's address to answer before the run is refused
RAY_CONNECT_TIMEOUT = 10.0


def check_reachable(address: str) -> None:
    """Refuse a ``--ray HOST:PORT`` (or ``ray://HOST:PORT``) that does not accept a connection within
    :data:`RAY_CONNECT_TIMEOUT` s, instead of waiting on it for minutes."""
    if address in ("auto", "local"):
        return
    host, _, port = address.removeprefix("ray://").rpartition(":")
    if not host or not port.isdigit():
        raise UserError(f"--ray {address!r}: give 'auto', 'local' or an address HOST:PORT (e.g. 10.0.0.5:6379)")
    try:
        socket.create_connection((host, int(port)), timeout=RAY_CONNECT_TIMEOUT).close()
    except OSError as e:
        raise UserError(f"--ray {address!r}: no answer within {RAY_CONNECT_TIMEOUT:g} s ({e.strerror or e}); is the "
                        "cluster running (`ray start --head`) and the address right?") from None  # fmt: skip


def _run_ray(fn, todo, address, record) -> None:
    ray = require("ray", "cluster")
    if not ray.is_initialized():
        check_reachable(address)
        try:
            if address == "local":
                ray.init(include_dashboard=False, log_to_driver=False)
            else:
                ray.init(address=address, log_to_driver=False)
        except (ConnectionError, RuntimeError, ValueError) as e:
            raise UserError(
                f"--ray {address!r}: could not start or reach Ray ({str(e).splitlines()[0]}). Start a cluster with "
                "`ray start --head`, pass its address, use --ray local for a one-machine Ray, or leave --ray out "
                "for the local process pool"
            ) from None
    remote = ray.remote(_call)
    args_of = dict(todo)
    refs = {remote.remote(fn, key, args): key for key, args in todo}
    try:
        while refs:
            done, _ = ray.wait(list(refs), num_returns=min(len(refs), 16), timeout=1.0)
            for ref in done:
                key, result, err = ray.get(ref)
                record(key, result, err, args_of[key])
                del refs[ref]
    except BaseException:
        for ref in refs:
            ray.cancel(ref, force=True)
        raise


class ProcessCache:
    """Objects that are expensive to build (a simulator, a face classifier, a search index), kept for
    the life of one process (a worker builds each once, not once per task).

    Entries are keyed by a digest of everything they are built from (the pickle of ``parts``: a robot,
    a spec, a folder and its settings), so two robots with the same name never share an entry; at most
    ``size`` are kept (the oldest is dropped).
    """

    def __init__(self, what: str, size: int = 8):
        self.what, self.size = what, int(size)
        self.items: dict[str, object] = {}

    @staticmethod
    def digest(parts: tuple) -> str:
        return hashlib.sha1(pickle.dumps(parts)).hexdigest()

    def get(self, parts: tuple, build: Callable[[], object]):
        """The entry of ``parts``, built by ``build()`` the first time."""
        key = self.digest(parts)
        if key not in self.items:
            if len(self.items) >= self.size:
                self.items.pop(next(iter(self.items)))
            self.items[key] = build()
        return self.items[key]
