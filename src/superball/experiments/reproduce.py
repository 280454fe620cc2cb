"""``superball reproduce``: every thesis item (:mod:`superball.experiments.reproduce_items`) in one resumable run,
and a report to read.

Each item's commands run as their own ``superball`` processes (this interpreter), their output in
``DIR/items/KEY/STEP.log``, their run folders in ``DIR/items/KEY/STEP/``; up to ``--workers`` items at a time (each
study given its share of the workers), the longest first. ``DIR/reproduce.json`` records every finished item
(exit codes, wall time, compared rows); rerunning the same command skips them and reruns the rest (an interrupted
study resumes from its own checkpoint). Ctrl-C or SIGTERM stops the running commands (each keeps what it
checkpointed) and writes the report of what is done; a killed ``reproduce`` takes its children with it. At the
end, and after an interruption, ``DIR/report.md`` and ``DIR/report.html`` (self-contained: figures embedded,
nothing fetched) are written.
"""

from __future__ import annotations

import dataclasses
import importlib.util
import json
import os
import signal
import subprocess
import sys
import threading
import time
from concurrent.futures import FIRST_COMPLETED, ThreadPoolExecutor, wait
from pathlib import Path

from tqdm import tqdm

from superball.errors import UserError
from superball.experiments.configs import ReproduceConfig
from superball.experiments.registry import ENTRIES
from superball.experiments.report import browser_check, item_verdict, write_report
from superball.experiments.reproduce_items import ITEMS, KEYS, Item, Row, Step
from superball.io.runfolder import guard, write_json
from superball.parallel import die_with_parent

STATE = "reproduce.json"
SCHEMA = "superball.reproduce/1"
STOP_TIMEOUT = 60.0  #: seconds a stopped command gets to write its checkpoint before it is killed


def select(only: str | None) -> list[Item]:
    """The items of ``--only`` (comma-separated keys; all when None), in thesis order."""
    if not only:
        return list(ITEMS)
    keys = [k.strip() for k in only.split(",") if k.strip()]
    unknown = [k for k in keys if k not in KEYS]
    if unknown or not keys:
        raise UserError(f"--only {only!r}: unknown item(s) {', '.join(unknown) or '(none given)'}; "
                        f"allowed: {', '.join(KEYS)}")  # fmt: skip
    return [i for i in ITEMS if i.key in keys]


def command_line(step: Step, budget: str, folder: Path, workers: int, ray: str | None) -> list[str]:
    """The ``superball`` words of ``step`` at ``budget``, writing into ``folder / step.name``."""
    entry = next(e for e in ENTRIES if e.command == step.command)
    names = {f.name for f in dataclasses.fields(entry.config)}
    opts = [o.format(item=folder) for o in step.options[budget]]
    if "workers" in names:
        opts += ["--workers", str(workers)]
    if ray and "ray" in names:
        opts += ["--ray", ray]
    if "quiet" in names:
        opts.append("--quiet")
    if "out" in names:
        opts += ["--out", str(folder / step.name)]
    return ["superball", *step.command, *opts]


def missing_extra(item: Item) -> str | None:
    """The extra ``item`` needs that is not installed, or None."""
    for module, extra in item.needs:
        if importlib.util.find_spec(module) is None:
            return extra
    return None


