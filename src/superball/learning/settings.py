"""The settings of the learning runs and studies, each one class that is also its command's options (``rl train``,
``rl distill``, ``crater``, ``coevolve``): one definition of every field, its unit, bounds, choices and default.

Kept apart from the learners (:mod:`superball.learning.rl`, :mod:`superball.learning.distill`,
:mod:`superball.learning.crater`, :mod:`superball.learning.coevolution`), which import MuJoCo, Stable-Baselines3 and
PyTorch, so that the command line can read these classes cheaply.
"""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path

from superball.choices import (
    EXPLORATIONS,
    MDGPS_INITS,
    OBS_MODES,
    REWARDS,
    RL_ALGOS,
    ROLLING_DETECT,
    START_ACTIONS,
    STARTS,
    STEP_RULES,
)
from superball.errors import UserError
from superball.settings import Checked, check, history_actions_opt, opt, robot_opt, safety_opt, seed_opt, terrain_opt
from superball.specs import parse_randomize


@dataclass(frozen=True)
class RLSettings(Checked):
    """What a training run is (all SI; the episode is ``episode_s`` of ``superball/Roll-v1``); each field is also an
    option of ``superball rl train``.

    Attributes:
        algo: ``ppo`` or ``sac``; obs_mode: ``full`` or ``limited``; steps: environment steps in all.
        envs: robots stepped together; seed: seed of the environments and the learner.
        noise: input noise (share of each reading's range; 0.1 = Table 6.1's normal condition).
        tension_penalty: reward penalty per newton above the safe tension [m/N].
        episode_s: episode length [s]; robot / terrain: as for ``superball sim``.
        randomize: domain randomisation spec ``NAME=LOW:HIGH,...`` (:func:`superball.envs.parse_randomize`, checked
            when the settings are made) of :class:`superball.envs.SuperballRollVecEnv`; None: none.
        safety: a safety-layer spec (``DIR`` or ``ray:DIR``, :func:`superball.control.safety.parse_safety`):
            training behind the layer (:class:`superball.envs.SafeActions`), as the thesis trained MDGPS.
        checkpoint_every: environment steps between checkpoints.
        exploration: ``gaussian`` (independent noise on every action) or ``gsde`` (generalized state-dependent
            exploration, Raffin et al. 2022: noise a function of the state, its weights redrawn every 4 steps,
            so a perturbation persists long enough for the rate-limited motors, 0.2 m/s over a 0.4 m
            stroke, to follow it).
        starts: ``random`` (a random stable face and heading at every reset) or ``ring`` (a random ring face,
            heading 0: Table 6.1's starts, from which MDGPS's local policies start).
        reward: the progress term, ``heading`` (along +x) or ``distance`` (growth of the distance from the
            episode's start, Table 6.1's measure; :func:`superball.envs.roll.progress`).
        safety_penalty: behind the layer, the reward's price of its intervention [m per m of L1 shift between
            the commanded and the safe rest lengths] (:class:`superball.envs.SafeActions`).
        static_penalty: reward penalty per newton of static tension above the layer's limit of the
            configuration the motors are in after each step [m/N] (:class:`superball.envs.StaticTensionPenalty`).
        init: a ``policy.zip`` of an earlier run (same algorithm, observation and exploration) whose weights
            the learner starts from, e.g. to go on training behind the safety layer; None: from scratch.
        start_action: a fresh policy's mean action: ``mid`` (SB3's initialisation, the network's output 0 =
            mid-stroke, every motor 0.2 m reeled in: on v1 statically beyond the safe tension) or ``nominal``
            (the output layer's bias set to the action of the nominal rest lengths, the robot at rest inside
            the safe set; the weights are SB3's). No gait is put in either way.
        learning_rate: the optimiser's step size (Adam), constant over the run; lower for a fine-tune
            (``init``) that should hold what the starting policy does.
        history: past steps the policy also reads: with K > 0 its input is the observation, the K before it and
            the K actions before it (:class:`superball.sensors.policy_input.PolicyInput`), memory for the ``limited``
            observation, which does not show the motors.
        history_actions: which past actions a policy with history reads behind a safety layer: ``applied``, the
            commands the motors received (the layer's cut or replacement), or ``policy``, its own outputs.
        eval_every: environment steps between in-run evaluations (0: none): the deterministic policy, ``rl eval``'s
            protocol (``eval_trials`` trials of ``episode_s`` from the ring faces in turn, at the run's input noise,
            behind the run's safety layer, on seed ``seed + EVAL_SEED_OFFSET``); the best is kept as
            ``best_policy.zip``.
    """

    algo: str = opt("ppo", "Stable-Baselines3 algorithm", choices=RL_ALGOS)
    obs_mode: str = opt("full", "policy input: full = motors + bar angles, limited = 12 bar-axis accelerations",
                        flag="--obs", choices=OBS_MODES)  # fmt: skip
    steps: int = opt(200_000, "environment steps in all, 0.1 s each", minimum=1, maximum=10**9)
    envs: int = opt(16, "robots simulated together in one mujoco.batch", minimum=1, maximum=4096)
    seed: int = seed_opt()
    noise: float = opt(0.1, "input noise: std as a share of each observation's range; 0.1 is Table 6.1's normal "
                       "condition", minimum=0, below=1)  # fmt: skip
    tension_penalty: float = opt(0.0, "reward penalty per newton above the motors' safe tension [m/N]", minimum=0,
                                 maximum=10)  # fmt: skip
    episode_s: float = opt(60.0, "episode length [s]", flag="--episode", above=0, maximum=3600)
    robot: str = robot_opt()
    terrain: str = terrain_opt()
    randomize: str | None = opt(
        None,
        "domain randomisation: NAME=LOW:HIGH[,...], each robot's value drawn uniformly at every reset; NAME one of "
        "mass_scale (x every mass), stiffness_scale (x every cable's stiffness), cap_friction (end-cap sliding "
        "friction), gravity_scale (x 9.81 m/s^2), terrain_seed (integer, rocky terrain); e.g. "
        "gravity_scale=0.1:2 spans Table 6.1's gravity rows; in-run evaluations stay nominal",
        metavar="SPEC",
    )
    safety: str | None = safety_opt("train behind the safety layer")
    checkpoint_every: int = opt(20_000, "environment steps between checkpoints", minimum=1)
    exploration: str = opt(
        "gaussian",
        "action noise while training: gaussian = independent on every step; gsde = state-dependent, its weights "
        "redrawn every 4 steps (0.4 s), slow enough for the 0.2 m/s motors to follow",
        choices=EXPLORATIONS,
    )
    starts: str = opt("random", "episode starts: random = a random stable face and heading; ring = a random ring "
                      "face, heading 0 (Table 6.1's starts)", choices=STARTS)  # fmt: skip
    reward: str = opt(
        "heading",
        "progress term of the reward: heading = displacement along +x [m]; distance = growth of the distance "
        "from the episode's start [m], any direction, Table 6.1's measure",
        choices=REWARDS,
    )
    init: str | None = opt(
        None,
        "policy.zip of an earlier rl train run (same --algo, --obs, --history and --exploration) to start from, e.g. "
        "to go on behind the safety layer (default: none, from scratch)",
        metavar="FILE",
    )
    safety_penalty: float = opt(
        0.0,
        "with --safety: reward penalty per metre of L1 shift between the commanded and the safe rest lengths "
        "[m/m], so that the policy learns to command safe configurations",
        minimum=0,
        maximum=100,
    )
    static_penalty: float = opt(
        0.0,
        "reward penalty per newton of static tension above the safe limit of the configuration the motors are "
        "in after each step, the safety layer's exact check [m/N], so that the policy learns configurations "
        "the layer lets through",
        minimum=0,
        maximum=10,
    )
    start_action: str = opt(
        "mid",
        "a fresh policy's mean action: mid = the network's output 0, mid-stroke (every motor 0.2 m reeled in, "
        "beyond v1's safe tension); nominal = the nominal rest lengths, the robot at rest inside the safe set "
        "(the output bias; not with --init)",
        choices=START_ACTIONS,
    )
    learning_rate: float = opt(
        3e-4,
        "the optimiser's (Adam's) step size, constant over the run; lower it for a fine-tune (--init) that should "
        "keep what the starting policy does",
        above=0,
        maximum=1,
    )
    history: int = opt(
        0,
        "memory: the policy also reads the K observations and the K actions before the current observation "
        "(zeros before an episode's start), for --obs limited, which does not show the motors; 0: the observation "
        "alone",
        minimum=0,
        maximum=100,
        metavar="K",
    )
    history_actions: str = history_actions_opt("the policy")
    eval_every: int = opt(
        0,
        "environment steps between in-run evaluations as rl eval makes them (deterministic policy, ring faces, "
        "the run's --noise and --safety, seed --seed + 10000); the best is kept as DIR/best_policy.zip; 0: none",
        minimum=0,
    )
    eval_trials: int = opt(6, "trials of each in-run evaluation", minimum=1, maximum=1000)

    def __post_init__(self):
        super().__post_init__()
        self.randomization()  # refuse a bad spec when the settings are made, not after the first checkpoint

    def randomization(self) -> dict[str, tuple[float, float]] | None:
        """``randomize`` parsed: parameter -> (low, high) (:func:`superball.specs.parse_randomize`)."""
        return parse_randomize(self.randomize)


