"""Terrains: parameters, heights, and the robot resting on them."""

import math

import numpy as np
import pytest

from superball.physics.mujoco_sim import Simulator
from superball.physics.terrain import Crater, Rocky, Slope, TerrainError, terrain_from_spec


def test_rocky_statistics_and_seed():
    r = Rocky(roughness=0.08, feature_size=0.5, seed=1, extent=10)
    h = r.heights()
    assert h.std() == pytest.approx(0.08, rel=1e-6)
    assert np.array_equal(h, Rocky(roughness=0.08, feature_size=0.5, seed=1, extent=10).heights())
    assert not np.array_equal(h, Rocky(roughness=0.08, feature_size=0.5, seed=2, extent=10).heights())


def test_crater_shape():
    c = Crater(radius=5, depth=1, wall_angle=20)
    floor = 5 - 1 / math.tan(math.radians(20))
    assert c.height(0.0, 0.0) == pytest.approx(0.0)
    assert c.height(floor + 0.5, 0.0) == pytest.approx(0.5 * math.tan(math.radians(20)), abs=0.01)
    assert c.height(8.0, 0.0) == pytest.approx(1.0)


def test_specs_and_errors():
    assert terrain_from_spec("uphill:angle=7").angle == 7
    assert terrain_from_spec("downhill").angle == -5
    assert terrain_from_spec("rocky:seed=3").seed == 3
    for bad, needle in [("lava", "unknown terrain"), ("rocky:roughness=abc", "number"),
                        ("crater:depth=5,radius=1", "too shallow"), ("slope:angle=80", "angle"),
                        ("rocky:bumpiness=1", "parameters of rocky")]:  # fmt: skip
        with pytest.raises(TerrainError, match=needle):
            terrain_from_spec(bad)


@pytest.mark.parametrize("terrain", [Slope(10.0), Rocky(roughness=0.05, seed=0, extent=6), Crater(extent=8)])
def test_robot_rests_on_terrain(v1, terrain):
    sim = Simulator(v1, terrain)
    s = sim.reset()
    caps = [n for n in s.contacts]
    assert len(caps) >= 3
    for name in caps:  # touching end caps sit one cap radius above the surface (soft contact: mm)
        p = s.node_pos[v1.node_index(name)]
        gap = p[2] - float(terrain.height(p[0], p[1]))
        assert gap == pytest.approx(0.04 / math.cos(math.radians(getattr(terrain, "angle", 0.0))), abs=0.02)
