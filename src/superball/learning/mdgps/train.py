"""MDGPS training on SUPERball (``superball mdgps train``): sequential local policies, checkpoints.

The chain of conditions (§6.3.3): condition 0 starts resting on the first ring face; with
``sequential`` each further condition starts where the previous condition's last sample ended,
so the local policies together cover a continuous roll over ``conditions`` x T steps. Local
policies start as a seed controller's commands along that chain: the hand-engineered stepwise
controller (``init="stepwise"``) or the face-triggered rolling gait (``init="rolling"``), with
K = 0 and exploration ``init_std``; or at the nominal rest lengths
(``init="nominal"``). Every iteration (Alg. 2):

1. collect ``samples`` rollouts of every local policy (the chain's starts are updated),
2. adapt each KL step size from the predicted vs actual cost change,
3. fit per-step linear dynamics with the GMM prior, linearise the global policy on the samples,
   and take the KL-bounded LQR step towards lower cost,
4. regress the global MLP on all local policies' mean actions (precision-weighted), from the
   noisy, drop-out observations the robot would see.

After every iteration the whole state (local policies, step sizes, dynamics priors, the chain's
start snapshots, the MLP, the random generator, the history) is written to ``out``; ``resume``
continues from there bit-identically. Environment steps are counted against ``max_env_steps``.
"""

from __future__ import annotations

import json
import time
from dataclasses import asdict
from pathlib import Path

import numpy as np
from threadpoolctl import threadpool_limits
from tqdm import tqdm

from superball.control.evaluation import evaluate_policy
from superball.control.registry import make_controller
from superball.control.safety import load_database, safe_wrapper
from superball.errors import UserError
from superball.io.runfolder import atomic_write, commit_checkpoint, open_checkpoint, write_json
from superball.learning.mdgps.algorithm import ConditionState, iteration
from superball.learning.mdgps.global_policy import MLPPolicy
from superball.learning.mdgps.lqr import LinearGaussianPolicy
from superball.learning.mdgps.superball_env import SuperballMDGPSEnv
from superball.learning.settings import TrainConfig
from superball.parallel import ProcessCache
from superball.physics.mujoco_sim import Snapshot

_SEEDS = ProcessCache("MDGPS seed controllers")


def _seed_controller(cfg: TrainConfig, robot):
    """The seed controller ``cfg.init`` (stepwise, rolling, rolling-state or policy:PATH), built once per process."""
    spec = "rolling:detect=state" if cfg.init == "rolling-state" else cfg.init
    return _SEEDS.get((spec, robot), lambda: make_controller(spec, robot))


def _controller_chain(env: SuperballMDGPSEnv, cfg: TrainConfig, face: int) -> tuple[list[np.ndarray], list[Snapshot]]:
    """The seed controller's (``cfg.init``) commands (T, du) per condition and the chain's start snapshots."""
    ctrl = _seed_controller(cfg, env.sim.robot)
    ctrl.reset(cfg.seed)
    state = env.sim.reset(face=face, seed=cfg.seed)
    cmds, starts = [], []
    for _c in range(cfg.conditions):
        starts.append(env.snapshot())
        U = []
        for _ in range(cfg.T):
            u = ctrl(env.sim.time, state)
            U.append(u)
            state = env.sim.step(u)
        cmds.append(np.array(U))
    return cmds, starts


def seed_env_steps(cfg: TrainConfig) -> int:
    """Environment steps that went into the seed controller itself: for ``policy:PATH`` the steps of
    the MDGPS run that trained it (its ``env_steps`` field, or that run's ``state.json`` beside the
    file), else 0 (the hand-made seeds and the rolling search are not counted: no learning data)."""
    if not cfg.init.startswith("policy:"):
        return 0
    path = Path(cfg.init[len("policy:") :])
    info = getattr(MLPPolicy.load(path), "info", {}) or {}
    if "env_steps" in info:
        return int(info["env_steps"])
    state = path.parent / "state.json"
    if not state.exists():
        raise UserError(f"init = {cfg.init!r}: the policy file has no field 'env_steps' and no state.json lies "
                         "beside it, so its training steps cannot be counted in the budget")  # fmt: skip
    meta = json.loads(state.read_text())
    return int(meta.get("inherited_env_steps", 0)) + sum(h["env_steps"] for h in meta["history"])


