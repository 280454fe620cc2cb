"""Euler-Lagrange model (thesis §3.1): invariants, closed-form cases, and agreement with MuJoCo."""

import math

import mujoco
import numpy as np
import pytest

from superball.model import Rod, Tensegrity, builtin
from superball.physics.lagrange import FIXED, PIN_A, LagrangeModel
from superball.physics.mjcf import World
from superball.physics.mujoco_sim import Simulator


def _one_rod(length=1.0, mass=2.0) -> Tensegrity:
    pos = np.array([[0.0, 0.0, 0.0], [length, 0.0, 0.0]])
    return Tensegrity("rod", ("a", "b"), pos, (Rod("r", ("a", "b"), mass, 0.0, 0.01, 0.02),), ())


@pytest.fixture(scope="module")
def probe():
    return builtin("probe", rod_length=1.5)


def _kick(model, robot, seed=0, speed=1.0):
    """Design geometry with random node and payload velocities (a cable-oscillation case)."""
    rng = np.random.default_rng(seed)
    nv = rng.normal(0, speed, (robot.n_nodes, 3))
    pv = rng.normal(0, speed, (len(robot.payloads), 3))
    return model.state_from_nodes(robot.node_positions, nv, None, pv)


@pytest.mark.slow
def test_energy_conserved_without_damping(probe):
    m = LagrangeModel(probe, damping=False)
    traj = m.integrate(_kick(m, probe), 0.5, dt=1e-4, record_dt=1e-3)
    e = traj.energy()
    rest = m.energy(m.state_from_nodes(probe.node_positions))  # design geometry at rest
    scale = e[0] - rest  # the energy of the kick [J]
    assert scale > 10.0
    assert np.abs(e - e[0]).max() < 1e-6 * scale
    # with cable damping (and no gravity) the energy above the rest state only decreases
    md = LagrangeModel(probe, gravity=np.zeros(3), damping=True)
    ed = md.integrate(_kick(md, probe), 0.3, dt=1e-4, record_dt=1e-3).energy()
    rest = md.energy(md.state_from_nodes(probe.node_positions))
    assert ed[-1] - rest < 0.9 * (ed[0] - rest) and np.all(np.diff(ed) < 1e-6 * scale)


@pytest.mark.slow
def test_constraint_drift_stays_tiny_over_long_run(probe):
    m = LagrangeModel(probe, damping=False)
    traj = m.integrate(_kick(m, probe, speed=2.0), 5.0, dt=2e-4, record_dt=0.05)
    # bound: |b.b - 1| < 1e-8 after 25 000 RK4 steps (5 s, 0.2 ms) without any projection
    assert traj.drift().max() < 1e-8


def test_free_rod_falls_as_rigid_body():
    rob = _one_rod()
    m = LagrangeModel(rob)
    w = np.array([0.0, 0.0, 3.0])  # spin about z [rad/s]
    v0 = np.array([1.0, 0.0, 2.0])
    nodes = rob.node_positions
    centre = nodes.mean(0)
    nv = v0 + np.cross(w, nodes - centre)
    y0 = m.state_from_nodes(nodes, nv)
    t_end = 0.7
    traj = m.integrate(y0, t_end, dt=1e-3)
    R, B, _, dR, dB, _ = m.unpack(traj.y[-1])
    g = m.gravity
    np.testing.assert_allclose(R[0], centre + v0 * t_end + 0.5 * g * t_end**2, atol=1e-10)
    ang = 3.0 * t_end
    np.testing.assert_allclose(B[0], [math.cos(ang), math.sin(ang), 0.0], atol=1e-8)
    np.testing.assert_allclose(dR[0], v0 + g * t_end, atol=1e-10)


