"""Every command's typed configuration: one frozen dataclass per command, fields with unit and default.

The command line is generated from these classes (:mod:`superball.cli.options`): a field becomes the
option ``--field-name`` (or the ``flag`` of its metadata), its ``help`` the option's help with the
default appended. Importing this module is cheap (no numpy, no MuJoCo), so ``--help`` stays fast.
Values are checked when a config is made: text not empty, numbers finite, counts and workers >= 1,
choices among the allowed, with a message naming the option, the value and what is allowed.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, fields
from typing import TYPE_CHECKING

from superball.choices import (
    EVAL_STARTS,
    INTEGRATORS,
    RECORD_SCENARIOS,
    REPRODUCE_BUDGETS,
    REPRODUCE_ITEMS,
    SAFETY_STATICS,
    TRACKER_SETTINGS,
    UWB_RANGING,
)
from superball.errors import UserError
from superball.estimation.settings import FilterSettings
from superball.landing.settings import DropConfig
from superball.learning.settings import (
    CoevoConfig,
    CraterConfig,
    DistillSettings,
    RLSettings,
    RollingSearch,
    TrainConfig,
)
from superball.settings import (
    MAX_IMPACT_SPEED,
    MIN_PHYSICS_DT,
    Checked,
    check,
    dynamic_filter_opt,
    opt,
    out_opt,
    robot_opt,
    safety_opt,
    seed_opt,
)
from superball.thesis import XVAL_ROD_LENGTH, XVAL_SPEED

if TYPE_CHECKING:
    from superball.sensors.imu import ImuModel


@dataclass(frozen=True)
class QuietOption(Checked):
    """``--quiet``."""

    quiet: bool = opt(False, "no progress bars")


@dataclass(frozen=True)
class ParallelOptions(Checked):
    """``--workers N`` and ``--ray ADDRESS`` of the studies that run in parallel."""

    workers: int | None = opt(None, "local worker processes (default: all cores)", minimum=1)
    ray: str | None = opt(
        None,
        "run on a Ray cluster: 'auto' (a running cluster), 'local' or an address (needs superball[cluster]) "
        "(default: local pool)",
        metavar="ADDRESS",
    )


@dataclass(frozen=True)
class WorldOptions(Checked):
    """The robot, its terrain and the physics settings (``sim``, ``export-mjcf``, ``view``)."""

    robot: str = opt("superball-v1", "built-in robot name (see `superball robots`) or a robot YAML file")
    rod_length: float | None = opt(None, "rod length [m] for the built-in 'probe' (default: 1.5)", above=0)
    terrain: str = opt(
        "flat",
        "terrain spec NAME[:key=value,...]: flat; uphill:angle=DEG / downhill:angle=DEG (default 5 deg); slope:angle=DEG (+ rises along +x); rocky:roughness=M,feature_size=M,seed=N,extent=M (defaults 0.05 m, 0.5 m, 0, 25 m); crater:radius=M,depth=M,wall_angle=DEG (defaults 5 m, 1 m, 20 deg)",
    )
    gravity_scale: float = opt(1.0, "gravity as a multiple of 9.81 m/s^2 (0.1 is Table 6.1's lowest gravity)",
                               flag="--gravity-scale", minimum=0)  # fmt: skip
    physics_dt: float | None = opt(
        None,
        "physics step [s]; must divide the 0.1 s control period (default: the largest round step stable for the "
        "robot's stiffest cable and lightest end cap: 0.01 for superball-v1, 0.005 for v2, 0.00125 for the probe)",
        minimum=MIN_PHYSICS_DT,
    )
    integrator: str = opt("Euler", "MuJoCo integrator", choices=INTEGRATORS)
    mass_scale: float = opt(1.0, "multiply all masses, 'heavy robot'", above=0)
    dead_motor: tuple[str, ...] = opt(
        (),
        "make a motor dead: MODE held (locked at reset position), passive (nominal rest length) or slack (cable carries no tension); repeatable",
        metavar="CABLE=MODE",
    )
    failed_end_cap: tuple[str, ...] = opt(
        (), "end cap whose MTR failed (its motor goes passive); repeatable", metavar="NODE"
    )


@dataclass(frozen=True)
class DropOptions(DropConfig):
    """The probe of every ``superball landing`` command, and the drop's settings (:class:`DropConfig`)."""

    robot: str = opt("probe", "built-in probe or a probe YAML file with a payload")
    rod_length: float = opt(1.5, "probe rod length [m]", above=0)
    outer_pretension: float = opt(2000.0, "probe outer-cable pretension [N] (not in the thesis)", minimum=0)
    payload_pretension: float = opt(500.0, "probe payload-cable pretension [N] (not in the thesis)", minimum=0)


@dataclass(frozen=True)
class RobotsConfig(Checked):
    """``superball robots``."""

    yaml: str | None = opt(
        None,
        "print the YAML description of built-in NAME (or of a robot file) instead; it loads back as the same robot",
        metavar="NAME",
    )


@dataclass(frozen=True)
class ExportMjcfConfig(WorldOptions):
    """``superball export-mjcf``."""

    out: str = opt(
        "runs/mjcf",
        "run folder: writes DIR/model.xml; '-' prints the XML to stdout",
        metavar="DIR",
    )


