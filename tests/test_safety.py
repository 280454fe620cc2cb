"""Spring-net statics and the safety layer (issue 6, first part)."""

import numpy as np
import pytest

from superball.control.packaged import resolve
from superball.control.safety import (
    SafeActionIndex,
    SafeController,
    SafetyModel,
    boundary_samples,
    build_database,
    load_database,
    parse_safety,
)
from superball.errors import UserError
from superball.physics.mjcf import World
from superball.physics.mujoco_sim import Simulator
from superball.physics.springnet import G, SpringNet, Support


def test_nominal_rest_lengths_give_the_design_pretension(v1):
    net = SpringNet(v1)
    eq = net.equilibrium(net.rest)
    assert eq.converged.all()
    np.testing.assert_allclose(eq.tension[0], 100.0, atol=0.05)  # 100 N in every cable (A.1.2)
    np.testing.assert_allclose(eq.nodes[0], v1.node_positions, atol=1e-4)


def test_equilibrium_matches_mujoco_settled_tensions_without_gravity(v1):
    net = SpringNet(v1)
    mp = np.random.default_rng(0).uniform(0.0, 0.4, (2, 12))
    eq = net.equilibrium(net.rest_lengths(mp))
    assert eq.converged.all()
    sim = Simulator(v1, world=World(gravity_scale=0.0))
    for i in range(2):
        sim.reset(height=1.0, settle=False)
        for _ in range(300):  # 30 s: motors reach their targets, the structure comes to rest
            state = sim.step(sim.nominal_rest - mp[i])
        assert np.abs(state.cable_tension - eq.tension[i]).max() < 0.5  # N, of 130-360 N tensions
    # equilibrium: zero net force on every node (bars carry the cable forces)
    assert eq.residual.max() < 1e-3


def test_on_the_ground_the_supports_carry_the_weight_and_every_face_is_found(v1):
    """Nominal lengths on flat ground: on each of v1's 20 hull faces the ground forces add up to the weight, act only
    on that face's three end caps, and the net's tensions rise from the 100 N pretension (the weight loads it)."""
    net = SpringNet(v1)
    free = net.equilibrium(net.rest)
    res = net.resting(net.rest[None], free.nodes, Support(G))
    assert len(res.face) == 20 and res.stays.all() and res.equilibrium.converged.all()
    np.testing.assert_allclose(res.ground_force.sum(axis=1), v1.total_mass * G, rtol=1e-6)
    for m, face in enumerate(res.face):
        assert len(face) == 3 and set(np.flatnonzero(res.ground_force[m] > 0)) == set(face)
    assert (res.equilibrium.tension.max(axis=1) > 120).all() and (res.equilibrium.tension.min(axis=1) > 0).all()
    assert SafetyModel(v1).max_tension(np.zeros((1, 12)))[0][0] == pytest.approx(res.equilibrium.tension.max())


def test_ground_statics_match_mujoco_settled_tensions_on_the_ground(v1):
    """Configurations at the free-floating limit (250 N), driven to on the ground in MuJoCo and left to settle:
    the largest tension of the face the robot ends on is the statics' for that face within 5 N (measured: within
    2.2 N over 8 configurations), and above the free-floating check's. MuJoCo's contacts have friction, the statics'
    none: single cables of a face without a cable side differ by up to ~17 N, the largest tension far less."""
    free = SafetyModel(v1, statics="free")
    pts, tens = boundary_samples(free, 12, seed=3)
    edge = pts[:12][tens[:12] > 249.0][:4]
    net = free.net
    rest = net.rest_lengths(edge)
    eq = net.equilibrium(rest)
    res = net.resting(rest, eq.nodes, Support(G), max_iter=100)
    sim = Simulator(v1)
    rng = np.random.default_rng(0)
    for b in range(len(edge)):
        sim.reset(face=int(rng.integers(len(sim.faces))))
        for _ in range(60):  # 6 s: the motors reach their targets, the robot comes to rest
            state = sim.step(rest[b, net.motor_index])
        tension = np.mean([sim.step(rest[b, net.motor_index]).cable_tension for _ in range(20)], axis=0)
        down = {int(c[1:]) for c in state.contacts if c.startswith("n")}
        (m,) = [m for m in np.flatnonzero(res.config == b) if set(res.face[m]) == down]
        assert res.equilibrium.converged[m]
        assert abs(tension.max() - res.equilibrium.tension[m].max()) < 5.0
        assert tension.max() > free.limit + 2.0  # standing on a face, above the free-floating check's 250 N


