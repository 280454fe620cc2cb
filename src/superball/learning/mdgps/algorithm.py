"""One MDGPS iteration in small named steps (§6.3.3, Alg. 2 with the C-step of Alg. 3).

``collect`` → ``fit_dynamics`` (per condition, GMM prior) → ``linearize_global`` (the global
policy as a TVLG controller, by regression of its actions on the sampled states) →
``mdgps_step_rule`` (the step size: the global policy's predicted against actual improvement,
in floating point; ``adapt_step`` is the per-condition rule on the local policies' sample costs)
→ ``update_local`` (KL-bounded LQR towards lower cost) → ``update_global`` (precision-weighted
regression of the MLP on the local controllers' mean actions).

An environment is a :class:`TrajectoryEnv`.
"""

from __future__ import annotations

import time
from collections.abc import Sequence
from dataclasses import dataclass, field
from typing import Protocol

import numpy as np

from superball.choices import STEP_RULES
from superball.errors import UserError
from superball.learning.mdgps.dynamics import GMMPrior, fit_dynamics
from superball.learning.mdgps.global_policy import MLPPolicy
from superball.learning.mdgps.lqr import (
    LinearDynamics,
    LinearGaussianPolicy,
    QuadraticCost,
    expected_cost,
    kl_bounded_update,
)


class TargetFilter(Protocol):
    """What stands between a sampled action and the motors (the safety layer)."""

    def safe_targets(self, targets: np.ndarray) -> np.ndarray: ...


class TrajectoryEnv(Protocol):
    """What MDGPS trains on: states of ``dx``, actions of ``du``, ``T`` steps per rollout from each of
    ``conditions``; ``cost(x, u)`` with its constant quadratic expansion ``quadratic_cost()``.

    ``safety``: the layer every sampled action passes before it reaches the plant, or None.
    ``clean_obs``: the last observation before training noise and drop-out, or None where
    :meth:`observe` adds none.
    """

    dx: int
    du: int
    T: int

    @property
    def conditions(self) -> Sequence: ...

    @property
    def safety(self) -> TargetFilter | None: ...

    @property
    def clean_obs(self) -> np.ndarray | None: ...

    def reset(self, condition, rng: np.random.Generator) -> np.ndarray: ...

    def step(self, x: np.ndarray, u: np.ndarray) -> np.ndarray: ...

    def observe(self, x: np.ndarray) -> np.ndarray: ...

    def cost(self, x: np.ndarray, u: np.ndarray) -> float: ...

    def quadratic_cost(self) -> QuadraticCost: ...


@dataclass
class Samples:
    """States X (N, T, dx), actions U (N, T, du), observations Ob (N, T, do) as the policy saw them
    (with training noise and drop-out), costs L (N, T); Oc (N, T, do): the clean observations when
    the environment gives them (``env.clean_obs``), else None."""

    X: np.ndarray
    U: np.ndarray
    Ob: np.ndarray
    L: np.ndarray
    Oc: np.ndarray | None = None

    @property
    def mean_cost(self) -> float:
        return float(self.L.sum(axis=1).mean())


def collect(env: TrajectoryEnv, condition, policy, n: int, rng: np.random.Generator, global_policy: MLPPolicy | None = None,
            use_global: bool = False) -> Samples:  # fmt: skip
    """``n`` rollouts of the local TVLG ``policy`` (or of the noisy global policy)."""
    T = env.T
    X, U = np.zeros((n, T, env.dx)), np.zeros((n, T, env.du))
    Ob, Oc, L = [], [], np.zeros((n, T))
    for i in range(n):
        x = env.reset(condition, rng)
        obs, clean = [], []
        for t in range(T):
            o = env.observe(x)
            obs.append(o)
            clean.append(o if env.clean_obs is None else env.clean_obs)
            if use_global:
                assert global_policy is not None and global_policy.sigma is not None, "use_global needs the policy"
                u = global_policy(o[None])[0] + rng.normal(0.0, global_policy.sigma)
            else:
                u = policy.act(t, x, rng)
            if env.safety is not None:  # the action that reaches the motors
                u = env.safety.safe_targets(u)
            X[i, t], U[i, t] = x, u
            L[i, t] = env.cost(x, u)
            if t < T - 1:
                x = env.step(x, u)
        Ob.append(obs)
        Oc.append(clean)
    return Samples(X, U, np.asarray(Ob, float), L, np.asarray(Oc, float))


