"""Batched rollouts are bit-identical to one-by-one runs."""

import numpy as np

from superball.control.base import open_loop_targets
from superball.control.flop import FlopSequence, SineWaves
from superball.physics.rollout import Episode, SimSpec, rollout, run_episode


def test_batched_equals_sequential(v1):
    spec = SimSpec(v1)
    eps = [Episode(open_loop_targets(FlopSequence(v1), 0.1, 8.0), {"seed": s, "face": "random", "yaw": "random"})
           for s in range(3)]  # fmt: skip
    eps.append(Episode(open_loop_targets(SineWaves(v1), 0.1, 8.0), {"seed": 9}))
    batched = rollout(spec, eps, workers=2, progress=False)
    sim = spec.make()
    for ep, b in zip(eps, batched):
        one = run_episode(sim, ep)
        assert np.array_equal(one.com, b.com)
        assert one.faces == b.faces and one.peak_tension == b.peak_tension
    assert len({round(r.distance, 6) for r in batched}) > 1  # the episodes really differ


def test_unstable_episode_reported_not_fatal(v1):
    from superball.model import builtin
    from superball.physics.mjcf import World

    probe = builtin("probe")
    spec = SimSpec(probe, world=World(physics_dt=0.02))
    ep = Episode(np.zeros((20, 0)), {"velocity": (0, 0, -15.0), "height": 0.01, "seed": 7})
    (res,) = rollout(spec, [ep], workers=1, progress=False)
    assert res.error and "seed" in res.error
