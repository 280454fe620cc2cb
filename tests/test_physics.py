"""MuJoCo backend against closed form, conservation, equilibrium and convergence."""

import dataclasses
import math

import mujoco
import numpy as np
import pytest

from superball.control.flop import FlopSequence, SingleFlop
from superball.errors import UserError
from superball.model import Cable, Rod, Tensegrity, builtin, load_robot
from superball.physics.mjcf import Variant, World
from superball.physics.mujoco_sim import (
    ENERGY_EVERY,
    SPEED_LIMIT,
    SPIN_LIMIT,
    SimulationUnstable,
    Simulator,
    Snapshot,
    substeps,
)

G = 9.81


def test_free_fall_matches_closed_form(v1):
    """Centre of mass of the whole robot falls as z0 - g t^2 / 2 (internal forces cancel)."""
    dt = 0.001
    sim = Simulator(v1, world=World(physics_dt=dt))
    s0 = sim.reset(height=10.0)
    for _ in range(10):  # 1 s
        s = sim.step()
    drop = s0.com[2] - s.com[2]
    # semi-implicit Euler lags the exact parabola by g dt t / 2
    assert drop == pytest.approx(0.5 * G * 1.0**2, abs=0.5 * G * dt * 1.0 + 1e-6)
    assert s.contacts == ()


def test_free_fall_impact_time(v1):
    h = 1.0
    sim = Simulator(v1, world=World(physics_dt=0.001), control_dt=0.001)
    sim.reset(height=h)
    t = 0.0
    while not sim.step().contacts:
        t += 0.001
    assert t == pytest.approx(math.sqrt(2 * h / G), abs=0.005)


def _two_rods(stretch: float, k: float = 1000.0, m: float = 2.0) -> Tensegrity:
    """Two collinear rods joined end to end by one cable stretched by ``stretch``."""
    pos = np.array([[-1.5, 0, 0], [-0.5, 0, 0], [0.5, 0, 0], [1.5, 0, 0]], float)
    rods = (Rod("a", ("n0", "n1"), m, 0.0, 0.01, 0.02), Rod("b", ("n2", "n3"), m, 0.0, 0.01, 0.02))
    cable = Cable("c", ("n1", "n2"), k, 0.0, rest_length=1.0 - stretch)
    return Tensegrity("two-rods", ("n0", "n1", "n2", "n3"), pos, rods, (cable,))


def test_one_cable_mass_spring_quarter_period_and_pull_only():
    """Released from rest the pair contracts harmonically (omega^2 = 2k/m) until the cable goes
    slack, then coasts: no force in the dead band."""
    k, m, a = 1000.0, 2.0, 0.1
    omega = math.sqrt(2 * k / m)
    dt = 1e-4
    sim = Simulator(_two_rods(a, k, m), world=World(gravity_scale=0, physics_dt=dt, integrator="RK4",
                                                    rod_angular_damping=0), control_dt=dt)  # fmt: skip
    sim.reset(height=1.0, settle=False)
    t, lengths = 0.0, []
    while True:
        s = sim.step()
        t += dt
        lengths.append(s.cable_length[0])
        if s.cable_length[0] <= 0.9:
            break
    assert t == pytest.approx(math.pi / (2 * omega), abs=2 * dt)
    rate = s.node_vel[2, 0] - s.node_vel[1, 0]
    assert rate == pytest.approx(-a * omega, rel=2e-3)
    for _ in range(200):  # slack: constant closing speed
        s = sim.step()
    assert s.node_vel[2, 0] - s.node_vel[1, 0] == pytest.approx(rate, rel=1e-6)
    assert s.cable_tension[0] == 0.0


def test_routing_friction_is_coulomb_friction_along_the_cable():
    """With dry friction F along the cable (the robot file's ``routing_friction``) the contracting pair moves as a
    Coulomb-damped oscillator: about the shifted rest point x = F/k, x(t) = F/k + (a - F/k) cos(omega t), so it
    reaches the slack point later, t = arccos(-F / (k a - F)) / omega, and slower,
    v = (a - F/k) omega sin(omega t)."""
    k, m, a, F = 1000.0, 2.0, 0.1, 20.0
    omega = math.sqrt(2 * k / m)
    dt = 1e-4
    robot = _two_rods(a, k, m)
    robot = dataclasses.replace(robot, cables=(dataclasses.replace(robot.cables[0], routing_friction=F),))
    sim = Simulator(robot, world=World(gravity_scale=0, physics_dt=dt, integrator="RK4", rod_angular_damping=0),
                    control_dt=dt)  # fmt: skip
    assert sim.model.tendon_frictionloss[0] == F
    sim.reset(height=1.0, settle=False)
    t = 0.0
    while True:
        s = sim.step()
        t += dt
        if s.cable_length[0] <= 0.9:
            break
    t_slack = math.acos(-F / (k * a - F)) / omega
    assert t_slack > math.pi / (2 * omega) + 10 * dt  # later than without friction
    assert t == pytest.approx(t_slack, abs=3 * dt)
    rate = s.node_vel[2, 0] - s.node_vel[1, 0]
    assert rate == pytest.approx(-(a - F / k) * omega * math.sin(omega * t_slack), rel=5e-3)


