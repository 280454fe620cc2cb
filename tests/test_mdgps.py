"""MDGPS building blocks (issue 6): LQR against closed form, the KL bound, dynamics fitting."""

import numpy as np
import pytest
from scipy.linalg import solve_discrete_are

from superball.learning.mdgps import (
    GMMPrior,
    LinearDynamics,
    LinearGaussianPolicy,
    QuadraticCost,
    expected_cost,
    fit_dynamics,
    kl_bounded_update,
    lqr_backward,
    policy_kl,
)

DX, DU, T = 4, 2, 40


def _system(seed=0, T=T):
    rng = np.random.default_rng(seed)
    A = np.eye(DX) + 0.1 * rng.normal(size=(DX, DX))
    B = 0.5 * rng.normal(size=(DX, DU))
    Qx, R = np.diag([1.0, 2.0, 0.5, 1.5]), 0.1 * np.eye(DU)
    F = np.repeat(np.hstack([A, B])[None], T, axis=0)
    dyn = LinearDynamics(F, np.zeros((T, DX)), np.repeat(1e-3 * np.eye(DX)[None], T, axis=0))
    C = np.zeros((T, DX + DU, DX + DU))
    C[:, :DX, :DX], C[:, DX:, DX:] = Qx, R
    return A, B, Qx, R, dyn, QuadraticCost(C, np.zeros((T, DX + DU)))


def test_lqr_matches_the_riccati_solution():
    A, B, Qx, R, dyn, cost = _system(T=200)
    pol = lqr_backward(dyn, cost, DX)
    P = solve_discrete_are(A, B, Qx, R)  # infinite horizon: the early gains of a long horizon converge to it
    K_inf = -np.linalg.solve(R + B.T @ P @ B, B.T @ P @ A)
    np.testing.assert_allclose(pol.K[0], K_inf, rtol=1e-6, atol=1e-8)
    np.testing.assert_allclose(pol.Sigma[0], np.linalg.inv(R + B.T @ P @ B), rtol=1e-6)  # max-entropy covariance
    np.testing.assert_allclose(pol.k, 0.0, atol=1e-12)


def test_kl_bounded_update_respects_the_bound_and_lowers_the_cost():
    A, B, Qx, R, dyn, cost = _system(1)
    mu0, S0 = np.ones(DX), 0.01 * np.eye(DX)
    prior = LinearGaussianPolicy(np.zeros((T, DU, DX)), np.zeros((T, DU)), np.repeat(np.eye(DU)[None], T, axis=0))
    opt = lqr_backward(dyn, cost, DX)
    kl_opt = policy_kl(dyn, opt, prior, mu0, S0).sum()
    for eps in (0.05 * kl_opt, 0.3 * kl_opt):
        step = kl_bounded_update(dyn, cost, prior, eps, mu0, S0)
        kl = policy_kl(dyn, step.policy, prior, mu0, S0).sum()
        assert kl <= eps * 1.05 and kl >= eps * 0.95  # the bound is active and met
        c_prior = expected_cost(dyn, prior, cost, mu0, S0)
        c_new = expected_cost(dyn, step.policy, cost, mu0, S0)
        assert c_new < c_prior
        # a warm start from a nearby eta (below or above) meets the same bound with fewer LQR solves
        for f in (0.3, 3.0):
            warm = kl_bounded_update(dyn, cost, prior, eps, mu0, S0, eta0=step.eta * f)
            kl_w = policy_kl(dyn, warm.policy, prior, mu0, S0).sum()
            assert eps * 0.95 <= kl_w <= eps * 1.05 and warm.iterations < step.iterations
    loose = kl_bounded_update(dyn, cost, prior, 10 * kl_opt, mu0, S0)  # slack: the unconstrained optimum
    np.testing.assert_allclose(loose.policy.K, opt.K, rtol=1e-3, atol=1e-6)
    with pytest.raises(ValueError, match="epsilon"):
        kl_bounded_update(dyn, cost, prior, 0.0, mu0, S0)
    bad = LinearGaussianPolicy(prior.K, prior.k, -prior.Sigma)  # no Gaussian: a clear error, not a None policy
    with pytest.raises(np.linalg.LinAlgError, match="every eta"):
        kl_bounded_update(dyn, cost, bad, 1.0, mu0, S0)