@dataclass(frozen=True)
class RunConfig(Checked):
    """What one ``superball sim`` run does (:func:`superball.experiments.sim.simulate`), SI.

    ``face`` and ``yaw`` are kept as given (text, as on the command line); :attr:`start_face` and
    :attr:`yaw_rad` are what the reset receives.
    """

    controller: str | None = opt(
        None,
        "roll[:amount=M,move_time=S,relax_time=S,start=K] (open-loop flops along the v1 ring; defaults 0.35 m, 2 s, 2 s, 0); flop[:cable=NAME,amount=M,start=S] (single flop); sines[:amplitude=M,frequency=HZ]; stepwise[:move_time=S,relax_time=S,steer=M,steer_face=K] (closed-loop v1 stepwise controller, packaged configurations); rolling[:seed=N,configs=FILE,detect=classifier|state] (face-triggered rolling gait, superball rolling); gait:FILE (a saved open-loop policy, e.g. best_gait.json from superball coevolve); policy:FILE (a learned MDGPS policy.npz from superball mdgps train, or policy:packaged:mdgps-full-v1, shipped); rl:FILE (a Stable-Baselines3 policy.zip from superball rl train, or rl:packaged:ppo-full-v1, shipped); hold (default: roll on a robot with a ring actuation pattern, else hold)",
    )
    duration: float = opt(30.0, "simulated time [s]", above=0, maximum=1e6)
    seed: int = seed_opt(0, "seed for random reset choices")
    face: str | None = opt(None, "starting face index or 'random' (default: robot's default face)")
    yaw: str = opt("0", "heading offset at reset [deg], or 'random' (uniform, from --seed)", metavar="DEG")
    video: bool = opt(False, "also render video.mp4 offscreen (needs EGL or OSMesa)")
    safety: str | None = safety_opt("only commands with static cable tensions below its limit reach the motors")
    dynamic_filter: float | None = dynamic_filter_opt()

    def __post_init__(self):
        super().__post_init__()
        face, yaw = str(self.face), str(self.yaw)
        if self.face is not None and face != "random" and not face.lstrip("-").isdigit():
            raise UserError(f"--face {face!r}: give a face index (an integer) or 'random'")
        if yaw != "random":
            try:
                ok = math.isfinite(float(yaw))
            except ValueError:
                raise UserError(f"--yaw {yaw!r}: give an angle in degrees or 'random'") from None
            if not ok:
                raise UserError(f"--yaw {yaw!r}: must be a finite angle in degrees or 'random'")

    @property
    def start_face(self) -> int | str | None:
        """The face index to start on, ``"random"`` or None (the robot's default face)."""
        if self.face is None or str(self.face) == "random":
            return self.face
        return int(self.face)

    @property
    def yaw_rad(self) -> float | str:
        """The heading offset at reset [rad] (in [-2 pi, 2 pi]), or ``"random"``."""
        yaw = str(self.yaw)
        return yaw if yaw == "random" else math.radians(math.fmod(float(yaw), 360.0))


@dataclass(frozen=True)
class SimConfig(WorldOptions, RunConfig, QuietOption):
    """``superball sim``."""

    out: str = out_opt("runs/sim")
    live: int | None = opt(None, "stream the run live to Foxglove on ws://127.0.0.1:PORT, paced to real time (0: a "
                           "free port; needs superball[live])", metavar="PORT", minimum=0, maximum=65535)  # fmt: skip


@dataclass(frozen=True)
class ViewConfig(WorldOptions):
    """``superball view``."""


@dataclass(frozen=True)
class LandingXvalConfig(DropOptions):
    """``superball landing xval``."""

    rod_length: float = opt(XVAL_ROD_LENGTH, "probe rod length [m]", above=0)
    speed: float = opt(XVAL_SPEED, "impact speed [m/s] (thesis)", above=0, maximum=MAX_IMPACT_SPEED)
    physics_dt: float = opt(5e-05, "MuJoCo step [s]", minimum=MIN_PHYSICS_DT)
    contact_timeconst: float = opt(0.0002, "ground contact time constant [s], >= 2 x physics-dt", above=0)
    out: str = out_opt("runs/landing-xval")
    el_dt: float = opt(5e-05, "Euler-Lagrange RK4 step [s]", minimum=MIN_PHYSICS_DT)
    quiet: bool = opt(False, "no progress bars (this command has none; accepted like everywhere)")


@dataclass(frozen=True)
class LandingDropConfig(DropOptions):
    """``superball landing drop``."""

    out: str = out_opt("runs/landing-drop")
    orientation: str = opt(
        "35,45",
        "DEGX,DEGZ (rotate the design geometry about X, then about Z; thesis 35,45), 'face', or quat:w,x,y,z",
    )
    quiet: bool = opt(False, "no progress bars (this command has none; accepted like everywhere)")


@dataclass(frozen=True)
class LandingRodsConfig(DropOptions, QuietOption):
    """``superball landing rods``."""

    out: str = out_opt("runs/landing-rods")
    orientation: str = opt("35,45", "as for `landing drop`")
    min: float = opt(1.0, "shortest rod [m]", above=0)
    max: float = opt(4.0, "longest rod [m]", above=0)
    step: float = opt(0.25, "rod-length step [m]", above=0)
    lengths: str | None = opt(None, "explicit comma-separated rod lengths [m] (overrides min/max/step)")


@dataclass(frozen=True)
class LandingOrientationsConfig(DropOptions, ParallelOptions, QuietOption):
    """``superball landing orientations``."""

    rod_length: float = opt(4.0, "probe rod length [m]", above=0)
    out: str = out_opt("runs/landing-orientations")
    count: int = opt(
        2000,
        "orientations, uniform over SO(3) (at most 1 million: about 6 h on 2 cores at the benchmarked 20 s per 1000)",
        minimum=1,
        maximum=1_000_000,
    )
    seed: int = seed_opt(0, "sampling seed")


@dataclass(frozen=True)
class FacesTrainConfig(QuietOption):
    """``superball faces train``."""

    robot: str = robot_opt()
    out: str = out_opt("runs/faces")
    seed: int = seed_opt()
    samples: int = opt(20, "poses per face", minimum=1)
    k: int = opt(3, "neighbours", minimum=1)
    motor_jitter: float = opt(0.05, "random motor retraction at rest [m]", minimum=0)
    noise: float = opt(0.04, "accelerometer white noise [m/s^2]", minimum=0)
    bias: float = opt(0.1, "accelerometer bias std [m/s^2]", minimum=0)