def test_a_motor_lag_is_a_first_order_response_of_the_cable_speed(v1):
    """With ``motor.lag`` tau each motor's cable speed approaches the commanded speed v as v (1 - exp(-t / tau)),
    exactly per physics step: after n steps of dt the rest length has moved v dt sum_i (1 - exp(-i dt / tau)), within
    one step's error of the continuous v (t - tau (1 - exp(-t / tau)))."""
    tau = 0.05
    lagged = dataclasses.replace(v1, cables=tuple(
        dataclasses.replace(c, motor=dataclasses.replace(c.motor, lag=tau)) if c.motor else c for c in v1.cables))  # fmt: skip
    sim, ideal = Simulator(lagged), Simulator(v1)
    assert sim.lagged and not ideal.lagged
    for s in (sim, ideal):
        s.reset(seed=0)
    start = sim.state().rest_length[sim.motor_index].copy()
    v = sim.max_speed[0]
    for s in (sim, ideal):
        s.step(start - 1.0)  # far beyond one period's reach: the motors run at full speed
    dt, n = sim.world.physics_dt, sim.n_sub
    moved = start - sim.state().rest_length[sim.motor_index]
    exact = v * dt * sum(1 - math.exp(-i * dt / tau) for i in range(1, n + 1))
    assert np.allclose(moved, exact, rtol=1e-9)
    t = n * dt
    assert exact == pytest.approx(v * (t - tau * (1 - math.exp(-t / tau))), abs=v * dt)
    assert np.allclose(start - ideal.state().rest_length[ideal.motor_index], v * t, rtol=1e-9)  # no lag: v t
    snap = sim.snapshot()  # the motors' speeds are part of the state a snapshot holds
    a = sim.step(start - 1.0).node_pos
    sim.restore(snap)
    assert np.array_equal(sim.step(start - 1.0).node_pos, a)
    # the state carries the speed each motor has reached: -v (1 - exp(-t / tau)) after a period from rest
    sim.reset(seed=0)
    speed = sim.step(start - 1.0).motor_speed
    assert np.allclose(speed, -v * (1 - math.exp(-t / tau)), rtol=1e-9)


def _energy(sim: Simulator) -> float:
    d, r = sim.data, sim.robot
    e = 0.0
    for k, rod in enumerate(r.rods):
        v, w = d.qvel[sim._rod_vadr[k] : sim._rod_vadr[k] + 3], d.qvel[sim._rod_vadr[k] + 3 : sim._rod_vadr[k] + 6]
        it, ia = rod.inertia(r.rod_length(rod))
        e += 0.5 * rod.mass * v @ v + 0.5 * (it * (w[0] ** 2 + w[1] ** 2) + ia * w[2] ** 2)
    s = sim.state()
    stretch = np.maximum(s.cable_length - s.rest_length, 0.0)
    return e + 0.5 * float(sim._k @ stretch**2)


def test_energy_conserved_without_damping_or_contact(v1):
    undamped = dataclasses.replace(v1, cables=tuple(dataclasses.replace(c, damping=0.0) for c in v1.cables))
    world = World(gravity_scale=0, physics_dt=0.0005, integrator="RK4", rod_angular_damping=0)
    sim = Simulator(undamped, world=world)
    sim.reset(height=5.0, settle=False)
    rng = np.random.default_rng(1)
    sim.data.qvel[:] = rng.normal(0, 0.3, sim.model.nv)
    e0 = _energy(sim)
    energies = [_energy(sim) for _ in range(30) if sim.step() is not None]
    assert e0 > 5.0  # a real oscillation: joules of kinetic and elastic energy
    assert max(abs(e - e0) for e in energies) < 1e-3 * e0