def test_pinned_pendulum_matches_closed_form_period():
    length, mass = 1.2, 3.0
    rob = _one_rod(length, mass)
    m = LagrangeModel(rob)
    theta0 = math.radians(2.0)  # small amplitude: the linear period applies
    nodes = np.array([[0.0, 0.0, 0.0], [length * math.sin(theta0), 0.0, -length * math.cos(theta0)]])
    y0 = m.pin(m.state_from_nodes(nodes), ["a"])
    assert m.mode[0] == PIN_A
    J_pin = rob.rods[0].inertia(length)[0] + mass * length**2 / 4
    period = 2 * math.pi * math.sqrt(J_pin / (mass * 9.81 * length / 2))
    traj = m.integrate(y0, 2.2 * period, dt=1e-3)
    x = traj.nodes()[:, 1, 0]
    # zero crossings of the swing (linear interpolation) give the period
    s = np.flatnonzero(np.sign(x[:-1]) != np.sign(x[1:]))
    tc = traj.t[s] - x[s] * (traj.t[s + 1] - traj.t[s]) / (x[s + 1] - x[s])
    measured = 2 * np.mean(np.diff(tc))
    assert measured == pytest.approx(period, rel=2e-4)  # amplitude correction at 2 deg: 8e-5
    # the pinned node does not move
    np.testing.assert_allclose(traj.nodes()[:, 0], 0.0, atol=1e-9)


def test_pin_stops_the_node_and_both_pins_fix_the_rod():
    rob = _one_rod()
    m = LagrangeModel(rob)
    y = m.state_from_nodes(rob.node_positions, np.array([[0.0, 0.0, -5.0], [0.0, 0.0, -5.0]]))
    y = m.pin(y, ["a"])
    np.testing.assert_allclose(m.node_velocities(y)[0], 0.0, atol=1e-12)
    assert m.node_velocities(y)[1][2] < 0  # the free end keeps moving down
    y = m.pin(y, ["b"])
    assert m.mode[0] == FIXED and np.abs(m.node_velocities(y)).max() == 0.0


def test_rk4_error_estimate_and_dop853_agree(probe):
    m = LagrangeModel(probe)
    y0 = _kick(m, probe)
    rk = m.integrate(y0, 0.2, dt=2e-4, record_dt=0.01, estimate_error=True)
    dp = m.integrate(y0, 0.2, dt=0.01, record_dt=0.01, method="dop853", rtol=1e-10, atol=1e-12)
    diff = np.abs(rk.nodes() - dp.nodes()).max()
    assert rk.error_estimate < 1e-6 and diff < 1e-6


def test_matches_mujoco_on_contact_free_cable_oscillation(probe):
    """Same kicked probe in zero gravity, no contact: E-L (DOP853) vs MuJoCo (RK4, 0.1 ms)."""
    m = LagrangeModel(probe, gravity=np.zeros(3))
    world = World(gravity_scale=0.0, physics_dt=1e-4, integrator="RK4", rod_angular_damping=0.0)
    sim = Simulator(probe, world=world)
    sim.reset(height=5.0, settle=False)  # far above the ground: no contact
    nodes = sim.state().node_pos
    rng = np.random.default_rng(1)
    nv, pv = rng.normal(0, 1.0, (12, 3)), rng.normal(0, 1.0, (1, 3))
    y0 = m.state_from_nodes(nodes, nv, sim.state().payload_pos, pv)
    # give MuJoCo the same (rigid-rod) velocities: centre velocity and b' -> angular velocity
    R, B, _, dR, dB, _ = m.unpack(y0)
    d = sim.data
    for k in range(len(probe.rods)):
        v = sim._rod_vadr[k]
        d.qvel[v : v + 3] = dR[k]
        omega_world = np.cross(B[k], dB[k])
        xmat = d.xmat[sim._rod_body[k]].reshape(3, 3)
        d.qvel[v + 3 : v + 6] = xmat.T @ omega_world  # free joint angular velocity is in the body frame
    d.qvel[sim.payload_dofs[0] : sim.payload_dofs[0] + 3] = pv[0]
    mujoco.mj_forward(sim.model, d)
    t_end = 0.3
    traj = m.integrate(y0, t_end, dt=1e-3, record_dt=0.05, method="dop853", rtol=1e-10, atol=1e-12)
    errs = []
    for i in range(1, 7):
        mujoco.mj_step(sim.model, d, nstep=500)
        errs.append(np.abs(d.site_xpos[sim.node_sites] - traj.nodes()[i]).max())
    amplitude = np.abs(traj.nodes() - traj.nodes()[0]).max()
    assert amplitude > 0.05
    assert max(errs) < 1e-3 * amplitude