def test_dynamics_fitting_recovers_a_known_linear_system():
    A, B, *_ = _system(2)
    rng = np.random.default_rng(3)
    N = 40
    X, U = np.zeros((N, T, DX)), rng.normal(size=(N, T, DU))
    X[:, 0] = rng.normal(size=(N, DX))
    c = np.array([0.1, -0.2, 0.0, 0.3])
    for t in range(T - 1):
        X[:, t + 1] = X[:, t] @ A.T + U[:, t] @ B.T + c + 1e-3 * rng.normal(size=(N, DX))
    dyn = fit_dynamics(X, U)
    np.testing.assert_allclose(dyn.F[5], np.hstack([A, B]), atol=2e-3)
    np.testing.assert_allclose(dyn.f[5], c, atol=2e-3)
    assert np.all(np.linalg.eigvalsh(dyn.W[5]) > 0) and np.trace(dyn.W[5]) < 1e-4 * 10
    # with 5 samples per step the problem is underdetermined; the GMM prior over all steps fixes it
    with pytest.raises(ValueError, match="without a prior"):
        fit_dynamics(X[:5], U[:5])
    prior = GMMPrior(components=2, strength=1.0)
    prior.update(X, U)
    few = fit_dynamics(X[:5], U[:5], prior)
    np.testing.assert_allclose(few.F[5], np.hstack([A, B]), atol=0.05)


class PointMass:
    """A 2-D point mass pushed by a force towards the origin: x = (p, v), u = force, dt = 0.1 s."""

    dx, du, T, conditions = 4, 2, 20, (0, 1)
    safety, clean_obs = None, None  # no safety layer, no observation noise

    def __init__(self):
        dt = 0.1
        self.A = np.block([[np.eye(2), dt * np.eye(2)], [np.zeros((2, 2)), np.eye(2)]])
        self.B = np.vstack([np.zeros((2, 2)), dt * np.eye(2)])
        self.Q, self.R = np.diag([1.0, 1.0, 0.1, 0.1]), 0.01 * np.eye(2)

    def reset(self, c, rng):
        return np.array([[2.0, 0.0, 0, 0], [0.0, -2.0, 0, 0]][c]) + 0.01 * rng.normal(size=4)

    def step(self, x, u):
        return self.A @ x + self.B @ u

    def observe(self, x):
        return x

    def cost(self, x, u):
        return 0.5 * x @ self.Q @ x + 0.5 * u @ self.R @ u

    def quadratic_cost(self):
        C = np.zeros((self.T, 6, 6))
        C[:, :4, :4], C[:, 4:, 4:] = self.Q, self.R
        return QuadraticCost(C, np.zeros((self.T, 6)))


def _point_mass_problem(seed: int, epsilon: float, epochs: int):
    """The point mass with zero-gain local policies of unit noise, their states and a small MLP."""
    from superball.learning.mdgps.algorithm import ConditionState
    from superball.learning.mdgps.global_policy import MLPPolicy

    env = PointMass()
    init = LinearGaussianPolicy(np.zeros((env.T, 2, 4)), np.zeros((env.T, 2)), np.repeat(np.eye(2)[None], env.T, 0))
    states = {c: ConditionState(init, epsilon=epsilon, prior=GMMPrior(components=2)) for c in env.conditions}
    glob = MLPPolicy(4, 2, hidden=(32, 32), epochs=epochs, sigma=np.full(2, 0.1))
    return env, np.random.default_rng(seed), states, glob