def test_static_equilibrium_on_equilateral_face(v1):
    sim = Simulator(v1)
    s = sim.reset()
    assert sim.faces[s.bottom_face].kind == "equilateral"
    assert len(s.contacts) == 3
    assert np.abs(s.node_vel).max() < 2e-3
    assert s.cable_tension.min() > 20.0  # every cable taut
    assert s.cable_tension.mean() == pytest.approx(100.0, rel=0.1)  # near the 100 N pretension
    normal = sum(_contact_normal(sim, i) for i in range(sim.data.ncon))
    assert normal == pytest.approx(v1.total_mass * G, rel=0.01)  # the ground carries the weight


def _contact_normal(sim, i) -> float:
    f = np.zeros(6)
    mujoco.mj_contactForce(sim.model, sim.data, i, f)
    return f[0]


@pytest.mark.parametrize("k", range(6))
def test_flop_lands_on_next_ring_face(v1, k):
    ring, ring_cable = v1.ring.faces, v1.ring.cables
    sim = Simulator(v1)
    s = sim.reset(face=ring[k])
    start = s.com.copy()
    ctl = SingleFlop(v1, ring_cable[k], amount=0.35, duration=2.5)
    peak = 0.0
    for _ in range(60):
        s = sim.step(ctl(sim.time))
        peak = max(peak, s.cable_tension.max())
    assert s.bottom_face == ring[(k + 1) % 6]
    assert s.com[0] - start[0] > 0.6  # rolled forward along +x
    assert peak < 250.0  # within the safe tension limit


def test_roll_sequence_visits_ring_in_order(v1):
    sim = Simulator(v1)
    s = sim.reset()
    ctl = FlopSequence(v1)
    visited = [s.bottom_face]
    for _ in range(250):
        s = sim.step(ctl(sim.time))
        if s.bottom_face != visited[-1]:
            visited.append(s.bottom_face)
    ring_visits = [f for f in visited if f in v1.ring.faces]
    ring = list(v1.ring.faces)
    assert len(ring_visits) >= 6
    for a, b in zip(ring_visits, ring_visits[1:]):
        assert ring.index(b) == (ring.index(a) + 1) % 6


def test_converges_as_step_halves(v1):
    def final(dt):
        sim = Simulator(v1, world=World(physics_dt=dt))
        sim.reset()
        ctl = FlopSequence(v1)
        for _ in range(40):
            s = sim.step(ctl(sim.time))
        return s.node_pos

    ref = final(0.000625)
    errs = [np.abs(final(dt) - ref).max() for dt in (0.01, 0.005, 0.0025)]
    assert errs[0] > errs[1] > errs[2]
    assert errs[0] < 0.03  # 10 ms default within 3 cm of a 0.625 ms reference through a flop


def test_same_seed_same_run(v1):
    def run(seed):
        sim = Simulator(v1)
        sim.reset(seed=seed, face="random", yaw="random")
        ctl = FlopSequence(v1)
        for _ in range(30):
            s = sim.step(ctl(sim.time))
        return s.node_pos

    assert np.array_equal(run(3), run(3))
    assert not np.array_equal(run(3), run(4))


def test_prism_from_yaml_stands(tmp_path):
    prism = load_robot("examples/prism-3bar.yaml")
    sim = Simulator(prism)
    s = sim.reset()
    for _ in range(20):
        s = sim.step()
    assert np.abs(s.node_vel).max() < 1e-3
    assert len(s.contacts) == 3 and s.cable_tension.min() > 5.0
    assert s.com[2] == pytest.approx(0.25 + 0.02, abs=0.02)


def test_motor_limits_enforced(v1):
    sim = Simulator(v1)
    sim.reset()
    j = 0
    target = sim.nominal_rest.copy()
    target[j] -= 10.0  # far beyond the 0.4 m stroke
    s = sim.step(target)
    assert s.motor_position[j] == pytest.approx(0.2 * 0.1, rel=1e-6)  # 0.2 m/s for one 0.1 s step
    for _ in range(40):
        s = sim.step(target)
    assert s.motor_position[j] == pytest.approx(0.4, abs=1e-9)  # stroke


def test_targets_refused_only_when_not_finite(v1):
    sim = Simulator(v1)
    sim.reset()
    for bad in (np.nan, np.inf, -np.inf):
        t = sim.nominal_rest.copy()
        t[3] = bad
        with pytest.raises(UserError, match="finite rest lengths"):
            sim.step(t)
    tiny = np.full(sim.n_motors, -1e308)  # finite: clamped to the stroke, not refused
    reeled = sim.step(tiny).motor_position  # moved at the motors' speed towards the stroke's end
    assert np.allclose(reeled, sim.max_speed * sim.control_dt)
    with pytest.raises(UserError, match="finite rest lengths"):
        sim.step(sim.nominal_rest[:-1])


