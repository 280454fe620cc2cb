"""Locomotion (issue 5): executor, policies, face detection, stepwise controller, crater stages, co-evolution."""

import json
import subprocess
import sys
import time

import numpy as np
import pytest

from superball.control.gaits import (
    LENGTH_RANGE,
    SineClusters,
    StepSignals,
    equilateral_clusters,
    length_bounds,
    load_policy,
    save_policy,
)
from superball.control.stepwise import load_configs, load_timing
from superball.estimation import faces
from superball.estimation.faces import FaceClassifier, collect, train
from superball.learning.coevolution import CoevoConfig, run
from superball.learning.crater import CraterConfig, perturb, run_study
from superball.learning.executor import EpisodeJob, evaluate
from superball.learning.stepwise_search import SearchSettings, try_configuration
from superball.model import get_robot
from superball.physics.mujoco_sim import Simulator
from superball.physics.rollout import SimSpec


@pytest.fixture(scope="module")
def v2():
    return get_robot("superball-v2")


def _sine_jobs(robot, n, seed=0):
    rng = np.random.default_rng(seed)
    return [EpisodeJob(f"e{i}", SineClusters.from_vector(robot, SineClusters.unit_to_physical(rng.random(32))), seed=i)
            for i in range(n)]  # fmt: skip


def test_clusters_are_the_eight_equilateral_faces(v1, v2):
    cl = equilateral_clusters(v2)
    assert len(cl) == 8 and all(len(c) == 3 for c in cl)
    assert sorted(m for c in cl for m in c) == list(range(24))  # every cable in exactly one equilateral face
    with pytest.raises(ValueError, match="not actuated"):
        equilateral_clusters(v1)


def test_sine_policy_follows_eq_6_1(v2):
    x = np.tile([0.2, 0.5, 0.3, 0.1], 8)  # every cluster: A = 0.2 L0, f = 0.5 Hz, phi = 0.3 rad, D = 0.1 L0
    x[4:8] = [0.1, 1.5, -1.0, 0.0]  # cluster 1: three periods in 2 s
    pol = SineClusters.from_vector(v2, x)
    tg = pol.targets(0.1, 100)
    k = pol.clusters[0][0]
    t = np.arange(100) * 0.1
    np.testing.assert_allclose(tg[:, k], pol.nominal[k] * (1 + 0.2 * np.sin(2 * np.pi * 0.5 * t + 0.3) + 0.1))
    np.testing.assert_allclose(tg[:20], tg[20:40], atol=1e-12)  # period 1/f = 2 s = 20 steps
    big = SineClusters.from_vector(v2, np.tile([0.5, 1.0, 0.0, 0.5], 8))  # 1 + A + D up to 2: clamped
    assert np.all(big.targets(0.05, 40) <= np.asarray(big.nominal) * (1 + LENGTH_RANGE) + 1e-12)


def test_step_signals_are_periodic_with_n_equal_sub_intervals(v2):
    lo, hi = length_bounds(v2)
    vals = np.linspace(lo, hi, 5).T  # (24, 5)
    pol = StepSignals(tuple(map(tuple, vals)), period=4.0)
    tg = pol.targets(0.1, 120)
    np.testing.assert_array_equal(tg[:40], tg[40:80])  # period 4 s
    for j in range(5):  # sub-interval j covers [0.8 j, 0.8 (j + 1)) s
        np.testing.assert_array_equal(tg[8 * j : 8 * (j + 1)], np.repeat(vals[:, j][None], 8, axis=0))
    np.testing.assert_array_equal(pol(4.0 + 0.85), vals[:, 1])


def test_policy_file_round_trip_and_errors(tmp_path, v1, v2):
    pol = SineClusters.from_vector(v2, SineClusters.unit_to_physical(np.random.default_rng(1).random(32)))
    p = save_policy(tmp_path / "p.json", pol, v2.name)
    assert load_policy(p, v2) == pol
    with pytest.raises(ValueError, match="drives 24 motors"):
        load_policy(p, v1)
    (tmp_path / "bad.json").write_text('{"kind": "neural"}')
    with pytest.raises(ValueError, match="field 'kind'"):
        load_policy(tmp_path / "bad.json")
    (tmp_path / "trunc.json").write_text('{"kind": "step_signals", "values": [[1.0')
    with pytest.raises(ValueError, match="not valid JSON"):
        load_policy(tmp_path / "trunc.json")