def _pretrain(env: SuperballMDGPSEnv, cfg: TrainConfig, policy: MLPPolicy, rng: np.random.Generator,
              anchor: MLPPolicy | None = None) -> int:  # fmt: skip
    """Regress ``policy`` on the seed controller's closed-loop (observation, command) pairs,
    ``cfg.pretrain`` s from each chain's start face (and ``anchor`` on the clean observations);
    returns the environment steps used."""
    ctrl = _seed_controller(cfg, env.sim.robot)
    obs, clean, cmds = [], [], []
    for j in range(cfg.chains):
        ctrl.seed = cfg.seed + j
        ctrl.reset()
        x = env.reset(j * cfg.conditions, rng)
        for _ in range(int(round(cfg.pretrain / env.sim.control_dt))):
            obs.append(env.observe(x))
            clean.append(env.clean_obs)
            cmds.append(ctrl(env.sim.time, env.state))
            x = env.step(x, cmds[-1])
    seed = int(rng.integers(2**31))
    policy.fit(np.array(obs), np.array(cmds), seed=seed)
    if anchor is not None:
        anchor.fit(np.array(clean), np.array(cmds), seed=seed + 1)
    return len(obs)


def _initial(env: SuperballMDGPSEnv, cfg: TrainConfig) -> dict:
    cmds: list[np.ndarray] = []
    starts: list[Snapshot | None] = []
    if cfg.init != "nominal" and cfg.start_faces == "ring":  # one seed-controller start per condition and face
        starts = [None] * cfg.total
        for c in range(cfg.total):
            cmds.append(_controller_chain(env, TrainConfig(**{**asdict(cfg), "conditions": 1}), env.faces[c])[0][0])
    elif cfg.init != "nominal":
        for j in range(cfg.chains):
            cj, sj = _controller_chain(env, cfg, env.faces[j * cfg.conditions])
            cmds += cj
            starts += sj
    else:
        cmds = [np.repeat(env.sim.nominal_rest[None], cfg.T, 0) for _ in range(cfg.total)]
        starts = [None] * cfg.total
    states = {}
    for c in range(cfg.total):
        K = np.zeros((cfg.T, env.du, env.dx))
        S = np.repeat((cfg.init_std**2 * np.eye(env.du))[None], cfg.T, 0)
        states[c] = ConditionState(LinearGaussianPolicy(K, cmds[c].copy(), S), cfg.kl_step)
        states[c].prior.max_tuples = cfg.prior_tuples
    env.set_starts(
        {c: s for c, s in enumerate(starts) if s is not None and (cfg.sequential or c % cfg.conditions == 0)}
    )
    return states


def _evaluate(out: Path, cfg: TrainConfig, policy: MLPPolicy, env, it: int, history: list) -> dict:
    """The global policy's distance in ``cfg.eval_trials`` normal-condition 60 s trials (m per 60 s)."""

    tmp = policy.save(out / "policy_eval.tmp.npz", info=_policy_info(cfg, env))
    try:
        r = evaluate_policy(tmp, cfg.robot, 60.0, cfg.eval_trials, noise=cfg.eval_noise, seed=cfg.seed,
                            safety=cfg.safety)  # fmt: skip
    finally:
        tmp.unlink(missing_ok=True)
    best = max((h["eval_m_per_60s"] for h in history if "eval_m_per_60s" in h), default=-np.inf)
    return {"eval_m_per_60s": r["mean_m"], "eval_std_m": r["std_m"], "eval_env_steps": cfg.eval_trials * 600,
            "best_so_far": bool(r["mean_m"] > best)}  # fmt: skip


def _distance(env: SuperballMDGPSEnv, X: np.ndarray) -> float:
    """Mean displacement of the bar endpoints along the heading over a rollout [m], averaged over samples."""
    n = env.sim.robot.n_nodes
    P0, P1 = X[:, 0, : 3 * n].reshape(-1, n, 3), X[:, -1, : 3 * n].reshape(-1, n, 3)
    return float(((P1 - P0).mean(1) @ env.heading).mean())