@pytest.mark.parametrize(
    ("edit", "reason"),
    [("nan", "non-finite"), ("speed", "a body reached"), ("spin", "a body spins"), ("energy", "mechanical energy")],
)
def test_each_instability_is_named(v1, edit, reason):
    sim = Simulator(v1)
    sim.reset()
    d = sim.data
    if edit == "nan":
        d.qpos[2] = np.nan
    elif edit == "speed":
        d.qvel[0] = 2 * SPEED_LIMIT
    elif edit == "spin":
        d.qvel[3] = 2 * SPIN_LIMIT
    else:  # every body rising at 30 m/s (below the speed limit): energy from nowhere, seen at an energy check
        d.qvel[sim.layout.lin_dofs[2::3]] = 30.0
    with pytest.raises(SimulationUnstable, match=reason):
        for _ in range(ENERGY_EVERY):
            sim.check_stable()


def test_dead_motor_ignores_commands(v1):
    name = v1.motors[0].name
    sim = Simulator(v1, variant=Variant(dead_motors={name: "held"}))
    sim.reset()
    target = sim.nominal_rest - 0.3
    for _ in range(10):
        s = sim.step(target)
    assert abs(s.motor_position[0]) < 1e-6 and s.motor_position[1] > 0.15
    slack = Simulator(v1, variant=Variant(dead_motors={name: "slack"}))
    assert slack.reset().cable_tension[v1.cables.index(v1.motors[0])] == 0.0
    with pytest.raises(ValueError, match="not an actuated cable"):
        Simulator(v1, variant=Variant(dead_motors={"c1": "held"}))


def test_heavy_and_gravity_variants_sag_more(v1):
    base = Simulator(v1).reset().com[2]
    heavy = Simulator(v1, variant=Variant(mass_scale=2.0)).reset().com[2]
    strong_g = Simulator(v1, world=World(gravity_scale=2.0)).reset().com[2]
    # same cable loads; they differ only by MuJoCo's mass-scaled soft contact (a few mm)
    assert heavy < base - 0.02 and strong_g == pytest.approx(heavy, abs=0.01)


def test_instability_is_detected_with_advice():
    probe = builtin("probe")
    sim = Simulator(probe, world=World(physics_dt=0.02), control_dt=0.1)
    with pytest.raises(SimulationUnstable, match="smaller step"):
        sim.reset(velocity=(0, 0, -15.0), height=0.01)
        for _ in range(20):
            sim.step()


def test_substeps_checked():
    assert substeps(0.1, 0.01) == 10
    with pytest.raises(ValueError, match="whole multiple"):
        substeps(0.1, 0.03)


def test_the_state_bottom_face_equals_the_topology_reference_along_a_tumbling_rollout():
    from superball.control.gaits import SineClusters
    from superball.model.topology import bottom_face

    robot = builtin("superball-v2")
    sim = Simulator(robot)
    sim.reset(seed=0)
    pol = SineClusters.from_vector(robot, SineClusters.unit_to_physical(np.random.default_rng(5).random(32)))
    faces = set()
    for targets in pol.targets(0.1, 150):
        state = sim.step(targets)
        ref = bottom_face(state.node_pos, sim._face_idx, (0.0, 0.0, -1.0))
        assert sim.current_bottom_face() == ref == state.bottom_face
        faces.add(ref)
    assert len(faces) >= 2  # the check saw the robot change faces


def test_accelerometer_reads_the_period_mean_of_the_substep_readings(v1):
    """``World.accelerometer = "mean"``: each control step's reading is the mean of its physics
    substeps' readings (the 'last' model read every substep, same physics); at rest both read the
    gravity reaction, +g along the bar axis projection; bad model names are refused."""
    mean = Simulator(v1, world=World(), control_dt=0.1)
    last = Simulator(v1, world=World(accelerometer="last"), control_dt=0.01)
    assert mean.n_sub == 10 and last.n_sub == 1
    for sim in (mean, last):
        sim.reset(height=0.3)  # dropped: the impact makes the substep readings differ widely
    fine = []
    for _ in range(3):
        mean.step(None)
        fine.append(np.mean([last.step(None).imu_acc for _ in range(10)], axis=0))
        assert np.allclose(mean.state().imu_acc, fine[-1], rtol=1e-9, atol=1e-9)
    assert np.abs(np.diff(fine, axis=0)).max() > 1.0  # the readings did move
    rest = Simulator(v1).reset()
    acc = rest.imu_acc
    assert np.allclose(np.linalg.norm(acc, axis=1), 9.81, rtol=0.02)  # the gravity reaction at rest
    with pytest.raises(ValueError, match="World.accelerometer = 'avg'"):
        Simulator(v1, world=World(accelerometer="avg"))