def test_one_mdgps_iteration_lowers_the_cost_and_the_global_policy_follows():
    from superball.learning.mdgps.algorithm import collect, iteration

    env, rng, states, glob = _point_mass_problem(seed=0, epsilon=5.0, epochs=200)
    phases: dict = {}
    first = iteration(env, states, glob, 10, rng, timings=phases).costs
    assert set(phases) == {"collect", "linearize", "dynamics", "local", "global"} and min(phases.values()) >= 0
    after = {c: collect(env, c, states[c].policy, 10, rng).mean_cost for c in env.conditions}
    for c in env.conditions:
        assert after[c] < 0.7 * first[c], (c, first[c], after[c])
    # the global policy imitates the local controllers (without their noise) on their own states
    g = {c: collect(env, c, None, 10, rng, glob, use_global=True).mean_cost for c in env.conditions}
    for c in env.conditions:
        assert g[c] < first[c]
    # on-policy MDGPS: once trained, the rollouts come from the noisy global policy
    res = []  # action minus the global policy's mean, taken before the iteration retrains the MLP

    def residual(c, s):
        res.append((s.U - glob(s.Ob.reshape(-1, s.Ob.shape[-1])).reshape(s.U.shape)).reshape(-1, 2))

    iteration(env, states, glob, 10, rng, on_samples=residual, sample_global=True)
    np.testing.assert_allclose(np.concatenate(res).std(0), glob.sigma, rtol=0.15)


def test_mdgps_step_rule_judges_the_global_policy_with_one_multiplier():
    from superball.learning.mdgps.algorithm import ConditionState, mdgps_step_rule

    pol = LinearGaussianPolicy(np.zeros((2, 1, 1)), np.zeros((2, 1)), np.ones((2, 1, 1)))

    def states(eps=(1.0, 4.0)):
        out = {c: ConditionState(pol, e) for c, e in enumerate(eps)}
        # last step: anchors cost -1 and -3, the KL steps promised -2 and -4 (predicted improvement 1)
        out[0].anchor_cost, out[0].predicted_cost = -1.0, -2.0
        out[1].anchor_cost, out[1].predicted_cost = -3.0, -4.0
        return out

    # realised as predicted on average (one condition better, one worse): grow, by the clip 5
    s = states()
    assert mdgps_step_rule(s, {0: -3.0, 1: -3.0}) == 5.0
    assert [s[0].epsilon, s[1].epsilon] == [5.0, 20.0] and [s[0].anchor_cost, s[1].anchor_cost] == [-3.0, -3.0]
    # half the predicted improvement: keep the step; none: halve it; worse: shrink, down to 0.1
    for new, mult in (((-1.5, -3.5), 1.0), ((-1.0, -3.0), 0.5), ((0.0, -2.0), 1.0 / 4.0), ((5.0, 3.0), 0.1)):
        s = states()
        assert mdgps_step_rule(s, dict(enumerate(new))) == pytest.approx(mult)
        assert s[1].epsilon == pytest.approx(4.0 * mult)
    # the first iteration has no previous step: nothing changes but the anchors' costs are kept
    s = {0: ConditionState(pol, 2.0)}
    assert mdgps_step_rule(s, {0: -1.0}) is None and s[0].epsilon == 2.0 and s[0].anchor_cost == -1.0


@pytest.mark.slow
def test_mdgps_iterations_keep_improving_under_the_step_rule():
    from superball.learning.mdgps.algorithm import collect, iteration

    env, rng, states, glob = _point_mass_problem(seed=1, epsilon=2.0, epochs=100)
    costs, mults = [], []
    for _ in range(4):
        result = iteration(env, states, glob, 8, rng)
        costs.append(np.mean(list(result.costs.values())))
        mults.append(result.step_mult)
        assert states[0].epsilon == states[1].epsilon  # one step size for all conditions
    assert mults[0] is None and all(0.1 <= m <= 5.0 for m in mults[1:]) and states[0].epsilon > 2.0
    assert costs[-1] < costs[1] < costs[0]
    g = np.mean([collect(env, c, None, 8, rng, glob, use_global=True).mean_cost for c in env.conditions])
    assert g < 0.7 * costs[0]  # and the global policy with it (23.3 against 37.6 when written)
    with pytest.raises(ValueError, match="step_rule"):
        iteration(env, states, glob, 8, rng, step_rule="classic")