@dataclass(frozen=True)
class FacesEvalConfig(QuietOption):
    """``superball faces eval``."""

    robot: str = robot_opt()
    out: str = out_opt("runs/faces-eval")
    seed: int = seed_opt(7, "random seed of the test poses")
    model: str = opt("runs/faces/faces.npz", "model file")
    terrain: str = opt("rocky", "terrain spec, e.g. flat, rocky:roughness=0.1")
    samples: int = opt(10, "poses per face", minimum=1)
    position_range: float = opt(
        8.0, "half-size of the square of random start positions on non-flat ground [m]", minimum=0
    )
    noise: float = opt(0.04, "accelerometer white noise [m/s^2]", minimum=0)
    bias: float = opt(0.1, "accelerometer bias std [m/s^2]", minimum=0)


@dataclass(frozen=True)
class StepwiseConfig(QuietOption):
    """``superball stepwise``."""

    robot: str = robot_opt()
    out: str = out_opt("runs/stepwise")
    seed: int = seed_opt()
    configs: str | None = opt(None, "stepwise configuration file (default: the packaged v1 data)")
    search: bool = opt(False, "search the configurations and timing anew (CMA-ES, ~25 s)")
    classifier: str | None = opt(None, "face classifier .npz (default: train one, ~4 s)")
    duration: float = opt(60.0, "simulated time [s]", above=0, maximum=1e6)
    move_time: float | None = opt(None, "detect-and-move state [s] (default: from the configs)", above=0)
    relax_time: float | None = opt(None, "relax state [s] (default: from the configs)", above=0)


@dataclass(frozen=True)
class RollingConfig(RollingSearch, QuietOption):
    """``superball rolling``: the search's settings (:class:`RollingSearch`) and the run's."""

    robot: str = robot_opt()
    out: str = out_opt("runs/rolling")
    configs: str | None = opt(
        None,
        "rolling configuration file to run, or with --search to start the search from (default: the packaged v1 data; the search starts from the stepwise configurations)",
    )
    search: bool = opt(
        False,
        "search the configurations anew (CMA-ES from the stepwise ones or --configs; with the defaults ~5 min on 2 cores, ~1.5 min with --detect state)",
    )
    resume: bool = opt(False, "continue the search saved in --out")
    workers: int | None = opt(None, "processes for the search (default: all cores)", minimum=1)
    classifier: str | None = opt(None, "face classifier .npz (default: train one, ~4 s)")
    duration: float = opt(60.0, "simulated time of each evaluation roll [s]", above=0, maximum=1e6)


@dataclass(frozen=True)
class SteerConfig(QuietOption):
    """``superball steer``."""

    robot: str = robot_opt()
    out: str = out_opt("runs/steer")
    seed: int = seed_opt()
    configs: str | None = opt(None, "stepwise configuration file (default: the packaged v1 data)")
    search: bool = opt(False, "search the configurations and timing anew (CMA-ES, ~25 s)")
    classifier: str | None = opt(None, "face classifier .npz (default: train one, ~4 s)")
    duration: float = opt(60.0, "simulated time [s]", above=0, maximum=1e6)
    squeeze: float = opt(0.1, "retraction of the 3 flank motors [m]", minimum=0)


@dataclass(frozen=True)
class CraterStudyConfig(CraterConfig, ParallelOptions, QuietOption):
    """``superball crater``: :class:`~superball.learning.settings.CraterConfig` and where and how the study runs."""

    out: str = out_opt("runs/crater")


@dataclass(frozen=True)
class CoevolveConfig(CoevoConfig, ParallelOptions, QuietOption):
    """``superball coevolve``: :class:`~superball.learning.settings.CoevoConfig` and where and how the run goes."""

    out: str = out_opt("runs/coevolve")
    resume: bool = opt(
        False,
        "continue the run in --out (a rerun into a folder that holds a run does so anyway; other settings are refused)",
    )


@dataclass(frozen=True)
class Table61Config(ParallelOptions, QuietOption):
    """``superball table61``."""

    out: str = out_opt("runs/table61")
    controllers: str | None = opt(
        None,
        "comma-separated columns: stepwise, rolling (ours: the face-triggered gait), mdgps_full_6, mdgps_limited_6, mdgps_limited_1, open_loop_mean, rl (ours: a Stable-Baselines3 policy) (default: stepwise, rolling and every column given a policy)",
    )
    policy_full: str | None = opt(None, "policy.npz of column mdgps_full_6", metavar="FILE")
    policy_limited: str | None = opt(None, "policy.npz of column mdgps_limited_6", metavar="FILE")
    policy_limited_1: str | None = opt(None, "policy.npz of column mdgps_limited_1", metavar="FILE")
    open_loop_policy: str | None = opt(
        None, "policy whose normal-condition actions are replayed open loop (column open_loop_mean)", metavar="FILE"
    )
    policy_rl: str | None = opt(
        None,
        "policy.zip of column rl, from superball rl train, or packaged:ppo-full-v1 (shipped)",
        metavar="FILE",
    )
    safety: str | None = safety_opt(
        "the learned columns run behind the safety layer, static cable tensions < its limit"
    )
    conditions: str | None = opt(None, "comma-separated rows, e.g. 'normal,rocky' (default: all)", minimum=1)
    trials: int = opt(5, "trials per cell", minimum=1)
    duration: float = opt(60.0, "trial length [s]", above=0, maximum=1e6)
    seed: int = opt(0, "seed of the first trial; trial k uses seed + k (start face, heading, noise)", minimum=0)


