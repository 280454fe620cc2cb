"""Named choices that the library accepts and the command line offers, kept where importing them is cheap.

The command line imports this module (not the heavy modules that use the names) to build its parser,
so ``--help`` stays fast and the lists cannot drift apart.
"""

from __future__ import annotations

from enum import StrEnum

#: filter settings of §5.3 (``superball estimate --setting``)
TRACKER_SETTINGS = ("full", "no_imu", "constant_offsets", "four_anchors")
#: recording scenarios (``superball record --scenario``)
RECORD_SCENARIOS = ("global", "local", "calibration")
#: budgets of ``superball reproduce``
REPRODUCE_BUDGETS = ("smoke", "quick", "full")
#: its thesis items (``--only``), in thesis order (``superball.experiments.reproduce_items.ITEMS``)
REPRODUCE_ITEMS = ("fig3.4", "sec3.4", "fig3.7", "fig3.8", "sec6.2", "fig6.5", "fig6.4", "sec6.3.1", "fig6.10",
                   "table6.1", "sec6.3.3", "ch5")  # fmt: skip
#: UWB ranging schedules: every module broadcasts in its slot, or one two-way exchange per pair
UWB_RANGING = ("broadcast", "pairwise")
#: how the state estimator starts: a rigid fit to the first anchor ranges, or the design shape at a given place
TRACKER_INITS = ("rigid", "design")
#: spring-mass model backends of the state estimator
SPRING_BACKENDS = ("jax", "numpy")
#: how the rolling controller knows its bottom face: the accelerometer classifier, or the simulator's true state
ROLLING_DETECT = ("classifier", "state")
#: controllers of the reality-gap check (``superball mdgps reality-gap --controllers``)
GAP_CONTROLLERS = ("policy", "open_loop", "stepwise", "policy_nominal")


class ObsMode(StrEnum):
    """What a policy reads (equal to its name as text, so a config's ``"full"`` is ``ObsMode.FULL``)."""

    FULL = "full"  # motor positions [m], then every end cap's bar elevation and rotation [rad]
    LIMITED = "limited"  # the bar-axis acceleration of every end-cap accelerometer [m/s^2]


#: the observation modes' names (``--obs``)
OBS_MODES = tuple(m.value for m in ObsMode)
#: Stable-Baselines3 algorithms of ``superball rl train``
RL_ALGOS = ("ppo", "sac")
#: the past actions a policy with history reads behind a safety layer (the motors' or its own)
HISTORY_ACTIONS = ("applied", "policy")
#: action noise of ``rl train``
EXPLORATIONS = ("gaussian", "gsde")
#: episode starts of the RL environment
STARTS = ("random", "ring")
#: starts of an evaluation: Table 6.1's ring faces in turn, or held-out random faces and headings
EVAL_STARTS = ("ring", "held-out")
#: reset seeds of the held-out starts (random face and heading): report on these, train on seeds below the first
HELD_OUT_SEEDS = tuple(range(2**31 - 30, 2**31))
#: the progress term of the RL reward
REWARDS = ("heading", "distance")
#: a fresh RL policy's mean action
START_ACTIONS = ("mid", "nominal")
#: the parameters a domain randomisation may draw per robot (the fields of :class:`superball.envs.vector.SimParams`)
RANDOMIZABLE = ("mass_scale", "stiffness_scale", "cap_friction", "gravity_scale", "terrain_seed")
#: how MDGPS adapts its KL bounds (``superball mdgps train --step-rule``)
STEP_RULES = ("mdgps", "local")
#: the seed controllers of MDGPS's initial local policies (besides ``policy:PATH``)
MDGPS_INITS = ("stepwise", "rolling", "rolling-state", "nominal")

#: statics of the safety layer's exact check: on flat ground under gravity on every face the robot can rest on
#: and free-floating (``ground``), or free-floating only, the thesis's check (``free``)
SAFETY_STATICS = ("ground", "free")

#: MuJoCo integrators a world may use (``physics.mjcf.World.integrator``).
INTEGRATORS = ("Euler", "implicitfast", "implicit", "RK4")