def test_executor_pool_equals_sequential(v2):
    spec = SimSpec(v2)
    jobs = _sine_jobs(v2, 4)
    seq, f1 = evaluate(spec, jobs, 3.0, workers=1, progress=None)
    pool, f2 = evaluate(spec, jobs, 3.0, workers=2, progress=None)
    assert not f1 and not f2
    assert [o.key for o in pool] == [j.key for j in jobs]
    assert seq == pool  # bit-identical outcomes, paths included


def test_executor_stops_at_distance_and_flags_infeasible(v2):
    spec = SimSpec(v2)
    job = _sine_jobs(v2, 1, seed=3)
    free, _ = evaluate(spec, job, 6.0, workers=1, progress=None)
    d = free[0].max_distance
    stop, _ = evaluate(spec, job, 6.0, stop_distance=d / 2, workers=1, progress=None)
    assert stop[0].reached and stop[0].duration < free[0].duration and stop[0].max_distance >= d / 2
    tight, _ = evaluate(spec, job, 6.0, tension_limit=1.0, workers=1, progress=None)
    assert not tight[0].feasible and tight[0].score == 0.0


KILL_SCRIPT = """
import sys, numpy as np
from superball.model import get_robot
from superball.physics.rollout import SimSpec
from superball.learning.executor import EpisodeJob, evaluate
from superball.control.gaits import SineClusters
r = get_robot("superball-v2")
rng = np.random.default_rng(0)
jobs = [EpisodeJob(f"e{i}", SineClusters.from_vector(r, SineClusters.unit_to_physical(rng.random(32))), seed=i)
        for i in range(int(sys.argv[2]))]
evaluate(SimSpec(r), jobs, 4.0, workers=1, checkpoint=sys.argv[1], progress=None)
"""


def test_killed_study_resumes_without_repeating_episodes(tmp_path):
    ck = tmp_path / "episodes.jsonl"
    proc = subprocess.Popen([sys.executable, "-c", KILL_SCRIPT, str(ck), "60"])
    deadline = time.time() + 60
    while time.time() < deadline and (not ck.exists() or len(ck.read_text().splitlines()) < 3):
        time.sleep(0.05)
    proc.kill()
    proc.wait()
    before = ck.read_text().splitlines()
    done = [json.loads(x)["key"] for x in before if x.strip().endswith("}")]
    assert 3 <= len(done) < 60
    subprocess.run([sys.executable, "-c", KILL_SCRIPT, str(ck), "12"], check=True)
    after = [json.loads(x) for x in ck.read_text().splitlines() if x.strip()]
    keys = [e["key"] for e in after]
    assert sorted(set(keys)) == sorted(f"e{i}" for i in range(max(12, len(done))))  # every episode once
    assert len(keys) == len(set(keys))  # none repeated
    assert after[: len(done)] == [json.loads(x) for x in before[: len(done)]]


def test_face_classifier_held_out_accuracy_and_file(tmp_path, v1):
    clf = train(v1, samples_per_face=8, seed=0, progress=False)
    assert sorted(set(clf.y)) == list(range(20))
    X, y = collect(v1, 4, seed=5, progress=False)
    assert clf.accuracy(X, y) == 1.0  # thesis: 100 % on flat ground
    path = clf.save(tmp_path / "faces.npz")
    back = FaceClassifier.load(path, v1)
    np.testing.assert_array_equal(back.predict(X), clf.predict(X))
    (tmp_path / "junk.npz").write_bytes(b"not a zip")
    with pytest.raises(ValueError, match="not a superball face model"):
        FaceClassifier.load(tmp_path / "junk.npz")
    with pytest.raises(ValueError, match="trained for"):
        FaceClassifier.load(path, get_robot("superball-v2"))