@dataclass(frozen=True)
class SafetyBuildConfig(ParallelOptions, QuietOption):
    """``superball safety build``."""

    robot: str = robot_opt()
    out: str = out_opt("runs/safety", "database folder")
    rays: int = opt(
        20000,
        "sampled rays, ~2 safe vectors each (at most 10 million: about 8 h on 2 cores at the benchmarked 700 vectors/s)",
        minimum=1,
        maximum=10_000_000,
    )
    chunk: int = opt(2000, "rays per task / .npy chunk", minimum=1)
    limit: float | None = opt(
        None,
        "tension limit [N] (default: the robot's safe limit, the smallest motor safe tension: 250 for v1, 1500 for v2)",
        above=0,
    )
    statics: str = opt(
        "ground",
        "the exact check: ground = every tension below the limit both free-floating and resting under gravity on "
        "flat ground on each face the robot can stand on (about 12 times the build time of free); free = "
        "free-floating only, no gravity or ground (the thesis's check)",
        choices=SAFETY_STATICS,
    )
    gravity: float = opt(1.0, "gravity of the ground check as a multiple of 9.81 m/s^2", flag="--gravity-scale",
                         above=0)  # fmt: skip
    seed: int = seed_opt()


@dataclass(frozen=True)
class IndexOptions(Checked):
    """A safe-action database and the settings of its nearest-neighbour index (``safety query``, ``bench``)."""

    robot: str = opt("superball-v1", "robot of the database")
    database: str = opt("runs/safety", "database folder")
    index: str = opt("hnsw", "hnsw: L1 small-world graph; ivf: L1 inverted file", choices=("hnsw", "ivf"))
    ef: int = opt(80, "HNSW candidates per search", minimum=1)
    M: int = opt(16, "HNSW links per node", minimum=2)
    ef_construction: int = opt(200, "HNSW candidates while building the graph", minimum=1)
    nprobe: int = opt(64, "IVF cells scanned per query", minimum=1)


@dataclass(frozen=True)
class SafetyQueryConfig(IndexOptions):
    """``superball safety query``."""

    motor_position: str | None = opt(None, "comma-separated motor positions [m]")


@dataclass(frozen=True)
class SafetyBenchConfig(IndexOptions):
    """``superball safety bench``."""

    queries: int = opt(1000, "test queries", minimum=1)
    seed: int = seed_opt()
    out: str | None = opt(None, "run folder: writes DIR/bench.json (default: none, print only)", metavar="DIR")
    policy_queries: str | None = opt(None, "also time the commands recorded by superball safety queries", metavar="NPY")
    save: bool = opt(
        False,
        "record these index settings in the database (database.json, field 'index'): the safety layer of every --safety DIR then searches with them (default: off; without a record the layer uses HNSW M 16, ef 80)",
    )


@dataclass(frozen=True)
class SafetyQueriesConfig(Checked):
    """``superball safety queries``."""

    policy: str = opt(None, "policy files (superball mdgps train)", positional=True)
    robot: str = robot_opt()
    database: str = opt("runs/safety", "database folder, for its tension limit")
    trials: int = opt(6, "trials per policy and noise level, from the ring faces in turn", minimum=1)
    duration: float = opt(60.0, "seconds per trial [s]", above=0, maximum=1e6)
    noise: str = opt(
        "0.1,0.2",
        "input noise levels, shares of the observation range (default: 0.1,0.2: Table 6.1's normal condition and its 20 %% row)",
        minimum=0,
    )
    seed: int = seed_opt()
    out: str = opt("runs/safety", "run folder: writes DIR/policy_queries.npy", metavar="DIR")


#: Default length of a calibration recording [s]: ten 20 s segments across the anchor field (30 s leave the
#: anchors poorly determined).
CALIBRATION_S = 200.0
#: Default length of a global or local recording [s].
RECORD_S = 30.0


@dataclass(frozen=True)
class RecordConfig(Checked):
    """What :func:`superball.experiments.record.record` simulates and logs (SI units); each field is also the
    ``superball record`` option of the same name (``failed_imus`` is ``--failed-imu``).

    Attributes:
        robot: built-in robot name or robot YAML file; scenario: one of RECORD_SCENARIOS.
        duration: recording length [s]; None: :data:`CALIBRATION_S` for the calibration scenario,
            :data:`RECORD_S` for the others (resolved when the config is made).
        seed: this run's random choices (noise, packet losses, starts); hardware_seed: the modules'
            clocks and antenna-delay pair offsets, the same for every recording of one robot and anchor
            set (so a calibration carries over).
        ranging: ``broadcast`` or ``pairwise``; rate: ranging cycle rate [Hz].
        sigma: range noise [m]; rejection: share of packets the signal-power test drops (0-0.9).
        start: (x, y) start of the global run [m]; segment: calibration segment length [s].
        local_amplitude / local_period / local_step: stepwise sines of the local scenario: amplitude
            [m], period [s], hold time of each step [s].
        anchor_layout_error: std of the rough anchor layout given to the calibration [m].
        measured_error: std of the hand (tape) measurements of anchors 0-2 [m].
        failed_imus: end caps whose IMU reads nothing.
        imu: the IMU error model (:class:`superball.sensors.imu.ImuModel`; None: its defaults); not an option.
    """

    robot: str = robot_opt()
    scenario: str = opt(
        "global",
        "global: stepwise face rolls; local: robot still, two actuators on stepwise sines; calibration: minutes of "
        "rolls across the anchor field",
        choices=RECORD_SCENARIOS,
    )
    duration: float = opt(  # None: resolved by __post_init__
        None,
        f"recording length [s] (default: {CALIBRATION_S:g} for the calibration scenario, {RECORD_S:g} for the others)",
        above=0,
        maximum=1e6,
    )
    seed: int = seed_opt(0, "noise, packet losses and starts")
    hardware_seed: int = opt(0, "module clocks and antenna-delay offsets, shared by all runs of one setup", minimum=0)
    ranging: str = opt("broadcast", "UWB schedule", choices=UWB_RANGING)
    rate: float = opt(15.0, "ranging cycle rate [Hz]", above=0, maximum=1e3)
    sigma: float = opt(0.03, "range noise std [m]", minimum=0, maximum=10)
    rejection: float = opt(0.5, "share of packets rejected", minimum=0, maximum=0.9)
    start: tuple[float, float] = opt((-3.0, -3.0), "start of the global run [m]", metavar=("X", "Y"))
    segment: float = opt(20.0, "length of each calibration segment [s]", above=0)
    local_amplitude: float = opt(0.1, "amplitude of the local scenario's stepwise sines [m]", minimum=0)
    local_period: float = opt(8.0, "period of the local scenario's stepwise sines [s]", above=0)
    local_step: float = opt(0.5, "hold time of each step of the local scenario's sines [s]", above=0)
    anchor_layout_error: float = opt(0.5, "std of the rough anchor layout given to the calibration [m]", minimum=0)
    measured_error: float = opt(0.01, "std of the hand (tape) measurements of anchors 0-2 [m]", minimum=0)
    failed_imus: tuple[str, ...] = opt(
        (), "end cap whose IMU reads nothing; repeatable", flag="--failed-imu", metavar="NODE"
    )
    imu: ImuModel | None = None

    def __post_init__(self):
        check(self)
        if self.duration is None:
            object.__setattr__(self, "duration", CALIBRATION_S if self.scenario == "calibration" else RECORD_S)


