"""Time-varying linear-Gaussian (TVLG) controllers and the KL-bounded LQR step of MDGPS (§6.3.3, Alg. 3).

Shapes: state dimension ``dx``, action dimension ``du``, horizon ``T``.

* :class:`LinearGaussianPolicy` — p(u_t | x_t) = N(K_t x_t + k_t, Sigma_t).
* :class:`LinearDynamics` — p(x_{t+1} | x_t, u_t) = N(F_t [x_t; u_t] + f_t, W_t).
* :class:`QuadraticCost` — l_t(x, u) = 1/2 [x; u]^T C_t [x; u] + [x; u]^T c_t (+ const).
* :func:`lqr_backward` — maximum-entropy LQR: for the cost l, the optimal policy
  N(-Q_uu^-1 (Q_ux x + q_u), Q_uu^-1).
* :func:`kl_bounded_update` — the C-step of mirror-descent GPS: minimise E_p[sum_t l_t] subject
  to sum_t E_p[KL(p(u|x) || pibar(u|x))] <= epsilon, where pibar is the linearised global
  policy. The Lagrangian is solved by LQR on the cost l / eta - log pibar(u|x) (and the policy's
  entropy), and the dual variable eta is found by bisection in log space so that the KL meets
  the bound (or eta is at its lower limit when the bound is slack).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from superball.errors import UserError


@dataclass(frozen=True)
class LinearGaussianPolicy:
    """p(u_t|x_t) = N(K_t x_t + k_t, Sigma_t): K (T, du, dx), k (T, du), Sigma (T, du, du)."""

    K: np.ndarray
    k: np.ndarray
    Sigma: np.ndarray

    @property
    def T(self) -> int:
        return len(self.k)

    def act(self, t: int, x: np.ndarray, rng: np.random.Generator | None = None) -> np.ndarray:
        mean = self.K[t] @ x + self.k[t]
        if rng is None:
            return mean
        return rng.multivariate_normal(mean, self.Sigma[t])


@dataclass(frozen=True)
class LinearDynamics:
    """x_{t+1} = F_t [x_t; u_t] + f_t + w, w ~ N(0, W_t): F (T, dx, dx+du), f (T, dx), W (T, dx, dx)."""

    F: np.ndarray
    f: np.ndarray
    W: np.ndarray


@dataclass(frozen=True)
class QuadraticCost:
    """l_t = 1/2 z^T C_t z + z^T c_t with z = [x; u]: C (T, dx+du, dx+du), c (T, dx+du)."""

    C: np.ndarray
    c: np.ndarray


def lqr_backward(dyn: LinearDynamics, cost: QuadraticCost, dx: int) -> LinearGaussianPolicy:
    """Maximum-entropy LQR backward pass: gains K, k and covariance Q_uu^-1 per time step."""
    T = len(cost.c)
    du = cost.c.shape[1] - dx
    K, k, S = np.zeros((T, du, dx)), np.zeros((T, du)), np.zeros((T, du, du))
    V, v = np.zeros((dx, dx)), np.zeros(dx)
    for t in range(T - 1, -1, -1):
        Q = cost.C[t].copy()
        q = cost.c[t].copy()
        if t < T - 1:
            Ft, ft = dyn.F[t], dyn.f[t]
            Q += Ft.T @ V @ Ft
            q += Ft.T @ (V @ ft + v)
        Qxx, Qux, Quu = Q[:dx, :dx], Q[dx:, :dx], Q[dx:, dx:]
        qx, qu = q[:dx], q[dx:]
        Quu = 0.5 * (Quu + Quu.T)
        try:
            L = np.linalg.cholesky(Quu)
        except np.linalg.LinAlgError:
            raise np.linalg.LinAlgError(
                f"LQR: Q_uu is not positive definite at t = {t} (cost too weak or eta too small); raise eta"
            ) from None
        inv = np.linalg.solve(L.T, np.linalg.solve(L, np.eye(du)))
        K[t] = -inv @ Qux
        k[t] = -inv @ qu
        S[t] = inv
        V = Qxx + Qux.T @ K[t] + K[t].T @ Qux + K[t].T @ Quu @ K[t]
        V = 0.5 * (V + V.T)
        v = qx + Qux.T @ k[t] + K[t].T @ qu + K[t].T @ Quu @ k[t]
    return LinearGaussianPolicy(K, k, S)


def forward(dyn: LinearDynamics, pol: LinearGaussianPolicy, mu0: np.ndarray, S0: np.ndarray):
    """State marginals under ``pol``: means (T, dx) and covariances (T, dx, dx) from x_0 ~ N(mu0, S0)."""
    T, dx = pol.T, len(mu0)
    mu, S = np.zeros((T, dx)), np.zeros((T, dx, dx))
    mu[0], S[0] = mu0, S0
    for t in range(T - 1):
        K, kk = pol.K[t], pol.k[t]
        m_xu = np.concatenate([mu[t], K @ mu[t] + kk])
        S_xu = np.block([[S[t], S[t] @ K.T], [K @ S[t], K @ S[t] @ K.T + pol.Sigma[t]]])
        mu[t + 1] = dyn.F[t] @ m_xu + dyn.f[t]
        S[t + 1] = dyn.F[t] @ S_xu @ dyn.F[t].T + dyn.W[t]
    return mu, S


def expected_cost(dyn: LinearDynamics, pol: LinearGaussianPolicy, cost: QuadraticCost, mu0, S0) -> float:
    """E_p[sum_t l_t] under the linear dynamics."""
    mu, S = forward(dyn, pol, mu0, S0)
    total = 0.0
    for t in range(pol.T):
        K, kk = pol.K[t], pol.k[t]
        m = np.concatenate([mu[t], K @ mu[t] + kk])
        Sz = np.block([[S[t], S[t] @ K.T], [K @ S[t], K @ S[t] @ K.T + pol.Sigma[t]]])
        total += 0.5 * (m @ cost.C[t] @ m + np.trace(cost.C[t] @ Sz)) + m @ cost.c[t]
    return float(total)


def policy_kl(dyn: LinearDynamics, p: LinearGaussianPolicy, q: LinearGaussianPolicy, mu0, S0) -> np.ndarray:
    """E_{x_t ~ p}[KL(p(u|x_t) || q(u|x_t))] per time step, (T,), under p's state marginals."""
    mu, S = forward(dyn, p, mu0, S0)
    out = np.zeros(p.T)
    du = p.k.shape[1]
    for t in range(p.T):
        Qi = np.linalg.inv(q.Sigma[t])
        D, e = p.K[t] - q.K[t], p.k[t] - q.k[t]
        mean_term = (D @ mu[t] + e) @ Qi @ (D @ mu[t] + e) + np.trace(D.T @ Qi @ D @ S[t])
        _, ld_q = np.linalg.slogdet(q.Sigma[t])
        _, ld_p = np.linalg.slogdet(p.Sigma[t])
        out[t] = 0.5 * (np.trace(Qi @ p.Sigma[t]) - du + ld_q - ld_p + mean_term)
    return out