@dataclass(frozen=True)
class DistillSettings(Checked):
    """What a distillation run is (all SI); each field is also an option of ``superball rl distill``.

    Attributes:
        teacher: the ``policy.zip`` of an ``rl train`` run (its ``policy.json`` beside it) to imitate.
        obs_mode / history: what the student reads (:class:`superball.sensors.policy_input.PolicyInput`).
        history_actions: the student's past actions behind a safety layer, ``applied`` or ``policy``
            (:class:`RLSettings`).
        iterations: DAgger iterations (rollouts of one episode per robot, each followed by a fit).
        envs: robots rolled out together; episode_s: episode length [s].
        noise: the student's input noise (share of each reading's range); the teacher reads noise-free.
        safety: a safety-layer spec (:func:`superball.control.safety.parse_safety`) both run behind; None: none.
        starts: ``random`` or ``ring`` episode starts (:class:`RLSettings`).
        epochs / batch_size / learning_rate: the fit of each iteration (Adam on the mean squared error between
            the student's mean action and the teacher's, over all labels so far).
        eval_trials: trials of the evaluation after every iteration (``rl eval``'s protocol).
        robot / terrain / seed: as for ``rl train``.
    """

    teacher: str = opt(None, "policy.zip of an rl train run (e.g. --obs full) whose actions the student imitates",
                       positional=True)  # fmt: skip
    obs_mode: str = opt("limited", "the student's input: full = motors + bar angles, limited = 12 bar-axis "
                        "accelerations", flag="--obs", choices=OBS_MODES)  # fmt: skip
    history: int = opt(8, "the student also reads its K previous observations and actions (as rl train --history)",
                       minimum=0, maximum=100, metavar="K")  # fmt: skip
    history_actions: str = history_actions_opt("the student")
    iterations: int = opt(
        10,
        "DAgger iterations: the teacher's rollout, then the student's, each one episode (--episode) per robot, each "
        "followed by a fit to all labels so far; raise it to extend a run",
        minimum=1,
        maximum=10_000,
    )
    envs: int = opt(32, "robots rolled out together in one mujoco.batch", minimum=1, maximum=4096)
    episode_s: float = opt(60.0, "episode length [s]", flag="--episode", above=0, maximum=3600)
    noise: float = opt(
        0.1,
        "the student's input noise: std as a share of each observation's range; 0.1 is Table 6.1's normal "
        "condition; the teacher reads noise-free",
        minimum=0,
        below=1,
    )
    safety: str | None = safety_opt("teacher and student run behind the safety layer")
    starts: str = opt("random", "episode starts: random = a random stable face and heading; ring = a random ring "
                      "face, heading 0", choices=STARTS)  # fmt: skip
    epochs: int = opt(10, "passes over all labels in each fit", minimum=1, maximum=10_000)
    batch_size: int = opt(512, "labels per Adam step", minimum=1, maximum=10**6)
    learning_rate: float = opt(1e-3, "Adam's step size in each fit", above=0, maximum=1)
    eval_trials: int = opt(
        6,
        "trials of the evaluation after each iteration as rl eval makes them (seed --seed + 10000); the best "
        "student is kept as DIR/best_policy.zip",
        minimum=1,
        maximum=1000,
    )
    robot: str = robot_opt()
    terrain: str = terrain_opt()
    seed: int = seed_opt()

    def student(self) -> RLSettings:
        """The ``rl train`` settings of the student (the same network, observation and exploration)."""
        return RLSettings(algo="ppo", obs_mode=self.obs_mode, history=self.history,
                          history_actions=self.history_actions, envs=self.envs,
                          seed=self.seed, noise=self.noise, episode_s=self.episode_s, robot=self.robot,
                          terrain=self.terrain, safety=self.safety, exploration="gsde", starts=self.starts,
                          reward="distance")  # fmt: skip