def test_the_ground_check_refuses_what_only_the_free_floating_check_passes(v1):
    """The default check (on the ground, every face) is stricter than the thesis's free-floating one: configurations
    at the free-floating boundary fail it, and its own database's entries pass both."""
    free, ground = SafetyModel(v1, statics="free"), SafetyModel(v1)
    pts, tens = boundary_samples(free, 20, seed=5)
    near = pts[tens > 245.0]
    assert len(near) and not ground.is_safe(near).any() and free.is_safe(near).all()
    g_pts, g_tens = boundary_samples(ground, 20, seed=5)
    assert ground.is_safe(g_pts).all() and free.is_safe(g_pts).all() and g_tens.max() > 0.97 * ground.limit
    with pytest.raises(UserError, match="statics"):
        SafetyModel(v1, statics="floor")


def test_boundary_samples_are_safe_and_reach_the_limit(v1):
    model = SafetyModel(v1)
    pts, tens = boundary_samples(model, 60, seed=3)
    assert len(pts) >= 60 and np.all(tens < model.limit)
    assert model.is_safe(pts).all()
    assert tens.max() > 0.98 * model.limit  # the bisection gets to the boundary


def test_the_shipped_database_is_the_thesis_check_and_its_entries_pass_it(v1):
    folder, mode = parse_safety("ray:packaged:safety-free-v1")
    assert mode == "ray" and folder == resolve("packaged:safety-free-v1") and folder.is_dir()
    data, manifest = load_database("packaged:safety-free-v1", v1)  # digests, travel, robot checked on load
    assert (manifest["statics"], manifest["limit_N"], manifest["count"], len(data)) == ("free", 250.0, 10000, 10000)
    model = SafetyModel.of_database(v1, manifest)
    rows = np.random.default_rng(0).choice(len(data), 300, replace=False)
    tens = model.max_tension(data[rows].astype(float), ground=False)[0]
    assert np.all(tens < 250.0) and tens.max() > 245.0  # inside the set, and the bisection reached its boundary


@pytest.mark.slow
def test_the_shipped_database_is_what_safety_build_gives_afresh(v1, tmp_path):
    build_database(v1, tmp_path / "db", rays=2000, chunk=2000, workers=1, progress=False, statics="free")
    fresh = np.load(tmp_path / "db" / "chunk-0.npy")
    shipped = np.load(resolve("packaged:safety-free-v1") / "chunk-0.npy")
    np.testing.assert_allclose(fresh, shipped, rtol=0, atol=1e-6)


def test_index_returns_the_exact_l1_neighbour_on_a_small_database(v1):
    rng = np.random.default_rng(1)
    data = rng.uniform(0, 0.4, (300, 12)).astype(np.float32)
    idx = SafeActionIndex(data)  # small: exact flat L1 scan
    q = rng.uniform(0, 0.4, (50, 12))
    near, d = idx.query(q)
    brute = np.abs(data[None] - q[:, None].astype(np.float32)).sum(-1)
    np.testing.assert_allclose(d, brute.min(axis=1), rtol=1e-5)
    np.testing.assert_array_equal(near, data[brute.argmin(axis=1)])
    assert idx.recall(q) == 1.0


def test_safe_controller_emits_only_safe_commands(v1, tmp_path):
    model = SafetyModel(v1)
    manifest = build_database(v1, tmp_path / "db", rays=200, chunk=100, workers=1, progress=False)
    data, man = load_database(tmp_path / "db", v1)
    assert len(data) == manifest["count"] == man["count"] >= 200
    wrapped = SafeController(lambda t, s: model.nominal - np.random.default_rng(int(t)).uniform(0, 0.4, 12), model,
                             SafeActionIndex(data))  # fmt: skip
    out = np.array([model.nominal - wrapped(float(t)) for t in range(40)])
    assert model.is_safe(out).all()
    assert wrapped.replaced > 0  # random commands are mostly unsafe
    with pytest.raises(ValueError, match="not a safety database"):
        load_database(tmp_path)


