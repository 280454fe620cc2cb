"""`superball mdgps` commands."""

from __future__ import annotations

import argparse
from pathlib import Path

from superball.cli.common import lazy

EPILOG = "Actions are motor rest-length targets [m] at 10 Hz; distances in m, speeds in m/min. Same seed, same result."


def _init_spec(value: str) -> str:
    """``--init``: a seed name, or ``policy:PATH`` naming an existing file."""

    if value.startswith("policy:"):
        if not Path(value[len("policy:") :]).is_file():
            raise argparse.ArgumentTypeError(f"{value!r}: no such policy file (a policy.npz of superball mdgps train)")
        return value
    if value not in ("stepwise", "rolling", "rolling-state", "nominal"):
        raise argparse.ArgumentTypeError(f"{value!r}: choose stepwise, rolling, rolling-state, nominal or policy:PATH")
    return value


def add_parser(sub) -> None:
    p = sub.add_parser("mdgps", help="Mirror Descent Guided Policy Search (§6.3.3): train and evaluate", epilog=EPILOG)
    ps = p.add_subparsers(dest="mdgps_command", required=True)
    t = ps.add_parser("train", help="train local policies and the global MLP policy (checkpointed)", epilog=EPILOG)
    t.add_argument("--robot", default="superball-v1", help="robot (default: superball-v1)")
    t.add_argument("--obs", default="limited", choices=["limited", "full"],
                   help="global-policy input: limited = 12 bar-axis accelerations, full = motors + bar angles (default: limited)")  # fmt: skip
    t.add_argument(
        "--conditions", type=int, default=6, help="local policies in the chain (default: 6, one per ring face)"
    )
    t.add_argument("--steps", type=int, default=30, help="time steps per local policy at 10 Hz (default: 30 = 3 s)")
    t.add_argument("--samples", type=int, default=5, help="rollouts per local policy and iteration (default: 5)")
    t.add_argument("--iterations", type=int, default=20, help="MDGPS iterations (default: 20)")
    t.add_argument("--independent", action="store_true", help="every local policy starts on the first ring face "
                   "instead of where the previous one ended")  # fmt: skip
    t.add_argument("--chains", type=int, default=1,
                   help="sequential chains of --conditions local policies; chain j starts on ring face j (default: 1)")  # fmt: skip
    t.add_argument("--ring-starts", action="store_true",
                   help="condition c starts resting on ring face c mod 6 (the thesis's 6 initial states; implies "
                        "--independent)")  # fmt: skip
    t.add_argument("--init", default="stepwise", type=_init_spec, metavar="{stepwise,rolling,rolling-state,nominal,policy:PATH}",
                   help="initial local policies: the commands of the stepwise controller, of the face-triggered "
                        "rolling gait (superball rolling; rolling-state: reading the true bottom face, privileged) or "
                        "of a policy file of another MDGPS run (policy:PATH, e.g. a full-observation policy seeding a "
                        "limited one; its training steps count in the budget) along the chain, or nominal rest "
                        "lengths (default: stepwise)")  # fmt: skip
    t.add_argument("--eval-every", type=int, default=0, metavar="K",
                   help="every K iterations run the global policy for --eval-trials 60 s trials from the ring faces "
                        "(no safety layer) and keep the best as policy_best.npz; these steps train nothing and are "
                        "reported apart from the budget (default: 0, never)")  # fmt: skip
    t.add_argument("--eval-trials", type=int, default=3, help="trials per evaluation (default: 3)")
    t.add_argument("--safety", default=None, metavar="DIR",
                   help="train behind the safety layer, as the thesis did: every sampled command passes through it "
                        "and the MLP learns the actions after it; DIR: nearest safe database action, ray:DIR: the "
                        "command scaled towards nominal until safe; about 5 ms of exact check per step "
                        "(default: none)")  # fmt: skip
    t.add_argument("--eval-noise", type=float, default=0.1,
                   help="input noise of those trials, share of each observation's range (default: 0.1, Table 6.1's "
                        "normal condition)")  # fmt: skip
    t.add_argument("--pretrain", type=float, default=0.0, metavar="S",
                   help="before iteration 0, regress the global policy on S seconds of the --init controller run "
                        "closed loop from each chain's start face (its env steps count) [s] (default: 0, none)")  # fmt: skip
    t.add_argument(
        "--init-std", type=float, default=0.02, help="initial exploration std of the local policies [m] (default: 0.02)"
    )
    t.add_argument("--anchor", default="global", choices=["global", "local"],
                   help="KL anchor of the local steps: global = the linearised global policy (MDGPS), local = the "
                        "previous local policy (ablation) (default: global)")  # fmt: skip
    t.add_argument("--sample-from", default="local", choices=["local", "global"],
                   help="roll out the local policies (off-policy MDGPS) or, once trained, the noisy global policy "
                        "(on-policy) (default: local)")  # fmt: skip
    t.add_argument("--step-rule", default="mdgps", choices=["mdgps", "local"],
                   help="how the KL bounds adapt: mdgps = one multiplier for all local policies from the linearised "
                        "global policy's predicted against actual improvement (Montgomery & Levine); local = each "
                        "local policy from its own sample costs (the rule before this option) (default: mdgps)")  # fmt: skip
    t.add_argument("--no-clean-anchor", action="store_true",
                   help="one global network, regressed on the noisy observations and linearised as the local "
                        "policies' anchor (the runs before this option); by default a second network regressed on "
                        "the clean observations is the anchor, so the input noise blurs the deployed policy once "
                        "instead of compounding over the iterations (default: off)")  # fmt: skip
    t.add_argument("--init-from", default=None, metavar="RUN",
                   help="start from another run's last iteration (local policies, priors, chain starts, MLP), e.g. a "
                        "noise-free run continued with training noise; its env steps count towards the budget "
                        "(default: none)")  # fmt: skip
    t.add_argument("--kl-step", type=float, default=2.0, help="initial KL bound per local policy (default: 2)")
    t.add_argument(
        "--noise",
        type=float,
        default=0.1,
        help="observation noise during training: std as a share of each observation's range (2 g for "
        "limited accelerations, stroke and angle ranges for full) (default: 0.1)",
    )
    t.add_argument(
        "--dropout", type=float, default=0.1, help="probability that a reading holds its last value (default: 0.1)"
    )
    t.add_argument("--prior-tuples", type=int, default=1200,
                   help="(x, u, x') tuples kept per condition for the GMM dynamics prior, newest first (default: 1200; "
                        "runs before this option used 4000)")  # fmt: skip
    t.add_argument("--epochs", type=int, default=30, help="MLP training epochs per iteration (default: 30)")
    t.add_argument("--max-env-steps", type=int, default=600_000, help="environment-step budget (default: 600000)")
    t.add_argument("--seed", type=int, default=0, help="random seed (default: 0)")
    t.add_argument("--out", default="runs/mdgps", help="run folder (default: runs/mdgps)")
    t.add_argument("--resume", action="store_true", help="continue the run in --out from its last iteration")
    t.add_argument("--quiet", action="store_true", help="no progress bar")
    t.set_defaults(func=lazy("superball.experiments.mdgps", "cmd_train"))
    e = ps.add_parser("eval", help="distance of a learned policy per trial (Table 6.1 protocol)", epilog=EPILOG)
    e.add_argument("policy", help="policy.npz from superball mdgps train")
    e.add_argument("--robot", default="superball-v1", help="robot (default: superball-v1)")
    e.add_argument("--duration", type=float, default=60.0, help="trial length [s] (default: 60)")
    e.add_argument("--trials", type=int, default=5, help="trials, starting on the ring faces in turn (default: 5)")
    e.add_argument("--terrain", default="flat", help="terrain spec (default: flat)")
    e.add_argument("--gravity", type=float, default=1.0, help="gravity as a multiple of 9.81 m/s^2 (default: 1)")
    e.add_argument(
        "--noise",
        type=float,
        default=0.1,
        help="input noise: std as a share of each observation's range (2 g for limited); 0.1 is Table 6.1's "
        "normal condition (the thesis's training conditions) (default: 0.1)",
    )
    e.add_argument("--open-loop", action="store_true", help="replay the policy's actions of each trial open loop")
    e.add_argument("--seed", type=int, default=0, help="random seed (default: 0)")
    e.add_argument("--safety", default=None, metavar="DIR",
                   help="safety database (superball safety build): run the policy behind the safety layer; DIR: unsafe commands replaced by the nearest safe database action (the thesis's layer); ray:DIR: by the command scaled towards nominal until safe (default: none)")  # fmt: skip
    e.add_argument("--out", default=None, help="write the results as JSON here")
    e.add_argument("--figure", default=None,
                   help="Fig. 6.11 (motor commands against accelerometer readings, 20 s) here (default: "
                        "POLICY_signals.png next to the policy)")  # fmt: skip
    e.set_defaults(func=lazy("superball.experiments.mdgps", "cmd_eval"))
    _gap_parser(ps)