@dataclass(frozen=True)
class CraterConfig(Checked):
    """Settings of the crater study (§6.3.1, all SI; :mod:`superball.learning.crater`); each field is also an
    option of ``superball crater``.

    Attributes:
        robot: a fully actuated robot (default superball-v2).
        radius / depth / wall_angle: crater rim radius [m], depth [m], wall slope [deg]. The thesis
            gives no crater geometry; ours is a shallow hole (0.5 m deep, 10 deg walls, floor
            radius 2.2 m) that the policies of this class can get out of at all (a 1 m deep,
            20 deg crater held every one of 747 random policies below its rim).
        escape: success distance [m] (thesis 25 m); duration: episode length [s].
        gen0 / perturbations / spread: stage sizes and the relative perturbation (0.005 = 0.5 %).
        compare: random policies in the full vs half-actuated comparison (0 skips it).
        dead_fraction: share of actuators dead in the comparison.
        cma_popsize: CMA-ES population (0 skips CMA-ES); cma_budget: episodes for CMA-ES (None: as many as the
            two-stage search used; 0 skips it).
        seed: seeds the policies, the dead actuators, CMA-ES and the start headings.
    """

    robot: str = robot_opt("superball-v2", "a fully actuated built-in robot or YAML file")
    radius: float = opt(5.0, "crater rim radius [m]", above=0)
    depth: float = opt(0.5, "crater depth [m]", above=0)
    wall_angle: float = opt(10.0, "wall slope [deg]", above=0, maximum=80)
    escape: float = opt(25.0, "success distance from the start [m] (thesis)", above=0)
    duration: float = opt(60.0, "episode length [s]", above=0, maximum=1e6)
    gen0: int = opt(1000, "random policies in generation 0", minimum=1)
    perturbations: int = opt(10, "generation-1 policies per success", minimum=1)
    spread: float = opt(0.005, "relative perturbation of each value", minimum=0, below=1)
    compare: int = opt(100, "policies in the full vs half-actuated comparison, 0 skips it", minimum=0)
    dead_fraction: float = opt(0.5, "share of actuators dead in the comparison", above=0, below=1)
    cma_popsize: int = opt(16, "CMA-ES population, 0 skips CMA-ES", minimum=0)
    cma_budget: int | None = opt(None, "CMA-ES episodes, 0 skips CMA-ES (default: as many as the two stages)",
                                 minimum=0)  # fmt: skip
    seed: int = seed_opt()

    def __post_init__(self):
        super().__post_init__()
        if self.cma_popsize == 1:
            raise UserError("--cma-popsize 1: CMA-ES needs a population >= 2 (or 0 to skip CMA-ES)")


