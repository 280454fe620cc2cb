"""`superball locomotion` commands."""

from __future__ import annotations

from superball.cli.common import lazy

EPILOG = "All quantities are SI (m, s, N). Same seed, same result; studies resume from their run folder."


def _common(p, out: str, robot: str = "superball-v1", seed: bool = True) -> None:
    p.add_argument("--robot", default=robot, help=f"built-in robot or YAML file (default: {robot})")
    p.add_argument("--out", default=out, help=f"run folder (default: {out})")
    if seed:
        p.add_argument("--seed", type=int, default=0, help="random seed (default: 0)")
    p.add_argument("--quiet", action="store_true", help="no progress bars")


def _parallel(p) -> None:
    p.add_argument("--workers", type=int, default=None, help="local worker processes (default: all cores)")
    p.add_argument("--ray", default=None, metavar="ADDRESS",
                   help="run episodes on Ray: 'auto' (a running cluster), 'local' or an address (default: local pool)")  # fmt: skip


def _stepwise_args(p) -> None:
    p.add_argument("--configs", default=None, help="stepwise configuration file (default: the packaged v1 data)")
    p.add_argument("--search", action="store_true", help="search the configurations and timing anew (CMA-ES, ~25 s)")
    p.add_argument("--classifier", default=None, help="face classifier .npz (default: train one, ~4 s)")
    p.add_argument("--duration", type=float, default=60.0, help="simulated time [s] (default: 60)")


