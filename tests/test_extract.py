"""State extraction (``physics.extract``): one implementation for one world and many, checked against MuJoCo
and against an independent face test."""

import mujoco
import numpy as np
import pytest

from superball.model import builtin
from superball.model.topology import BottomFace
from superball.physics import extract
from superball.physics.batch import BatchSimulator
from superball.physics.mjcf import World
from superball.physics.mujoco_sim import Simulator


def reference_bottom_face(nodes: np.ndarray, face_idx: np.ndarray) -> int:
    """Face by face: the unit normal pointing away from the nodes' mean, the one most along -z."""
    centre, best, face = nodes.mean(axis=0), -np.inf, -1
    for k, (a, b, c) in enumerate(face_idx):
        n = np.cross(nodes[b] - nodes[a], nodes[c] - nodes[a])
        n /= np.linalg.norm(n)
        if np.dot((nodes[a] + nodes[b] + nodes[c]) / 3 - centre, n) < 0:
            n = -n
        if -n[2] > best:
            best, face = -n[2], k
    return face


@pytest.mark.parametrize("name", ["superball-v1", "probe"])
def test_the_state_is_what_mujoco_computes(name):
    """End caps are MuJoCo's sites, the tensions MuJoCo's actuator forces on the same state (the payload robot
    included), the centre of mass MuJoCo's subtree centre of mass, along a motion with every motor moving."""
    world = World(physics_dt=0.0005) if name == "probe" else World()  # the probe's stiff payload cables
    sim = Simulator(builtin(name), world=world, control_dt=0.01 if name == "probe" else 0.1)
    sim.reset(seed=0)
    faces = np.array([f.nodes for f in sim.faces])
    rng = np.random.default_rng(1)
    for _ in range(12):
        targets = sim.nominal_rest - rng.uniform(0, 0.3, sim.n_motors) if sim.n_motors else None
        s = sim.step(targets)
        mujoco.mj_forward(sim.model, sim.data)
        d = sim.data
        assert np.allclose(s.node_pos, d.site_xpos[sim.node_sites], atol=1e-12)
        assert np.allclose(s.cable_tension, -d.actuator_force[sim.layout.cable_act], atol=1e-9)
        assert np.allclose(s.com, d.subtree_com[0], atol=1e-12)
        assert s.bottom_face == reference_bottom_face(s.node_pos, faces)


def test_the_face_test_equals_the_reference_on_random_nets():
    """Random configurations (not a tensegrity's: faces of any orientation, some turned inside out)."""
    sim = Simulator(builtin("superball-v1"))
    idx = np.array([f.nodes for f in sim.faces])
    test = BottomFace.of(idx, sim.robot.n_nodes)
    pts = np.random.default_rng(0).normal(size=(300, sim.robot.n_nodes, 3))
    assert np.array_equal(test(pts), [reference_bottom_face(p, idx) for p in pts])
    assert np.array_equal(BottomFace.of(np.zeros((0, 3), int), 4)(pts[:2, :4]), [-1, -1])


def test_one_world_and_many_give_the_same_numbers():
    """The batch's extraction of several worlds equals each world's SimState, bit for bit."""
    robot = builtin("superball-v1")
    sims = [Simulator(robot) for _ in range(3)]
    for k, s in enumerate(sims):
        s.reset(seed=k, yaw="random")
    batch = BatchSimulator(sims, nthread=1)
    for k in range(3):
        batch.load(k)
    rng = np.random.default_rng(2)
    for _ in range(5):
        t = sims[0].nominal_rest - rng.uniform(0, 0.3, (3, sims[0].n_motors))
        batch.step(t)
        for k, s in enumerate(sims):
            s.advance_peak(t[k])
    states = [s.state() for s in sims]
    assert np.array_equal(batch.com(), [s.com for s in states])
    assert np.array_equal(batch.node_pos(), [s.node_pos for s in states])
    assert np.array_equal(batch.motor_position(), [s.motor_position for s in states])
    ix = sims[0].state_index
    assert np.array_equal(extract.bottom_face(ix, batch.node_pos()), [s.bottom_face for s in states])
