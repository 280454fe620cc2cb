"""Built-in robots, icosahedron topology and the v1 actuation-pattern rules (§6.1.1)."""

import subprocess
import sys
from itertools import combinations

import numpy as np
import pytest

from superball.model import builtin, equilateral_adjacency, faces, resolve_name, v1_actuation_pattern
from superball.model.robots import REGISTRY
from superball.model.structure import Rod
from superball.model.topology import EQUILATERAL, ISOSCELES, bottom_face, cable_node_pairs


def test_v1_parameters_match_reference(v1):
    assert len(v1.rods) == 6 and len(v1.cables) == 24 and len(v1.motors) == 12
    assert v1.total_mass == pytest.approx(21.0)
    assert all(v1.rod_length(r) == pytest.approx(1.7) for r in v1.rods)
    assert {c.stiffness for c in v1.cables if not c.actuated} == {998.0}
    assert {c.stiffness for c in v1.cables if c.actuated} == {2850.0}
    assert all(v1.cable_pretension(c) == pytest.approx(100.0) for c in v1.cables)
    m = v1.motors[0].motor
    assert (m.stroke, m.max_speed, m.safe_tension) == (0.4, 0.2, 250.0)
    # most of the strut mass sits in the end caps (MTRs)
    assert all(2 * r.cap_mass > r.tube_mass for r in v1.rods)


def test_v2_and_probe():
    v2 = builtin("superball-v2")
    assert len(v2.motors) == 24 and v2.total_mass == pytest.approx(30.0)
    probe = builtin("probe", rod_length=4.0)
    assert probe.total_mass == pytest.approx(100.0)
    assert probe.payloads[0].mass == 70.0
    assert all(probe.rod_length(r) == pytest.approx(4.0) for r in probe.rods)
    outer = [c for c in probe.cables if "payload" not in c.ends]
    assert {c.stiffness for c in outer} == {44e3}
    assert {c.stiffness for c in probe.cables if "payload" in c.ends} == {10e3}


def test_versioned_names():
    assert resolve_name("superball-v1") == "superball-v1-r1"
    assert resolve_name("superball-v1-r1") == "superball-v1-r1"
    assert all(REGISTRY[n].build().name.startswith(n.split("(")[0]) for n in REGISTRY)
    with pytest.raises(KeyError, match="unknown robot"):
        resolve_name("superball-v9")


def test_design_geometry_is_an_equilibrium(v1):
    """With 100 N in every cable the rods balance the nodes exactly (expanded octahedron)."""
    from superball.model.validate import rod_forces

    pos = v1.node_positions
    pairs = cable_node_pairs(v1)
    cables = list(pairs)
    rods = [tuple(r) for r in v1.rod_node_index]
    f_rod = rod_forces(pos, cables, np.full(24, 100.0), rods)
    res = np.zeros((12, 3))
    for (a, b), f in zip(cables + rods, np.concatenate([np.full(24, 100.0), f_rod])):
        n = (pos[b] - pos[a]) / np.linalg.norm(pos[b] - pos[a])
        res[a] += f * n
        res[b] -= f * n
    assert np.abs(res).max() < 1e-9
    assert np.all(f_rod < 0)  # rods in compression


def test_faces(v1):
    fcs = faces(v1)
    assert len(fcs) == 20
    assert sum(f.kind == EQUILATERAL for f in fcs) == 8
    assert sum(f.kind == ISOSCELES for f in fcs) == 12
    for k in range(24):  # each cable in exactly one face of each kind
        kinds = sorted(f.kind for f in fcs if k in f.cables)
        assert kinds == [EQUILATERAL, ISOSCELES]
    lengths = {round(v1.cable_length(c), 9) for c in v1.cables}
    assert len(lengths) == 1  # equilateral faces really are equilateral


def test_equilateral_adjacency_is_cube_graph(v1):
    adj = equilateral_adjacency(v1)
    assert len(adj) == 8 and all(len(n) == 3 for n in adj.values())
    # bipartite with no triangles, like the cube
    for a, b in combinations(adj, 2):
        if b in adj[a]:
            assert not (adj[a] & adj[b])


def test_bottom_face_of_rotated_robot(v1):
    from superball.physics.mujoco_sim import Simulator

    sim = Simulator(v1)
    for f in sim.faces:
        rot = sim.face_rotation(f.index, yaw=0.7)
        assert bottom_face(v1.node_positions @ rot.T, sim.faces) == f.index


@pytest.fixture(scope="module")
def pat(v1):
    return v1_actuation_pattern(v1)


class TestV1PatternRules:
    """Each rule of §6.1.1, checked on the derived pattern."""

    def test_twelve_actuated_cables_are_the_motors(self, v1, pat):
        assert sorted(pat.actuated) == sorted(k for k, c in enumerate(v1.cables) if c.actuated)
        assert len(pat.actuated) == 12

    def test_flanks_fully_actuated_and_opposite(self, v1, pat):
        fcs = faces(v1)
        a, b = pat.flank
        assert all(k in pat.actuated for k in fcs[a].cables + fcs[b].cables)
        assert not set(fcs[a].nodes) & set(fcs[b].nodes)  # opposite: no shared end cap
        assert b not in equilateral_adjacency(v1)[a]

    def test_ring_of_six_with_one_actuated_side(self, v1, pat):
        fcs = faces(v1)
        adj = equilateral_adjacency(v1)
        assert len(pat.ring) == 6 and not set(pat.ring) & set(pat.flank)
        for k, face in enumerate(pat.ring):
            assert pat.ring[(k + 1) % 6] in adj[face]  # a cycle of neighbours
            assert sum(c in pat.actuated for c in fcs[face].cables) == 1
            assert pat.ring_cable[k] in fcs[face].cables

    def test_every_end_cap_two_actuated_two_passive_one_motor(self, v1, pat):
        for i in range(12):
            touching = [k for k, c in enumerate(v1.cables) if v1.node_names[i] in c.ends]
            assert len(touching) == 4
            assert sum(k in pat.actuated for k in touching) == 2
        hosts = sorted(pat.motor_node.values())
        assert hosts == list(range(12))
        assert sorted(c.motor.node for c in v1.motors) == sorted(v1.node_names)


def test_rod_inertia_closed_form():
    rod = Rod("r", ("a", "b"), mass=2.0, end_mass_fraction=1.0, radius=1e-6, cap_radius=1e-6)
    it, ia = rod.inertia(2.0)
    assert it == pytest.approx(2 * 1.0 * 1.0**2)
    assert ia == pytest.approx(0.0, abs=1e-9)
    tube = Rod("r", ("a", "b"), mass=3.0, end_mass_fraction=0.0, radius=1e-6)
    assert tube.inertia(2.0)[0] == pytest.approx(3.0 * 4 / 12)


def test_model_does_not_import_mujoco():
    code = "import sys, superball.model; superball.model.builtin('superball-v1'); print('mujoco' in sys.modules)"
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True).stdout
    assert out.strip() == "False"