def test_packaged_stepwise_configurations_tip_onto_the_next_ring_face(v1):
    configs = load_configs(None, v1)
    ring = v1.ring.faces
    assert sorted(configs) == sorted(ring)
    sim = Simulator(v1)
    for i, face in enumerate(ring):
        u = configs[face]
        assert np.all(u >= 0) and np.all(u <= 0.4 + 1e-9)  # v1 stroke
        r = try_configuration(sim, face, ring[(i + 1) % 6], u, SearchSettings())
        assert r["final_face"] == ring[(i + 1) % 6], (face, r)
        assert r["peak_tension"] < 250.0, (face, r)
    t = load_timing()
    assert t["move_time"] > 0 and t["relax_time"] >= 0


def test_two_stage_sampling_rules(tmp_path):
    rng = np.random.default_rng(0)
    x = SineClusters.unit_to_physical(rng.random(32))
    P = perturb(x, 0.005, 10, rng)
    assert P.shape == (10, 32)
    assert np.all(np.abs(P - x) <= 0.005 * np.abs(x) + 1e-15)
    assert np.all(P != x)
    U = SineClusters.unit_to_physical(rng.random((2000, 32)))
    lo = np.array([b[0] for b in SineClusters.BOUNDS] * 8)
    hi = np.array([b[1] for b in SineClusters.BOUNDS] * 8)
    assert np.all(U >= lo) and np.all(U <= hi)
    np.testing.assert_allclose(U.mean(axis=0), (lo + hi) / 2, atol=0.05 * (hi - lo).max())
    # a tiny study: generation 1 has exactly `perturbations` episodes per generation-0 success
    cfg = CraterConfig(gen0=6, perturbations=2, compare=0, cma_popsize=0, escape=1.0, duration=4.0)
    s = run_study(cfg, tmp_path / "crater", workers=1, progress=False)
    assert s["gen1"]["episodes"] == 2 * s["gen0"]["successes"]
    with pytest.raises(ValueError, match="other settings"):
        run_study(CraterConfig(gen0=7, compare=0, cma_popsize=0, duration=4.0), tmp_path / "crater", workers=1,
                  progress=False)  # fmt: skip


@pytest.mark.slow
def test_short_coevolution_improves_and_resumes(tmp_path):
    cfg = CoevoConfig(population=4, replace=2, evaluations=8, generations=6, duration=10.0, seed=0)
    s = run(cfg, tmp_path / "a", workers=1, progress=False)
    curve = json.loads((tmp_path / "a" / "state.json").read_text())["curve"]
    assert curve[-1]["mean_m"] > curve[0]["mean_m"]
    assert s["best_distance_m"] >= curve[0]["best_m"]
    # the same run stopped after 3 generations and resumed gives the same result
    run(CoevoConfig(**{**cfg.__dict__, "generations": 3}), tmp_path / "b", workers=1, progress=False)
    s2 = run(cfg, tmp_path / "b", resume=True, workers=1, progress=False)
    assert s2["best_distance_m"] == s["best_distance_m"]
    a = json.loads((tmp_path / "a" / "state.json").read_text())
    b = json.loads((tmp_path / "b" / "state.json").read_text())
    assert a["pops"] == b["pops"] and [c["mean_m"] for c in a["curve"]] == [c["mean_m"] for c in b["curve"]]
    gait = load_policy(tmp_path / "a" / "best_gait.json", get_robot("superball-v2"))
    assert isinstance(gait, StepSignals) and gait.period == 4.0


def test_failing_episode_is_reported_with_seed_and_does_not_stop_the_others(v2):
    spec = SimSpec(v2)
    good = _sine_jobs(v2, 2)
    bad = EpisodeJob("bad", StepSignals(((1.0, 1.1),) * 3, 2.0), seed=42)  # 3 motors for a 24-motor robot
    outs, failures = evaluate(spec, [good[0], bad, good[1]], 2.0, workers=1, progress=None)
    assert [o.key for o in outs] == ["e0", "e1"]
    assert len(failures) == 1 and failures[0].key == "bad"
    assert "seed=42" in failures[0].error and "targets must be 24" in failures[0].error
    assert "step_signals" in failures[0].error  # the policy parameters are named