class Reproduction:
    """One ``superball reproduce`` run folder."""

    def __init__(self, cfg: ReproduceConfig):
        self.cfg, self.out = cfg, Path(cfg.out)
        self.items = select(cfg.only)
        guard(self.out, {"command": "reproduce", "budget": cfg.budget}, "a reproduction at another budget",
              "use a new --out folder or the same --budget")  # fmt: skip
        old = _previous(self.out / STATE)
        self.state: dict = {"schema": SCHEMA, "budget": cfg.budget, "items": old.get("items", {}),
                            "wall_s": old.get("wall_s", 0.0)}  # fmt: skip
        self.lock = threading.Lock()
        self.procs: dict[str, subprocess.Popen] = {}
        self.stopping = threading.Event()

    def save(self) -> None:
        with self.lock:
            write_json(self.out / STATE, self.state)

    def run_item(self, item: Item, workers: int) -> None:
        folder = self.out / "items" / item.key
        folder.mkdir(parents=True, exist_ok=True)
        t0 = time.perf_counter()
        rec: dict = {"status": "running", "title": item.title, "thesis": item.thesis,
                     "size": item.sizes.get(self.cfg.budget, ""), "commands": []}  # fmt: skip
        for step in item.steps:
            words = command_line(step, self.cfg.budget, folder, workers, self.cfg.ray)
            rec["commands"].append(" ".join(words))
            log = folder / f"{step.name}.log"
            with open(log, "wb") as f:
                p = subprocess.Popen([sys.executable, "-m", "superball.cli", *words[1:]], stdout=f,
                                     stderr=subprocess.STDOUT, stdin=subprocess.DEVNULL, preexec_fn=die_with_parent,
                                     env={**os.environ, "PYTHONUNBUFFERED": "1"})  # fmt: skip
                with self.lock:
                    self.procs[item.key] = p
                rc = p.wait()
                with self.lock:
                    self.procs.pop(item.key, None)
            if rc != 0:
                if self.stopping.is_set():
                    return  # not recorded: the next run does it again (the study resumes from its checkpoint)
                tail = log.read_text(errors="replace").strip().splitlines()[-5:]
                rec.update(status="failed", exit=rc, error=" / ".join(tail), wall_s=time.perf_counter() - t0)
                break
        else:
            rec["status"] = "done"
            self.compare(item, rec)
            rec["wall_s"] = time.perf_counter() - t0
        with self.lock:
            self.state["items"][item.key] = rec
        self.save()

    def compare(self, item: Item, rec: dict) -> None:
        """Put ``item``'s compared rows, read from its run folders, into its record ``rec`` (failed when its results
        cannot be read)."""
        try:
            rec["rows"] = [dataclasses.asdict(r) for r in item.compare(self.out / "items" / item.key)]
        except (OSError, KeyError, ValueError, TypeError, IndexError) as e:
            rec.update(status="failed", error=f"results unreadable: {type(e).__name__}: {e}")

    def refresh(self) -> None:
        """Compare every finished item again from its run folders (the rows follow the comparison's definition)."""
        for item in self.items:
            rec = self.state["items"].get(item.key, {})
            if rec.get("status") == "done":
                self.compare(item, rec)

    def stop(self) -> None:
        """Stop the running commands as Ctrl-C would, then kill what has not ended in ``STOP_TIMEOUT``."""
        self.stopping.set()
        with self.lock:
            procs = list(self.procs.values())
        for p in procs:
            if p.poll() is None:
                os.killpg(p.pid, signal.SIGINT)
        deadline = time.monotonic() + STOP_TIMEOUT
        for p in procs:
            try:
                p.wait(max(0.1, deadline - time.monotonic()))
            except subprocess.TimeoutExpired:
                os.killpg(p.pid, signal.SIGKILL)
                p.wait()

    def run(self) -> int:
        cfg = self.cfg
        todo, skipped = [], 0
        for item in self.items:
            if self.state["items"].get(item.key, {}).get("status") == "done":
                skipped += 1
                continue
            extra = missing_extra(item)
            if extra:
                self.state["items"][item.key] = {"status": "skipped", "title": item.title, "thesis": item.thesis,
                                                 "error": f"needs superball[{extra}]"}  # fmt: skip
                continue
            todo.append(item)
        self.save()
        concurrent = 1 if cfg.ray else max(1, min(cfg.workers, len(todo)))
        share = max(1, cfg.workers // concurrent)
        todo.sort(key=lambda i: -i.cost.get(cfg.budget, 1.0))
        t0 = time.perf_counter()
        if skipped and not cfg.quiet:
            print(f"{skipped} item(s) already done in {self.out}; running {len(todo)}")
        bar = tqdm(total=len(todo), desc=f"reproduce ({cfg.budget})", unit="item", disable=cfg.quiet)
        interrupted = False
        with ThreadPoolExecutor(concurrent) as pool:
            futures = {pool.submit(self.run_item, i, share): i for i in todo}
            pending = set(futures)
            try:
                while pending:
                    done, pending = wait(pending, timeout=1.0, return_when=FIRST_COMPLETED)
                    for f in done:
                        f.result()
                        bar.update()
                    with self.lock:
                        running = sorted(self.procs)
                    bar.set_postfix_str(", ".join(running))
            except KeyboardInterrupt:
                interrupted = True
                for f in pending:
                    f.cancel()
                self.stop()
        bar.close()
        self.state["wall_s"] = self.state.get("wall_s", 0.0) + time.perf_counter() - t0
        self.state["cores"] = os.cpu_count()
        self.state["workers"] = cfg.workers
        self.refresh()
        self.save()
        write_report(self.out, self.state, self.items)
        self.summary(interrupted)
        if cfg.browser_check:
            check = browser_check(self.out / "report.html", self.out / "report.png")
            write_json(self.out / "browser_check.json", check)
            print(f"browser check: {check['images_loaded']}/{check['images']} images loaded, "
                  f"{len(check['overflowing'])} overflowing element(s); screenshot {self.out}/report.png")  # fmt: skip
            if not check["ok"]:
                return 1
        if interrupted:
            print(f"interrupted; finished items are kept in {self.out}/{STATE} - rerun the same command to resume")
            return 130
        return 0 if all(self.state["items"].get(i.key, {}).get("status") in ("done", "skipped")
                        for i in self.items) else 1  # fmt: skip

    def summary(self, interrupted: bool) -> None:
        items = self.state["items"]
        print(f"{'item':<10} {'thesis':<22} {'verdict':<26} {'wall':>7}")
        for i in self.items:
            rec = items.get(i.key, {})
            rows = [Row(**r) for r in rec.get("rows", [])]
            v = item_verdict(rec, rows)
            wall = f"{rec['wall_s']:.0f} s" if "wall_s" in rec else "-"
            print(f"{i.key:<10} {i.thesis:<22} {v:<26} {wall:>7}")
        total = self.state.get("wall_s", 0.0)
        print(f"{total / 60:.1f} min in all ({'interrupted' if interrupted else 'done'}); report: "
              f"{self.out}/report.html, {self.out}/report.md")  # fmt: skip


def _previous(path: Path) -> dict:
    """The state of an earlier run into the same folder ({} when none); a damaged one is refused by name."""
    if not path.exists():
        return {}
    try:
        old = json.loads(path.read_text())
    except (json.JSONDecodeError, UnicodeDecodeError) as e:
        raise UserError(f"{path}: not a reproduce record ({e}); remove it to start over, or use a new --out") from None
    if not isinstance(old, dict) or old.get("schema") != SCHEMA or not isinstance(old.get("items"), dict):
        raise UserError(f"{path}: not a {SCHEMA} record; remove it to start over, or use a new --out")
    return old


def cmd_reproduce(cfg: ReproduceConfig) -> int:
    return Reproduction(cfg).run()