class NoisyPointMass(PointMass):
    """The point mass observed through Gaussian noise (the clean reading in ``clean_obs``)."""

    def __init__(self, noise: float, seed: int = 0):
        super().__init__()
        self.noise, self._rng = noise, np.random.default_rng(seed)

    def observe(self, x):
        self.clean_obs = np.array(x, float)
        return self.clean_obs + self._rng.normal(0.0, self.noise, 4)


@pytest.mark.slow
def test_a_clean_anchor_keeps_the_input_noise_from_compounding():
    """Regressed on noisy inputs every iteration, on targets made from its own outputs, one network
    fits E[output | noisy input] again and again; the clean anchor carries the iterations instead and
    the deployed copy is blurred once."""
    from superball.learning.mdgps.algorithm import collect, iteration, update_global
    from superball.learning.mdgps.global_policy import MLPPolicy

    env = NoisyPointMass(noise=0.5)
    _, rng, states, anchor = _point_mass_problem(seed=2, epsilon=5.0, epochs=100)
    deployed = MLPPolicy(4, 2, hidden=(32, 32), epochs=100, sigma=np.full(2, 0.1))
    for _ in range(2):
        result = iteration(env, states, anchor, 8, rng, deployed=deployed)
    assert result.anchor_loss > 0 and deployed.stats and anchor.stats
    # both learned from the same targets: on the clean states the anchor reproduces them, the noisy-input copy
    # less well, and the deployed copy is the one that rolls out on-policy (its noisy inputs)
    s = collect(env, 0, states[0].policy, 8, rng)
    target = np.einsum("tux,ntx->ntu", states[0].policy.K, s.X) + states[0].policy.k
    err = {n: np.abs(p(s.Oc.reshape(-1, 4)).reshape(target.shape) - target).mean() for n, p in
           (("anchor", anchor), ("deployed", deployed))}  # fmt: skip
    assert err["anchor"] < 0.5 * err["deployed"], err
    with pytest.raises(ValueError, match="inputs"):
        update_global(anchor, [(s, states[0].policy)], inputs="denoised")


def test_superball_mdgps_environment_state_cost_and_dropout():
    from superball.learning.mdgps.superball_env import SuperballMDGPSEnv

    env = SuperballMDGPSEnv(T=5, noise=0.0, dropout=0.5)
    assert (env.dx, env.du) == (96, 12) and len(env.conditions) == 6  # 12 endpoints + 12 motors; 6 ring faces
    rng = np.random.default_rng(0)
    x = env.reset(env.conditions[0], rng)
    np.testing.assert_allclose(x[:36].reshape(12, 3), env.sim.state().node_pos)
    u = env.sim.nominal_rest.copy()
    u[0] -= 0.2
    x1 = env.step(x, u)
    v = x1[36:72].reshape(12, 3)
    assert env.cost(x1, env.sim.nominal_rest) == pytest.approx(-v[:, 0].mean())
    np.testing.assert_allclose(x1[72:84], env.sim.state().motor_position)
    assert x1[84] == pytest.approx(x1[72] / env.sim.control_dt)  # motor velocity from the position change
    # the quadratic expansion equals the cost up to a constant
    q = env.quadratic_cost()

    def quad(xx, uu):
        z = np.concatenate([xx, uu])
        return 0.5 * z @ q.C[0] @ z + z @ q.c[0]

    u2 = u + 0.05
    assert env.cost(x1, u) - quad(x1, u) == pytest.approx(env.cost(x, u2) - quad(x, u2), abs=1e-9)
    o1 = env.observe(x1)
    env.step(x1, u)
    o2 = env.observe(x1)
    held = o2 == o1
    assert 0 < held.sum() < len(o1)  # about half the readings dropped and held
    # training noise is a share of the signal's range: 2 g for the bar-axis accelerations (not the
    # accelerometer's 32 g full scale), the stroke and angle ranges for the full observation
    noisy = SuperballMDGPSEnv(T=5, noise=0.1, dropout=0.0)
    noisy.reset(noisy.conditions[0], np.random.default_rng(1))
    d = np.array([noisy.observe(None) - noisy.clean_obs for _ in range(400)])
    assert d.std() == pytest.approx(0.1 * 2 * 9.81, rel=0.1)