def test_snapshot_continues_bit_exactly_and_refuses_another_model(v1):
    """A snapshot (MuJoCo's integration state) restored into a fresh simulator continues exactly as the
    original does, through the npz arrays a checkpoint stores; a snapshot of another robot is refused."""
    a = Simulator(v1)
    a.reset(seed=0)
    for _ in range(5):
        a.step(a.nominal_rest - 0.1)
    snap = Snapshot.from_arrays(a.snapshot().arrays(), "test")
    ref = [a.step(a.nominal_rest - 0.05 * k) for k in range(4)]
    b = Simulator(v1)
    b.reset(seed=3)
    b.restore(snap)
    got = [b.step(b.nominal_rest - 0.05 * k) for k in range(4)]
    for r, g in zip(ref, got):
        assert r.time == g.time and np.array_equal(r.node_pos, g.node_pos) and np.array_equal(r.node_vel, g.node_vel)
        assert np.array_equal(r.cable_tension, g.cable_tension) and np.array_equal(r.imu_acc, g.imu_acc)
    other = Simulator(builtin("probe"))
    with pytest.raises(UserError, match="another robot"):
        other.restore(snap)
    with pytest.raises(UserError, match="not a simulator snapshot"):
        Snapshot.from_arrays({"qpos": np.zeros(3)}, "old.npz")


def test_motor_speed_variant_is_built_into_the_model(v1):
    """A slower-motor variant is compiled into the actuators' ctrlrange (what MuJoCo clamps), so the
    simulator, its batch layout and an exported model agree; a cable then reels at most the scaled speed."""
    slow = Simulator(v1, variant=Variant(motor_speed=0.5))
    nominal = Simulator(v1)
    assert np.allclose(slow.max_speed, 0.5 * nominal.max_speed, rtol=1e-9)
    assert np.array_equal(slow.layout.max_speed, slow.max_speed)
    assert np.allclose(slow.model.actuator_ctrlrange[slow.layout.motor_act, 1], slow.max_speed)
    slow.reset(seed=0)
    before = slow.state().rest_length.copy()
    after = slow.step(slow.nominal_rest - 1.0).rest_length  # asks for far more than one period allows
    reeled = (before - after)[[v1.cables.index(c) for c in v1.motors]]
    assert np.allclose(reeled, slow.max_speed * slow.control_dt, rtol=1e-6)
    with pytest.raises(UserError, match="motor_speed"):
        Variant(motor_speed=0.0)


def test_motor_variants_are_edits_of_the_nominal_models_actuators(v1):
    """model_spec edits only the dead motors' actuator ranges of the nominal MjSpec: every other array of the
    compiled model is the nominal model's, and the edited rows are zero (speed; force for a slack motor)."""
    from superball.physics.mjcf import model_spec

    names = [c.name for c in v1.motors]
    nominal = model_spec(v1).compile()
    dead = model_spec(v1, variant=Variant(dead_motors={names[0]: "held", names[1]: "slack"})).compile()
    for field in ("body_mass", "body_inertia", "tendon_stiffness", "actuator_gainprm", "actuator_biasprm",
                  "actuator_actrange", "geom_friction", "opt_timestep"):  # fmt: skip
        a = getattr(nominal, field) if not field.startswith("opt_") else nominal.opt.timestep
        b = getattr(dead, field) if not field.startswith("opt_") else dead.opt.timestep
        assert np.array_equal(a, b), field
    i0, i1 = (mujoco.mj_name2id(dead, mujoco.mjtObj.mjOBJ_ACTUATOR, n) for n in names[:2])
    assert np.all(dead.actuator_ctrlrange[[i0, i1]] == 0) and np.all(dead.actuator_forcerange[i1] == 0)
    assert np.array_equal(dead.actuator_forcerange[i0], nominal.actuator_forcerange[i0])
    others = [k for k in range(nominal.nu) if k not in (i0, i1)]
    assert np.array_equal(dead.actuator_ctrlrange[others], nominal.actuator_ctrlrange[others])