# ---- checkpoints --------------------------------------------------------------------------------------
def _save(out: Path, cfg: TrainConfig, it: int, states: dict, policy: MLPPolicy, env, rng, history: list,
          anchor: MLPPolicy | None = None, inherited: int = 0) -> None:  # fmt: skip
    """Checkpoint the run; ``inherited``: environment steps of the runs and seeds this one continues."""
    arrays = {}
    for c, cs in states.items():
        arrays.update({f"K{c}": cs.policy.K, f"k{c}": cs.policy.k, f"S{c}": cs.policy.Sigma})
        if cs.prior.data is not None:
            arrays[f"prior{c}"] = cs.prior.data
    for c, snap in env.starts.items():
        arrays.update({f"start{c}_{k}": v for k, v in snap.arrays().items()})
    used = inherited + sum(h["env_steps"] for h in history)
    info = _policy_info(cfg, env, used)
    files = {out / "state.npz": lambda tmp: np.savez(tmp, **arrays),
             out / "policy.npz": lambda tmp: policy.save(tmp, info=info)}  # fmt: skip
    if anchor is not None:  # the clean anchor (TrainConfig.clean_anchor)
        files[out / "anchor.npz"] = lambda tmp: anchor.save(tmp, info=info)
    meta = {"config": asdict(cfg), "iteration": it, "rng": rng.bit_generator.state, "history": history,
            "inherited_env_steps": inherited,
            "conditions": {str(c): {"epsilon": cs.epsilon, "last_cost": cs.last_cost, "eta": cs.eta,
                                    "predicted_cost": cs.predicted_cost, "anchor_cost": cs.anchor_cost} for c, cs in states.items()}}  # fmt: skip
    commit_checkpoint(out / "state.json", meta, files)


#: the data files of an MDGPS checkpoint (beside its state.json)
CHECKPOINT_FILES = ("state.npz", "policy.npz", "anchor.npz")


def _policy_info(cfg: TrainConfig, env, env_steps: int | None = None) -> dict:
    info = {"kind": "mdgps", "robot": env.sim.robot.name, "obs_mode": cfg.obs_mode, "heading": env.heading[:2].tolist()}
    if env_steps is not None:  # every environment step that trained this policy, inherited ones included
        info["env_steps"] = int(env_steps)
    return info


def _saved_config(meta: dict) -> dict:
    """A run's settings from its state.json: settings added later get their defaults, except
    ``step_rule`` and ``clean_anchor``, which runs from before those options had as ``local`` and
    ``False``."""
    saved = {**asdict(TrainConfig()), "step_rule": "local", "clean_anchor": False, **meta["config"]}
    return {k: tuple(v) if isinstance(v, list) else v for k, v in saved.items()}


def _two_networks(cfg: TrainConfig) -> bool:
    """Whether the run keeps a clean anchor beside the deployed policy."""
    return cfg.clean_anchor and (cfg.noise > 0 or cfg.dropout > 0)


def _load_anchor(folder: Path, cfg: TrainConfig) -> MLPPolicy | None:
    """The clean anchor of a run folder (``anchor.npz``; a copy of its policy when the run had none)."""
    if not _two_networks(cfg):
        return None
    path = folder / "anchor.npz"
    anchor = MLPPolicy.load(path if path.exists() else folder / "policy.npz")
    anchor.epochs = cfg.epochs
    return anchor


def _load(out: Path, cfg: TrainConfig, env) -> tuple[int, dict, MLPPolicy, np.random.Generator, list]:
    with threadpool_limits(1):  # the GMM priors are refitted here
        return _load_state(out, cfg, env)