@dataclass(frozen=True)
class CoevoConfig(Checked):
    """Settings of a co-evolution run (§6.3.2, Alg. 1; defaults: the thesis example and the 2017 release); each field
    is also an option of ``superball coevolve``.

    Attributes:
        robot: fully actuated robot; n_sub / period: signal sub-intervals and period [s].
        population: agents per actuator; replace: agents replaced per generation (z, at most half the population);
        evaluations: teams evaluated per generation; generations: how many to run.
        duration: episode length [s]; mutation: mutation standard deviation / value range.
        exact_peak: check the tension limit at every physics substep (else at the 10 Hz control rate).
        seed: seeds the initial populations, team draws and mutations.
    """

    robot: str = robot_opt("superball-v2", "a fully actuated built-in robot or YAML file")
    n_sub: int = opt(5, "sub-intervals per period", minimum=1)
    period: float = opt(4.0, "signal period [s]", above=0)
    population: int = opt(10, "agents per actuator", minimum=1)
    replace: int = opt(5, "agents replaced per generation, at most half the population", minimum=0)
    evaluations: int = opt(50, "teams evaluated per generation", minimum=1)
    generations: int = opt(100, "generations to run", minimum=1)
    duration: float = opt(60.0, "episode length [s]", above=0, maximum=1e6)
    mutation: float = opt(0.1, "mutation std as a fraction of the range", above=0)
    exact_peak: bool = opt(True, "check tensions at the 10 Hz control rate only (faster; default: every physics "
                           "step)", flag="--sampled-peak")  # fmt: skip
    seed: int = seed_opt()

    def __post_init__(self):
        super().__post_init__()
        if self.replace > self.population // 2:
            raise UserError(f"--replace {self.replace}: allowed 0..population/2 = {self.population // 2}")