@pytest.mark.slow
def test_superball_training_checkpoints_and_resumes_bit_identically(tmp_path):
    from superball.cli import main
    from superball.control.policies import load_policy_controller
    from superball.learning.mdgps.global_policy import MLPPolicy
    from superball.learning.mdgps.train import TrainConfig, train

    kw = dict(conditions=2, T=5, samples=2, epochs=2, init="nominal", hidden=(16, 16, 16), prior_tuples=200)
    full = train(TrainConfig(iterations=2, **kw), tmp_path / "a", progress=False)
    train(TrainConfig(iterations=1, **kw), tmp_path / "b", progress=False)
    resumed = train(TrainConfig(iterations=2, **kw), tmp_path / "b", resume=True, progress=False)
    assert [h["cost"] for h in full["history"]] == [h["cost"] for h in resumed["history"]]
    with np.load(tmp_path / "a" / "state.npz") as za, np.load(tmp_path / "b" / "state.npz") as zb:
        assert sorted(za.files) == sorted(zb.files)
        for k in za.files:
            assert np.array_equal(za[k], zb[k]), k
    for name in ("policy.npz", "anchor.npz"):  # the deployed policy and the clean anchor (10 % noise)
        pa, pb = MLPPolicy.load(tmp_path / "a" / name), MLPPolicy.load(tmp_path / "b" / name)
        for (Wa, ba), (Wb, bb) in zip(pa.params, pb.params):
            assert np.array_equal(np.asarray(Wa), np.asarray(Wb)) and np.array_equal(np.asarray(ba), np.asarray(bb))
    assert not np.array_equal(pa.params[0][0], MLPPolicy.load(tmp_path / "a" / "policy.npz").params[0][0])
    assert full["env_steps"] == 2 * 2 * 2 * 5
    # a snapshot restores the simulator exactly, also in a fresh environment (as on --resume)
    from superball.learning.mdgps.superball_env import SuperballMDGPSEnv

    e1 = SuperballMDGPSEnv(T=5)
    e1.reset(e1.conditions[0], np.random.default_rng(0))
    for _ in range(3):
        e1.step(None, e1.sim.nominal_rest - 0.05)
    snap = e1.snapshot()
    o1 = e1.gym.observation(e1.state)  # the accelerometers' period mean travels with the snapshot
    x1 = [e1.step(None, e1.sim.nominal_rest - 0.1) for _ in range(3)][-1]
    e2 = SuperballMDGPSEnv(T=5)
    e2.set_starts({0: snap})
    e2.reset(0, np.random.default_rng(0))
    assert np.array_equal(e2.gym.observation(e2.state), o1)
    x2 = [e2.step(None, e2.sim.nominal_rest - 0.1) for _ in range(3)][-1]
    assert np.array_equal(x1, x2)
    # other settings on resume are refused; the policy file drives the simulator as policy:FILE
    with pytest.raises(ValueError, match="other settings"):
        train(TrainConfig(iterations=3, **{**kw, "samples": 3}), tmp_path / "b", resume=True, progress=False)
    # a run from before --step-rule adapted its steps by the local rule: it resumes only with that rule
    import json

    meta = json.loads((tmp_path / "b" / "state.json").read_text())
    del meta["config"]["step_rule"]
    (tmp_path / "b" / "state.json").write_text(json.dumps(meta))
    with pytest.raises(ValueError, match=r"'step_rule': \('local', 'mdgps'\)"):
        train(TrainConfig(iterations=3, **kw), tmp_path / "b", resume=True, progress=False)
    resumed_old = train(TrainConfig(iterations=3, step_rule="local", **kw), tmp_path / "b", resume=True, progress=False)
    assert resumed_old["iterations_done"] == 3
    # a new run may start from another run's last iteration with other noise; its steps count
    warm = train(TrainConfig(iterations=1, noise=0.05, init_from=str(tmp_path / "a"), **kw), tmp_path / "c",
                 progress=False)  # fmt: skip
    assert warm["inherited_env_steps"] == 40 and warm["env_steps"] == 60
    with pytest.raises(ValueError, match="settings differ"):
        train(
            TrainConfig(iterations=1, init_from=str(tmp_path / "a"), **{**kw, "T": 6}), tmp_path / "d", progress=False
        )
    from superball.model import builtin

    ctrl = load_policy_controller(tmp_path / "a" / "policy.npz", builtin("superball-v1"))
    assert ctrl.obs_mode == "limited"
    out = tmp_path / "sim"
    assert (
        main(["sim", "--controller", f"policy:{tmp_path / 'a' / 'policy.npz'}", "--duration", "1", "--out", str(out)])
        == 0
    )
    assert main(["sim", "--controller", f"policy:{tmp_path / 'none.npz'}", "--duration", "1", "--out", str(out)]) == 2