def kl_augmented_cost(cost: QuadraticCost, prior: LinearGaussianPolicy, eta: float, dx: int) -> QuadraticCost:
    """The cost l / eta - log prior(u|x) as a quadratic in z = [x; u] (constants dropped)."""
    C, c = cost.C / eta, cost.c / eta
    C, c = C.copy(), c.copy()
    for t in range(len(c)):
        P = np.linalg.inv(prior.Sigma[t])
        K, kk = prior.K[t], prior.k[t]
        # -log N(u; K x + k, S) = 1/2 (u - K x - k)^T P (u - K x - k) + const
        C[t, :dx, :dx] += K.T @ P @ K
        C[t, :dx, dx:] -= K.T @ P
        C[t, dx:, :dx] -= P @ K
        C[t, dx:, dx:] += P
        c[t, :dx] += K.T @ P @ kk
        c[t, dx:] -= P @ kk
    return QuadraticCost(C, c)


@dataclass(frozen=True)
class KLStep:
    """Result of :func:`kl_bounded_update`: the policy, eta, the KL reached (sum over t) and the bound."""

    policy: LinearGaussianPolicy
    eta: float
    kl: float
    epsilon: float
    iterations: int


def kl_bounded_update(dyn: LinearDynamics, cost: QuadraticCost, prior: LinearGaussianPolicy, epsilon: float,
                      mu0: np.ndarray, S0: np.ndarray, eta_range=(1e-6, 1e16), tol: float = 0.05,
                      max_iter: int = 60, eta0: float | None = None) -> KLStep:  # fmt: skip
    """Minimise the expected cost within a KL ball of ``prior`` (summed over time) by dual bisection on eta.

    Large eta keeps the policy at the prior; small eta lets the cost dominate. The returned
    policy satisfies KL <= epsilon (1 + tol) unless even the largest eta cannot (then it is
    the closest one found). ``eta0`` (e.g. the previous iteration's eta) starts the search with
    a bracket around it (a factor e^2 each way, widened until it holds the bound), which needs
    fewer LQR solves than bisecting all of ``eta_range``."""
    if not epsilon > 0:
        raise UserError(f"epsilon = {epsilon}: must be > 0")
    dx = len(mu0)
    lo, hi = np.log(eta_range[0]), np.log(eta_range[1])

    def solve(log_eta):
        try:
            pol = lqr_backward(dyn, kl_augmented_cost(cost, prior, float(np.exp(log_eta)), dx), dx)
        except np.linalg.LinAlgError:
            return None, np.inf
        return pol, float(policy_kl(dyn, pol, prior, mu0, S0).sum())

    best = None
    it = 0
    if eta0 is not None and lo < np.log(eta0) < hi:
        # bracket [infeasible lo, feasible hi] around eta0, widening by e^2, e^4, ... each way
        e0 = float(np.log(eta0))
        pol, kl = solve(e0)
        it += 1
        if kl <= epsilon * (1 + tol):
            best = (pol, e0, kl)
            if kl >= epsilon * (1 - tol):
                return KLStep(pol, float(eta0), kl, epsilon, it)
            width, top = 2.0, e0
            while it < max_iter:
                cand = max(lo, top - width)
                pol, kl = solve(cand)
                it += 1
                if kl > epsilon * (1 + tol):
                    lo, hi = cand, top
                    break
                best, top = (pol, cand, kl), cand
                if kl >= epsilon * (1 - tol) or cand <= lo:
                    return KLStep(pol, float(np.exp(cand)), kl, epsilon, it)
                width *= 2.0
        else:
            width, bottom = 2.0, e0
            while it < max_iter:
                cand = min(hi, bottom + width)
                pol, kl = solve(cand)
                it += 1
                if kl <= epsilon * (1 + tol):
                    best, lo, hi = (pol, cand, kl), bottom, cand
                    if kl >= epsilon * (1 - tol):
                        return KLStep(pol, float(np.exp(cand)), kl, epsilon, it)
                    break
                bottom = cand
                if cand >= hi:
                    lo = hi
                    break
                width *= 2.0
    else:
        pol_lo, kl_lo = solve(lo)
        it += 1
        if kl_lo <= epsilon * (1 + tol):  # the bound is slack even at the smallest eta
            return KLStep(pol_lo, float(np.exp(lo)), kl_lo, epsilon, it)
    while it < max_iter and hi - lo > 1e-9:
        it += 1
        mid = 0.5 * (lo + hi)
        pol, kl = solve(mid)
        if kl <= epsilon * (1 + tol):
            best = (pol, mid, kl)
            hi = mid  # feasible: try a smaller eta (closer to the cost optimum)
            if kl >= epsilon * (1 - tol):
                break
        else:
            lo = mid
    if best is None:
        pol, kl = solve(hi)
        if pol is None:
            raise np.linalg.LinAlgError(
                f"KL step: the LQR failed for every eta up to {np.exp(hi):.3g} (Q_uu not positive definite); "
                "the anchor policy's covariance must be positive definite and the dynamics finite"
            )
        best = (pol, hi, kl)
    pol, log_eta, kl = best
    return KLStep(pol, float(np.exp(log_eta)), kl, epsilon, it)