def linearize_global(global_policy: MLPPolicy, samples: Samples, reg: float = 1e-6,
                     relative_reg: float | None = None) -> LinearGaussianPolicy:  # fmt: skip
    """pibar_t(u|x) = N(Kbar_t x + kbar_t, Sbar_t): per-step least squares of the global policy's
    mean actions on the sampled states; Sbar = its exploration covariance + the fit residual.
    The policy is evaluated on the clean observations (``samples.Oc``) when there are any: the
    training noise is there to make the regression robust, not part of the policy the local
    controllers are held near (with 10 % noise the fit on noisy inputs made the chain stop rolling).

    ``relative_reg`` (default: 1 when there are fewer samples than state dimensions, else 0) adds
    a ridge of that multiple of the mean state variance: with N samples and dx > N state
    dimensions the plain fit interpolates the N points with arbitrary gains, and a local policy
    held near that fit stops working (observed on SUPERball: 5 samples, 96-D state). GPS's
    alternative, a Gaussian prior over the (state, action) pairs of all time steps, predicted the
    global policy's actions on new samples of SUPERball's chain worse than this ridge (error 0.37
    and 0.19 of the actions' spread against 0.30 and 0.12, two conditions)."""
    N, T, dx = samples.X.shape
    du = samples.U.shape[2]
    K, k, S = np.zeros((T, du, dx)), np.zeros((T, du)), np.zeros((T, du, du))
    obs = samples.Oc if samples.Oc is not None else samples.Ob
    Ug = global_policy(obs.reshape(N * T, -1)).reshape(N, T, du)
    sig2 = np.diag(np.asarray(global_policy.sigma, float) ** 2)
    for t in range(T):
        x, u = samples.X[:, t], Ug[:, t]
        xm, um = x.mean(0), u.mean(0)
        Cxx = (x - xm).T @ (x - xm) / N
        rr = relative_reg if relative_reg is not None else (1.0 if N <= dx else 0.0)
        Cxx = Cxx + (reg + rr * np.trace(Cxx) / dx) * np.eye(dx)
        Cux = (u - um).T @ (x - xm) / N
        K[t] = np.linalg.solve(Cxx, Cux.T).T
        k[t] = um - K[t] @ xm
        r = u - x @ K[t].T - k[t]
        S[t] = sig2 + r.T @ r / N
    return LinearGaussianPolicy(K, k, S)


@dataclass
class ConditionState:
    """Per-condition state: the local policy, the KL step size and the dynamics prior."""

    policy: LinearGaussianPolicy
    epsilon: float
    prior: GMMPrior = field(default_factory=GMMPrior)
    dynamics: LinearDynamics | None = None
    predicted_cost: float | None = None
    eta: float | None = None  # the last KL step's dual variable (starts the next search)
    last_cost: float | None = None
    anchor_cost: float | None = None  # the KL anchor's (linearised global policy's) Laplace cost, last step


def fit_local_dynamics(cs: ConditionState, samples: Samples, timings: dict | None = None) -> LinearDynamics:
    """Add the samples to the condition's GMM prior and fit its per-step dynamics (``cs.dynamics``).
    ``timings``: seconds added under ``dynamics``."""
    t0 = time.perf_counter()
    if len(samples.X) < 2:
        raise UserError(f"fitting dynamics needs >= 2 samples per condition, got {len(samples.X)}")
    cs.prior.update(samples.X, samples.U)
    cs.dynamics = fit_dynamics(samples.X, samples.U, cs.prior)
    if timings is not None:
        timings["dynamics"] = timings.get("dynamics", 0.0) + time.perf_counter() - t0
    return cs.dynamics


def initial_state_distribution(env: TrajectoryEnv, samples: Samples) -> tuple[np.ndarray, np.ndarray]:
    """(mu0 (dx,), S0 (dx, dx)): the Gaussian of the samples' first states (+ 1e-6 I)."""
    x0 = samples.X[:, 0]
    return x0.mean(0), np.cov(x0.T) + 1e-6 * np.eye(env.dx)


def local_step(env: TrajectoryEnv, cs: ConditionState, samples: Samples, pibar: LinearGaussianPolicy,
               timings: dict | None = None, x0=None) -> float:  # fmt: skip
    """The KL-bounded LQR step around ``pibar`` under ``cs.dynamics`` (fitted first); returns the
    predicted expected cost of the new local policy. ``x0``: the samples' (mu0, S0) when already
    computed (:func:`initial_state_distribution`). ``timings``: seconds added under ``local``."""
    t0 = time.perf_counter()
    mu0, S0 = x0 if x0 is not None else initial_state_distribution(env, samples)
    assert cs.dynamics is not None, "the dynamics are fitted before the local step"
    step = kl_bounded_update(cs.dynamics, env.quadratic_cost(), pibar, cs.epsilon, mu0, S0, eta0=cs.eta)
    cs.policy, cs.eta = step.policy, step.eta
    cs.predicted_cost = expected_cost(cs.dynamics, step.policy, env.quadratic_cost(), mu0, S0)
    if timings is not None:
        timings["local"] = timings.get("local", 0.0) + time.perf_counter() - t0
    return cs.predicted_cost


