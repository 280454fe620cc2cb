"""Table 6.1's evaluation protocol: trials of a controller from the ring faces in turn, their distances and peak
tensions. :func:`evaluate` takes the objects (a simulator and a controller per trial); :func:`evaluate_policy`
builds them from a policy file for the commands and the learners.
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import replace
from pathlib import Path

import numpy as np
from tqdm.auto import tqdm

from superball.choices import EVAL_STARTS
from superball.control.base import Controller
from superball.control.episode import held_out_starts, ring_starts, run_batch, run_controller
from superball.control.policies import OpenLoop, load_policy_controller, load_rl_controller
from superball.control.safety import SafeController
from superball.control.safety.dynamic import DynamicFilter
from superball.errors import UserError
from superball.io.runfolder import atomic_write
from superball.io.video import VideoWriter
from superball.model import get_robot
from superball.model.structure import Tensegrity
from superball.physics.mjcf import default_world
from superball.physics.mujoco_sim import Simulator
from superball.physics.terrain import terrain_from_spec


def evaluate(sim: Simulator, controller_for: Callable[[int], Controller], duration: float, trials: int, seed: int = 0,
             *, open_loop: bool = False, video: str | Path | None = None, starts: str = "ring", batch: bool = True,
             nthread: int | None = None) -> dict:  # fmt: skip
    """Distances [m] of ``trials`` runs of ``duration`` [s] on ``sim`` from its ring faces in turn (Table 6.1's
    protocol; trial k starts from :func:`~superball.control.episode.ring_starts` with ``seed``).

    Args:
        sim: the simulator (robot, terrain, world); controller_for: trial k -> its controller (e.g. a policy with
            input noise seeded ``seed + k``); duration [s]; trials; seed.
        open_loop: replay each trial's closed-loop actions open loop instead (:class:`OpenLoop`).
        starts: ``"ring"`` (Table 6.1's: the ring faces in turn, seeded ``seed + k``) or ``"held-out"`` (random faces
            and headings from reset seeds no training uses, :func:`~superball.control.episode.held_out_starts`).
        video: an ``.mp4`` path: the first trial is also rendered offscreen at the control rate (written whole or
            not at all).
        batch: run the trials side by side (:func:`~superball.control.episode.run_batch`, one simulator per trial
            made with :meth:`Simulator.twin`, on ``nthread`` threads, default the CPU cores this process may use);
            the results equal the one-by-one runs bit for bit. One by one all the same with a video, a single
            trial, one controller object for several trials, or controllers that step a simulator of their own
            (:class:`DynamicFilter`).

    Returns:
        ``trials`` (one dict per trial: distance, speed, peak tension, face changes, error, the share of physics
        substeps in which some motor cable pulled above its safe tension, and behind a safety layer the share of
        commands it replaced and their mean L1 shift) and over them ``mean_m``, ``std_m`` (the
        population standard deviation), ``se_m`` (standard error), ``median_m`` [m] and ``mean_m_per_min``.
    """
    out = []
    if starts not in EVAL_STARTS:
        raise UserError(f"starts = {starts!r}: allowed {', '.join(EVAL_STARTS)}")
    resets = ring_starts(sim, trials, seed) if starts == "ring" else held_out_starts(trials)
    policies = [controller_for(k) for k in range(len(resets))]
    ctrls = [OpenLoop.record(p, sim, duration, r) if open_loop else p for p, r in zip(policies, resets, strict=True)]
    own = len({id(p) for p in policies}) == len(policies)  # one controller object per trial
    side_by_side = batch and video is None and len(resets) > 1 and own and not any(isinstance(p, DynamicFilter)
                                                                                  for p in policies)  # fmt: skip
    if side_by_side:
        results = run_batch([sim.twin() for _ in resets], ctrls, duration, resets, nthread=nthread)
    else:
        results = []
        for k, (ctrl, reset) in enumerate(zip(ctrls, resets, strict=True)):
            if video is not None and k == 0:
                results.append(_filmed(sim, ctrl, duration, reset, Path(video)))
            else:
                results.append(run_controller(sim, ctrl, duration, reset))
    for policy, r in zip(policies, results, strict=True):
        layer = policy if isinstance(policy, (SafeController, DynamicFilter)) else None  # of the closed-loop run
        replaced = layer.replaced / max(layer.calls, 1) if layer else 0.0
        shift = layer.moved_l1 / max(layer.replaced, 1) if isinstance(layer, SafeController) else 0.0
        substeps = max(round(r.duration / sim.world.physics_dt), 1)
        over = r.safe_limit.get("substeps_over", 0) / substeps
        out.append({"distance_m": r.distance, "speed_m_per_min": r.speed_m_per_min, "peak_tension_N": r.peak_tension,
                    "faces": len(r.faces) - 1, "error": r.error, "replaced": replaced, "mean_shift_l1_m": shift,
                    "over_safe_limit": over})  # fmt: skip
    d = np.array([o["distance_m"] for o in out])
    return {
        "starts": starts,
        "trials": out,
        "mean_m": float(d.mean()),
        "std_m": float(d.std()),
        "se_m": float(d.std() / np.sqrt(len(d))),
        "median_m": float(np.median(d)),
        "mean_m_per_min": float(d.mean() / duration * 60),
    }


def evaluate_policy(path, robot: Tensegrity | str, duration: float, trials: int, *, terrain: str = "flat",
                    gravity: float = 1.0, noise: float = 0.0, open_loop: bool = False, seed: int = 0, safety=None,
                    kind: str | None = None, video: str | Path | None = None,
                    dynamic_filter: float | None = None, starts: str = "ring") -> dict:  # fmt: skip
    """:func:`evaluate` of an MDGPS policy (``.npz``) or an RL policy (``.zip`` / ``.json`` of ``superball rl train``),
    told apart by ``kind`` (``"mdgps"`` or ``"rl"``; None: by the file's suffix), on ``robot`` (or a robot name) on
    ``terrain`` at ``gravity`` x 9.81 m/s^2, trial k with input ``noise`` seeded ``seed + k``; with ``safety`` (a
    database folder) behind the safety layer; with ``dynamic_filter`` (a margin [N]) behind
    :class:`~superball.control.safety.dynamic.DynamicFilter` (after the layer)."""
    robot = get_robot(robot) if isinstance(robot, str) else robot
    sim = Simulator(robot, terrain_from_spec(terrain), replace(default_world(robot), gravity_scale=gravity))
    rl = kind == "rl" if kind else Path(path).suffix in (".zip", ".json")
    load = load_rl_controller if rl else load_policy_controller

    seen: list[str] = []

    def controller_for(k: int):
        ctrl = load(path, robot, noise=noise, seed=seed + k, safety=safety)
        inner = ctrl.controller if isinstance(ctrl, SafeController) else ctrl
        seen.append(getattr(inner, "observation_set", None) or str(getattr(inner, "obs_mode", None)))
        return ctrl if dynamic_filter is None else DynamicFilter(ctrl, sim, margin=dynamic_filter)

    res = evaluate(sim, controller_for, duration, trials, seed, open_loop=open_loop, video=video, starts=starts)
    return {
        "observation_set": seen[0] if seen else None,
        "safety": None if safety is None else str(safety),
        "dynamic_filter_margin_N": dynamic_filter,
        "input_noise": noise,
        **res,
    }


def _filmed(sim: Simulator, ctrl, duration: float, reset: dict, path: Path):
    """:func:`run_controller` with every control step rendered into ``path`` (via a temporary file)."""
    path.parent.mkdir(parents=True, exist_ok=True)
    result = []

    def film(tmp: Path) -> None:
        writer = VideoWriter(tmp, sim, fps=int(round(1 / sim.control_dt)))
        bar = tqdm(total=int(round(duration / sim.control_dt)), desc=f"rendering {path.name}", unit="frame",
                   dynamic_ncols=True)  # fmt: skip

        def capture(*args, **kwargs):
            writer.capture(*args, **kwargs)
            bar.update()

        try:
            result.append(run_controller(sim, ctrl, duration, reset, on_step=capture))
        finally:
            bar.close()
            writer.close()

    atomic_write(path, film)
    return result[0]
