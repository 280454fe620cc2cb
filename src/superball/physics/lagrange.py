"""Euler-Lagrange model of a class-1 tensegrity (thesis §3.1, Skelton's constrained rods).

Each rod ``k`` is described by its centre ``r_k`` and unit direction ``b_k = (n_b - n_a) / l_k``
(the rod's two nodes are ``n_a = r - l/2 b`` and ``n_b = r + l/2 b``). With the constraint
``c = J xi / 2 (b.b - 1)`` added to the Lagrangian, the equations of motion are Skelton's

    (Q'' + Q Xi) M = F_Q,      Q = [R B],  M = diag(m_1..m_k, J_1..J_k),  Xi = diag(0..0, xi_1..xi_k)

i.e. per rod ``m r'' = f_r`` and ``J (b'' + xi b) = f_b`` with the generalised forces
``f_r = f_a + f_b`` and ``f_b = l/2 (f_nb - f_na)`` from the nodal forces, and the multiplier
``xi = (b.f_b / J + b'.b') / (b.b)`` that keeps ``b.b = 1`` (its second derivative is zero).
``J`` is the rod's transverse moment of inertia about its centre; the axial spin of a class-1
rod is not a degree of freedom (point forces at the nodes cannot excite it).

A rod whose node is *pinned* (the thesis pins the ground-contact nodes at impact) keeps ``b``
as its coordinate about the fixed node, with ``J_pin = J + m l^2 / 4`` and ``f_b = +-l f_free``
(the free end's nodal force); a rod with both nodes pinned is fixed. Pinning a moving node is a
perfectly plastic impulse that stops that node (`LagrangeModel.pin`).

Payloads are point masses (the payload cables attach at the payload centre, as in the MuJoCo
model, so a payload's rotation is decoupled and not simulated). Gravity enters as nodal forces
``m g / 2`` on each end of a rod (exact for the symmetric rods of a class-1 structure) and
``m g`` on a payload. Cables are the same pull-only Kelvin-Voigt members as the MuJoCo model:
tension ``T = clip(k (l - L0) + c dl/dt, 0, T_max)``. There is no ground contact: the model is
meant for the instant of impact (pinned contact nodes), for free flight and for cross-checks.

Integration: fixed-step classical RK4 (the thesis's method) with a step-doubling error estimate
(`LagrangeModel.integrate(..., method="rk4")`), or SciPy's adaptive DOP853 (8th order, error
controlled by ``rtol``/``atol``). Constraint drift ``max |b.b - 1|`` is reported by
`LagrangeModel.constraint_drift` and is not corrected unless ``project=True``.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np
from scipy.integrate import solve_ivp

from superball.errors import UserError
from superball.model.structure import Tensegrity

FREE, PIN_A, PIN_B, FIXED = 0, 1, 2, 3


@dataclass
class Trajectory:
    """Recorded E-L trajectory.

    Attributes:
        t: times [s], shape (T,).
        y: state vectors, shape (T, n_state) (see `LagrangeModel` for the layout).
        model: the model that produced it (for `nodes`, `payload`, `energy`).
        error_estimate: step-doubling estimate of the RK4 global position error [m] (rk4 only).
    """

    t: np.ndarray
    y: np.ndarray
    model: LagrangeModel
    error_estimate: float | None = None

    def nodes(self) -> np.ndarray:
        """Node positions [m], shape (T, n_nodes, 3)."""
        return np.array([self.model.node_positions(y) for y in self.y])

    def node_velocities(self) -> np.ndarray:
        """Node velocities [m/s], shape (T, n_nodes, 3)."""
        return np.array([self.model.node_velocities(y) for y in self.y])

    def payload(self, j: int = 0) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """Position [m], velocity [m/s] and exact acceleration [m/s^2] of payload ``j``, each (T, 3)."""
        m = self.model
        pos = np.array([m.unpack(y)[2][j] for y in self.y])
        vel = np.array([m.unpack(y)[5][j] for y in self.y])
        acc = np.array([m.accelerations(y)[2][j] for y in self.y])
        return pos, vel, acc

    def energy(self) -> np.ndarray:
        """Total mechanical energy [J], shape (T,)."""
        return np.array([self.model.energy(y) for y in self.y])

    def drift(self) -> np.ndarray:
        """max_k |b_k.b_k - 1| at each sample, shape (T,)."""
        return np.array([self.model.constraint_drift(y) for y in self.y])


@dataclass
class LagrangeModel:
    """Skelton class-1 rod dynamics for a `Tensegrity`.

    The state vector is ``[R, B, P, R', B', P']`` flattened, where ``R``/``B`` are the rod centres
    [m] and unit directions, shape (k, 3), and ``P`` the payload positions [m], shape (p, 3).

    Args:
        robot: the tensegrity description (rods, cables, payloads, masses, inertias).
        gravity: gravitational acceleration vector [m/s^2], (3,) (default Earth, -z).
        damping: include the cables' damping (False: conservative model).
        rest_length: cable rest lengths [m], shape (n_cables,) (default: the description's nominal).
    """

    robot: Tensegrity
    gravity: np.ndarray = field(default_factory=lambda: np.array([0.0, 0.0, -9.81]))
    damping: bool = True
    rest_length: np.ndarray | None = None

    def __post_init__(self):
        r = self.robot
        if not r.rods:
            raise UserError(f"{r.name}: the Euler-Lagrange model needs at least one rod")
        self.gravity = np.asarray(self.gravity, float).reshape(3)
        idx = r.rod_node_index
        self.k_rods, self.n_pay = len(r.rods), len(r.payloads)
        self.node_a, self.node_b = idx[:, 0], idx[:, 1]
        self.length = np.array([r.rod_length(rod) for rod in r.rods])
        self.mass = np.array([rod.mass for rod in r.rods])
        self.J = np.array([rod.inertia(lk)[0] for rod, lk in zip(r.rods, self.length)])
        self.pay_mass = np.array([p.mass for p in r.payloads])
        self.mode = np.zeros(self.k_rods, dtype=int)
        self.anchor = np.zeros((self.k_rods, 3))  # fixed node position of pinned rods
        points = list(r.node_names) + [p.name for p in r.payloads]
        n_pts = len(points)
        self.C = np.zeros((len(r.cables), n_pts))  # incidence matrix: +1 at end 0, -1 at end 1
        for i, c in enumerate(r.cables):
            self.C[i, points.index(c.ends[0])] = 1.0
            self.C[i, points.index(c.ends[1])] = -1.0
        self.k_cable = np.array([c.stiffness for c in r.cables])
        self.c_cable = np.array([c.damping for c in r.cables]) * (1.0 if self.damping else 0.0)
        self.t_max = np.array([c.drive.max_tension if c.actuated else np.inf for c in r.cables])
        nominal = np.array([r.cable_rest_length(c) for c in r.cables])
        self.rest = nominal if self.rest_length is None else np.asarray(self.rest_length, float).reshape(nominal.shape)
        self.n_q = 2 * self.k_rods + self.n_pay  # 3-vectors per half state

    # ---- state packing ------------------------------------------------------------------
    def pack(self, R, B, P, dR, dB, dP) -> np.ndarray:
        parts = [np.asarray(a, float).reshape(-1, 3) for a in (R, B, P, dR, dB, dP)]
        return np.concatenate(parts).ravel()

    def unpack(self, y: np.ndarray):
        """(R, B, P, R', B', P') views of the state vector."""
        z = y.reshape(2 * self.n_q, 3)
        k, p = self.k_rods, self.n_pay
        q, v = z[: self.n_q], z[self.n_q :]
        return q[:k], q[k : 2 * k], q[2 * k : 2 * k + p], v[:k], v[k : 2 * k], v[2 * k : 2 * k + p]

    def state_from_nodes(self, nodes, node_vel=None, payload=None, payload_vel=None) -> np.ndarray:
        """State from node positions (n, 3) [m] and velocities (n, 3) [m/s] (rod lengths are taken
        from the description; ``b`` is normalised), payload positions and velocities (p, 3)."""
        nodes = np.asarray(nodes, float)
        nv = np.zeros_like(nodes) if node_vel is None else np.asarray(node_vel, float)
        a, b = nodes[self.node_a], nodes[self.node_b]
        d = b - a
        B = d / np.linalg.norm(d, axis=1, keepdims=True)
        R = (a + b) / 2
        dR = (nv[self.node_a] + nv[self.node_b]) / 2
        dd = (nv[self.node_b] - nv[self.node_a]) / self.length[:, None]
        dB = dd - np.sum(dd * B, axis=1, keepdims=True) * B  # keep b.b' = 0
        if payload is None:
            payload = np.array([p.position for p in self.robot.payloads], float).reshape(-1, 3)
        P = np.asarray(payload, float).reshape(-1, 3)
        dP = np.zeros_like(P) if payload_vel is None else np.asarray(payload_vel, float).reshape(-1, 3)
        return self.pack(R, B, P, dR, dB, dP)

    # ---- kinematics -------------------------------------------------------------------------
    def node_positions(self, y: np.ndarray) -> np.ndarray:
        """Node positions [m], shape (n_nodes, 3)."""
        R, B, *_ = self.unpack(y)
        out = np.empty((self.robot.n_nodes, 3))
        h = (self.length / 2)[:, None]
        out[self.node_a], out[self.node_b] = R - h * B, R + h * B
        return out

    def node_velocities(self, y: np.ndarray) -> np.ndarray:
        """Node velocities [m/s], shape (n_nodes, 3)."""
        _, _, _, dR, dB, _ = self.unpack(y)
        out = np.empty((self.robot.n_nodes, 3))
        h = (self.length / 2)[:, None]
        out[self.node_a], out[self.node_b] = dR - h * dB, dR + h * dB
        return out

    def cable_state(self, y: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """(lengths [m], length rates [m/s], tensions [N]) of the cables, each (n_cables,)."""
        X = np.vstack([self.node_positions(y), self.unpack(y)[2]])
        V = np.vstack([self.node_velocities(y), self.unpack(y)[5]])
        d, dv = self.C @ X, self.C @ V
        ln = np.linalg.norm(d, axis=1)
        rate = np.sum(d * dv, axis=1) / ln
        tension = np.clip(self.k_cable * (ln - self.rest) + self.c_cable * rate, 0.0, self.t_max)
        return ln, rate, tension

    # ---- dynamics -----------------------------------------------------------------------------
    def accelerations(self, y: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """(R'', B'', P'') [m/s^2, 1/s^2, m/s^2] at state ``y``."""
        R, B, P, dR, dB, dP = self.unpack(y)
        h = (self.length / 2)[:, None]
        na, nb = R - h * B, R + h * B
        X = np.empty((self.robot.n_nodes + self.n_pay, 3))
        V = np.empty_like(X)
        X[self.node_a], X[self.node_b], X[self.robot.n_nodes :] = na, nb, P
        V[self.node_a], V[self.node_b], V[self.robot.n_nodes :] = dR - h * dB, dR + h * dB, dP
        d, dv = self.C @ X, self.C @ V  # end0 - end1
        ln = np.sqrt(np.einsum("ij,ij->i", d, d))
        rate = np.einsum("ij,ij->i", d, dv) / ln
        tension = np.clip(self.k_cable * (ln - self.rest) + self.c_cable * rate, 0.0, self.t_max)
        F = -self.C.T @ ((tension / ln)[:, None] * d)  # pulls end0 towards end1 and vice versa
        fa, fb = F[self.node_a], F[self.node_b]
        fa = fa + 0.5 * self.mass[:, None] * self.gravity
        fb = fb + 0.5 * self.mass[:, None] * self.gravity
        fp = F[self.robot.n_nodes :] + self.pay_mass[:, None] * self.gravity
        mode = self.mode
        fr = fa + fb
        fB = h * (fb - fa)
        J = self.J.copy()
        pinned = mode != FREE
        if pinned.any():
            l2 = (self.length**2 / 4)[pinned]
            J[pinned] = J[pinned] + self.mass[pinned] * l2
            fB = np.where((mode == PIN_A)[:, None], 2 * h * fb, fB)
            fB = np.where((mode == PIN_B)[:, None], -2 * h * fa, fB)
        bb = np.einsum("ij,ij->i", B, B)
        xi = (np.einsum("ij,ij->i", B, fB) / J + np.einsum("ij,ij->i", dB, dB)) / bb
        ddB = fB / J[:, None] - xi[:, None] * B
        ddR = fr / self.mass[:, None]
        if pinned.any():
            ddR = np.where((mode == PIN_A)[:, None], h * ddB, ddR)
            ddR = np.where((mode == PIN_B)[:, None], -h * ddB, ddR)
            fixed = mode == FIXED
            ddR[fixed], ddB[fixed] = 0.0, 0.0
        ddP = fp / self.pay_mass[:, None] if self.n_pay else np.zeros((0, 3))
        return ddR, ddB, ddP

    def derivative(self, t: float, y: np.ndarray) -> np.ndarray:
        """dy/dt for an ODE solver."""
        n = 3 * self.n_q
        ddR, ddB, ddP = self.accelerations(y)
        out = np.empty_like(y)
        out[:n] = y[n:]
        out[n:] = np.concatenate([ddR.ravel(), ddB.ravel(), ddP.ravel()])
        return out

    # ---- pins -----------------------------------------------------------------------------------
    def pin(self, y: np.ndarray, nodes) -> np.ndarray:
        """Pin ``nodes`` (indices or names) where they are now; returns the state after the
        plastic impulse that stops them (rod momentum is otherwise kept)."""
        y = y.copy()
        R, B, P, dR, dB, dP = self.unpack(y)
        names = self.robot.node_names
        for node in nodes:
            i = names.index(node) if isinstance(node, str) else int(node)
            rods = np.flatnonzero((self.node_a == i) | (self.node_b == i))
            if rods.size == 0:
                raise UserError(f"pin: node {names[i]!r} is not a rod end")
            k = int(rods[0])
            is_a = self.node_a[k] == i
            h = self.length[k] / 2
            b = B[k]
            other_pinned = self.mode[k] == (PIN_B if is_a else PIN_A)
            if other_pinned or self.mode[k] == FIXED:
                self.mode[k] = FIXED
                dR[k], dB[k] = 0.0, 0.0
                continue
            s = -1.0 if is_a else 1.0  # node = r + s h b
            v = dR[k] + s * h * dB[k]
            vb = (b @ v) * b
            # impulse P at the node: dR += P/m, dB += s h (I - bb^T) P / J; choose P so v -> 0
            p = -vb * self.mass[k] - (v - vb) / (1 / self.mass[k] + h * h / self.J[k])
            dR[k] += p / self.mass[k]
            dB[k] += s * h * (p - (b @ p) * b) / self.J[k]
            self.mode[k] = PIN_A if is_a else PIN_B
            self.anchor[k] = R[k] + s * h * b
        return y

    def release_pins(self) -> None:
        self.mode[:] = FREE

    # ---- invariants -------------------------------------------------------------------------------
    def energy(self, y: np.ndarray) -> float:
        """Kinetic + gravitational + elastic energy [J] (the elastic part ignores the T_max clamp)."""
        R, B, P, dR, dB, dP = self.unpack(y)
        kin = 0.5 * np.sum(self.mass * np.sum(dR**2, 1)) + 0.5 * np.sum(self.J * np.sum(dB**2, 1))
        kin += 0.5 * np.sum(self.pay_mass * np.sum(dP**2, 1))
        grav = -np.sum(self.mass * (R @ self.gravity)) - np.sum(self.pay_mass * (P @ self.gravity))
        ln, _, _ = self.cable_state(y)
        stretch = np.maximum(ln - self.rest, 0.0)
        return float(kin + grav + 0.5 * np.sum(self.k_cable * stretch**2))

    def constraint_drift(self, y: np.ndarray) -> float:
        """max_k |b_k.b_k - 1| (dimensionless)."""
        B = self.unpack(y)[1]
        return float(np.abs(np.einsum("ij,ij->i", B, B) - 1.0).max())

    def project(self, y: np.ndarray) -> np.ndarray:
        """Renormalise every b and remove the component of b' along b (optional drift correction)."""
        y = y.copy()
        _, B, _, _, dB, _ = self.unpack(y)
        B /= np.linalg.norm(B, axis=1, keepdims=True)
        dB -= np.einsum("ij,ij->i", B, dB)[:, None] * B
        return y

    # ---- integration ------------------------------------------------------------------------------
    def rk4_step(self, y: np.ndarray, dt: float, t: float = 0.0) -> np.ndarray:
        f = self.derivative
        k1 = f(t, y)
        k2 = f(t + dt / 2, y + dt / 2 * k1)
        k3 = f(t + dt / 2, y + dt / 2 * k2)
        k4 = f(t + dt, y + dt * k3)
        return y + dt / 6 * (k1 + 2 * k2 + 2 * k3 + k4)

    def integrate(self, y0: np.ndarray, t_end: float, dt: float = 1e-4, record_dt: float | None = None,
                  method: str = "rk4", rtol: float = 1e-9, atol: float = 1e-10, project: bool = False,
                  estimate_error: bool = False) -> Trajectory:  # fmt: skip
        """Integrate from t = 0 to ``t_end`` [s].

        Args:
            y0: initial state.
            t_end: final time [s].
            dt: RK4 step [s] (``method="rk4"``), or the maximum step for DOP853.
            record_dt: sampling interval of the returned trajectory [s] (default ``dt``); a
                multiple of ``dt`` for RK4.
            method: ``"rk4"`` (fixed step) or ``"dop853"`` (adaptive, SciPy).
            rtol, atol: DOP853 error tolerances (relative, absolute in state units).
            project: renormalise b after every RK4 step (off: the constraint is kept by xi alone).
            estimate_error: also run RK4 with ``dt/2`` and report the step-doubling estimate of the
                global position error, ``max |x_dt - x_dt/2| * 16/15`` [m].
        """
        if t_end <= 0 or dt <= 0:
            raise UserError(f"integrate: t_end = {t_end} s and dt = {dt} s must be > 0")
        record_dt = dt if record_dt is None else record_dt
        if method == "dop853":
            t_eval = np.arange(0.0, t_end + record_dt / 2, record_dt)
            sol = solve_ivp(self.derivative, (0.0, t_eval[-1]), y0, method="DOP853", t_eval=t_eval,
                            rtol=rtol, atol=atol, max_step=dt)  # fmt: skip
            if not sol.success:
                raise RuntimeError(f"E-L integration failed: {sol.message}")
            return Trajectory(sol.t, sol.y.T, self)
        if method != "rk4":
            raise UserError(f"integrate: method = {method!r}; allowed 'rk4', 'dop853'")
        every = max(1, round(record_dt / dt))
        n = round(t_end / dt)
        t, y = self._rk4_run(y0, dt, n, every, project)
        err = None
        if estimate_error:
            _, y_half = self._rk4_run(y0, dt / 2, 2 * n, 2 * every, project)
            q = 3 * self.n_q
            err = float(np.abs(y[:, :q] - y_half[:, :q]).max() * 16 / 15)
        return Trajectory(t, y, self, err)

    def _rk4_run(self, y0, dt, n, every, project):
        ts, ys = [0.0], [np.asarray(y0, float).copy()]
        y = ys[0]
        for i in range(1, n + 1):
            y = self.rk4_step(y, dt, (i - 1) * dt)
            if project:
                y = self.project(y)
            if not np.all(np.isfinite(y)):
                raise RuntimeError(f"E-L integration diverged at t = {i * dt:.4g} s; use a smaller dt (now {dt:g} s)")
            if i % every == 0:
                ts.append(i * dt)
                ys.append(y)
        return np.array(ts), np.array(ys)