def _gap_parser(ps) -> None:
    from superball.experiments.reality_gap import CONTROLLERS, Perturbation

    d = Perturbation()
    g = ps.add_parser("reality-gap", epilog=EPILOG,
                      help="a policy and its open-loop mean on a perturbed robot (friction, mass, motor lag, packet "
                           "loss, sensor noise), 100 s trials; resumable")  # fmt: skip
    g.add_argument("policy", help="policy.npz from superball mdgps train")
    g.add_argument(
        "--trials", type=int, default=3, help="trials per controller, from the ring faces in turn (default: 3)"
    )
    g.add_argument("--duration", type=float, default=100.0, help="trial length [s] (default: 100, as on the hardware)")
    g.add_argument("--controllers", default=",".join(CONTROLLERS),
                   help=f"comma-separated, from {', '.join(CONTROLLERS)} (default: all)")  # fmt: skip
    for name, unit, hlp in (("friction", "", "sliding friction coefficient, end caps on the ground (model 1.0)"),
                            ("rolling-friction", " m", "rolling friction of the end caps [m] (model 0.04)"),
                            ("mass-scale", "", "multiple of the robot's mass (model 1)"),
                            ("motor-speed", "", "multiple of the motors' cable speed (model 1)"),
                            ("lag", " s", "command latency [s], whole 0.1 s periods (model 0)"),
                            ("packet-loss", "", "probability a 10 Hz sensor reading or motor command is lost (model 0)"),
                            ("sensor-noise", "", "extra input noise, share of the observation range (model 0)")):  # fmt: skip
        default = getattr(d, name.replace("-", "_"))
        g.add_argument(f"--{name}", type=float, default=default, help=f"{hlp} (default: {default:g}{unit})")
    g.add_argument(
        "--safety",
        default=None,
        metavar="DIR",
        help="run the policy behind this safety database; DIR: unsafe commands replaced by the nearest safe database action (the thesis's layer); ray:DIR: by the command scaled towards nominal until safe (default: none)",
    )
    g.add_argument("--workers", type=int, default=None, help="local worker processes (default: all cores)")
    g.add_argument("--out", default="runs/reality-gap", help="run folder (default: runs/reality-gap)")
    g.add_argument("--quiet", action="store_true", help="no progress bar")
    g.set_defaults(func=lazy("superball.experiments.mdgps", "cmd_gap"))
