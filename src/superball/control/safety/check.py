"""The exact check of the safety layer (§6.3.3): the spring-net equilibrium without gravity or ground for a vector of
motor positions (:mod:`superball.physics.springnet`), max tension below the robot's safe limit."""

from __future__ import annotations

import math

import numpy as np

from superball.control.base import nominal_rest
from superball.errors import UserError
from superball.model.structure import Tensegrity
from superball.physics.springnet import SpringNet

#: A check starts from a previous equilibrium only where no motor moved farther than this [m] since (else
#: from the design geometry: a far start can take more Newton iterations than the design).
WARM_RADIUS = 0.05


class SafetyModel:
    """Exact static-tension check of motor positions for ``robot``.

    Args:
        robot: the robot; limit: tension limit [N] (default: :attr:`Tensegrity.safe_limit`).
    """

    def __init__(self, robot: Tensegrity, limit: float | None = None):
        self.robot = robot
        self.net = SpringNet(robot)
        motors = robot.motors
        self.limit = robot.safe_limit if limit is None else float(limit)
        if not (math.isfinite(self.limit) and self.limit > 0):
            raise UserError(f"safety limit = {self.limit} N: must be a finite tension > 0")
        self.lo = np.array([-c.drive.extension for c in motors])  # motor position = cable reeled in [m]
        self.hi = np.array([c.drive.stroke for c in motors])
        self.nominal = nominal_rest(robot)

    @property
    def n_motors(self) -> int:
        return len(self.lo)

    def max_tension(self, motor_position: np.ndarray, X0=None) -> tuple[np.ndarray, np.ndarray]:
        """(largest cable tension [N] (B,), equilibrium node positions (B, n, 3)) of motor positions (B, n_motors) [m]."""
        mp = np.atleast_2d(np.asarray(motor_position, float))
        rest = self.net.rest_lengths(mp)
        eq = self.net.equilibrium(rest, X0)
        T, X = eq.tension.max(axis=1), eq.nodes
        if X0 is not None and not eq.converged.all():  # a warm start can be poor: retry from the design
            bad = np.flatnonzero(~eq.converged)
            again = self.net.equilibrium(rest[bad])
            T[bad], X[bad] = again.tension.max(axis=1), again.nodes
            eq.converged[bad] = again.converged
        if not eq.converged.all():
            bad = np.flatnonzero(~eq.converged)
            raise RuntimeError(
                f"spring-net equilibrium did not converge for {len(bad)} configurations (first {mp[bad[0]]})"
            )
        return T, X

    def check(self, motor_position: np.ndarray, X0=None) -> tuple[np.ndarray, np.ndarray]:
        """Exact check of motor positions (B, n_motors) [m]: ((B,) bools, within the motor ranges and every
        static tension below the limit; the equilibrium node positions (B, n, 3) [m], a later check's start).
        ``X0``: starting node positions (B, n, 3) [m] (a nearby configuration's equilibrium: a few Newton
        iterations instead of a solve from the design geometry)."""
        mp = np.atleast_2d(np.asarray(motor_position, float))
        inside = np.all((mp >= self.lo - 1e-12) & (mp <= self.hi + 1e-12), axis=1)
        T, X = self.max_tension(np.clip(mp, self.lo, self.hi), X0)
        return inside & (T < self.limit), X

    def is_safe(self, motor_position: np.ndarray) -> np.ndarray:
        """Exact check, (B,) bools: within the motor ranges and every static tension below the limit."""
        return self.check(motor_position)[0]

    def warm_start(self, motor_position: np.ndarray, warm) -> np.ndarray | None:
        """Starting node positions (B, n, 3) [m] for solving motor positions (B, n_motors) [m] (clipped):
        ``warm`` = (earlier motor positions, their equilibria) row by row, used where no motor moved more
        than :data:`WARM_RADIUS`, the design geometry elsewhere; None without ``warm`` or for another batch."""
        if warm is None or warm[0].shape != np.shape(motor_position):
            return None
        X0 = np.array(warm[1])
        X0[np.abs(motor_position - warm[0]).max(axis=1) > WARM_RADIUS] = self.robot.node_positions
        return X0


def boundary_samples(model: SafetyModel, n: int, seed: int, bisections: int = 10) -> tuple[np.ndarray, np.ndarray]:
    """``n`` rays from the nominal posture through uniform samples of the motor box; per ray the
    largest safe point found by bisection and a uniform point inside it. Returns
    (safe motor positions (m, n_motors) [m], their max tensions (m,) [N]), every one checked."""
    rng = np.random.default_rng(seed)
    x = rng.uniform(model.lo, model.hi, (n, model.n_motors))
    T1, X1 = model.max_tension(x)
    lo_t, hi_t = np.zeros(n), np.ones(n)
    safe1 = T1 < model.limit
    lo_t[safe1] = 1.0
    best_T = np.where(safe1, T1, 0.0)
    X = X1.copy()
    todo = ~safe1
    for _ in range(bisections):
        if not todo.any():
            break
        ia = np.flatnonzero(todo)
        mid = 0.5 * (lo_t[ia] + hi_t[ia])
        T, Xm = model.max_tension(mid[:, None] * x[ia], X[ia])
        ok = T < model.limit
        lo_t[ia[ok]], best_T[ia[ok]] = mid[ok], T[ok]
        hi_t[ia[~ok]] = mid[~ok]
        X[ia] = Xm
    edge = lo_t[:, None] * x
    inner_t = lo_t * rng.uniform(0.0, 1.0, n)
    inner = inner_t[:, None] * x
    T_in, _ = model.max_tension(inner)
    pts = np.vstack([edge[lo_t > 0], inner[T_in < model.limit]])
    tens = np.concatenate([best_T[lo_t > 0], T_in[T_in < model.limit]])
    return pts, tens