def test_the_database_records_the_index_the_layer_searches_with(v1, tmp_path):
    """``safety bench --save`` writes the index settings into database.json; every safety layer of
    that folder then builds its index with them; a bad record is refused with the field named."""
    import json

    from superball.cli import main
    from superball.control.safety import index_settings, index_tag, safe_wrapper

    db = tmp_path / "db"
    build_database(v1, db, rays=200, chunk=100, workers=1, progress=False)
    assert index_settings(db) == {} and safe_wrapper(None, v1, db).index.M == 16  # no record: the defaults
    assert index_tag(db) == ""  # trial keys of runs without a record stay as they were
    args = ["safety", "bench", "--database", str(db), "--M", "32", "--ef", "24", "--ef-construction", "100",
            "--queries", "20", "--save"]  # fmt: skip
    assert main(args) == 0
    assert index_settings(f"ray:{db}") == {"kind": "hnsw", "M": 32, "ef": 24, "ef_construction": 100}
    assert index_tag(db) == '|index{"M":32,"ef":24,"ef_construction":100,"kind":"hnsw"}'  # trials are not reused
    layer = safe_wrapper(None, v1, f"ray:{db}")
    assert (layer.index.M, layer.index.ef, layer.index.ef_construction, layer.mode) == (32, 24, 100, "ray")
    assert safe_wrapper(None, v1, db, ef=40).index.ef == 40  # an explicit option wins over the record
    manifest = json.loads((db / "database.json").read_text())
    for bad, match in (({"M": "32"}, "M = '32'"), ({"kind": "flat"}, "kind = 'flat'"), ({"depth": 3}, "allowed keys")):
        (db / "database.json").write_text(json.dumps({**manifest, "index": bad}))
        with pytest.raises(ValueError, match=match):
            safe_wrapper(None, v1, db)


def test_inverted_file_index_recall_against_exact_search():
    rng = np.random.default_rng(2)
    data = rng.uniform(0, 0.4, (6000, 12))
    idx = SafeActionIndex(data, nprobe=10**6, kind="ivf")  # every cell probed: must equal exact search
    q = rng.uniform(0, 0.4, (100, 12))
    assert idx.recall(q) == 1.0
    fast = SafeActionIndex(data, nprobe=4, kind="ivf")
    assert 0.2 < fast.recall(q) <= 1.0  # approximate, measured
    graph = SafeActionIndex(data, ef=512)  # HNSW with a wide search: (almost) exact
    assert graph.recall(q) >= 0.98
    assert SafeActionIndex(data, ef=8).recall(q) < graph.recall(q)
    with pytest.raises(ValueError, match="kind = 'x'"):
        SafeActionIndex(data, kind="x")


def test_single_queries_match_batched_ones_and_bad_settings_are_refused(tmp_path):
    rng = np.random.default_rng(3)
    data = rng.uniform(0, 0.4, (4000, 12))
    idx = SafeActionIndex(data, M=32, ef=32, ef_construction=400)
    q = rng.uniform(0, 0.4, (20, 12))
    near, d = idx.query(q)
    for k in range(len(q)):  # the preallocated single-query path returns what the batch does
        n1, d1 = idx.query(q[k])
        assert np.array_equal(n1[0], near[k]) and d1[0] == d[k]
    with pytest.raises(ValueError, match="ef_construction = 0"):
        SafeActionIndex(data, ef_construction=0)
    from superball.experiments.safety import load_queries

    np.save(tmp_path / "q.npy", q)
    assert load_queries(tmp_path / "q.npy", 12).shape == (20, 12)
    with pytest.raises(ValueError, match=r"expected a finite \(n, 24\) array"):
        load_queries(tmp_path / "q.npy", 24)
    (tmp_path / "bad.npy").write_text("not numpy")
    with pytest.raises(ValueError, match="not a .npy array"):
        load_queries(tmp_path / "bad.npy", 12)


