"""The exact check of the safety layer (§6.3.3): the spring-net equilibria of a vector of motor positions
(:mod:`superball.physics.springnet`) — free-floating, and by default also resting under gravity on flat ground on
every face it can stand on — with every cable tension below the robot's safe limit."""

from __future__ import annotations

import math

import numpy as np

from superball.choices import SAFETY_STATICS
from superball.control.base import nominal_rest
from superball.errors import UserError
from superball.model.structure import Tensegrity
from superball.physics.springnet import G, SpringNet, Support

#: A check starts from a previous equilibrium only where no motor moved farther than this [m] since (else
#: from the design geometry: a far start can take more Newton iterations than the design).
WARM_RADIUS = 0.05
#: Newton iteration limit of a solve on the ground (the soft modes of a prestressed net sag by centimetres under
#: its weight: 20-60 iterations from the free-floating shape on v1; a configuration balanced on an edge of a face
#: takes a few hundred before it tips off or settles).
GROUND_ITERATIONS = 400
#: Regula-falsi steps of the database's search for the boundary on the ground (:func:`boundary_samples`).
GROUND_STEPS = 3


class SafetyModel:
    """Exact static-tension check of motor positions for ``robot``.

    Args:
        robot: the robot; limit: tension limit [N] (default: :attr:`Tensegrity.safe_limit`).
        statics: ``"ground"`` — the largest tension of the free-floating net and of the net resting under
            ``gravity`` on flat, frictionless ground on each face it can stand on
            (:meth:`~superball.physics.springnet.SpringNet.resting`); ``"free"`` — the free-floating net only
            (no gravity, no ground), the thesis's check (§6.3.3). On v1 configurations at 250 N free-floating
            carry 257-283 N in MuJoCo standing on a face (``benchmarks/probes/ground_statics.py``).
        gravity: gravitational acceleration [m/s^2] of ``"ground"``.
    """

    def __init__(self, robot: Tensegrity, limit: float | None = None, statics: str = "ground", gravity: float = G):
        self.robot = robot
        self.net = SpringNet(robot)
        motors = robot.motors
        self.limit = robot.safe_limit if limit is None else float(limit)
        if not (math.isfinite(self.limit) and self.limit > 0):
            raise UserError(f"safety limit = {self.limit} N: must be a finite tension > 0")
        if statics not in SAFETY_STATICS:
            raise UserError(f"safety statics = {statics!r}: allowed {', '.join(SAFETY_STATICS)}")
        if not (math.isfinite(gravity) and gravity > 0):
            raise UserError(f"safety gravity = {gravity} m/s^2: must be a finite acceleration > 0")
        self.statics, self.gravity = statics, float(gravity)
        self.support = Support(self.gravity) if statics == "ground" else None
        self.lo = np.array([-c.drive.extension for c in motors])  # motor position = cable reeled in [m]
        self.hi = np.array([c.drive.stroke for c in motors])
        self.nominal = nominal_rest(robot)

    @classmethod
    def of_database(cls, robot: Tensegrity, manifest: dict) -> SafetyModel:
        """The check a safety database was built with (its manifest's limit, statics and gravity; a manifest
        without statics is the free-floating check, the only one there was)."""
        return cls(robot, manifest["limit_N"], manifest.get("statics", "free"), manifest.get("gravity_m_s2", G))

    @property
    def identity(self) -> dict:
        """What a database built with this check records of it."""
        return {"limit_N": self.limit, "statics": self.statics, "gravity_m_s2": self.gravity}

    @property
    def n_motors(self) -> int:
        return len(self.lo)

    def max_tension(self, motor_position: np.ndarray, X0=None, *, ground: bool = True) -> tuple[np.ndarray, np.ndarray]:
        """(largest cable tension [N] (B,), free-floating equilibrium node positions (B, n, 3)) of motor positions
        (B, n_motors) [m]. With ``"ground"`` statics the largest over the free-floating net and every face it
        rests on (``ground=False``: the free-floating net only); a face whose solve stops short (it neither converges
        nor tips off) counts as infinite."""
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
        if ground and self.support is not None:
            T = np.maximum(T, self.ground_tension(rest, X))
        return T, X

    def ground_tension(self, rest: np.ndarray, X: np.ndarray) -> np.ndarray:
        """Largest cable tension [N], (B,), of cable rest lengths (B, n_cables) [m] resting on any face it can stand
        on, from the free-floating equilibria ``X`` (B, n, 3) [m] (0 where it rests on none)."""
        res = self.net.resting(rest, X, self.support, max_iter=GROUND_ITERATIONS)
        top = np.where(res.equilibrium.converged, res.equilibrium.tension.max(axis=1, initial=0.0), 0.0)
        top[~res.equilibrium.converged & res.stays] = np.inf
        out = np.zeros(len(rest))
        np.maximum.at(out, res.config, top)
        return out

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


