"""Evaluate many open-loop episodes in parallel: local process pool (all cores) or Ray.

One interface for every study of ch. 6: :func:`evaluate` takes a :class:`~superball.physics.rollout.SimSpec`
and a list of :class:`EpisodeJob` (a key, an open-loop policy, a seed) and returns one
:class:`Outcome` per job in job order. It runs on :func:`superball.parallel.run_tasks`, so it has
its checkpoint (JSON lines, one line per finished episode; a rerun with the same checkpoint skips
them), its progress bar and its failure records (key, seed, policy parameters, traceback). Each
worker process builds the simulator once per distinct spec and runs episodes with the sequential
code path (:func:`~superball.physics.rollout.run_episode`), so results are the same sequentially,
in the pool and on Ray.
"""

from __future__ import annotations

import math
import os
from dataclasses import asdict, dataclass, field, replace
from typing import Protocol

import numpy as np

from superball.control.gaits import policy_to_dict
from superball.errors import UserError
from superball.parallel import ProcessCache, TaskFailure, run_tasks
from superball.physics.rollout import Episode, SimSpec, run_episode

_SIMS = ProcessCache("episode simulators")


class OpenLoopPolicy(Protocol):
    """An open-loop policy of the executor (a gait: :class:`~superball.control.gaits.SineClusters`,
    :class:`~superball.control.gaits.StepSignals`)."""

    def targets(self, control_dt: float, n_steps: int) -> np.ndarray:
        """Rest-length targets [m] at t = 0, dt, ..., (n_steps, n_motors)."""


@dataclass(frozen=True)
class EpisodeJob:
    """One episode: a unique key, an open-loop policy (``policy.targets(dt, n)``) and a seed.

    Attributes:
        reset: extra keyword arguments of :meth:`Simulator.reset` (face, yaw, position, ...);
            ``seed`` is passed as the reset seed.
    """

    key: str
    policy: OpenLoopPolicy
    seed: int = 0
    reset: dict = field(default_factory=dict)


@dataclass(frozen=True)
class Outcome:
    """Result of one episode (all SI).

    Attributes:
        key / seed: of the job.
        distance: horizontal distance of the centre of mass from its start at the end [m].
        max_distance: largest horizontal distance reached during the episode [m].
        reached: the episode reached its ``stop_distance`` (e.g. escaped the crater).
        peak_tension: largest cable tension [N]; feasible: it stayed below the tension limit and
            the simulation was stable.
        duration: simulated time [s] (shorter than asked when the episode stopped early).
        faces: number of bottom-face changes.
        path: centre of mass (x, y) [m] every ``path_dt`` seconds, (n, 2) as a list.
        error: instability or exception message, None if the episode ran.
    """

    key: str
    seed: int
    distance: float
    max_distance: float
    reached: bool
    peak_tension: float
    feasible: bool
    duration: float
    faces: int
    path: list
    error: str | None = None

    @property
    def score(self) -> float:
        """Distance if feasible, else 0 (the fitness of §6.3.2)."""
        return self.distance if self.feasible else 0.0


def _quiet_mujoco() -> None:
    """Keep MuJoCo's own "simulation is unstable" prints off the console during a study: the
    simulator detects the same event and the episode's ``error`` says when, why and what to do."""
    import mujoco

    mujoco.set_mju_user_warning(lambda msg: None)


def _sim_for(spec: SimSpec):
    def build():
        os.environ.setdefault("OMP_NUM_THREADS", "1")
        _quiet_mujoco()
        return spec.make()

    return _SIMS.get((spec,), build)


def run_job(spec: SimSpec, job: EpisodeJob, duration: float, stop_distance: float | None, tension_limit: float,
            exact_peak: bool, path_dt: float) -> dict:  # fmt: skip
    """Run one episode in this process and return its :class:`Outcome` as a dict (the task function)."""
    sim = _sim_for(spec)
    n = int(round(duration / spec.control_dt))
    reset = {"seed": int(job.seed), **job.reset}
    res = run_episode(sim, Episode(job.policy.targets(spec.control_dt, n), reset, stop_distance, exact_peak))
    com = res.com
    d = np.hypot(*(com[:, :2] - com[0, :2]).T)
    every = max(1, int(round(path_dt / spec.control_dt)))
    path = np.round(com[::every, :2], 4)
    if (len(com) - 1) % every:
        path = np.vstack([path, np.round(com[-1:, :2], 4)])
    feasible = res.error is None and res.peak_tension < tension_limit
    return asdict(
        Outcome(
            job.key, int(job.seed), float(d[-1]), float(d.max()), bool(res.stopped), float(res.peak_tension),
            bool(feasible), float((len(com) - 1) * spec.control_dt), max(0, len(res.faces) - 1), path.tolist(),
            res.error,
        )
    )  # fmt: skip


def tension_limit_of(spec: SimSpec) -> float:
    """The controller tension limit of the robot [N] (:attr:`superball.model.structure.Tensegrity.safe_limit`)."""
    return spec.robot.safe_limit


def evaluate(spec: SimSpec, jobs: list[EpisodeJob], duration: float, *, stop_distance: float | None = None,
             tension_limit: float | None = None, exact_peak: bool = False, path_dt: float = 1.0,
             workers: int | None = None, ray_address: str | None = None, checkpoint=None,
             progress: str | None = "episodes") -> tuple[list[Outcome], list[TaskFailure]]:  # fmt: skip
    """Evaluate ``jobs`` and return (outcomes in job order, failures).

    Args:
        spec: the simulation (robot, terrain, world, variant, control period).
        jobs: the episodes; keys must be unique.
        duration: episode length [s].
        stop_distance: end an episode once the centre of mass is this far [m] from its start.
        tension_limit: an episode whose peak cable tension reaches this [N] is infeasible
            (default: the robot's safe tension, see :func:`tension_limit_of`). A tension at the
            motor clamp means the motor stalled.
        exact_peak: check tensions at every physics substep (about 30 % slower) instead of at the
            control rate.
        path_dt: sampling of the stored centre-of-mass path [s].
        workers / ray_address / checkpoint / progress: as :func:`superball.parallel.run_tasks`.

    A failing episode (an exception, not an instability: those are outcomes with ``error``) is
    returned in ``failures`` with its key, seed and policy parameters and does not stop the others.
    """
    if duration <= 0 or not math.isfinite(duration):
        raise UserError(f"duration = {duration} s: must be > 0")
    limit = tension_limit_of(spec) if tension_limit is None else float(tension_limit)
    tasks = [(j.key, (spec, j, duration, stop_distance, limit, exact_peak, path_dt)) for j in jobs]
    results, failures = run_tasks(run_job, tasks, workers=workers, ray_address=ray_address,
                                  checkpoint=checkpoint, progress=progress)  # fmt: skip
    by_key = {j.key: j for j in jobs}
    described = []
    for f in failures:  # say which seed and parameters failed
        job = by_key.get(f.key)
        if job is not None:
            try:
                params: object = policy_to_dict(job.policy, spec.robot.name)
            except TypeError:
                params = repr(job.policy)
            f = replace(f, error=f"{f.error} (episode {f.key}, seed={job.seed}, policy={str(params)[:300]})")
        described.append(f)
    return [Outcome(**results[j.key]) for j in jobs if j.key in results], described
