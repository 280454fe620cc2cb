"""The study executor: same results in a pool, sequentially and on Ray; failures and resume."""

import importlib.util
from pathlib import Path

import numpy as np
import pytest

from superball.parallel import Checkpoint, run_tasks


def _noisy_sum(seed: int, n: int) -> float:
    if seed == 3:
        raise ValueError("seed 3 is bad on purpose")
    return float(np.random.default_rng(seed).normal(size=n).sum())


TASKS = [(s, (s, 1000)) for s in range(8)]


def test_pool_equals_sequential_and_failures_are_reported(tmp_path):
    seq, fail_seq = run_tasks(_noisy_sum, TASKS, workers=1, progress=None)
    pool, fail_pool = run_tasks(_noisy_sum, TASKS, workers=2, progress=None, checkpoint=tmp_path / "c.jsonl")
    assert seq == pool and list(pool) == [str(s) for s in range(8) if s != 3]
    assert [f.key for f in fail_seq] == ["3"] and "bad on purpose" in fail_pool[0].error
    entries = Checkpoint(tmp_path / "c.jsonl").load()
    assert entries["3"]["error"].startswith("ValueError") and "(3, 1000)" in entries["3"]["args"]


def test_resume_skips_finished_and_recorded_failures(tmp_path):
    path = tmp_path / "c.jsonl"
    run_tasks(_noisy_sum, TASKS[:5], workers=1, progress=None, checkpoint=path)
    calls = []

    def counting(seed, n):
        calls.append(seed)
        return _noisy_sum(seed, n)

    res, fails = run_tasks(counting, TASKS, workers=1, progress=None, checkpoint=path)
    assert calls == [5, 6, 7] and len(res) == 7 and len(fails) == 1
    res2, _ = run_tasks(counting, TASKS, workers=1, progress=None, checkpoint=path, retry_failed=True)
    assert calls[-1] == 3 and res2 == res


def test_duplicate_keys_rejected():
    with pytest.raises(ValueError, match="unique"):
        run_tasks(_noisy_sum, [(1, (1, 2)), (1, (1, 3))], progress=None)


@pytest.mark.slow
@pytest.mark.skipif(importlib.util.find_spec("ray") is None, reason="ray not installed")
def test_ray_gives_the_same_drops_as_the_pool():
    import ray

    from superball.landing.drop import DropConfig
    from superball.landing.orientations import _drop_task, sample_orientations
    from superball.model import builtin

    probe = builtin("probe", rod_length=4.0)
    tasks = [(i, (probe, tuple(q), DropConfig())) for i, q in enumerate(sample_orientations(3, seed=5))]
    try:
        res, fails = run_tasks(_drop_task, tasks, ray_address="local", progress=None)
    finally:
        ray.shutdown()
    pool, _ = run_tasks(_drop_task, tasks, workers=2, progress=None)
    assert not fails and res == pool


@pytest.mark.slow
@pytest.mark.skipif(importlib.util.find_spec("ray") is None, reason="ray not installed")
def test_ray_gives_the_same_episodes_as_sequential():
    import numpy as np
    import ray

    from superball.control.gaits import SineClusters
    from superball.learning.executor import EpisodeJob, evaluate
    from superball.model import builtin
    from superball.physics.rollout import SimSpec

    robot = builtin("superball-v2")
    rng = np.random.default_rng(4)
    jobs = [EpisodeJob(f"e{i}", SineClusters.from_vector(robot, SineClusters.unit_to_physical(rng.random(32))), seed=i)
            for i in range(3)]  # fmt: skip
    spec = SimSpec(robot)
    try:
        on_ray, fails = evaluate(spec, jobs, 3.0, ray_address="local", progress=None)
    finally:
        ray.shutdown()
    seq, _ = evaluate(spec, jobs, 3.0, workers=1, progress=None)
    assert not fails and on_ray == seq


def test_a_torn_last_line_is_cut_before_the_next_record(tmp_path):
    """A run killed (or out of disk) mid-write leaves half a line; the next append must not glue its record to it."""
    from superball.parallel import Checkpoint

    ck = Checkpoint(tmp_path / "done.jsonl")
    ck.append({"key": "a", "value": 1})
    with open(ck.path, "ab") as f:
        f.write(b'{"key": "b", "val')  # torn
    assert set(ck.load()) == {"a"}
    ck.append({"key": "c", "value": 3})
    assert ck.load() == {"a": {"key": "a", "value": 1}, "c": {"key": "c", "value": 3}}
    assert ck.path.read_bytes().count(b"\n") == 2


def test_an_unreachable_ray_address_is_refused_quickly():
    import time

    from superball.errors import UserError
    from superball.parallel import check_reachable

    t0 = time.perf_counter()
    with pytest.raises(UserError, match="--ray '127.0.0.1:1': no answer"):
        check_reachable("127.0.0.1:1")  # nothing listens on port 1
    with pytest.raises(UserError, match="HOST:PORT"):
        check_reachable("my-cluster")
    assert time.perf_counter() - t0 < 12


def _descendants(pid: int) -> set[int]:
    """Every process below ``pid`` (Linux /proc)."""
    children: dict[int, list[int]] = {}
    for stat in Path("/proc").glob("[0-9]*/stat"):
        try:
            fields = stat.read_text().rsplit(")", 1)[1].split()
        except OSError:
            continue
        children.setdefault(int(fields[1]), []).append(int(stat.parent.name))
    out, todo = set(), [pid]
    while todo:
        for c in children.get(todo.pop(), []):
            out.add(c)
            todo.append(c)
    return out


@pytest.mark.skipif(not Path("/proc/self/stat").exists(), reason="reads the process tree from Linux's /proc")
def test_the_workers_of_a_killed_study_end_with_it(tmp_path):
    """A study SIGKILLed (nothing of it runs) leaves no process behind: its pool workers (each waiting in a
    task) and the fork server they came from end within seconds."""
    import signal
    import subprocess
    import sys
    import time

    code = ("import time\nfrom superball.parallel import run_tasks\n"
            "run_tasks(time.sleep, [(k, (60,)) for k in range(4)], workers=2, progress=None)\n")  # fmt: skip
    proc = subprocess.Popen([sys.executable, "-c", code])
    deadline = time.time() + 60
    while len(_descendants(proc.pid)) < 3 and time.time() < deadline:  # the fork server and two workers
        time.sleep(0.05)
    below = _descendants(proc.pid)
    assert len(below) >= 3, below
    proc.send_signal(signal.SIGKILL)
    proc.wait()
    deadline = time.time() + 10
    while any(Path(f"/proc/{p}").exists() and "Z" not in _state(p) for p in below) and time.time() < deadline:
        time.sleep(0.05)
    left = [p for p in below if Path(f"/proc/{p}").exists() and "Z" not in _state(p)]
    assert not left, f"processes left behind: {left}"


def _state(pid: int) -> str:
    try:
        return Path(f"/proc/{pid}/stat").read_text().rsplit(")", 1)[1].split()[0]
    except OSError:
        return "Z"