@dataclass(frozen=True)
class RecordingConfig(RecordConfig, QuietOption):
    """``superball record``: what to record (:class:`RecordConfig`), the anchors and the run folder."""

    anchors: str | None = opt(
        None,
        "anchor positions [m]: JSON [[x, y, z], ...] or CSV x,y,z lines (default: 8 anchors over 91 m^2 at 0.2-2.5 m)",
        metavar="FILE",
    )
    out: str = opt("runs/record", "run folder: writes DIR/SCENARIO.mcap", metavar="DIR")


@dataclass(frozen=True)
class CalibrateConfig(QuietOption):
    """``superball calibrate``."""

    log: str = opt(None, "sensor log (.mcap) with a few minutes of motion", positional=True)
    robot: str | None = opt(None, "robot (default: the one named in the log)")
    period: float = opt(0.5, "one ranging cycle per PERIOD seconds is used [s]", above=0)
    no_measured: bool = opt(False, "ignore the log's hand-measured anchors (gauge from anchors 0-2)")
    loss: str = opt("cauchy", "robust loss", choices=("cauchy", "soft_l1", "huber", "linear"))
    max_iter: int = opt(300, "Levenberg-Marquardt iteration limit, all stages", minimum=1)
    offsets: str = opt(
        "module",
        "offset model: module (o_ja = d_j + d_a, one antenna delay per device) or pair (one free offset per module-anchor pair, as in the thesis)",
        choices=("module", "pair"),
    )
    out: str | None = opt(
        None, "run folder: writes DIR/LOGNAME.calibration.json (default: the log's own folder)", metavar="DIR"
    )


@dataclass(frozen=True)
class ImportRos2Config(Checked):
    """``superball import-ros2``."""

    bag: str = opt(None, "MCAP file of ROS 2 messages (ros2 bag record -s mcap)", positional=True)
    setup: str = opt(None, "setup file (YAML): robot, anchors, topic names (see docs/ros2.md); required",
                     metavar="FILE")  # fmt: skip
    max_gap: float = opt(1.0, "longest silence of a topic accepted [s]; a longer one is refused as a clock jump",
                         above=0)  # fmt: skip
    out: str | None = opt(None, "folder: writes DIR/BAGNAME.sensors.mcap (default: the bag's own folder)",
                          metavar="DIR")  # fmt: skip

    def __post_init__(self):
        super().__post_init__()
        if not self.setup:
            raise UserError("--setup FILE is required: the robot, the anchors and the topic names (see docs/ros2.md)")


#: the parameters ``superball sysid`` fits and ``sysid-plan`` plans for by default
SYSID_PARAMS = "stiffness:passive,stiffness:actuated,damping,end_mass_fraction,friction"


@dataclass(frozen=True)
class SysidConfig(QuietOption):
    """``superball sysid``."""

    logs: tuple[str, ...] = opt((), "run logs (superball sim) or sensor logs (encoders with /estimate/state or "
                                "/truth/state) to fit", positional=True, metavar="LOG")  # fmt: skip
    robot: str = opt("superball-v1", "the model to fit: a built-in robot name or a robot YAML file")
    params: str = opt(
        SYSID_PARAMS,
        "parameters NAME[:TARGET][=LOW:HIGH], comma-separated: stiffness, damping (multiples; TARGET passive, "
        "actuated, a cable or *), routing_friction [N] (targets as for stiffness), rest_offset:CABLE [m], motor_speed, "
        "mass (multiples), motor_lag [s], end_mass_fraction, friction, rolling_friction [m], contact_timeconst [s]",
    )
    held_out: tuple[str, ...] = opt((), "a log kept out of the fit, to test the identified model on; repeatable",
                                    metavar="LOG")  # fmt: skip
    terrain: str = opt("flat", "terrain spec the logs were recorded on (as for superball sim)")
    chunk: float = opt(1.0, "length of each shooting interval [s]", above=0, maximum=60)
    position_noise: float = opt(
        0.005, "1-sigma node-position uncertainty of a log that states none [m] (added to an estimate's)", above=0
    )
    velocity_noise: float = opt(0.01, "1-sigma node-velocity noise of the logs [m/s] (how far fitted start states "
                                "may move; the bootstrap draws it)", minimum=0)  # fmt: skip
    bootstrap: int = opt(16, "replicates of the parametric bootstrap behind the intervals (0: chunk-robust only)",
                         minimum=0)  # fmt: skip
    seed: int = seed_opt(0, "seed of the bootstrap's noise")
    start_states: str = opt(
        "fitted", "fitted: the chunks' start states are as uncertain as the logs' noise says, and what a change of "
        "them within it explains is projected out; recorded: they are exact (a simulator's run log)",
        choices=("fitted", "recorded"))  # fmt: skip
    start_window: int = opt(
        1,
        "samples the chunk start positions are smoothed over (Savitzky-Golay, order 2; 1: as recorded)",
        minimum=1,
    )
    max_iter: int = opt(30, "least-squares iteration limit", minimum=1)
    workers: int | None = opt(None, "worker processes (default: all cores)", minimum=1)
    out: str = out_opt("runs/sysid")