@dataclass(frozen=True)
class TrainConfig(Checked):
    """MDGPS settings (§6.3.3, Alg. 2; SI; actions are rest-length targets [m]); each field is also an option of
    ``superball mdgps train``.

    Attributes:
        robot; obs_mode: ``limited`` (12 bar-axis accelerations) or ``full`` (36);
        conditions: local policies in the chain (6: one per ring face); T: steps per local
            policy (10 Hz); samples: rollouts per local policy and iteration; iterations.
        sequential: chain the conditions (each starts where the previous one ended).
        init: ``stepwise`` (the hand-engineered stepwise controller), ``rolling`` (the face-triggered
            rolling gait of :mod:`superball.control.rolling`), ``rolling-state`` (the same gait
            reading the true bottom face from the simulator, with the configurations searched that
            way: privileged state, as GPS allows its local policies), ``policy:PATH`` (a policy file
            of another MDGPS run, e.g. a full-observation policy seeding a limited-observation run;
            its own training steps count towards ``max_env_steps``) or ``nominal``; init_std:
            initial exploration std [m].
        kl_step: initial KL bound per condition; noise / dropout: observation training noise (share
            of the range) and drop-out probability; hidden: MLP widths; epochs: MLP epochs per
            iteration; max_env_steps: budget; seed.
        prior_tuples: (x, u, x') tuples each condition's GMM dynamics prior keeps, the newest
            (1200: about 8 iterations of 5 samples x 30 steps; the GMM refit grows with it).
        chains: sequential chains of ``conditions`` local policies each; chain j starts resting on
            ring face j mod 6.
        pretrain: before iteration 0, regress the global policy on this many seconds [s] of the
            seed controller (``init``) run closed loop from each chain's start face, on the
            observations it saw (with the training noise and drop-out); 0: no pretraining. Its
            environment steps count towards ``max_env_steps``.
        safety: a safety-layer spec (``DIR`` or ``ray:DIR``, see
            :func:`superball.control.safety.parse_safety`) in the training loop, as in the thesis
            ("embedded into both training and testing"): every sampled command passes through it (the
            executed action is what the samples record) and the global policy is regressed on the
            local controllers' actions after it; the evaluations run behind it too. None: no layer.
        eval_every / eval_trials / eval_noise: every ``eval_every`` iterations (0: never) run the
            global policy for ``eval_trials`` 60 s trials from the ring faces in turn with input noise
            ``eval_noise`` (share of the range; 0.1: Table 6.1's normal condition, the thesis's
            training conditions; behind ``safety`` when given) and keep the best one as ``policy_best.npz``; these
            evaluation steps do not train anything and are reported apart from ``max_env_steps``.
        start_faces: ``first`` (chain j starts on ring face j) or ``ring`` (with
            ``sequential=False``: condition c rests on ring face c mod 6 at its start, the thesis's
            "6 initial states").
        anchor: ``global`` (MDGPS: each local step is KL-bounded around the linearised global
            policy) or ``local`` (ablation: around the previous local policy, as plain
            trajectory optimisation; the global policy is still trained on the results).
        step_rule: how the KL bounds adapt: ``mdgps`` (the MDGPS rule of Montgomery & Levine: one
            multiplier for all conditions from the linearised global policy's predicted against
            actual improvement, Laplace estimates, :func:`~.algorithm.mdgps_step_rule`) or ``local``
            (each condition from its own local policy's sample costs, :func:`~.algorithm.adapt_step`).
        clean_anchor: keep a second MLP regressed on the clean observations, the one the local
            policies are anchored to (linearised), while the deployed policy (``policy.npz``) is
            regressed on the same targets from the noisy, drop-out observations
            (:func:`~.algorithm.iteration`'s ``deployed``). With one network, regressed on noisy inputs
            every iteration on targets made from its own outputs, the blur of the input noise
            compounds; the anchor stops that. Without noise and drop-out there is one network
            either way.
        sample_from: ``local`` (roll out the local policies, off-policy MDGPS) or ``global`` (the
            noisy global policy once trained, on-policy MDGPS).
        init_from: another run folder to start from (its local policies, dynamics priors, chain
            starts and MLP; e.g. a noise-free run continued with training noise). It must have the
            same robot, observation, chains, conditions, T, start faces and MLP widths; its
            environment steps count towards ``max_env_steps``.
    """

    robot: str = robot_opt()
    obs_mode: str = opt("limited", "global-policy input: limited = 12 bar-axis accelerations, full = motors + bar "
                        "angles", flag="--obs", choices=OBS_MODES)  # fmt: skip
    conditions: int = opt(6, "local policies in the chain (one per ring face)", minimum=1)
    T: int = opt(30, "time steps per local policy at 10 Hz (30 = 3 s)", flag="--steps", minimum=1)
    samples: int = opt(5, "rollouts per local policy and iteration; the dynamics are fitted per step from them",
                       minimum=2)  # fmt: skip
    iterations: int = opt(20, "MDGPS iterations", minimum=1)
    sequential: bool = opt(True, "every local policy starts on the first ring face instead of where the previous "
                           "one ended", flag="--independent")  # fmt: skip
    init: str = opt(
        "stepwise",
        "initial local policies: the commands of the stepwise controller, of the face-triggered rolling gait "
        "(superball rolling; rolling-state: reading the true bottom face, privileged) or of a policy file of another "
        "MDGPS run (policy:PATH, e.g. a full-observation policy seeding a limited one; its training steps count in "
        "the budget) along the chain, or nominal rest lengths",
        metavar="{stepwise,rolling,rolling-state,nominal,policy:PATH}",
    )
    init_std: float = opt(0.02, "initial exploration std of the local policies [m]", above=0)
    kl_step: float = opt(2.0, "initial KL bound per local policy", above=0)
    noise: float = opt(0.1, "observation noise during training: std as a share of each observation's range (2 g "
                       "for limited accelerations, stroke and angle ranges for full)", minimum=0)  # fmt: skip
    dropout: float = opt(0.1, "probability that a reading holds its last value", minimum=0, below=1)
    hidden: tuple[int, ...] = opt((64, 64, 64), "width of one hidden layer of the MLP policy; repeat for each layer", metavar="WIDTH", minimum=1)  # fmt: skip
    epochs: int = opt(30, "MLP training epochs per iteration", minimum=1)
    max_env_steps: int = opt(600_000, "environment-step budget", minimum=1)
    seed: int = seed_opt()
    prior_tuples: int = opt(1200, "(x, u, x') tuples kept per condition for the GMM dynamics prior, newest first",
                            minimum=1)  # fmt: skip
    anchor: str = opt("global", "KL anchor of the local steps: global = the linearised global policy (MDGPS), local "
                      "= the previous local policy (ablation)", choices=("global", "local"))  # fmt: skip
    sample_from: str = opt("local", "roll out the local policies (off-policy MDGPS) or, once trained, the noisy "
                           "global policy (on-policy)", choices=("local", "global"))  # fmt: skip
    step_rule: str = opt(
        "mdgps",
        "how the KL bounds adapt: mdgps = one multiplier for all local policies from the linearised global policy's "
        "predicted against actual improvement (Montgomery & Levine); local = each local policy from its own sample "
        "costs",
        choices=STEP_RULES,
    )
    clean_anchor: bool = opt(
        True,
        "one global network, regressed on the noisy observations and linearised as the local policies' anchor; by "
        "default a second network regressed on the clean observations is the anchor, so the input noise blurs the "
        "deployed policy once instead of compounding over the iterations",
        flag="--no-clean-anchor",
    )
    init_from: str | None = opt(None, "start from another run's last iteration (local policies, priors, chain starts, "
                                "MLP), e.g. a noise-free run continued with training noise; its env steps count "
                                "towards the budget", metavar="RUN")  # fmt: skip
    start_faces: str = opt("first", "first = chain j starts resting on ring face j; ring = condition c starts on "
                           "ring face c mod 6 (the thesis's 6 initial states; with --independent)",
                           choices=("first", "ring"))  # fmt: skip
    chains: int = opt(1, "sequential chains of --conditions local policies; chain j starts on ring face j", minimum=1)
    pretrain: float = opt(0.0, "before iteration 0, regress the global policy on S seconds of the --init controller "
                          "run closed loop from each chain's start face (its env steps count) [s]; 0: none",
                          metavar="S", minimum=0)  # fmt: skip
    eval_every: int = opt(0, "every K iterations run the global policy for --eval-trials 60 s trials from the ring "
                          "faces (behind --safety when given) and keep the best as policy_best.npz; these steps train "
                          "nothing and are reported apart from the budget; 0: never", metavar="K", minimum=0)  # fmt: skip
    eval_trials: int = opt(3, "trials per evaluation", minimum=1)
    eval_noise: float = opt(0.1, "input noise of those trials, share of each observation's range (0.1: Table 6.1's "
                            "normal condition)", minimum=0, below=1)  # fmt: skip
    safety: str | None = safety_opt(
        "train behind the safety layer, as the thesis did: every sampled command passes through it and the MLP "
        "learns the actions after it; about 5 ms of exact check per step"
    )

    @property
    def total(self) -> int:
        """All local policies: ``chains`` x ``conditions``."""
        return self.chains * self.conditions

    def __post_init__(self):
        super().__post_init__()
        if self.start_faces == "ring" and self.sequential:
            raise UserError("--start-faces ring starts every condition on its own face: add --independent "
                            "(sequential = False)")  # fmt: skip
        if self.init.startswith("policy:"):
            if not Path(self.init[len("policy:") :]).is_file():
                raise UserError(f"--init {self.init!r}: no such policy file (a policy.npz of superball mdgps train)")
        elif self.init not in MDGPS_INITS:
            raise UserError(f"--init {self.init!r}: allowed {', '.join(map(repr, MDGPS_INITS))}, 'policy:PATH'")
        if self.pretrain and self.init == "nominal":
            raise UserError(f"--pretrain {self.pretrain:g} s needs a seed controller (--init 'stepwise', 'rolling', "
                            "'rolling-state' or 'policy:PATH')")  # fmt: skip


