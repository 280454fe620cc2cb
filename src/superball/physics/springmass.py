"""Spring-mass process model of the UKF (§5.2.1), batched over many states at once.

Point masses at the nodes (each strut's mass split over its two ends), linear spring-dampers for the
cables that only pull,

    tension_k = max(0, K_k (L_k - L0_k) + c_k dL_k/dt)     (= q_k L_k of the thesis, q = K(1 - L0/L) + ...)

rigid struts, gravity, and a flat ground at z = 0 touching the end-cap spheres, with Coulomb
friction. Integrated by semi-implicit Euler with a fixed internal step (5 ms, [release]):

1. v += dt F_cables / m + dt g,
2. ground contact at the velocity level: the downward speed of a cap is limited so that it ends
   the step on the ground (or stops sinking when it already penetrates), and the normal impulse
   this takes, j_n, bounds the Coulomb friction impulse: the tangential speed is cut by at most
   mu j_n (stick when that stops it, slip otherwise). Unlike a penalty spring this is stable at any
   step and any penetration (sigma points and poor initial states often start below ground),
3. x += dt v, then a penetrating cap is moved out by a share of its depth (a position
   correction that adds no energy),
4. each strut is projected back to its length (centre kept, relative velocity along the strut
   removed). Struts share no nodes in a class-1 tensegrity, so one projection per strut is exact.

The same code runs on NumPy arrays and, jitted, on JAX arrays (``backend``); a batch of S states
(S, n, 3) goes through in one call, so the UKF propagates all sigma points together. JAX runs in
64-bit (the sigma points of alpha = 0.0139 differ from the mean by ~1e-3 of the state spread, and
the mean weight is ~-5000).
"""

from __future__ import annotations

import hashlib
from dataclasses import dataclass

import numpy as np

from superball.choices import SPRING_BACKENDS
from superball.errors import UserError
from superball.extras import require
from superball.model.net import Net
from superball.model.structure import Tensegrity

G = 9.81


#: jitted propagation functions by :meth:`SpringMass.constants_key`
_COMPILED: dict = {}


@dataclass(frozen=True)
class Ground:
    """Flat ground at ``height`` [m] with Coulomb ``friction``; a penetrating cap is moved out by
    ``restitution_depth`` of its depth per step (a position correction: inelastic, no bounce)."""

    friction: float = 1.0
    height: float = 0.0
    restitution_depth: float = 0.5


