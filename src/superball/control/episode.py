"""The one closed-loop episode runner and the ring-face evaluation protocol of Table 6.1.

:func:`run_controller` runs any :class:`~superball.control.base.Controller` on a simulator and
returns an :class:`EpisodeResult`; :func:`ring_starts` gives the resets of Table 6.1's protocol
(trial k starts resting on ring face k mod 6, seed ``seed + k``).
"""

from __future__ import annotations

from collections.abc import Callable, Sequence
from dataclasses import dataclass, field

import numpy as np

from superball.choices import HELD_OUT_SEEDS
from superball.control.base import Controller, as_controller
from superball.errors import UserError
from superball.physics import extract
from superball.physics.batch import BatchSimulator
from superball.physics.mujoco_sim import SimulationUnstable, Simulator


@dataclass(frozen=True)
class EpisodeResult:
    """One closed-loop episode.

    Attributes:
        distance: centre-of-mass displacement in the ground plane, start to end [m].
        speed_m_per_min: ``distance`` per minute of simulated time [m/min].
        path: (n_steps + 1, 3) centre of mass at every control step [m].
        peak_tension: largest cable tension MuJoCo applied [N], over every physics substep when ``exact_peak``,
            else over the last substep of each control step.
        faces: bottom faces visited, in order (a face repeats only after another).
        error: the instability message if the simulation became unstable (the episode stops there), else None.
        duration: simulated time [s].
        safe_limit: the motors' safe-limit exceedances over every physics substep
            (:class:`~superball.physics.mujoco_sim.SafeLimitRecord` as a dict).
    """

    distance: float
    speed_m_per_min: float
    path: np.ndarray
    peak_tension: float
    faces: list[int]
    error: str | None
    duration: float
    safe_limit: dict = field(default_factory=dict)

    @classmethod
    def of(cls, path: list, control_dt: float, peak: float, faces: list[int], error: str | None,
           safe_limit: dict) -> EpisodeResult:  # fmt: skip
        """The result of an episode whose centre of mass went through ``path`` (one (3,) point per control step
        and the start) [m], at ``control_dt`` [s] per step."""
        coms = np.array(path)
        dist = float(np.linalg.norm(coms[-1, :2] - coms[0, :2]))
        t = (len(coms) - 1) * control_dt
        return cls(dist, dist / t * 60 if t else 0.0, coms, peak, faces, error, t, safe_limit)


def run_controller(sim: Simulator, controller: Controller, duration: float, reset: dict | None = None,
                   exact_peak: bool = True, on_step: Callable[[], None] | None = None) -> EpisodeResult:  # fmt: skip
    """Run ``controller`` closed loop for ``duration`` [s] from ``sim.reset(**reset)``.

    The controller is reset first (its own seed). With ``exact_peak`` the peak tension is MuJoCo's
    largest cable force over every physics substep, otherwise over the last substep of each control step. ``on_step`` (e.g. a video frame grab) is
    called after every control step.
    """
    controller = as_controller(controller)
    controller.reset()
    state = sim.reset(**(reset or {}))
    path, faces, peak, error = [state.com], [state.bottom_face], 0.0, None
    try:
        for _ in range(int(round(duration / sim.control_dt))):
            targets = controller(sim.time, state)
            if exact_peak:
                peak = max(peak, sim.advance_peak(targets))
            else:
                sim.advance(targets)
                peak = max(peak, sim.peak_tension())
            state = sim.state()
            path.append(state.com)
            if on_step is not None:
                on_step()
            if state.bottom_face != faces[-1]:
                faces.append(state.bottom_face)
    except SimulationUnstable as e:
        error = str(e)
    return EpisodeResult.of(path, sim.control_dt, peak, faces, error, sim.limits.as_dict())


