"""Shared output of the benchmark scripts: the machine, a results table and the JSON file."""

from __future__ import annotations

import json
import os
import platform
from pathlib import Path


def machine() -> dict:
    return {"cpus": os.cpu_count(), "python": platform.python_version()}


def report(rows: list[tuple[str, str, str]], results: dict, out: str, footer: str | None = None) -> None:
    """Print ``(benchmark, result, target)`` rows as a table and write ``results`` to ``out`` (JSON)."""
    w = max(len(r[0]) for r in rows)
    print(f"\n{'benchmark'.ljust(w)}  result  [target]")
    for r in rows:
        print(f"{r[0].ljust(w)}  {r[1]}  [{r[2]}]")
    if footer:
        print(footer)
    Path(out).parent.mkdir(parents=True, exist_ok=True)
    Path(out).write_text(json.dumps(results, indent=2))
    print(f"wrote {out}")
