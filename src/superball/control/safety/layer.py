"""The safety layer: a controller wrapper through which only commands that pass the exact check reach the motors,
the others replaced as its mode says (:class:`~superball.control.safety.modes.SafetyMode`)."""

from __future__ import annotations

from pathlib import Path

import numpy as np

from superball.control.base import CommandAware, as_controller
from superball.control.safety.check import SafetyModel
from superball.control.safety.database import load_database
from superball.control.safety.index import SafeActionIndex, index_settings
from superball.control.safety.modes import SAFETY_MODES, SafetyMode, parse_safety
from superball.errors import UserError
from superball.model.structure import Tensegrity
from superball.parallel import ProcessCache

#: Bisections of the ``stop`` mode's way to an unsafe command (a resolution of 1/16 of one period's travel).
STOP_BISECTIONS = 4
#: Control period [s] that the ``reach`` and ``stop`` modes assume between commands (the simulator's 10 Hz).
REACH_PERIOD = 0.1


class SafeController:
    """Wrap a controller ``controller(t, state) -> rest-length targets [m]`` so that only safe
    commands reach the motors. ``replaced`` counts the commands that were swapped, ``moved_l1``
    sums how far (L1, motor positions [m]) the replacements were from the commands. A wrapped
    :class:`~superball.control.base.CommandAware` controller is told the targets sent after each call.

    ``mode``: ``"nearest"`` — an unsafe command is replaced by the nearest (L1) safe database
    action (the thesis's layer: FLANN over ~100 M entries); ``"ray"`` — by the command scaled
    towards the nominal lengths, ``nominal + s (command - nominal)`` with the largest safe ``s`` on a
    grid of 1/64 (two batched exact checks of 7 scales each; nominal itself carries only the
    pretension), falling back to the database if no scale is safe. In 12-D a database of any
    practical size is sparse: on the Table 6.1 policies' unsafe commands the nearest of 40 000
    entries lay a median 0.61 m (L1) away, the ray's safe point 0.04 m.

    ``"reach"`` — each command is first cut to the motor positions the rate-limited motors reach by
    the next command (each motor within ``max_speed`` x :data:`REACH_PERIOD` of where it is, from the
    state), which moves the motors exactly as the command would have over that period; that reachable
    command is then checked and, if unsafe, replaced as in ``"ray"``. So the motors only ever hold a
    setpoint that is statically safe and one period away, and a far setpoint that the motors would not
    reach before the next command is not judged as if they would (a policy that commands the ends of
    the stroke to move at full speed). Without a state (open loop) it is ``"ray"``.

    ``"stop"`` — cut as ``"reach"``; an unsafe reachable command ``c`` is replaced by the farthest safe
    point ``p + s (c - p)`` of the way from the motor positions ``p`` to it (``s`` bisected to 1/16),
    ``p`` itself when none is found: the motors stop at the edge of the safe set instead of
    heading for the nominal lengths, so the replacement varies smoothly with the command. Where ``p``
    itself is unsafe (the motors not yet at a safe setpoint) it is ``"reach"``. Without a state it is
    ``"ray"``."""

    def __init__(self, controller, model: SafetyModel, index: SafeActionIndex,
                 mode: SafetyMode | str = SafetyMode.NEAREST):  # fmt: skip
        try:
            mode = SafetyMode(mode)
        except ValueError:
            raise UserError(f"safety mode = {mode!r}: allowed {', '.join(SAFETY_MODES)}") from None
        # controller None: a layer that only filters given commands (safe_targets / safe_batch)
        self.controller = None if controller is None else as_controller(controller)
        self.model, self.index, self.mode = model, index, mode
        self.speed = np.array([c.drive.max_speed for c in model.robot.motors])  # [m/s], ``reach`` and ``stop``
        self.replaced = self.calls = 0
        self.moved_l1 = 0.0
        self.open_loop = False
        self._nominal_safe: bool | None = None
        self._warm: tuple | None = None  # the last check's motor positions and equilibrium

    def reset(self, seed: int | None = None) -> None:
        """Reset the wrapped controller and the counters."""
        if self.controller is not None:
            self.controller.reset(seed)
        self.replaced = self.calls = 0
        self.moved_l1 = 0.0
        self._warm = None

    def ray_safe(self, mp: np.ndarray) -> np.ndarray:
        """The largest exactly checked safe ``s mp``, s on a 1/64 grid in [0, 1), for each row of motor
        positions ``mp`` (m, n_motors) [m] at once: two batched checks of 7 scales per row, the 1/8 grid from
        the design geometry, then the 1/64 steps above its largest safe scale, started from that scale's
        equilibrium. NaN rows where not even the nominal lengths (s = 0) are safe."""
        mp = np.atleast_2d(np.asarray(mp, float))
        m, n = mp.shape
        lo = np.zeros(m)
        best = np.broadcast_to(self.model.robot.node_positions, (m, *self.model.robot.node_positions.shape))
        for grid in (np.arange(1, 8) / 8, np.arange(1, 8) / 64):
            s = lo[:, None] + grid[None]
            start = None if lo.max() == 0.0 else np.repeat(best, len(grid), axis=0)
            ok, X = self.model.check((s[..., None] * mp[:, None]).reshape(-1, n), start)
            ok, X = ok.reshape(m, len(grid)), X.reshape(m, len(grid), *X.shape[1:])
            found = np.asarray(ok.any(axis=1))
            top = np.where(ok, s, 0.0).argmax(axis=1)
            lo = np.where(found, s[np.arange(m), top], lo)
            best = np.where(found[:, None, None], X[np.arange(m), top], best)
        out = lo[:, None] * mp
        if (lo == 0.0).any() and not self.nominal_safe:
            out[lo == 0.0] = np.nan
        return out

    def stop_safe(self, mp: np.ndarray, now: np.ndarray, X0=None) -> np.ndarray:
        """The farthest safe ``now + s (mp - now)`` found by bisection of ``s`` to 1/16 (four batched exact
        checks, each started from the last one's equilibria, first from ``X0`` (m, n, 3) [m]), for each row
        of motor positions ``mp`` and current positions ``now`` (m, n_motors) [m]; NaN rows where no
        ``s`` > 0 is found safe and ``now`` itself is not."""
        mp, now = np.atleast_2d(np.asarray(mp, float)), np.atleast_2d(np.asarray(now, float))
        lo, hi = np.zeros(len(mp)), np.ones(len(mp))
        X = X0
        for _ in range(STOP_BISECTIONS):
            mid = 0.5 * (lo + hi)
            ok, X = self.model.check(now + mid[:, None] * (mp - now), X)
            lo, hi = np.where(ok, mid, lo), np.where(ok, hi, mid)
        out = now + lo[:, None] * (mp - now)
        held = np.flatnonzero(lo == 0.0)
        if len(held):
            ok = self.model.check(now[held], X[held])[0]
            out[held[~ok]] = np.nan
        return out

    @property
    def nominal_safe(self) -> bool:
        """Whether the nominal lengths (every motor at 0) pass the exact check."""
        if self._nominal_safe is None:
            self._nominal_safe = bool(self.model.is_safe(np.zeros((1, self.model.n_motors)))[0])
        return self._nominal_safe

    def filter(self, targets: np.ndarray, warm=None, motor_position=None) -> tuple[np.ndarray, np.ndarray, tuple]:
        """Rest-length targets (m, n_motors) [m] -> (the same rows where their static tensions are safe, the
        replacements of ``mode`` elsewhere; replaced (m,) bools; ``warm`` for the next call). One batched
        exact check of all rows, then one batched search of the unsafe ones; the counters are not touched.

        ``warm``: (motor positions (m, n_motors) [m], their equilibria (m, n, 3) [m]) of the previous call, the
        checks' start where no motor moved more than :data:`WARM_RADIUS`. ``motor_position``: the motors'
        positions (m, n_motors) [m], for ``stop`` (without them ``stop`` is ``ray``). The targets of ``reach``
        and ``stop`` are expected cut already (:meth:`reachable`)."""
        mp = np.clip(self.model.nominal - np.atleast_2d(np.asarray(targets, float)), self.model.lo, self.model.hi)
        ok, X = self.model.check(mp, self.model.warm_start(mp, warm))
        warm = (mp.copy(), X)
        bad = np.flatnonzero(~ok)
        if len(bad):
            safe = np.full((len(bad), mp.shape[1]), np.nan)
            if self.mode == "stop" and motor_position is not None:
                now = np.clip(np.atleast_2d(np.asarray(motor_position, float))[bad], self.model.lo, self.model.hi)
                safe = self.stop_safe(mp[bad], now, X[bad])
            if self.mode != "nearest":
                ray = np.isnan(safe[:, 0])
                if ray.any():
                    safe[ray] = self.ray_safe(mp[bad[ray]])
            fall = np.isnan(safe[:, 0])
            if fall.any():
                safe[fall] = self.index.query(mp[bad[fall]])[0].astype(float)
            mp[bad] = safe
        return self.model.nominal - mp, ~ok, warm

    def safe_targets(self, targets: np.ndarray, motor_position: np.ndarray | None = None) -> np.ndarray:
        """Rest-length targets (n_motors,) [m] -> the same if their static tensions are safe, else the
        replacement of ``mode`` (``motor_position`` (n_motors,) [m]: where the motors are, for ``stop``)."""
        self.calls += 1
        now = None if motor_position is None else np.asarray(motor_position, float)[None]
        safe, replaced, self._warm = self.filter(np.asarray(targets, float)[None], self._warm, now)
        if replaced[0]:  # the warm state holds the clipped command's motor positions
            self.replaced += 1
            self.moved_l1 += float(np.abs((self.model.nominal - safe[0]) - self._warm[0][0]).sum())
        return safe[0]

    def safe_batch(self, targets: np.ndarray) -> np.ndarray:
        """:meth:`safe_targets` for many rest-length targets (n, n_motors) [m] at once (the counters are not
        touched): e.g. the regression targets of a policy trained behind the layer."""
        return self.filter(targets)[0]

    def reachable(self, targets: np.ndarray, motor_position: np.ndarray, period: float = REACH_PERIOD) -> np.ndarray:
        """Rest-length targets (..., n_motors) [m] cut to what the motors reach in one control period
        ``period`` [s] from ``motor_position`` (..., n_motors) [m] (``reach`` and ``stop``; other modes: unchanged)."""
        if self.mode not in ("reach", "stop"):
            return np.asarray(targets, float)
        now, step = np.asarray(motor_position, float), self.speed * period
        mp = np.clip(self.model.nominal - np.asarray(targets, float), now - step, now + step)
        return self.model.nominal - mp

    def __call__(self, t: float, state=None) -> np.ndarray:
        if self.controller is None:
            raise TypeError("a SafeController made without a controller only filters commands (safe_targets)")
        targets = self.controller(t, state)
        if state is None:
            out = self.safe_targets(targets)
        else:
            out = self.safe_targets(self.reachable(targets, state.motor_position), state.motor_position)
        if isinstance(self.controller, CommandAware):
            self.controller.commanded(out)
        return out


_LAYERS = ProcessCache("safety models and indexes")


def safe_wrapper(controller, robot: Tensegrity, database: str | Path, **index_options) -> SafeController:
    """``controller`` behind the safety layer of ``database`` (a database folder built by ``superball
    safety build`` for ``robot``, or ``ray:FOLDER``, see :func:`parse_safety`); the model and index
    are built once per process. The index uses the settings the database records
    (:func:`index_settings`), overridden by ``index_options``."""
    folder, mode = parse_safety(database)
    options = {**index_settings(folder), **index_options}

    def build():
        data, manifest = load_database(folder, robot)
        return SafetyModel.of_database(robot, manifest), SafeActionIndex(data, **options)

    model, index = _LAYERS.get((str(folder.resolve()), robot, tuple(sorted(options.items()))), build)
    return SafeController(controller, model, index, mode)