def _load_state(out: Path, cfg: TrainConfig, env) -> tuple[int, dict, MLPPolicy, np.random.Generator, list]:
    meta = open_checkpoint(out / "state.json", tuple(out / f for f in CHECKPOINT_FILES))
    if meta is None:
        raise UserError(f"{out}: no MDGPS checkpoint (state.json) to resume")
    saved = _saved_config(meta)
    ours = asdict(cfg)
    diff = {k: (v, ours.get(k)) for k, v in saved.items() if k != "iterations" and ours.get(k) != v}
    if diff:
        raise UserError(f"{out}/state.json: the run was started with other settings (theirs, yours): {diff}; use "
                         "a new --out or the same options (only --iterations may change)")  # fmt: skip
    with np.load(out / "state.npz", allow_pickle=False) as z:
        states = {}
        for c in range(cfg.total):
            m = meta["conditions"][str(c)]
            cs = ConditionState(LinearGaussianPolicy(z[f"K{c}"], z[f"k{c}"], z[f"S{c}"]), m["epsilon"])
            cs.last_cost, cs.predicted_cost, cs.eta = m["last_cost"], m["predicted_cost"], m.get("eta")
            cs.anchor_cost = m.get("anchor_cost")
            cs.prior.max_tuples = cfg.prior_tuples
            if f"prior{c}" in z.files:
                cs.prior.data = z[f"prior{c}"]
                cs.prior.update(np.zeros((0, 2, env.dx)), np.zeros((0, 2, env.du)))  # refit the GMM on the kept data
            states[c] = cs
        env.set_starts({})
        for c in range(cfg.total):
            keys = [k for k in z.files if k.startswith(f"start{c}_")]
            if keys:
                named = {k[len(f"start{c}_") :]: z[k] for k in keys}
                env.set_start(c, Snapshot.from_arrays(named, f"{out / 'state.npz'} start {c}"))
    policy = MLPPolicy.load(out / "policy.npz")
    policy.epochs = cfg.epochs
    rng = np.random.default_rng()
    rng.bit_generator.state = meta["rng"]
    return int(meta["iteration"]) + 1, states, policy, rng, meta["history"]