def test_ray_mode_scales_unsafe_commands_towards_nominal_until_safe(v1, tmp_path):
    """``ray:DIR``: an unsafe command becomes ``s x command`` (motor positions) with the largest safe
    s on the 1/64 grid; it is exactly safe and on the segment to nominal; safe commands pass
    unchanged; specs parse. (Whether it lies closer than the nearest database action depends on the
    command: on the policies' unsafe commands it does, by far, see ``superball safety queries``.)"""
    from superball.control.safety import parse_safety, safe_wrapper

    model = SafetyModel(v1)
    build_database(v1, tmp_path / "db", rays=200, chunk=100, workers=1, progress=False)
    assert parse_safety(f"ray:{tmp_path / 'db'}") == (tmp_path / "db", "ray")
    assert parse_safety(tmp_path / "db") == (tmp_path / "db", "nearest")
    rng = np.random.default_rng(4)
    cmds = model.nominal - rng.uniform(0, 0.4, (15, 12))
    ray = safe_wrapper(lambda t, s: cmds[int(t)], v1, f"ray:{tmp_path / 'db'}")
    near = safe_wrapper(lambda t, s: cmds[int(t)], v1, tmp_path / "db")
    for k in range(len(cmds)):
        mp = model.nominal - cmds[k]
        r, n = model.nominal - ray(float(k)), model.nominal - near(float(k))
        assert model.is_safe(np.array([r, n])).all()
        if model.is_safe(mp[None])[0]:
            assert np.allclose(r, mp) and np.allclose(n, mp)
            continue
        s = r @ mp / (mp @ mp)
        assert np.allclose(r, s * mp) and 0 <= s < 1  # on the segment from nominal to the command
        assert s == 63 / 64 or not model.is_safe((min(s + 1 / 64, 1.0) * mp)[None])[0]  # the grid's last safe point
    assert ray.replaced == near.replaced > 0 and ray.moved_l1 > 0
    with pytest.raises(ValueError, match="safety mode = 'x'"):
        SafeController(None, model, None, mode="x")


def test_reach_mode_cuts_commands_to_one_period_of_motor_travel_which_moves_the_motors_alike(v1, tmp_path):
    """``reach:DIR``: a command beyond one control period of motor travel is cut to where the rate-limited
    motors get by the next command; the motors move exactly as under the far command (the cut is not a
    replacement), and a reachable command that is unsafe is replaced as in ``ray``."""
    from superball.control.safety import REACH_PERIOD, parse_safety, safe_wrapper
    from superball.physics.mujoco_sim import Simulator

    build_database(v1, tmp_path / "db", rays=100, chunk=100, workers=1, progress=False)
    assert parse_safety(f"reach:{tmp_path / 'db'}") == (tmp_path / "db", "reach")
    lo, hi = Simulator(v1).rest_limits
    far = np.where(np.arange(12) % 2 == 0, lo, hi)  # the ends of the stroke: full speed on every motor
    layer = safe_wrapper(lambda t, s: far, v1, f"reach:{tmp_path / 'db'}")
    sims = [Simulator(v1), Simulator(v1)]
    states = [sim.reset(seed=0) for sim in sims]
    step = np.array([c.motor.max_speed for c in v1.motors]) * REACH_PERIOD
    for _ in range(3):
        cut = layer(0.0, states[1])
        moved = np.abs((layer.model.nominal - cut) - states[1].motor_position)
        assert np.all(moved <= step + 1e-12)  # within one period of travel of where the motors are
        if layer.replaced:
            break
        states = [sims[0].step(far), sims[1].step(cut)]
        assert np.allclose(states[0].rest_length, states[1].rest_length, atol=1e-12, rtol=0)
    assert layer.calls == 3 and layer.replaced == 0  # the first periods from rest stay safe
    unsafe = safe_wrapper(lambda t, s: far, v1, f"reach:{tmp_path / 'db'}")
    hot = sims[1]
    for _ in range(12):  # keep pulling until the reachable configuration is statically unsafe
        state = hot.step(far)
    out = unsafe(0.0, state)
    assert layer.model.is_safe((layer.model.nominal - out)[None])[0]
    assert unsafe.replaced == 1 and unsafe.moved_l1 > 0