def test_ring_starts_put_each_condition_on_its_own_face(tmp_path):
    from superball.learning.mdgps.train import TrainConfig, train

    with pytest.raises(ValueError, match="--start-faces ring .* add --independent"):
        TrainConfig(start_faces="ring")
    with pytest.raises(ValueError, match="--anchor 'x': allowed global, local"):
        TrainConfig(anchor="x")
    with pytest.raises(ValueError, match="--samples 1: must be >= 2"):
        TrainConfig(samples=1)
    cfg = TrainConfig(conditions=2, T=3, samples=2, iterations=1, epochs=1, init="nominal", hidden=(8, 8, 8),
                      sequential=False, start_faces="ring", anchor="local", prior_tuples=50)  # fmt: skip
    s = train(cfg, tmp_path, progress=False)
    assert s["env_steps"] == 2 * 2 * 3
    from superball.model import builtin

    ring = builtin("superball-v1").ring.faces
    assert s["start_faces"] == {0: ring[0], 1: ring[1]} and ring[0] != ring[1]
    with np.load(tmp_path / "state.npz") as z:
        assert not [k for k in z.files if k.startswith("start")]  # independent conditions keep no chain snapshots


def test_chains_start_on_successive_ring_faces_and_do_not_leak_into_each_other(tmp_path):
    from superball.learning.mdgps.train import TrainConfig, train
    from superball.model import builtin

    cfg = TrainConfig(conditions=2, chains=2, T=3, samples=2, iterations=1, epochs=1, init="nominal",
                      hidden=(8, 8, 8), anchor="local", prior_tuples=50)  # fmt: skip
    s = train(cfg, tmp_path, progress=False)
    ring = builtin("superball-v1").ring.faces
    assert s["start_faces"] == {0: ring[0], 1: ring[0], 2: ring[1], 3: ring[1]}
    assert s["env_steps"] == 4 * 2 * 3
    with np.load(tmp_path / "state.npz") as z:
        heads = sorted({int(k[5]) for k in z.files if k.startswith("start")})
    assert heads == [1, 3]  # condition 1 continues condition 0, 3 continues 2; chain heads rest on faces


