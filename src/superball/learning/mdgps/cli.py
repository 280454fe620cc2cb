"""``superball mdgps train | eval``: Mirror Descent Guided Policy Search on SUPERball (§6.3.3)."""

from __future__ import annotations

import json
import time
from pathlib import Path

import numpy as np

EPILOG = "Actions are motor rest-length targets [m] at 10 Hz; distances in m, speeds in m/min. Same seed, same result."


def cmd_train(args) -> int:
    from superball.learning.mdgps.train import TrainConfig, train

    cfg = TrainConfig(robot=args.robot, obs_mode=args.obs, conditions=args.conditions, T=args.steps,
                      samples=args.samples, iterations=args.iterations, sequential=not (args.independent or args.ring_starts),
                      init=args.init, init_std=args.init_std, kl_step=args.kl_step, noise=args.noise,
                      dropout=args.dropout, epochs=args.epochs, max_env_steps=args.max_env_steps, seed=args.seed,
                      anchor=args.anchor, start_faces="ring" if args.ring_starts else "first",
                      chains=args.chains, sample_from=args.sample_from, step_rule=args.step_rule, clean_anchor=not args.no_clean_anchor, init_from=args.init_from,
                      prior_tuples=args.prior_tuples, pretrain=args.pretrain, eval_every=args.eval_every,
                      eval_trials=args.eval_trials, eval_noise=args.eval_noise, safety=args.safety)  # fmt: skip
    out = Path(args.out)
    if (out / "state.json").exists() and not args.resume:
        raise ValueError(
            f"{out} already holds a run (state.json); pass --resume to continue it or choose another --out"
        )
    try:
        s = train(cfg, out, resume=args.resume, progress=not args.quiet)
    except KeyboardInterrupt:
        print(f"\ninterrupted; the last finished iteration is saved in {out} - rerun with --resume to continue")
        return 130
    h = s["history"]
    if h:
        best = max(h, key=lambda r: r["chain_speed_m_per_min"])
        print(f"MDGPS ({args.obs}): {len(h)} iterations, {s['env_steps']} environment steps "
              f"(budget {args.max_env_steps}), {sum(r['wall_s'] for r in h):.0f} s; local-policy chain "
              f"{h[0]['chain_speed_m_per_min']:.1f} -> {h[-1]['chain_speed_m_per_min']:.1f} m/min (best "
              f"{best['chain_speed_m_per_min']:.1f} at iteration {best['iteration']}); policy -> {s['policy']}")  # fmt: skip
        if s.get("best_eval"):
            b = s["best_eval"]
            print(f"best evaluated global policy: iteration {b['iteration']}, {b['m_per_60s']:.2f} m per 60 s "
                  f"-> {b['policy']} ({s['eval_env_steps']} evaluation steps, not in the budget)")  # fmt: skip
        print(f"evaluate it: superball mdgps eval {s['policy']}   (thesis: limited 24.1, full 25.3 m/min)")
    return 0


class OpenLoop:
    """Replays recorded targets (n, n_motors) step by step: the open-loop mean actions of a policy."""

    def __init__(self, targets, dt: float = 0.1):
        self.targets, self.dt = np.asarray(targets, float), dt

    def __call__(self, t: float, state) -> np.ndarray:
        return self.targets[min(int(round(t / self.dt)), len(self.targets) - 1)]

    @classmethod
    def record(cls, controller, sim, duration: float, reset: dict) -> OpenLoop:
        """The actions of ``controller`` run closed loop on ``sim`` for ``duration`` [s] from ``reset``."""
        from superball.control.stepwise import run_controller

        rec: list = []
        run_controller(sim, lambda t, st: rec.append(controller(t, st)) or rec[-1], duration, reset)
        return cls(rec, sim.control_dt)


def evaluate_policy(path, robot_name: str, duration: float, trials: int, terrain: str = "flat", gravity: float = 1.0,
                    noise: float = 0.0, open_loop: bool = False, seed: int = 0, safety=None) -> dict:  # fmt: skip
    """Distances [m] of ``trials`` runs of ``duration`` [s] from the ring faces in turn (Table 6.1's protocol);
    with ``safety`` (a database folder) behind the safety layer (``replaced``: share of commands swapped)."""
    from superball.control.stepwise import run_controller
    from superball.learning.mdgps.train import load_policy_controller
    from superball.model import get_robot
    from superball.physics.mjcf import World
    from superball.physics.mujoco_sim import Simulator
    from superball.physics.terrain import terrain_from_spec

    robot = get_robot(robot_name)
    sim = Simulator(robot, terrain_from_spec(terrain), World(gravity_scale=gravity))
    ring = list(robot.meta.get("ring") or [sim.default_face()])
    out = []
    for k in range(trials):
        policy = load_policy_controller(path, robot, noise=noise, seed=seed + k, safety=safety)
        reset = {"face": ring[k % len(ring)], "seed": seed + k}
        ctrl = OpenLoop.record(policy, sim, duration, reset) if open_loop else policy
        r = run_controller(sim, ctrl, duration, reset)
        replaced = getattr(policy, "replaced", 0) / max(getattr(policy, "calls", 0), 1)  # of its closed-loop run
        out.append({"distance_m": r["distance"], "speed_m_per_min": r["speed_m_per_min"], "peak_tension_N": r["peak_tension"],
                    "faces": len(r["faces"]) - 1, "error": r["error"], "replaced": replaced,
                    "mean_shift_l1_m": getattr(policy, "moved_l1", 0.0) / max(getattr(policy, "replaced", 0), 1)})  # fmt: skip
    d = np.array([o["distance_m"] for o in out])
    return {
        "trials": out,
        "mean_m": float(d.mean()),
        "std_m": float(d.std()),
        "mean_m_per_min": float(d.mean() / duration * 60),
    }