def update_local(env: TrajectoryEnv, cs: ConditionState, samples: Samples, pibar: LinearGaussianPolicy,
                 timings: dict | None = None) -> float:  # fmt: skip
    """Fit dynamics and take the KL-bounded step; returns the predicted expected cost of the new policy.
    ``timings``: seconds added under ``dynamics`` (GMM prior + fit) and ``local`` (KL-bounded LQR)."""
    fit_local_dynamics(cs, samples, timings)
    return local_step(env, cs, samples, pibar, timings)


def update_global(global_policy: MLPPolicy, data: list[tuple[Samples, LinearGaussianPolicy]], seed: int = 0,
                  safety=None, inputs: str = "noisy") -> float:  # fmt: skip
    """Regress the MLP on the local controllers' mean actions at the sampled states (precision-weighted);
    with ``safety`` (a :class:`~superball.control.safety.SafeController`) on those actions after the
    safety layer, so that the policy learns commands that reach the motors unchanged. ``inputs``:
    ``noisy`` (the observations as the policy saw them, with training noise and drop-out) or
    ``clean`` (``Samples.Oc``)."""
    if inputs not in ("noisy", "clean"):
        raise UserError(f"inputs = {inputs!r}: allowed 'noisy', 'clean'")
    Ob, U, P = [], [], []
    for s, pol in data:
        N, T, _ = s.X.shape
        obs = s.Oc if inputs == "clean" and s.Oc is not None else s.Ob
        for t in range(T):
            Ob.append(obs[:, t])
            U.append(s.X[:, t] @ pol.K[t].T + pol.k[t])
            P.append(np.repeat(np.linalg.inv(pol.Sigma[t])[None], N, axis=0))
    targets = np.vstack(U)
    if safety is not None:
        targets = safety.safe_batch(targets)
    return global_policy.fit(np.vstack(Ob), targets, np.vstack(P), seed=seed)


def adapt_step(cs: ConditionState, new_cost: float, eps_range=(1e-3, 1e3)) -> float:
    """Per-condition step-size rule on the local policies' sample costs (``step_rule="local"``):
    eps *= predicted / (2 (predicted - actual)), clipped to [0.1, 10]x and ``eps_range``, with
    predicted = last sample cost - the LQR's predicted cost and actual = last - new sample cost.

    All in floating point (the 2017 release accumulated costs in integers)."""
    if cs.last_cost is not None and cs.predicted_cost is not None:
        predicted = float(cs.last_cost) - float(cs.predicted_cost)
        actual = float(cs.last_cost) - float(new_cost)
        mult = predicted / (2.0 * max(1e-4, predicted - actual)) if predicted > 0 else 0.5
        cs.epsilon = float(np.clip(cs.epsilon * np.clip(mult, 0.1, 10.0), *eps_range))
    cs.last_cost = float(new_cost)
    return cs.epsilon


def mdgps_step_rule(states: dict, anchor_costs: dict, eps_range=(1e-3, 1e3)) -> float | None:
    """The MDGPS step-size rule (Montgomery & Levine 2016), one multiplier for all conditions.

    The step is a mirror-descent step of the *global* policy, so it is judged by the linearised
    global policy, all costs under the Laplace (linear-Gaussian) estimate, averaged over conditions:

    * predicted = mean_c [L(pibar_c^prev; dyn_c^prev) - L(p_c^prev; dyn_c^prev)]: what the last
      KL step promised over its anchor, under the dynamics fitted then (``cs.anchor_cost`` and
      ``cs.predicted_cost``);
    * actual = mean_c [L(pibar_c^prev; dyn_c^prev) - L(pibar_c^now; dyn_c^now)]: how much the global
      policy, retrained and linearised on the new samples, improved under the new dynamics
      (``anchor_costs[c]``).

    Every epsilon is multiplied by predicted / (2 max(1e-4, predicted - actual)), clipped to
    [0.1, 5] (0.5 when nothing was predicted) and to ``eps_range``. Comparing Laplace estimates
    with Laplace estimates keeps the model's bias out of the ratio; the mean over conditions keeps
    a few noisy conditions from setting the step. Returns the multiplier, or None when there is no
    previous step yet (nothing changes). Also records ``anchor_costs`` as the next ``anchor_cost``."""
    prev = [c for c in anchor_costs if states[c].anchor_cost is not None and states[c].predicted_cost is not None]
    mult = None
    if prev:
        base = np.mean([states[c].anchor_cost for c in prev])
        predicted = float(base - np.mean([states[c].predicted_cost for c in prev]))
        actual = float(base - np.mean([anchor_costs[c] for c in prev]))
        mult = float(np.clip(predicted / (2.0 * max(1e-4, predicted - actual)), 0.1, 5.0)) if predicted > 0 else 0.5
        for c in prev:
            states[c].epsilon = float(np.clip(states[c].epsilon * mult, *eps_range))
    for c, v in anchor_costs.items():
        states[c].anchor_cost = float(v)
    return mult