# ---- the loop -------------------------------------------------------------------------------------------
def train(cfg: TrainConfig, out: str | Path, resume: bool = False, progress: bool = True) -> dict:
    """Run (or continue) MDGPS; returns the summary (also in ``out``/summary.json)."""
    if cfg.safety is not None:
        load_database(cfg.safety)  # a clear error before anything is written: not a database folder
    out = Path(out)
    out.mkdir(parents=True, exist_ok=True)
    env = SuperballMDGPSEnv(cfg.robot, cfg.obs_mode, T=cfg.T, noise=cfg.noise, dropout=cfg.dropout)
    ring = list(env.conditions)
    env.set_conditions({c: ring[(c if cfg.start_faces == "ring" else c // cfg.conditions) % len(ring)]
                        for c in range(cfg.total)})  # fmt: skip
    if cfg.safety:
        env.set_safety(safe_wrapper(None, env.sim.robot, cfg.safety))
    anchor: MLPPolicy | None
    if resume and (out / "state.json").exists():
        start, states, policy, rng, history = _load(out, cfg, env)
        inherited = int(json.loads((out / "state.json").read_text()).get("inherited_env_steps", 0))
        anchor = _load_anchor(out, cfg)
    elif cfg.init_from:
        src = Path(cfg.init_from)
        if not (src / "state.json").exists():
            raise UserError(
                f"init_from = {src}: no MDGPS run there (state.json); give a folder of superball mdgps train"
            )
        meta = json.loads((src / "state.json").read_text())
        src_cfg = TrainConfig(**_saved_config(meta))
        same = ("robot", "obs_mode", "conditions", "chains", "T", "start_faces", "sequential", "hidden")
        diff = {k: (getattr(src_cfg, k), getattr(cfg, k)) for k in same if getattr(src_cfg, k) != getattr(cfg, k)}
        if diff:
            raise UserError(f"init_from = {src}: settings differ (theirs, ours): {diff}; these must match")
        _, states, policy, _, src_hist = _load(src, src_cfg, env)
        policy.epochs = cfg.epochs
        anchor = _load_anchor(src, cfg)
        rng, start, history = np.random.default_rng(cfg.seed), 0, []
        inherited = int(meta.get("inherited_env_steps", 0)) + sum(h["env_steps"] for h in src_hist)
    else:
        rng = np.random.default_rng(cfg.seed)
        obs_dim = len(env.gym.observation_space.low)

        def new_mlp():
            return MLPPolicy(obs_dim, env.du, cfg.hidden, seed=cfg.seed, epochs=cfg.epochs,
                             sigma=np.full(env.du, cfg.init_std))  # fmt: skip

        policy = new_mlp()
        anchor = new_mlp() if _two_networks(cfg) else None
        states = _initial(env, cfg)
        start, history = 0, []
        # counted: the seed's own training, the seed controller's run along the chains, pretraining
        inherited = seed_env_steps(cfg) + (cfg.total * cfg.T if cfg.init != "nominal" else 0)
        if cfg.pretrain:
            with threadpool_limits(1):
                inherited += _pretrain(env, cfg, policy, rng, anchor)
    steps_per_it = cfg.total * cfg.samples * cfg.T
    used = inherited + sum(h["env_steps"] for h in history)
    bar = tqdm(range(start, cfg.iterations), desc="MDGPS", unit="it", disable=not progress, initial=start,
               total=cfg.iterations)  # fmt: skip
    t0 = time.perf_counter()
    for it in bar:
        if used + steps_per_it > cfg.max_env_steps:
            print(f"stopping before iteration {it}: the budget of {cfg.max_env_steps} environment steps is used")
            break
        w0 = time.perf_counter()
        dists: dict[int, float] = {}

        def chain(c, s, dists=dists):
            if cfg.sequential and (c + 1) % cfg.conditions:
                env.set_start(c + 1, env.snapshot())  # the next condition continues from here
            dists[c] = _distance(env, s.X)

        phases: dict = {}
        # one BLAS thread: the GMM prior and the LQR work on small matrices, where threads only
        # contend (the GMM fits ran 2.7x faster with one thread on 2 busy cores)
        with threadpool_limits(1):
            lead = anchor if anchor is not None else policy  # the network the local policies are held near
            result = iteration(env, states, lead, cfg.samples, rng, cfg.anchor == "global", chain, phases,
                               cfg.sample_from == "global", cfg.step_rule, deployed=policy if anchor else None)  # fmt: skip
        costs, loss = result.costs, result.loss
        used += steps_per_it
        total = sum(dists.values())
        rec = {"iteration": it, "cost": float(np.mean(list(costs.values()))), "chain_distance_m": total,
               "chain_speed_m_per_min": total / (cfg.total * cfg.T * env.sim.control_dt) * 60,
               "global_loss": loss, "env_steps": steps_per_it, "wall_s": time.perf_counter() - w0,
               "epsilon": [states[c].epsilon for c in env.conditions],
               "step_mult": result.step_mult,
               "phase_s": {k: round(v, 3) for k, v in phases.items()}}  # fmt: skip
        if anchor is not None:
            rec["anchor_loss"] = result.anchor_loss
        if env.safety is not None:  # share of the sampled commands the layer replaced
            rec["safety_replaced"] = env.safety.replaced / max(env.safety.calls, 1)
            env.safety.reset()
        if cfg.eval_every and ((it + 1) % cfg.eval_every == 0 or it + 1 == cfg.iterations):
            rec.update(_evaluate(out, cfg, policy, env, it, history))
            if rec["best_so_far"]:  # written before the checkpoint that records it
                info = _policy_info(cfg, env, used)
                atomic_write(out / "policy_best.npz", lambda tmp: policy.save(tmp, info=info))  # noqa: B023
        history.append(rec)
        bar.set_postfix(cost=f"{rec['cost']:+.3f}", chain=f"{total:.2f} m")
        _save(out, cfg, it, states, policy, env, rng, history, anchor, inherited)
    evals = [h for h in history if "eval_m_per_60s" in h]
    best = max(evals, key=lambda h: h["eval_m_per_60s"]) if evals else None
    summary = {"iterations_done": len(history), "env_steps": used, "inherited_env_steps": inherited, "wall_s_this_run": time.perf_counter() - t0,
               "history": history, "policy": str(out / "policy.npz"),
               "best_eval": {"iteration": best["iteration"], "m_per_60s": best["eval_m_per_60s"],
                             "policy": str(out / "policy_best.npz")} if best else None,
               "eval_env_steps": sum(h.get("eval_env_steps", 0) for h in history),
               "start_faces": {int(c): int(f) for c, f in env.faces.items()}}  # fmt: skip
    write_json((out / "summary.json"), summary, indent=1)
    return summary