def add_parser(sub) -> None:
    f = sub.add_parser("faces", help="k-NN face detection from IMU data (§6.2)", epilog=EPILOG)
    fs = f.add_subparsers(dest="faces_command", required=True)
    t = fs.add_parser("train", help="train on simulated data for every face; report held-out accuracy", epilog=EPILOG)
    _common(t, "runs/faces")
    t.add_argument("--samples", type=int, default=20, help="poses per face (default: 20)")
    t.add_argument("--k", type=int, default=3, help="neighbours (default: 3)")
    for q in (t,):
        q.add_argument(
            "--motor-jitter", type=float, default=0.05, help="random motor retraction at rest [m] (default: 0.05)"
        )
    e = fs.add_parser("eval", help="accuracy of a trained model on flat or rocky ground", epilog=EPILOG)
    _common(e, "runs/faces-eval", seed=False)
    e.add_argument("--seed", type=int, default=7, help="random seed of the test poses (default: 7)")
    e.add_argument("--model", default="runs/faces/faces.npz", help="model file (default: runs/faces/faces.npz)")
    e.add_argument("--terrain", default="rocky", help="terrain spec, e.g. flat, rocky:roughness=0.1 (default: rocky)")
    e.add_argument("--samples", type=int, default=10, help="poses per face (default: 10)")
    e.add_argument("--position-range", type=float, default=8.0,
                   help="half-size of the square of random start positions on non-flat ground [m] (default: 8)")  # fmt: skip
    for q in (t, e):
        q.add_argument("--noise", type=float, default=0.04, help="accelerometer white noise [m/s^2] (default: 0.04)")
        q.add_argument("--bias", type=float, default=0.1, help="accelerometer bias std [m/s^2] (default: 0.1)")
    t.set_defaults(func=lazy("superball.experiments.locomotion", "cmd_faces_train"))
    e.set_defaults(func=lazy("superball.experiments.locomotion", "cmd_faces_eval"))

    s = sub.add_parser(
        "stepwise", help="the stepwise detect-move/relax controller on flat ground (§6.2)", epilog=EPILOG
    )
    _common(s, "runs/stepwise")
    _stepwise_args(s)
    s.add_argument(
        "--move-time", type=float, default=None, help="detect-and-move state [s] (default: from the configs)"
    )
    s.add_argument("--relax-time", type=float, default=None, help="relax state [s] (default: from the configs)")
    s.set_defaults(func=lazy("superball.experiments.locomotion", "cmd_stepwise"))

    r = sub.add_parser("rolling", help="face-triggered rolling: ring-face configurations switched on landing, "
                       "no relax; CMA-ES search for speed under the static 250 N limit", epilog=EPILOG)  # fmt: skip
    _common(r, "runs/rolling")
    r.add_argument("--configs", default=None, help="rolling configuration file to run, or with --search to start the "
                   "search from (default: the packaged v1 data; the search starts from the stepwise configurations)")  # fmt: skip
    r.add_argument("--search", action="store_true", help="search the configurations anew (CMA-ES from the stepwise "
                   "ones or --configs; with the defaults ~5 min on 2 cores, ~1.5 min with --detect state)")  # fmt: skip
    r.add_argument("--generations", type=int, default=50, help="CMA-ES generations (default: 50)")
    r.add_argument("--popsize", type=int, default=16, help="CMA-ES candidates per generation (default: 16)")
    r.add_argument("--search-duration", type=float, default=20.0,
                   help="simulated time of each candidate's rolls (from ring faces 0 and 3) [s] (default: 20)")  # fmt: skip
    r.add_argument("--detect", default="classifier", choices=["classifier", "state"],
                   help="bottom face from the accelerometer classifier (as deployed) or from the simulator's true "
                        "state (privileged: the MDGPS seed --init rolling-state) (default: classifier)")  # fmt: skip
    r.add_argument("--resume", action="store_true", help="continue the search saved in --out")
    r.add_argument("--workers", type=int, default=None, help="processes for the search (default: all cores)")
    r.add_argument("--classifier", default=None, help="face classifier .npz (default: train one, ~4 s)")
    r.add_argument(
        "--duration", type=float, default=60.0, help="simulated time of each evaluation roll [s] (default: 60)"
    )
    r.set_defaults(func=lazy("superball.experiments.locomotion", "cmd_rolling"))

    st = sub.add_parser("steer", help="left / straight / right rolls by squeezing a flank face (§6.1.2)", epilog=EPILOG)
    _common(st, "runs/steer")
    _stepwise_args(st)
    st.add_argument("--squeeze", type=float, default=0.1, help="retraction of the 3 flank motors [m] (default: 0.1)")
    st.set_defaults(func=lazy("superball.experiments.locomotion", "cmd_steer"))

    c = sub.add_parser("crater", help="crater escape: two-stage Monte Carlo, half actuators, CMA-ES (§6.3.1); resumable",
                       epilog=EPILOG)  # fmt: skip
    _common(c, "runs/crater", robot="superball-v2")
    _parallel(c)
    c.add_argument("--radius", type=float, default=5.0, help="crater rim radius [m] (default: 5)")
    c.add_argument("--depth", type=float, default=0.5, help="crater depth [m] (default: 0.5)")
    c.add_argument("--wall-angle", type=float, default=10.0, help="wall slope [deg] (default: 10)")
    c.add_argument(
        "--escape", type=float, default=25.0, help="success distance from the start [m] (default: 25, thesis)"
    )
    c.add_argument("--duration", type=float, default=60.0, help="episode length [s] (default: 60)")
    c.add_argument("--gen0", type=int, default=1000, help="random policies in generation 0 (default: 1000)")
    c.add_argument("--perturbations", type=int, default=10, help="generation-1 policies per success (default: 10)")
    c.add_argument("--spread", type=float, default=0.005, help="relative perturbation of each value (default: 0.005)")
    c.add_argument("--compare", type=int, default=100, help="policies in the full vs half comparison (default: 100)")
    c.add_argument("--cma-popsize", type=int, default=16, help="CMA-ES population, 0 skips CMA-ES (default: 16)")
    c.add_argument("--cma-budget", type=int, default=None, help="CMA-ES episodes (default: as many as the two stages)")
    c.set_defaults(func=lazy("superball.experiments.locomotion", "cmd_crater"))

    v = sub.add_parser("coevolve", help="cooperative co-evolution of periodic step gaits (§6.3.2, Alg. 1); resumable",
                       epilog=EPILOG)  # fmt: skip
    _common(v, "runs/coevolve", robot="superball-v2")
    _parallel(v)
    v.add_argument("--n-sub", type=int, default=5, help="sub-intervals per period (default: 5)")
    v.add_argument("--period", type=float, default=4.0, help="signal period [s] (default: 4)")
    v.add_argument("--population", type=int, default=10, help="agents per actuator (default: 10)")
    v.add_argument("--replace", type=int, default=5, help="agents replaced per generation (default: 5)")
    v.add_argument("--evaluations", type=int, default=50, help="teams evaluated per generation (default: 50)")
    v.add_argument("--generations", type=int, default=100, help="generations to run (default: 100)")
    v.add_argument("--duration", type=float, default=60.0, help="episode length [s] (default: 60)")
    v.add_argument("--mutation", type=float, default=0.1, help="mutation std as a fraction of the range (default: 0.1)")
    v.add_argument("--sampled-peak", action="store_true",
                   help="check tensions at the 10 Hz control rate only (faster; default: every physics step)")  # fmt: skip
    v.add_argument("--resume", action="store_true", help="continue the run in --out")
    v.set_defaults(func=lazy("superball.experiments.locomotion", "cmd_coevolve"))

    t = sub.add_parser("table61", help="Table 6.1: distance per 60 s trial across terrains, gravities, failures; resumable",
                       epilog=EPILOG)  # fmt: skip
    t.add_argument("--out", default="runs/table61", help="run folder (default: runs/table61)")
    t.add_argument("--controllers", default=None,
                   help="comma-separated columns: stepwise, rolling (ours: the face-triggered gait), mdgps_full_6, "
                        "mdgps_limited_6, mdgps_limited_1, open_loop_mean (default: stepwise, rolling and every "
                        "column given a policy)")  # fmt: skip
    for opt, col in (("--policy-full", "mdgps_full_6"), ("--policy-limited", "mdgps_limited_6"),
                     ("--policy-limited-1", "mdgps_limited_1")):  # fmt: skip
        t.add_argument(opt, default=None, metavar="FILE", help=f"policy.npz of column {col} (default: none)")
    t.add_argument("--open-loop-policy", default=None, metavar="FILE",
                   help="policy whose normal-condition actions are replayed open loop (column open_loop_mean)")  # fmt: skip
    t.add_argument("--safety", default=None, metavar="DIR",
                   help="safety database (superball safety build): the learned columns run behind the safety layer, "
                        "static cable tensions < its limit; DIR: unsafe commands replaced by the nearest safe database "
                        "action (the thesis's layer); ray:DIR: by the command scaled towards nominal until safe "
                        "(default: none)")  # fmt: skip
    t.add_argument("--conditions", default=None, help="comma-separated rows, e.g. 'normal,rocky' (default: all)")
    t.add_argument("--trials", type=int, default=5, help="trials per cell (default: 5)")
    t.add_argument("--duration", type=float, default=60.0, help="trial length [s] (default: 60)")
    t.add_argument("--quiet", action="store_true", help="no progress bar")
    _parallel(t)
    t.set_defaults(func=lazy("superball.experiments.locomotion", "cmd_table61"))