@dataclass(frozen=True)
class IterationResult:
    """What one MDGPS iteration returns.

    Attributes:
        costs: condition -> mean sample cost of its rollouts.
        loss: the final loss of the global regression (of the deployed network when there is one).
        anchor_loss: with a clean anchor, the anchor's regression loss (else None).
        step_mult: the ``mdgps`` step rule's multiplier (None before there is a previous step, or with ``local``).
    """

    costs: dict
    loss: float
    anchor_loss: float | None = None
    step_mult: float | None = None


def iteration(env: TrajectoryEnv, states: dict, global_policy: MLPPolicy, n: int, rng: np.random.Generator,
              anchor_global: bool = True, on_samples=None, timings: dict | None = None,
              sample_global: bool = False, step_rule: str = "mdgps", deployed: MLPPolicy | None = None
              ) -> IterationResult:  # fmt: skip
    """One MDGPS iteration over all conditions; returns the mean sample cost per condition and the losses
    (:class:`IterationResult`).

    Per condition: collect, fit the dynamics, linearise the global policy on the samples; then the
    step sizes (``step_rule``: ``mdgps``, :func:`mdgps_step_rule`, or ``local``, :func:`adapt_step`);
    then every condition's KL-bounded step; then the global regression on all of them.
    ``anchor_global=False`` bounds each local step around the previous local policy instead of the
    linearised global policy (an ablation); ``on_samples(condition, samples)`` is called right
    after each condition's rollouts (e.g. to chain the next condition's start).
    ``sample_global``: roll out the (noisy) global policy instead of the local ones, once it has been
    trained (the on-policy variant of MDGPS; the first iteration samples the local policies).
    ``deployed``: a second MLP, the policy that is deployed (it rolls out when ``sample_global``):
    then ``global_policy`` is the *clean anchor*, regressed on the clean observations and the one
    linearised, and ``deployed`` is regressed on the same targets from the noisy, drop-out
    observations. Regressing one network on the noisy inputs every iteration, on targets that come
    from its own previous outputs, fits E[its output | noisy input] again and again: a blur that
    compounds with each iteration. With a clean anchor the noise acts once, in the deployed copy.
    ``timings``: seconds per step (``collect``, ``linearize``, ``dynamics``, ``local``, ``global``)
    are added to this dict."""
    if step_rule not in STEP_RULES:
        raise UserError(f"step_rule = {step_rule!r}: allowed {', '.join(map(repr, STEP_RULES))}")
    costs, data, fitted, anchor_costs = {}, [], {}, {}
    tm = timings if timings is not None else {}

    def clock(key, t0):
        tm[key] = tm.get(key, 0.0) + time.perf_counter() - t0

    for c, cs in states.items():
        t0 = time.perf_counter()
        actor = deployed if deployed is not None else global_policy
        s = collect(env, c, cs.policy, n, rng, actor, use_global=sample_global and bool(actor.stats))
        if on_samples is not None:
            on_samples(c, s)
        clock("collect", t0)
        costs[c] = s.mean_cost
        if step_rule == "local":
            adapt_step(cs, s.mean_cost)
        else:
            cs.last_cost = s.mean_cost
        fit_local_dynamics(cs, s, tm)
        t0 = time.perf_counter()
        pibar = linearize_global(global_policy, s) if global_policy.stats and anchor_global else cs.policy
        clock("linearize", t0)
        x0 = initial_state_distribution(env, s)
        if step_rule == "mdgps":
            t0 = time.perf_counter()
            anchor_costs[c] = expected_cost(cs.dynamics, pibar, env.quadratic_cost(), *x0)
            clock("local", t0)
        fitted[c] = (s, pibar, x0)
    step_mult = mdgps_step_rule(states, anchor_costs) if step_rule == "mdgps" else None
    for c, cs in states.items():
        s, pibar, x0 = fitted[c]
        local_step(env, cs, s, pibar, tm, x0)
        data.append((s, cs.policy))
    t0 = time.perf_counter()
    seed, safety = int(rng.integers(2**31)), env.safety
    anchor_loss = None
    if deployed is None:
        loss = update_global(global_policy, data, seed=seed, safety=safety)
    else:
        loss = update_global(deployed, data, seed=seed, safety=safety)
        anchor_loss = update_global(global_policy, data, seed=seed + 1, safety=safety, inputs="clean")
    clock("global", t0)
    return IterationResult(costs, loss, anchor_loss, step_mult)