def test_rolling_seed_commands_are_ring_face_configurations_and_roll_forward():
    from superball.control.rolling import load_rolling
    from superball.learning.mdgps.superball_env import SuperballMDGPSEnv
    from superball.learning.mdgps.train import TrainConfig, _controller_chain

    with pytest.raises(ValueError, match="allowed 'stepwise', 'rolling', 'rolling-state', 'nominal', 'policy:PATH'"):
        TrainConfig(init="gait")
    with pytest.raises(ValueError, match="no such policy file"):
        TrainConfig(init="policy:/no/such/policy.npz")
    env = SuperballMDGPSEnv(T=30)
    cfg = TrainConfig(conditions=2, T=30, init="rolling")
    ring = env.sim.robot.ring.faces
    x0 = env.sim.reset(face=ring[0]).com[0]
    cmds, starts = _controller_chain(env, cfg, ring[0])
    assert len(cmds) == len(starts) == 2 and cmds[0].shape == (30, env.du)
    nominal = env.sim.nominal_rest
    allowed = np.array([nominal] + [nominal - u for u in load_rolling(None, env.sim.robot).values()])
    U = np.concatenate(cmds)
    assert np.abs(U[:, None] - allowed[None]).max(axis=2).min(axis=1).max() < 1e-9  # only whole configurations
    assert len({tuple(np.round(u, 9)) for u in U}) >= 3  # it switched configuration along the roll
    assert env.sim.com()[0] - x0 > 1.0  # 6 s of rolling along +x


@pytest.mark.slow
def test_pretraining_fits_the_seed_controller_and_counts_its_steps(tmp_path):
    from superball.learning.mdgps.global_policy import MLPPolicy
    from superball.learning.mdgps.train import TrainConfig, train

    with pytest.raises(ValueError, match="needs a seed controller"):
        TrainConfig(init="nominal", pretrain=1.0)
    with pytest.raises(ValueError, match="--pretrain -1: must be >= 0"):
        TrainConfig(pretrain=-1)
    with pytest.raises(ValueError, match="--eval-every -1: must be >= 0"):
        TrainConfig(eval_every=-1)
    cfg = TrainConfig(conditions=1, chains=2, T=3, samples=2, iterations=2, epochs=1, init="rolling", pretrain=0.5,
                      hidden=(8, 8, 8), prior_tuples=50, noise=0, dropout=0, eval_every=1, eval_trials=1)  # fmt: skip
    s = train(cfg, tmp_path, progress=False)
    # counted before iteration 0: the seed controller's run along the 2 chains (3 steps each) and
    # 0.5 s of pretraining per chain
    assert s["inherited_env_steps"] == 2 * 3 + 2 * 5 and s["env_steps"] == 2 * 3 + 2 * 5 + 2 * 2 * 2 * 3
    assert MLPPolicy.load(tmp_path / "policy.npz").stats  # the regression ran (normalisation set)
    assert MLPPolicy.load(tmp_path / "policy.npz").info["env_steps"] == s["env_steps"]
    # the global policy evaluated after every iteration; the best one kept apart, outside the budget
    evals = [h["eval_m_per_60s"] for h in s["history"]]
    assert len(evals) == 2 and s["eval_env_steps"] == 2 * 600
    assert s["best_eval"]["m_per_60s"] == max(evals) and s["best_eval"]["iteration"] == int(np.argmax(evals))
    best = MLPPolicy.load(tmp_path / "policy_best.npz")
    obs = np.random.default_rng(0).normal(size=(4, 12))
    same_as_last = np.allclose(best(obs), MLPPolicy.load(tmp_path / "policy.npz")(obs))
    assert same_as_last == (s["best_eval"]["iteration"] == 1)