#: the motions ``superball sysid-plan`` compares by default: the gaits, open-loop flops, and sine waves on every
#: motor from slow to fast
PLAN_CANDIDATES = ("stepwise", "rolling", "roll", "sines:amplitude=0.05,frequency=0.5",
                   "sines:amplitude=0.08,frequency=1.5", "sines:amplitude=0.1,frequency=3")  # fmt: skip


@dataclass(frozen=True)
class SysidPlanConfig(QuietOption):
    """``superball sysid-plan``."""

    robot: str = opt("superball-v1", "the model the logs will be fitted to: a built-in robot name or a robot YAML file")
    params: str = opt(SYSID_PARAMS,
                      "the parameters to determine, as for superball sysid --params")  # fmt: skip
    candidates: str = opt(";".join(PLAN_CANDIDATES), "the motions to compare: controller specs (as for superball "
                          "sim), separated by ';'")  # fmt: skip
    duration: float = opt(20.0, "length of each planned log [s]", above=0, maximum=3600)
    terrain: str = opt("flat", "terrain spec the logs will be recorded on (as for superball sim)")
    chunk: float = opt(1.0, "length of each shooting interval of the fit [s]", above=0, maximum=60)
    position_noise: float = opt(0.005, "1-sigma node-position noise of the logs [m]", above=0)
    velocity_noise: float = opt(0.01, "1-sigma node-velocity noise of the logs [m/s]", minimum=0)
    seed: int = seed_opt(0, "seed of the start pose and of the simulated noise")
    workers: int | None = opt(None, "worker processes (default: all cores)", minimum=1)
    out: str = out_opt("runs/sysid-plan")


@dataclass(frozen=True)
class EstimateConfig(FilterSettings, QuietOption):
    """``superball estimate``: the log, its calibration, the filter's settings (:class:`FilterSettings`) and the
    §5.3.3 configuration they are run in."""

    log: str = opt(None, "sensor log (.mcap)", positional=True)
    calibration: str | None = opt(
        None, "calibration file from `superball calibrate`, or 'truth' for a simulated log's true values"
    )
    robot: str | None = opt(None, "robot (default: the one named in the log)")
    setting: str = opt(
        "full",
        "full; no_imu (ranges only); constant_offsets (every offset = their median); four_anchors (anchors 0, 2, 4, "
        "6 only); applied on top of the options below",
        choices=TRACKER_SETTINGS,
    )
    out: str | None = opt(None, "run folder (default: runs/estimate/LOGNAME)", metavar="DIR")


@dataclass(frozen=True)
class EstimationStudyConfig(QuietOption):
    """``superball estimation-study``."""

    out: str = out_opt("runs/estimation")
    seed: int = seed_opt(0, "seed of the three recordings")
    calibration_duration: float = opt(
        200.0, "calibration recording [s] (default: 200 = 400 samples)", above=0, maximum=1e6
    )
    local_duration: float = opt(
        30.0, "local-tracking run [s]; the accuracy counts after the first 5 s", above=5, maximum=1e6
    )
    global_duration: float = opt(
        30.0, "global-tracking run [s]; the accuracy counts after the first 5 s", above=5, maximum=1e6
    )


@dataclass(frozen=True)
class MdgpsTrainConfig(TrainConfig, QuietOption):
    """``superball mdgps train``: :class:`~superball.learning.settings.TrainConfig` and where the run goes."""

    out: str = out_opt("runs/mdgps")
    resume: bool = opt(
        False,
        "continue the run in --out from its last iteration (a rerun into a folder that holds a "
        "run does so anyway; other settings are refused)",
    )


@dataclass(frozen=True)
class MdgpsEvalConfig(Checked):
    """``superball mdgps eval``."""

    policy: str = opt(None, "policy.npz from superball mdgps train", positional=True)
    robot: str = robot_opt()
    duration: float = opt(60.0, "trial length [s]", above=0, maximum=1e6)
    trials: int = opt(5, "trials, starting on the ring faces in turn", minimum=1)
    terrain: str = opt("flat", "terrain spec")
    gravity: float = opt(1.0, "gravity as a multiple of 9.81 m/s^2", flag="--gravity-scale", minimum=0)
    noise: float = opt(
        0.1,
        "input noise: std as a share of each observation's range (2 g for limited); 0.1 is Table 6.1's normal condition (the thesis's training conditions)",
        minimum=0,
    )
    open_loop: bool = opt(False, "replay the policy's actions of each trial open loop")
    seed: int = seed_opt()
    safety: str | None = safety_opt("run the policy behind the safety layer")
    out: str | None = opt(
        None,
        "run folder: writes DIR/eval.json and the Fig. 6.11 plot (default: none; the plot goes next to the policy)",
        metavar="DIR",
    )
    figure: str | None = opt(
        None,
        "Fig. 6.11 (motor commands against accelerometer readings, 20 s) here (default: POLICY_signals.png next to the policy)",
    )


