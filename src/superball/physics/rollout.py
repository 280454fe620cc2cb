"""Batched open-loop rollouts over all cores, identical to running the episodes one by one.

Each worker process builds its own :class:`Simulator` from a picklable :class:`SimSpec` and runs
whole episodes with the same code as the sequential path, so results are bit-identical.
"""

from __future__ import annotations

import os
from dataclasses import dataclass, field

import numpy as np
from tqdm.auto import tqdm

from superball.model.structure import Tensegrity
from superball.parallel import worker_pool
from superball.physics.mjcf import Variant, World
from superball.physics.mujoco_sim import SimulationUnstable, Simulator
from superball.physics.terrain import Flat, Terrain


@dataclass(frozen=True)
class SimSpec:
    """Everything needed to build a :class:`Simulator` in another process."""

    robot: Tensegrity
    terrain: Terrain = field(default_factory=Flat)
    world: World | None = None  # None: the robot's stable step (:func:`superball.physics.mjcf.default_world`)
    variant: Variant = field(default_factory=Variant)
    control_dt: float = 0.1

    def make(self) -> Simulator:
        return Simulator(self.robot, self.terrain, self.world, self.variant, self.control_dt)


@dataclass(frozen=True)
class Episode:
    """One open-loop episode.

    Attributes:
        targets: motor rest-length targets per control step [m], (n_steps, n_motors).
        reset: keyword arguments of :meth:`Simulator.reset` (seed, face, yaw, position, ...).
        stop_distance: end the episode early once the centre of mass is this far [m] from its
            start in the ground plane (e.g. a crater escape); None runs every step.
        exact_peak: track the cable tension at every physics substep (:meth:`Simulator.advance_peak`)
            instead of sampling it at the control rate.
    """

    targets: np.ndarray
    reset: dict = field(default_factory=dict)
    stop_distance: float | None = None
    exact_peak: bool = False


@dataclass
class EpisodeResult:
    """Outcome of one episode.

    Attributes:
        com: centre of mass after reset and after every control step [m], (n_steps + 1, 3).
        faces: bottom faces in the order visited (consecutive repeats removed).
        peak_tension: largest cable tension [N], sampled at the control rate unless the episode
            asked for ``exact_peak``.
        error: the instability message if the simulation diverged (then ``com`` stops there).
        stopped: the episode reached its ``stop_distance`` (then ``com`` stops there).
    """

    com: np.ndarray
    faces: list[int]
    peak_tension: float
    error: str | None = None
    stopped: bool = False

    @property
    def distance(self) -> float:
        """Horizontal distance from start to end [m]."""
        return float(np.linalg.norm(self.com[-1, :2] - self.com[0, :2]))


def run_episode(sim: Simulator, episode: Episode) -> EpisodeResult:
    """Run ``episode`` on ``sim`` (the reference, sequential path)."""
    sim.reset(**episode.reset)
    com = [sim.com()]
    faces = [sim.current_bottom_face()]
    peak = 0.0
    stop = episode.stop_distance
    try:
        for targets in episode.targets:
            if episode.exact_peak:
                peak = max(peak, sim.advance_peak(targets))
            else:
                sim.advance(targets)
                peak = max(peak, sim.peak_tension())
            com.append(sim.com())
            f = sim.current_bottom_face()
            if f != faces[-1]:
                faces.append(f)
            if stop is not None and np.hypot(*(com[-1][:2] - com[0][:2])) >= stop:
                return EpisodeResult(np.array(com), faces, peak, stopped=True)
    except SimulationUnstable as e:
        return EpisodeResult(np.array(com), faces, peak, f"{e} (episode reset={episode.reset})")
    return EpisodeResult(np.array(com), faces, peak)


_WORKER_SIM: Simulator | None = None


def _init_worker(spec: SimSpec) -> None:
    global _WORKER_SIM
    os.environ.setdefault("OMP_NUM_THREADS", "1")
    _WORKER_SIM = spec.make()


def _run_in_worker(episode: Episode) -> EpisodeResult:
    assert _WORKER_SIM is not None
    return run_episode(_WORKER_SIM, episode)


def rollout(spec: SimSpec, episodes: list[Episode], workers: int | None = None,
            progress: bool = True) -> list[EpisodeResult]:  # fmt: skip
    """Run ``episodes`` on ``workers`` processes (default: all cores); results in input order.

    ``workers=1`` runs in this process. Diverged episodes carry ``error`` instead of stopping
    the batch.
    """
    workers = workers or os.cpu_count() or 1
    bar = tqdm(total=len(episodes), desc="episodes", unit="ep", disable=not progress)
    if workers == 1:
        sim = spec.make()
        out = []
        for ep in episodes:
            out.append(run_episode(sim, ep))
            bar.update()
        bar.close()
        return out
    chunk = max(1, len(episodes) // (workers * 8))

    with worker_pool(workers, __name__, _init_worker, (spec,)) as pool:
        out = []
        for res in pool.map(_run_in_worker, episodes, chunksize=chunk):
            out.append(res)
            bar.update()
    bar.close()
    return out