def test_a_policy_seed_drives_the_chain_and_its_training_steps_count(tmp_path):
    """``init="policy:PATH"``: another run's global policy gives the initial local commands (a
    limited run seeded from a full-observation policy) and the steps that trained it count."""
    from superball.control.policies import PolicyController
    from superball.learning.mdgps.global_policy import MLPPolicy
    from superball.learning.mdgps.train import TrainConfig, seed_env_steps, train

    kw = dict(conditions=1, T=3, samples=2, iterations=1, epochs=1, hidden=(8, 8, 8), prior_tuples=50, noise=0,
              dropout=0)  # fmt: skip
    first = train(TrainConfig(obs_mode="full", init="nominal", **kw), tmp_path / "full", progress=False)
    seed = tmp_path / "full" / "policy.npz"
    assert MLPPolicy.load(seed).info["env_steps"] == first["env_steps"] == 2 * 3
    cfg = TrainConfig(obs_mode="limited", init=f"policy:{seed}", **kw)
    assert seed_env_steps(cfg) == 6
    s = train(cfg, tmp_path / "limited", progress=False)
    assert s["inherited_env_steps"] == 6 + 3 and s["env_steps"] == 6 + 3 + 2 * 3  # seed's training + its chain run
    # the initial local policy's mean commands are the seed policy's along the chain
    from superball.learning.mdgps.superball_env import SuperballMDGPSEnv
    from superball.learning.mdgps.train import _controller_chain
    from superball.model import get_robot

    env = SuperballMDGPSEnv(T=3)
    cmds, _ = _controller_chain(env, cfg, env.sim.robot.ring.faces[0])
    ctrl = PolicyController(MLPPolicy.load(seed), get_robot("superball-v1"), "full")
    state = env.sim.reset(face=env.sim.robot.ring.faces[0], seed=cfg.seed)
    assert np.allclose(cmds[0][0], ctrl(0.0, state))


def test_training_behind_the_safety_layer_records_and_learns_safe_actions(tmp_path):
    """``safety``: the sampled commands pass through the layer (the samples record what reached the
    motors) and the MLP regresses on the local actions after it."""
    from superball.control.safety import SafetyModel, build_database, safe_wrapper
    from superball.learning.mdgps.algorithm import collect, update_global
    from superball.learning.mdgps.global_policy import MLPPolicy
    from superball.learning.mdgps.lqr import LinearGaussianPolicy
    from superball.learning.mdgps.superball_env import SuperballMDGPSEnv
    from superball.learning.mdgps.train import TrainConfig, train
    from superball.model import get_robot

    v1 = get_robot("superball-v1")
    build_database(v1, tmp_path / "db", rays=100, chunk=100, workers=1, progress=False)
    with pytest.raises(ValueError, match="not a safety database"):  # before anything is written
        train(TrainConfig(safety=str(tmp_path)), tmp_path / "run")
    assert not (tmp_path / "run").exists()
    env = SuperballMDGPSEnv(T=4, noise=0.0, dropout=0.0)
    env.set_safety(safe_wrapper(None, v1, f"ray:{tmp_path / 'db'}"))
    model = SafetyModel(v1)
    # local policy commanding deep retractions: unsafe, replaced
    pol = LinearGaussianPolicy(np.zeros((4, 12, env.dx)), np.repeat((model.nominal - 0.35)[None], 4, 0),
                               np.repeat(1e-6 * np.eye(12)[None], 4, 0))  # fmt: skip
    s = collect(env, env.conditions[0], pol, 2, np.random.default_rng(0))
    mp = model.nominal - s.U.reshape(-1, 12)
    assert model.is_safe(mp).all() and env.safety.replaced == 8
    mlp = MLPPolicy(12, 12, (8, 8, 8), epochs=200)
    update_global(mlp, [(s, pol)], safety=env.safety)
    out = mlp(s.Ob.reshape(-1, 12))
    assert np.abs(out - s.U.reshape(-1, 12)).max() < np.abs(out - (model.nominal - 0.35)).max()  # learned the safe ones
    cfg = TrainConfig(conditions=1, T=3, samples=2, iterations=1, epochs=1, init="nominal", hidden=(8, 8, 8),
                      prior_tuples=50, noise=0, dropout=0, safety=str(tmp_path / "db"))  # fmt: skip
    h = train(cfg, tmp_path / "run", progress=False)["history"]
    assert h[0]["safety_replaced"] == 0.0  # nominal commands are safe