def test_stop_mode_stops_the_motors_at_the_edge_of_the_safe_set_on_their_way_to_the_command(v1, tmp_path):
    """``stop:DIR``: commands are cut as in ``reach``; an unsafe one becomes the farthest safe point found by
    bisection on the way from the motors to it: exactly safe, on that segment, and 1/16 of the way farther
    is unsafe. Pulling every motor in at full speed, the motors come to rest at the edge of the safe set
    with the static tension below the limit, never beyond it."""
    from superball.control.safety import REACH_PERIOD, parse_safety, safe_wrapper
    from superball.physics.mujoco_sim import Simulator

    build_database(v1, tmp_path / "db", rays=100, chunk=100, workers=1, progress=False)
    assert parse_safety(f"stop:{tmp_path / 'db'}") == (tmp_path / "db", "stop")
    for empty in ("stop:", "", "ray:  "):
        with pytest.raises(UserError, match="names no database folder"):
            parse_safety(empty)
    lo, _ = Simulator(v1).rest_limits
    layer = safe_wrapper(lambda t, s: lo, v1, f"stop:{tmp_path / 'db'}")  # every cable fully reeled in
    model = layer.model
    sim = Simulator(v1)
    state = sim.reset(seed=0)
    step = np.array([c.motor.max_speed for c in v1.motors]) * REACH_PERIOD
    held = []
    for _ in range(20):
        now = state.motor_position.copy()
        out = model.nominal - layer(0.0, state)
        assert np.all(np.abs(out - now) <= step + 1e-12) and model.is_safe(out[None])[0]
        cut = np.clip(model.nominal - lo, now - step, now + step)
        if not model.is_safe(cut[None])[0]:  # replaced: on the way to the cut command, and the last safe point
            way = cut - now
            s = (out - now) @ way / (way @ way)
            assert np.allclose(out, now + s * way, atol=1e-12) and 0 <= s < 1
            assert not model.is_safe((now + min(s + 1 / 16, 1.0) * way)[None])[0]
        held.append(out)
        state = sim.step(model.nominal - out)
    assert layer.replaced > 5  # the full pull-in passes the limit within 20 periods
    assert np.abs(held[-1] - held[-2]).max() < 1e-3  # the motors have come to rest at the edge
    assert 0.9 * model.limit < model.max_tension(held[-1][None])[0][0] < model.limit


def test_warm_started_checks_give_the_cold_checks_answers(v1, tmp_path):
    """The layer's batched checks start from the previous call's equilibria; the answers are those of
    checks from the design geometry (a sequence of nearby and far commands, every mode)."""
    from superball.control.safety import safe_wrapper

    build_database(v1, tmp_path / "db", rays=100, chunk=100, workers=1, progress=False)
    model = SafetyModel(v1)
    rng = np.random.default_rng(7)
    mp = np.cumsum(rng.uniform(-0.03, 0.05, (6, 4, 12)), axis=0).clip(model.lo, model.hi)
    mp[3] = rng.uniform(model.lo, model.hi, (4, 12))  # a jump: beyond the warm radius
    for mode in ("nearest", "ray", "stop"):
        layer = safe_wrapper(None, v1, f"{mode}:{tmp_path / 'db'}" if mode != "nearest" else tmp_path / "db")
        warm, replaced = None, []
        for k in range(len(mp)):
            now = mp[k - 1] if k else np.zeros((4, 12))
            hot, rep_hot, warm = layer.filter(model.nominal - mp[k], warm, now)
            cold, rep_cold, _ = layer.filter(model.nominal - mp[k], None, now)
            assert np.array_equal(rep_hot, rep_cold) and np.allclose(hot, cold, atol=1e-12, rtol=0)
            replaced.append(rep_cold)
        assert np.any(replaced) and not np.all(replaced)