def run_batch(sims: Sequence[Simulator], controllers: Sequence[Controller], duration: float,
              resets: Sequence[dict | None], *, nthread: int | None = None) -> list[EpisodeResult]:  # fmt: skip
    """:func:`run_controller` of episode k = (``sims[k]``, ``controllers[k]``, ``resets[k]``) for every k, side by
    side: each control period asks every running episode's controller for its targets, then steps them all in one
    :class:`~superball.physics.batch.BatchSimulator` call on ``nthread`` threads (default: the CPU cores this
    process may use). Each result equals :func:`run_controller`'s, bit for bit (exact peak tension); an unstable
    episode stops there with its error, as there. The simulators must share a model layout (parameters may differ)
    and may not be stepped by their controllers; the states the controllers see carry no contacts."""
    n = len(sims)
    if not (len(controllers) == len(resets) == n) or n == 0:
        raise UserError(f"run_batch: {n} simulators, {len(controllers)} controllers and {len(resets)} resets: "
                        "give one of each per episode (at least one)")  # fmt: skip
    if len({id(c) for c in controllers}) < n:
        raise UserError("run_batch: the same controller object drives two episodes; give each episode its own "
                        "(a controller keeps the state of one episode)")  # fmt: skip
    if len({id(s) for s in sims}) < n:
        raise UserError("run_batch: the same simulator appears twice; give each episode its own (Simulator.twin)")
    ctrls = [as_controller(c) for c in controllers]
    for c in ctrls:
        c.reset()
    states = [s.reset(**(r or {})) for s, r in zip(sims, resets, strict=True)]
    batch = BatchSimulator(sims, nthread)
    for i in range(n):
        batch.load(i)
    dt, steps = sims[0].control_dt, int(round(duration / sims[0].control_dt))
    paths = [[st.com] for st in states]
    faces = [[st.bottom_face] for st in states]
    peak, time = np.zeros(n), [s.time for s in sims]
    errors: list[str | None] = [None] * n
    running = list(range(n))
    for _ in range(steps):
        if not running:
            break
        asked = [ctrls[i](time[i], states[i]) for i in running]
        if all(a is None for a in asked):
            targets = None
        else:  # None holds the rest lengths: a target at the current rest length commands exactly zero speed
            rest = batch.act[running][:, batch.layout.motor_actadr]
            targets = np.stack([rest[k] if a is None else np.asarray(a, float) for k, a in enumerate(asked)])
        period = batch.step(targets, running, record_limits=True)
        still = []
        for k, i in enumerate(running):
            why = period.unstable[k]
            if why is not None:  # as the simulator raises it, before the period's peak counts
                errors[i] = str(sims[i].unstable(why, time[i] + float(batch.mjtime[i])))
                continue
            peak[i] = max(peak[i], float(period.peak_tension[k]))
            time[i] += dt
            still.append(i)
        if still:  # the paths and faces of all at once, as each one's SimState computes them
            coms = batch.com(still)
            down = extract.bottom_face(batch.index, batch.node_pos(still))
            for j, i in enumerate(still):
                states[i] = sims[i].state_from(time[i], batch.qpos[i], batch.qvel[i], batch.xmat[i], batch.act[i],
                                               batch.ctrl[i], batch.acc_mean[i].reshape(-1, 3).copy())  # fmt: skip
                paths[i].append(coms[j])
                if down[j] != faces[i][-1]:
                    faces[i].append(int(down[j]))
        running = still
    return [EpisodeResult.of(paths[i], dt, float(peak[i]), faces[i], errors[i], sims[i].limits.as_dict())
            for i in range(n)]  # fmt: skip


def held_out_starts(trials: int) -> list[dict]:
    """Held-out resets: trial k on a random stable face with a random heading, drawn from reset seed
    ``HELD_OUT_SEEDS[k]`` (:data:`superball.choices.HELD_OUT_SEEDS`, seeds no training run uses); at most 30."""
    if not 1 <= trials <= len(HELD_OUT_SEEDS):
        raise UserError(f"trials = {trials} with held-out starts: allowed 1..{len(HELD_OUT_SEEDS)}")
    return [{"face": "random", "yaw": "random", "seed": HELD_OUT_SEEDS[k]} for k in range(trials)]


def ring_starts(sim: Simulator, trials: int, seed: int = 0) -> list[dict]:
    """Resets of Table 6.1's protocol: trial k rests on ring face k mod 6 (the default face for a robot
    without a ring), seed ``seed + k``; pass each to :func:`run_controller`."""
    ring = list(sim.robot.ring.faces if sim.robot.ring else [sim.default_face()])
    return [{"face": ring[k % len(ring)], "seed": seed + k} for k in range(trials)]