def signals_figure(path, robot_name: str, out, duration: float = 20.0, safety=None, seed: int = 0) -> dict:
    """Fig. 6.11: a policy's motor commands against the bar-axis accelerometer readings it acts on,
    over ``duration`` [s] of one normal-condition trial from the first ring face; writes ``out`` (PNG)."""
    from superball.io.figures import pyplot
    from superball.learning.mdgps.train import load_policy_controller
    from superball.model import get_robot
    from superball.physics.mujoco_sim import Simulator

    robot = get_robot(robot_name)
    sim = Simulator(robot)
    ctrl = load_policy_controller(path, robot, seed=seed, safety=safety)
    ring = list(robot.meta.get("ring") or [sim.default_face()])
    state = sim.reset(face=ring[0], seed=seed)
    t, cmd, acc = [], [], []
    for _ in range(int(round(duration / sim.control_dt))):
        u = ctrl(sim.time, state)
        t.append(sim.time)
        cmd.append(sim.nominal_rest - u)  # retraction [m]
        acc.append(state.imu_acc[:, 2])
        state = sim.step(u)
    t, cmd, acc = np.array(t), np.array(cmd), np.array(acc)
    plt = pyplot()
    fig, (a1, a2) = plt.subplots(2, 1, figsize=(10, 6), sharex=True)
    a1.plot(t, cmd * 100, lw=0.9)
    a1.set_ylabel("motor command:\nretraction [cm]")
    a2.plot(t, acc, lw=0.8)
    a2.set_ylabel("bar-axis acceleration\n[m/s$^2$]")
    a2.set_xlabel("time [s]")
    a1.set_title(f"{Path(path).name}: 12 motor commands (top) and the 12 end-cap accelerometers (bottom)")
    for a in (a1, a2):
        a.grid(alpha=0.3)
    fig.tight_layout()
    fig.savefig(out, dpi=100)
    plt.close(fig)
    return {"time_s": t.tolist(), "retraction_m": cmd.tolist(), "bar_acc_m_s2": acc.tolist()}


def cmd_eval(args) -> int:
    t0 = time.perf_counter()
    res = evaluate_policy(args.policy, args.robot, args.duration, args.trials, args.terrain, args.gravity, args.noise,
                          args.open_loop, args.seed, args.safety)  # fmt: skip
    if args.out:
        Path(args.out).parent.mkdir(parents=True, exist_ok=True)
        Path(args.out).write_text(json.dumps(res, indent=1))
    fig = Path(args.figure or Path(args.policy).with_name(Path(args.policy).stem + "_signals.png"))
    signals_figure(args.policy, args.robot, fig, safety=args.safety, seed=args.seed)
    mode = "open-loop mean actions" if args.open_loop else "closed loop"
    print(f"{args.policy} ({mode}, {args.terrain}, gravity x{args.gravity:g}, input noise {args.noise:.0%}): "
          f"{res['mean_m']:.2f} +- {res['std_m']:.2f} m per {args.duration:g} s = {res['mean_m_per_min']:.1f} m/min over "
          f"{args.trials} trials; peak tension {max(t['peak_tension_N'] for t in res['trials']):.0f} N; "
          + (f"safety layer replaced {np.mean([t['replaced'] for t in res['trials']]):.1%} of the commands, moving "
             f"them {np.mean([t['mean_shift_l1_m'] for t in res['trials']]):.2f} m (L1) on average; "
             if args.safety else "")
          + f"{time.perf_counter() - t0:.0f} s. {_thesis_line(args.noise)}")  # fmt: skip
    print(f"motor commands against accelerometer readings (Fig. 6.11): {fig}")
    return 0


def _thesis_line(noise: float) -> str:
    """The thesis's Table 6.1 numbers at this input noise (normal conditions include 10 %)."""
    rows = {0.1: ("normal (10 % input noise)", 24.1, 25.3), 0.0: ("input noise 0 %", 25.8, 26.5),
            0.2: ("input noise 20 %", 19.2, 7.7)}  # fmt: skip
    if noise not in rows:
        return "Thesis Table 6.1 has input noise 0, 10 (normal) and 20 %."
    name, lim, full = rows[noise]
    return f"Thesis, {name}: limited {lim}, full {full} m/min"


def _init_spec(value: str) -> str:
    """``--init``: a seed name, or ``policy:PATH`` naming an existing file."""
    import argparse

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
    t.set_defaults(func=cmd_train)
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
    e.set_defaults(func=cmd_eval)
    _gap_parser(ps)


def cmd_gap(args) -> int:
    from superball.learning.reality_gap import Perturbation, format_summary, run_reality_gap

    p = Perturbation(args.friction, args.rolling_friction, args.mass_scale, args.motor_speed, args.lag,
                     args.packet_loss, args.sensor_noise)  # fmt: skip
    ctls = [c.strip() for c in args.controllers.split(",") if c.strip()]
    t0 = time.perf_counter()
    try:
        s = run_reality_gap(args.policy, args.out, args.trials, args.duration, p, ctls, args.safety, args.workers,
                            progress=not args.quiet)  # fmt: skip
    except KeyboardInterrupt:
        print(f"\ninterrupted; finished trials are in {args.out}/trials.jsonl - rerun the same command to resume")
        return 130
    print(format_summary(s))
    print(
        f"{time.perf_counter() - t0:.0f} s; files in {args.out}/: reality_gap.json, reality_gap_paths.png, trials.jsonl"
    )
    return 0


def _gap_parser(ps) -> None:
    from superball.learning.reality_gap import CONTROLLERS, Perturbation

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
    g.set_defaults(func=cmd_gap)