class SpringMass:
    """Spring-mass net of ``robot`` (payload-free).

    Args:
        robot: the tensegrity description; dt: internal step [s]; ground: contact model;
        gravity: [m/s^2] (down = -z); backend: ``jax`` (jitted, 64-bit) or ``numpy``.
        sweeps: Gauss-Seidel sweeps over the strut and ground velocity constraints per step (2: the
            one-step prediction error against MuJoCo over 0.1 s is 5.3 mm median; 4: 4.6 mm; 1: 6.9 mm).

    Attributes: n (nodes), mass (n,) [kg], ends/k/c/rest (cables), motor_index, bars, bar_length [m],
    cap_radius (n,) [m].
    """

    def __init__(self, robot: Tensegrity, dt: float = 0.005, ground: Ground = Ground(), gravity: float = G,
                 backend: str = "jax", sweeps: int = 2):  # fmt: skip
        if robot.payloads:
            raise UserError(f"{robot.name}: the spring-mass model handles payload-free robots only")
        if not (np.isfinite(dt) and dt > 0):
            raise UserError(f"dt = {dt} s: must be > 0")
        if backend not in SPRING_BACKENDS:
            raise UserError(f"backend = {backend!r}: allowed 'jax', 'numpy'")
        self.robot, self.dt, self.backend, self.gravity = robot, float(dt), backend, float(gravity)
        net = Net.of(robot)
        self.n = robot.n_nodes
        self.ends, self.k, self.c, self.rest = net.ends, net.stiffness, net.damping, net.rest
        self.motor_index, self.bars, self.bar_length = net.motor_index, net.bars, net.bar_length
        self.mass, self.cap_radius = net.node_mass.copy(), net.cap_radius.copy()
        self.ground = ground
        self.sweeps = int(sweeps)
        self._int = self._internal()
        self._jit: dict = {}

    def rest_lengths(self, motor_position: np.ndarray) -> np.ndarray:
        """Cable rest lengths (n_cables,) [m] for motor positions (n_motors,) [m] (+ = reeled in)."""
        mp = np.asarray(motor_position, float).reshape(-1)
        if len(mp) != len(self.motor_index):
            raise UserError(f"motor positions must have {len(self.motor_index)} values, got {len(mp)}")
        rest = self.rest.copy()
        rest[self.motor_index] -= mp
        return rest

    # ---- one internal step, written once for NumPy and JAX -------------------------------------
    # Internally the nodes are ordered strut by strut (a0, b0, a1, b1, ...), so that the strut
    # constraints are reshapes, not gathers; simulate() converts at entry and exit.
    def _internal(self):
        perm = self.bars.ravel()
        inv = np.argsort(perm)
        ends = inv[self.ends]
        inc = np.zeros((self.n, len(ends)))
        inc[ends[:, 0], np.arange(len(ends))] = 1.0
        inc[ends[:, 1], np.arange(len(ends))] = -1.0
        return perm, inv, ends, inc, self.mass[perm], self.cap_radius[perm]

    def _step(self, xp, X, V, rest):
        """One step on component-first arrays X, V (3, n, S): the batch is the fast axis, so every
        operation vectorises over the sigma points (the thesis's column-wise stacking)."""
        gnd, dt = self.ground, self.dt
        _, _, ends, inc, mass, cap = self._int
        n, S, nb = self.n, X.shape[2], len(self.bars)
        m = mass[:, None]
        d = X[:, ends[:, 1]] - X[:, ends[:, 0]]  # (3, C, S)
        L = xp.sqrt((d * d).sum(0))
        u = d / L
        rate = (u * (V[:, ends[:, 1]] - V[:, ends[:, 0]])).sum(0)
        t = xp.where(
            L > rest[:, None], xp.maximum(self.k[:, None] * (L - rest[:, None]) + self.c[:, None] * rate, 0.0), 0.0
        )
        F = xp.matmul(inc, t * u)  # (n, C) @ (3, C, S): the cable pulls node 0 towards node 1
        V = V + dt * F / m
        V = xp.stack([V[0], V[1], V[2] - dt * self.gravity])
        pen = cap[:, None] + gnd.height - X[2]  # (n, S), > 0 = penetrating
        floor = xp.minimum(pen, 0.0) / dt
        # velocity constraints, a few Gauss-Seidel sweeps: rigid struts (no stretch rate), then the
        # ground (a cap ends the step on the surface and does not sink further when it already
        # penetrates) with a Coulomb friction impulse bounded by mu x the normal impulse
        X4 = X.reshape(3, nb, 2, S)
        db = X4[:, :, 1] - X4[:, :, 0]
        ub = (db / xp.sqrt((db * db).sum(0)))[:, :, None]  # (3, nb, 1, S)
        sign = np.array([0.5, -0.5])[:, None]  # a gets +vrel/2, b gets -vrel/2
        for _ in range(self.sweeps):
            V4 = V.reshape(3, nb, 2, S)
            vrel = ((V4[:, :, 1:] - V4[:, :, :1]) * ub).sum(0) * ub  # (3, nb, 1, S)
            V = (V4 + sign * vrel).reshape(3, n, S)
            vz_new = xp.maximum(V[2], floor)
            cut = gnd.friction * (vz_new - V[2])  # mu x the normal impulse per unit mass [m/s]
            vt = xp.sqrt(V[0] ** 2 + V[1] ** 2)
            scale = xp.where(vt > cut, 1.0 - cut / xp.maximum(vt, 1e-12), 0.0)
            V = xp.stack([V[0] * scale, V[1] * scale, vz_new])
        X = X + dt * V
        # position corrections (no velocity, so no energy is added): penetration, then strut lengths
        pen = cap[:, None] + gnd.height - X[2]
        X = xp.stack([X[0], X[1], X[2] + gnd.restitution_depth * xp.maximum(pen, 0.0)])
        X4 = X.reshape(3, nb, 2, S)
        ctr = 0.5 * (X4[:, :, 0] + X4[:, :, 1])
        db = X4[:, :, 1] - X4[:, :, 0]
        ub = db / xp.sqrt((db * db).sum(0))
        half = (0.5 * self.bar_length)[:, None]
        X = xp.stack([ctr - half * ub, ctr + half * ub], axis=2).reshape(3, n, S)
        return X, V

    def _run(self, xp, states, rest, steps, loop):
        """states (S, 6n) [positions, velocities] -> the same after ``steps`` internal steps; the
        component-first, strut-ordered layout lives only inside (for JAX: inside the compiled code)."""
        n, S = self.n, states.shape[0]
        perm, inv = self._int[0], self._int[1]
        X = states[:, : 3 * n].reshape(S, n, 3)[:, perm].transpose(2, 1, 0)
        V = states[:, 3 * n :].reshape(S, n, 3)[:, perm].transpose(2, 1, 0)
        X, V = loop(X, V)
        X, V = X.transpose(2, 1, 0)[:, inv], V.transpose(2, 1, 0)[:, inv]
        return xp.concatenate([X.reshape(S, -1), V.reshape(S, -1)], axis=1)

    def _jax_fn(self):
        """One jitted function for every step count (a dynamic loop bound: compiled once per batch shape), shared
        by every model of the same constants (:meth:`constants_key`): a filter made anew for each run of a study
        compiles once per process."""
        if "run" not in self._jit:
            key = self.constants_key()
            if key not in _COMPILED:
                jax = require("jax", "learning")
                jnp = require("jax.numpy", "learning")

                def run(states, rest, steps):
                    body = lambda _, s: self._step(jnp, s[0], s[1], rest)  # noqa: E731
                    return self._run(jnp, states, rest, steps, lambda X, V: jax.lax.fori_loop(0, steps, body, (X, V)))

                _COMPILED[key] = jax.jit(run)
            self._jit["run"] = _COMPILED[key]
        return self._jit["run"]

    def constants_key(self) -> str:
        """SHA-256 of everything the compiled step reads of this model: the net (cable ends, stiffness, damping,
        struts and their lengths, node masses, cap radii), the ground, gravity, the step and the sweeps."""
        h = hashlib.sha256(repr((self.n, self.dt, self.gravity, self.sweeps, self.ground)).encode())
        for a in (self.ends, self.k, self.c, self.bars, self.bar_length, self.mass, self.cap_radius):
            arr = np.ascontiguousarray(a)
            h.update(f"{arr.dtype.str}{arr.shape}".encode())
            h.update(arr.tobytes())
        return h.hexdigest()

    def propagate(self, states: np.ndarray, rest: np.ndarray, duration: float) -> np.ndarray:
        """UKF process function: states (S, 6n) = [positions, velocities] flattened -> (S, 6n), after
        ``duration`` [s] (rounded to whole internal steps); rest: cable rest lengths [m], (n_cables,)."""
        s = np.ascontiguousarray(states, dtype=float)
        rest = np.asarray(rest, float)
        steps = max(int(round(duration / self.dt)), 0)
        if steps == 0:
            return s.copy()
        if self.backend == "numpy":

            def loop(X, V):
                for _ in range(steps):
                    X, V = self._step(np, X, V, rest)
                return X, V

            return self._run(np, s, rest, steps, loop)
        jax = require("jax", "learning")
        with jax.enable_x64(True):
            return np.asarray(self._jax_fn()(s, rest, np.int32(steps)))

    def simulate(
        self, X: np.ndarray, V: np.ndarray, rest: np.ndarray, duration: float
    ) -> tuple[np.ndarray, np.ndarray]:
        """Advance a batch of states by ``duration`` [s] (rounded to whole internal steps).

        Args: X, V: node positions [m] and velocities [m/s], (S, n, 3) or (n, 3); rest: cable rest
        lengths [m], (n_cables,). Returns the new (X, V) with the input's shape (NumPy arrays)."""
        single = np.ndim(X) == 2
        X = np.asarray(X, float).reshape(-1, self.n, 3)
        V = np.asarray(V, float).reshape(-1, self.n, 3)
        S = len(X)
        out = self.propagate(np.concatenate([X.reshape(S, -1), V.reshape(S, -1)], axis=1), rest, duration)
        Xo, Vo = out[:, : 3 * self.n].reshape(S, self.n, 3), out[:, 3 * self.n :].reshape(S, self.n, 3)
        return (Xo[0], Vo[0]) if single else (Xo, Vo)

    def tensions(self, X: np.ndarray, rest: np.ndarray) -> np.ndarray:
        """Static cable tensions [N] (no damping term) for positions (..., n, 3)."""
        d = X[..., self.ends[:, 1], :] - X[..., self.ends[:, 0], :]
        return self.k * np.maximum(np.linalg.norm(d, axis=-1) - rest, 0.0)