@dataclass(frozen=True)
class Perturbation:
    """What the "real" robot does differently (defaults: our guess at SUPERball v1 against the model).

    Attributes:
        friction: sliding friction coefficient between the end caps and the ground (model 1.0).
        rolling_friction: rolling friction of the end caps [m] (model 0.04).
        mass_scale: multiple of every rod and payload mass (model 1).
        motor_speed: multiple of the motors' no-load cable speed (model 1).
        lag: command latency over WiFi/ROS [s], rounded to whole 0.1 s control periods.
        packet_loss: probability that a sensor reading or a motor command of one 10 Hz period is lost.
        sensor_noise: extra input noise, share of each observation's range.
    """

    friction: float = 0.7
    rolling_friction: float = 0.06
    mass_scale: float = 1.1
    motor_speed: float = 0.8
    lag: float = 0.1
    packet_loss: float = 0.1
    sensor_noise: float = 0.05

    def __post_init__(self):
        for f in fields(self):
            v = getattr(self, f.name)
            if not (isinstance(v, (int, float)) and math.isfinite(v)):
                raise UserError(f"perturbation {f.name} = {v!r}: must be a finite number")
        for name in ("friction", "mass_scale", "motor_speed"):
            if getattr(self, name) <= 0:
                raise UserError(f"perturbation {name} = {getattr(self, name)}: must be > 0")
        for name in ("packet_loss", "sensor_noise"):
            if not 0 <= getattr(self, name) < 1:
                raise UserError(f"perturbation {name} = {getattr(self, name)}: must be in [0, 1)")
        if self.rolling_friction < 0 or self.lag < 0:
            raise UserError(
                f"perturbation rolling_friction = {self.rolling_friction} m, lag = {self.lag} s: must be >= 0"
            )


_PERTURBED = Perturbation()


@dataclass(frozen=True)
class MdgpsRealityGapConfig(QuietOption):
    """``superball mdgps reality-gap``."""

    policy: str = opt(None, "policy.npz from superball mdgps train", positional=True)
    trials: int = opt(3, "trials per controller, from the ring faces in turn", minimum=1)
    duration: float = opt(100.0, "trial length [s] (as on the hardware)", above=0, maximum=1e6)
    controllers: str = opt(
        "policy,open_loop,stepwise,policy_nominal",
        "comma-separated, from policy, open_loop, stepwise, policy_nominal (default: all)",
    )
    friction: float = opt(
        _PERTURBED.friction, "sliding friction coefficient, end caps on the ground (model 1.0)", minimum=0
    )
    rolling_friction: float = opt(
        _PERTURBED.rolling_friction, "rolling friction of the end caps [m] (model 0.04)", minimum=0
    )
    mass_scale: float = opt(_PERTURBED.mass_scale, "multiple of the robot's mass (model 1)", above=0)
    motor_speed: float = opt(_PERTURBED.motor_speed, "multiple of the motors' cable speed (model 1)", above=0)
    lag: float = opt(_PERTURBED.lag, "command latency [s], whole 0.1 s periods (model 0)", minimum=0)
    packet_loss: float = opt(
        _PERTURBED.packet_loss,
        "probability a 10 Hz sensor reading or motor command is lost (model 0)",
        minimum=0,
        below=1,
    )
    sensor_noise: float = opt(
        _PERTURBED.sensor_noise, "extra input noise, share of the observation range (model 0)", minimum=0
    )
    safety: str | None = safety_opt("run the policy behind this safety database")
    identify: str | None = opt(
        None,
        "first identify the perturbed robot: fit these superball sysid parameters (e.g. "
        "friction,rolling_friction,mass,motor_speed) to runs of the policy on it (seeds from 10000, through the "
        "same link); the policy then also runs on the nominal and on the identified model, and the summary gives "
        "each one's gap to the perturbed robot (default: none)",
        metavar="PARAMS",
    )
    identify_logs: int = opt(2, "runs of the policy on the perturbed robot that --identify fits", minimum=1)
    identify_duration: float = opt(30.0, "length of each run that --identify fits [s]", above=0, maximum=1e4)
    workers: int | None = opt(None, "local worker processes (default: all cores)", minimum=1)
    out: str = out_opt("runs/reality-gap")

    seed: int = opt(0, "seed of the first trial; trial k uses seed + k", minimum=0)


@dataclass(frozen=True)
class RlTrainConfig(RLSettings, QuietOption):
    """``superball rl train``: :class:`~superball.learning.settings.RLSettings` and where the run goes."""

    out: str = opt(
        "runs/rl",
        "run folder; an existing run of the same settings resumes, --steps may be raised to extend it",
        metavar="DIR",
    )


@dataclass(frozen=True)
class RlDistillConfig(DistillSettings, QuietOption):
    """``superball rl distill``: :class:`~superball.learning.settings.DistillSettings` and where the run goes."""

    out: str = opt(
        "runs/distill",
        "run folder; an existing run of the same settings resumes, --iterations may be raised to extend it",
        metavar="DIR",
    )


