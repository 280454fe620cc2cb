"""Long commands stopped by a signal resume to the result of a run never stopped.

Each command runs as a user runs it (``superball ...`` in its own process), is sent SIGTERM (handled as Ctrl-C,
exit 130) or SIGKILL (nothing handled, nothing flushed) once its checkpoint shows progress, and is then run again
with the same options (``--resume`` where the command has it); its result files must equal those of a run never
stopped. ``rl train``, ``rl distill`` and ``table61`` have theirs beside their other tests."""

from __future__ import annotations

import json
import os
import signal
import subprocess
import sys
import time
from collections.abc import Callable
from pathlib import Path

import numpy as np
import pytest

from superball.cli import main

EXE = str(Path(sys.executable).parent / "superball")


def _lines(path: Path) -> int:
    return path.read_text().count("\n") if path.exists() else 0


def _iterations(path: Path) -> int:
    try:
        return len(json.loads(path.read_text()).get("history", []))
    except (OSError, ValueError):
        return 0


def _without_times(value):
    """``value`` with every wall-clock entry (a key naming wall time, seconds of a phase) left out."""
    if isinstance(value, dict):
        return {k: _without_times(v) for k, v in value.items() if "wall" not in k and k != "phase_s"}
    if isinstance(value, list):
        return [_without_times(v) for v in value]
    return value


def _stopped_then_resumed(tmp_path: Path, sig: str, argv: list[str], progress: Callable[[Path], bool],
                          resume: list[str]) -> tuple[Path, Path]:  # fmt: skip
    """Run ``argv`` whole into ``tmp_path/whole``; run it into ``tmp_path/cut``, send ``sig`` once ``progress`` of the
    folder holds, then run it again with ``resume`` added. Returns both folders."""
    whole, cut = tmp_path / "whole", tmp_path / "cut"
    assert main([*argv, "--out", str(whole)]) == 0
    proc = subprocess.Popen([EXE, *argv, "--out", str(cut)], stdout=subprocess.DEVNULL, stderr=subprocess.PIPE)
    deadline = time.time() + 300
    while proc.poll() is None and time.time() < deadline and not progress(cut):
        time.sleep(0.02)
    assert proc.poll() is None, "the run ended before the signal: make it longer"
    os.kill(proc.pid, getattr(signal, sig))
    _, err = proc.communicate(timeout=300)
    assert proc.returncode == (130 if sig == "SIGTERM" else -signal.SIGKILL), err.decode()[-2000:]
    assert not (cut / "summary.json").exists()  # stopped before the end
    assert main([*argv, *resume, "--out", str(cut)]) == 0
    return whole, cut


@pytest.mark.slow
@pytest.mark.parametrize("sig", ["SIGTERM", "SIGKILL"])
def test_mdgps_stopped_by_a_signal_resumes_to_the_run_never_stopped(tmp_path, sig):
    """Stopped in its second iteration, ``mdgps train --resume`` redoes it from the first iteration's checkpoint:
    the same history, the same whole state (local policies, priors, snapshots, generator) and the same network."""
    argv = ["mdgps", "train", "--conditions", "2", "--steps", "5", "--samples", "2", "--epochs", "2", "--init",
            "nominal", "--hidden", "16", "--hidden", "16", "--prior-tuples", "200", "--iterations", "4", "--quiet"]  # fmt: skip
    whole, cut = _stopped_then_resumed(tmp_path, sig, argv, lambda d: _iterations(d / "state.json") >= 1, ["--resume"])
    a, b = (json.loads((d / "summary.json").read_text()) for d in (whole, cut))
    assert _without_times(a["history"]) == _without_times(b["history"]) and len(a["history"]) == 4
    for name in ("state.npz", "policy.npz"):
        with np.load(whole / name) as za, np.load(cut / name) as zb:
            assert sorted(za.files) == sorted(zb.files)
            assert all(np.array_equal(za[k], zb[k]) for k in za.files), name


@pytest.mark.slow
@pytest.mark.parametrize("sig", ["SIGTERM", "SIGKILL"])
def test_coevolution_stopped_by_a_signal_resumes_to_the_run_never_stopped(tmp_path, sig):
    """Stopped once a generation is saved, ``coevolve --resume`` ends with the populations, curve and best gait of
    a run never stopped."""
    argv = ["coevolve", "--population", "4", "--replace", "2", "--evaluations", "8", "--generations", "4",
            "--duration", "4", "--workers", "2", "--quiet"]  # fmt: skip
    whole, cut = _stopped_then_resumed(tmp_path, sig, argv, lambda d: _lines(d / "episodes.jsonl") >= 10, ["--resume"])
    a, b = (json.loads((d / "state.json").read_text()) for d in (whole, cut))
    assert a["pops"] == b["pops"] and _without_times(a["curve"]) == _without_times(b["curve"])
    assert (whole / "best_gait.json").read_text() == (cut / "best_gait.json").read_text()


@pytest.mark.slow
@pytest.mark.parametrize("sig", ["SIGTERM", "SIGKILL"])
def test_crater_stopped_by_a_signal_resumes_to_the_run_never_stopped(tmp_path, sig):
    """Stopped once some episodes are recorded, the same ``crater`` command takes them from ``episodes.jsonl`` and
    ends with the summary of a run never stopped."""
    argv = ["crater", "--gen0", "8", "--perturbations", "1", "--compare", "0", "--cma-popsize", "0", "--duration",
            "3", "--workers", "2", "--quiet"]  # fmt: skip
    whole, cut = _stopped_then_resumed(tmp_path, sig, argv, lambda d: _lines(d / "episodes.jsonl") >= 3, [])
    a, b = (json.loads((d / "summary.json").read_text()) for d in (whole, cut))
    assert _without_times(a) == _without_times(b)