def test_table61_rows_run_and_unknown_columns_are_refused(tmp_path):
    from superball.experiments.table61 import TrialSpec, run_table, run_trial

    r = run_trial(TrialSpec("gravity 200 %", "stepwise", seed=1, duration=8.0))
    assert r["error"] is None and r["distance_m"] > 0.3  # at least one flop in 8 s
    # the face-triggered gait keeps its momentum: further than the stepwise controller in the same trial
    # (15 s: its first roll starts from rest like the stepwise one's; 8 s gave 2.35 vs 2.02 m, 15 s 5.38 vs 3.55)
    roll = run_trial(TrialSpec("normal", "rolling", seed=1, duration=15.0))
    step = run_trial(TrialSpec("normal", "stepwise", seed=1, duration=15.0))
    assert roll["error"] is None and roll["distance_m"] > max(1.5, 1.2 * step["distance_m"]), (roll, step)
    with pytest.raises(ValueError, match="needs a policy file"):
        run_trial(TrialSpec("normal", "mdgps_full_6", seed=0, duration=1.0))
    with pytest.raises(ValueError, match="unknown conditions"):
        run_table(tmp_path, conditions=["mars"], progress=False)


@pytest.mark.slow
@pytest.mark.parametrize("sig", ["SIGTERM", "SIGKILL"])
def test_table61_stopped_by_a_signal_resumes_to_the_uninterrupted_table(tmp_path, sig):
    """Table 6.1's trials run through the study executor: stopped by SIGTERM (handled as Ctrl-C) or SIGKILL (nothing
    handled) once some trials are recorded, the same command resumes from trials.jsonl and writes the table of a run
    never stopped."""
    import json
    import os
    import signal
    import subprocess
    import sys
    import time
    from pathlib import Path

    from superball.cli import main

    argv = ["table61", "--conditions", "normal,rocky", "--controllers", "stepwise", "--trials", "4", "--duration", "4",
            "--workers", "2", "--quiet"]  # fmt: skip
    assert main([*argv, "--out", str(tmp_path / "whole")]) == 0
    cut = tmp_path / "cut"
    exe = str(Path(sys.executable).parent / "superball")
    proc = subprocess.Popen([exe, *argv, "--out", str(cut)], stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
    deadline = time.time() + 120
    while proc.poll() is None and time.time() < deadline:
        done = (cut / "trials.jsonl").read_text().count("\n") if (cut / "trials.jsonl").exists() else 0
        if done >= 2:
            break
        time.sleep(0.02)
    os.kill(proc.pid, getattr(signal, sig))
    code = proc.wait()
    assert code in ((130,) if sig == "SIGTERM" else (-signal.SIGKILL,)), code
    assert not (cut / "table61.json").exists()  # stopped before the table
    assert main([*argv, "--out", str(cut)]) == 0
    whole, resumed = (json.loads((tmp_path / r / "table61.json").read_text())["table"] for r in ("whole", "cut"))
    assert whole == resumed


def test_the_shipped_face_classifier_is_what_training_gives(v1):
    shipped = faces.shipped_classifier_file(v1)
    assert shipped is not None, "superball-v1's default classifier is not shipped"
    packaged = faces.FaceClassifier.load(shipped, v1)
    fresh = faces.train(v1, samples_per_face=20, seed=0, progress=False)
    # if this fails the model changed: re-ship faces.train(v1, 20, seed=0).save(shipped)
    assert packaged.robot == fresh.robot and np.array_equal(packaged.y, fresh.y)
    np.testing.assert_allclose(packaged.X, fresh.X, rtol=0, atol=1e-9)
    assert np.array_equal(faces.default_classifier(v1).X, packaged.X)  # the default is the shipped one