@dataclass(frozen=True)
class RollingSearch(Checked):
    """CMA-ES search of the rolling gait's ring-face configurations (SI); each field with a help text is also
    the option of ``superball rolling --search`` of the same name.

    Attributes:
        search_duration: simulated time of each candidate's rolls [s]; starts: ring-face indices each
            candidate starts from (its cost is the mean over them).
        popsize / generations / sigma0: CMA-ES settings (sigma0 [m]); seed: CMA-ES and noise seed.
        tension_limit: static (spring-net) tension limit of every configuration [N]; None: the robot's
            :attr:`~superball.model.structure.Tensegrity.safe_limit` (v1 250 N, v2 1500 N).
        detect: how the controller knows the bottom face: ``classifier`` (accelerometers, as
            deployed) or ``state`` (the simulator's true face; the privileged MDGPS seed).
    """

    search_duration: float = opt(
        20.0, "simulated time of each candidate's rolls (from ring faces 0 and 3) [s]", above=0, maximum=1e6
    )
    starts: tuple[int, ...] = (0, 3)
    popsize: int = opt(16, "CMA-ES candidates per generation", minimum=2)
    generations: int = opt(50, "CMA-ES generations", minimum=1)
    sigma0: float = opt(0.05, "CMA-ES initial step of the retractions [m]", above=0)
    seed: int = seed_opt(0, "seed of the search, the sensor noise and the rolls")
    tension_limit: float | None = opt(
        None, "static tension limit of every configuration [N] (default: the robot's safe limit)", above=0
    )
    detect: str = opt(
        "classifier",
        "bottom face from the accelerometer classifier (as deployed) or from the simulator's true state "
        "(privileged: the MDGPS seed --init rolling-state)",
        choices=ROLLING_DETECT,
    )

    def __post_init__(self):
        check(self)
        if not self.starts:
            raise UserError("rolling search starts = (): give at least one ring-face index to start from")