@dataclass(frozen=True)
class RlEvalConfig(Checked):
    """``superball rl eval``."""

    policy: str = opt(
        None,
        "policy.zip from superball rl train, or packaged:ppo-full-v1 (shipped with superball)",
        positional=True,
    )
    robot: str = robot_opt()
    duration: float = opt(60.0, "trial length [s]", above=0, maximum=1e6)
    trials: int = opt(6, "trials, starting on the ring faces in turn", minimum=1)
    terrain: str = opt("flat", "terrain spec")
    noise: float = opt(
        0.1,
        "input noise: std as a share of each observation's range; 0.1 is Table 6.1's normal condition",
        minimum=0,
        below=1,
    )
    seed: int = seed_opt()
    safety: str | None = safety_opt("run the policy behind the safety layer")
    dynamic_filter: float | None = dynamic_filter_opt()
    starts: str = opt(
        "ring",
        "ring: Table 6.1's starts, the ring faces in turn; held-out: random faces and headings "
        "from 30 fixed reset seeds that no training run uses (at most 30 trials)",
        choices=EVAL_STARTS,
    )
    video: bool = opt(False, "also render the first trial as DIR/video.mp4 offscreen (needs EGL or OSMesa)")
    out: str | None = opt(None, "write DIR/eval.json (and DIR/video.mp4) (default: next to the policy)", metavar="DIR")


@dataclass(frozen=True)
class ReproduceConfig(QuietOption):
    """``superball reproduce``."""

    budget: str = opt("quick", "smoke: seconds per item (what the tests run); quick: every item in about 15 min on 2 "
                      "cores, sizes reduced where the report says; full: the thesis's sizes (hours)",
                      choices=REPRODUCE_BUDGETS)  # fmt: skip
    only: str | None = opt(None, "comma-separated items, e.g. fig3.7,table6.1 (default: all; the list: "
                           + ", ".join(REPRODUCE_ITEMS) + ")")  # fmt: skip
    workers: int = opt(2, "worker processes in all: items run side by side, each study given its share", minimum=1)
    ray: str | None = opt(None, "run each study on a Ray cluster, one item at a time: 'auto', 'local' or an address "
                          "(needs superball[cluster]) (default: local processes)", metavar="ADDRESS")  # fmt: skip
    browser_check: bool = opt(False, "open report.html in headless Chromium: check that every figure loaded and "
                              "nothing overflows the window, save report.png (needs Debian's chromium)")  # fmt: skip
    out: str = out_opt("runs/reproduce")


@dataclass(frozen=True)
class RuntimeUpConfig(QuietOption):
    """``superball runtime up``."""

    plant: str = opt("sim", "sim: this machine simulates the robot and runs its 12 end-cap nodes; none: the end caps "
                     "are elsewhere (a robot's, or another machine's, joining by --listen)", choices=("sim", "none"))  # fmt: skip
    controller: str = opt("stepwise", "controller spec, as for superball sim (stepwise, rolling, roll, gait:FILE, "
                          "policy:FILE, ...)")  # fmt: skip
    safety: str | None = safety_opt("the controller node sends only commands the layer passes")
    state: str = opt("sensors", "what the controller reads: sensors (the end caps' IMUs and encoders, as on a robot), "
                     "estimate (also the estimator's node positions) or truth (also the simulated plant's positions "
                     "and tensions)", choices=("sensors", "estimate", "truth"))  # fmt: skip
    robot: str = robot_opt()
    terrain: str = opt("flat", "terrain spec of the simulated plant (as for superball sim)")
    face: int | None = opt(None, "the plant's starting face (default: the robot's)", minimum=0)
    duration: float = opt(60.0, "run length [s] of wall-clock time", above=0, maximum=86400)
    packet_loss: float = opt(0.0, "probability that a message between an end cap and the laptop is lost, each "
                             "independently", minimum=0, below=1)  # fmt: skip
    latency: float = opt(0.0, "delay added to every message between an end cap and the laptop [s]", minimum=0,
                         maximum=10)  # fmt: skip
    jitter: float = opt(0.0, "standard deviation of a further half-normal delay of those messages [s]", minimum=0,
                        maximum=10)  # fmt: skip
    link: tuple[str, ...] = opt((), "one end cap's own radio link, in place of the three options above: "
                                "CAP:loss=P,latency=S,jitter=S (fields left out take those options' values), e.g. "
                                "n3:loss=0.5; repeatable", metavar="CAP:FIELD=VALUE,...")  # fmt: skip
    clock_offset: float = opt(0.0, "each node's clock is off by a uniform draw in +-this [s] (its stamps carry it)",
                              minimum=0, maximum=3600)  # fmt: skip
    watchdog: float = opt(0.5, "silence of the controller or the supervisor after which every end cap holds its "
                          "motors [s]", above=0, maximum=60)  # fmt: skip
    tension_limit: float | None = opt(None, "tension above which an end cap refuses to reel in [N] (default: the "
                                      "motor's stall tension)", above=0)  # fmt: skip
    faults: str | None = opt(None, "scheduled faults, comma-separated: kill:NODE@S, restart:NODE@S (NODE: controller, "
                      "recorder or an end cap), estop@S, release@S; S = run time [s]")  # fmt: skip
    imu_noise: float = opt(0.0, "IMU noise of the simulated plant, a multiple of superball record's model (0: "
                           "exact readings)", minimum=0, maximum=100)  # fmt: skip
    seed: int = seed_opt(0, "seed of the plant's start, its sensor noise, the link models and the clock offsets")
    estimator: str = opt("truth", "the estimator node's calibration: truth (the simulated plant's anchors and antenna "
                         "offsets), a calibration file from superball calibrate, or none (no estimator node)")  # fmt: skip
    live: int | None = opt(None, "stream the plant's scene and tensions live to Foxglove on ws://127.0.0.1:PORT (0: a "
                           "free port; needs superball[live])", metavar="PORT", minimum=0, maximum=65535)  # fmt: skip
    listen: str | None = opt(None, "Zenoh endpoint of this run's router (default: a free port on 127.0.0.1); "
                             "e.g. tcp/0.0.0.0:7447 lets a second machine's nodes join", metavar="ENDPOINT")  # fmt: skip
    connect: tuple[str, ...] = opt((), "another router to join (a second machine's --listen); repeatable",
                                   metavar="ENDPOINT")  # fmt: skip
    out: str = out_opt("runs/runtime")