def boundary_samples(model: SafetyModel, n: int, seed: int, bisections: int = 10,
                     ground_steps: int = GROUND_STEPS) -> tuple[np.ndarray, np.ndarray]:  # fmt: skip
    """``n`` rays from the nominal posture through uniform samples of the motor box; per ray the
    largest safe point found and a uniform point inside it. Returns (safe motor positions (m, n_motors) [m],
    their max tensions (m,) [N]), every one checked.

    The free-floating statics are bisected (``bisections`` halvings). With ``"ground"`` statics the
    boundary then lies at or inside the free-floating one (the robot's weight adds tension): a ray whose free
    boundary is unsafe on the ground is searched between the nominal posture and that boundary by
    ``ground_steps`` steps of regula falsi (Illinois) on the largest tension, which keeps the largest safe
    scale found; each step solves every face, about 30 free-floating solves' worth."""
    rng = np.random.default_rng(seed)
    x = rng.uniform(model.lo, model.hi, (n, model.n_motors))
    T1, X1 = model.max_tension(x, ground=False)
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
        T, Xm = model.max_tension(mid[:, None] * x[ia], X[ia], ground=False)
        ok = T < model.limit
        lo_t[ia[ok]], best_T[ia[ok]] = mid[ok], T[ok]
        hi_t[ia[~ok]] = mid[~ok]
        X[ia] = Xm
    if model.support is not None:
        lo_t, best_T = _ground_search(model, x, lo_t, ground_steps)
    edge = lo_t[:, None] * x
    inner_t = lo_t * rng.uniform(0.0, 1.0, n)
    inner = inner_t[:, None] * x
    T_in, _ = model.max_tension(inner)
    pts = np.vstack([edge[lo_t > 0], inner[T_in < model.limit]])
    tens = np.concatenate([best_T[lo_t > 0], T_in[T_in < model.limit]])
    return pts, tens


def _ground_search(model: SafetyModel, x: np.ndarray, top: np.ndarray, steps: int) -> tuple[np.ndarray, np.ndarray]:
    """Largest scales t in [0, ``top``] (n,) found safe with every face of ``model``'s statics along the rays ``x``
    (n, n_motors) [m] (``top``: the free-floating boundary), and their max tensions [N]."""
    n = len(x)
    T0 = float(model.max_tension(np.zeros((1, model.n_motors)))[0][0])
    if T0 >= model.limit:  # not even the nominal posture is safe on the ground
        return np.zeros(n), np.zeros(n)
    a, Ta, b, Tb = np.zeros(n), np.full(n, T0), top.copy(), np.full(n, np.inf)
    ia = np.flatnonzero(top > 0)
    if len(ia):
        T, _ = model.max_tension(top[ia, None] * x[ia])
        ok = T < model.limit
        a[ia[ok]], Ta[ia[ok]] = top[ia[ok]], T[ok]
        Tb[ia[~ok]] = T[~ok]
        ia = ia[~ok]
    fa, fb = Ta - model.limit, Tb - model.limit  # Illinois: the retained end's value is halved
    for _ in range(steps):
        if len(ia) == 0:
            break
        span = b[ia] - a[ia]
        frac = np.where(np.isfinite(fb[ia]), fa[ia] / (fa[ia] - fb[ia]), 0.5)
        t = a[ia] + np.clip(frac, 0.05, 0.95) * span
        T, _ = model.max_tension(t[:, None] * x[ia])
        ok = T < model.limit
        f = T - model.limit
        up, down = ia[ok], ia[~ok]
        fb[up] *= 0.5
        fa[down] *= 0.5
        a[up], Ta[up], fa[up] = t[ok], T[ok], f[ok]
        b[down], fb[down] = t[~ok], f[~ok]
    return a, np.where(a > 0, Ta, 0.0)
