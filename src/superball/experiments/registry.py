"""The registry of commands and studies: what the command line offers and what the smoke test runs.

Each :class:`Entry` names its command, its config class (:mod:`superball.experiments.configs`), the
function that runs it (``module:function``, imported only when it runs), the thesis figure or table it
reproduces, and a smoke-size command line whose results ``tests/test_golden.py`` compares with the
numbers recorded before the code was restructured. Importing this module is cheap.
"""

from __future__ import annotations

from dataclasses import dataclass

from superball.experiments import configs

SI = "All quantities are SI (m, kg, s, N; angles in degrees on the command line). Same seed, same result."
LANDING = ("All quantities are SI (m, kg, s, N); accelerations in G = 9.81 m/s^2. The G load is the payload's "
           "specific force |a - g| (what an accelerometer in it reads), SAE J211 CFC-filtered.")  # fmt: skip
LOCOMOTION = "All quantities are SI (m, s, N). Same seed, same result; studies resume from their run folder."
SAFETY = ("Motor position = cable reeled in from nominal [m]; tensions in N. The check is the static equilibrium "
          "of the spring-net, free-floating and (a database built with --statics ground, the default) resting "
          "under gravity on flat, frictionless ground on every face the robot can stand on; a database records "
          "its check, and the layer uses that one.")  # fmt: skip
ESTIMATION = ("All quantities are SI (m, s, rad; magnetometer in uT). Sensor logs are MCAP (schema "
              "superball.sensors/1, see superball.io.sensor_log). Same seed, same result.")  # fmt: skip
SYSID = ("Parameters in their units (multiples are 1 at the model's value); positions in m. A parameter the logs "
         "cannot determine is held at the model's value and named, with the motion that would show it.")  # fmt: skip
MDGPS = ("Actions are motor rest-length targets [m] at 10 Hz; distances in m, speeds in m/min. "
         "Same seed, same result.")  # fmt: skip
RL = ("Actions in [-1, 1] per motor, mapped onto its rest-length range, at 10 Hz; rewards and distances in m. "
      "Needs superball[rl]. Same seed, same result on one machine.")  # fmt: skip

RUNTIME = ("Messages are ROS 2 types in CDR on rmw_zenoh's key layout; motor positions = cable reeled in from nominal "
           "[m]; times in s of wall clock. Loopback endpoints unless --listen/--connect say otherwise; multicast "
           "scouting off. Needs superball[runtime].")  # fmt: skip

REPRODUCE = ("Each item runs its registry commands (listed in the report, with the command that reruns the item alone); "
             "verdicts compare ours with the thesis's numbers within the tolerance stated per row. Rerun the same "
             "command to resume.")  # fmt: skip

#: command groups (``superball GROUP COMMAND``) and their help
GROUPS = {
    "landing": ("landing studies: E-L cross-validation, drop tests, rod sweep, orientation map (thesis ch. 3)",
                LANDING),
    "faces": ("k-NN face detection from IMU data (§6.2)", LOCOMOTION),
    "safety": ("safe-action database and nearest-safe-action lookup (§6.3.3)", SAFETY),
    "mdgps": ("Mirror Descent Guided Policy Search (§6.3.3): train, evaluate, reality gap", MDGPS),
    "runtime": ("the robot runtime: end-cap, plant, controller and recorder nodes over Zenoh", RUNTIME),
    "rl": ("reinforcement-learning baselines (Stable-Baselines3 PPO, SAC) on superball/Roll-v1", RL),
}  # fmt: skip


@dataclass(frozen=True)
class Entry:
    """One command.

    Attributes:
        command: the words after ``superball`` (e.g. ``("landing", "drop")``).
        config: its config class (:mod:`superball.experiments.configs`), whose fields are its options.
        run: ``"module:function"`` that runs it with the config; returns the exit code.
        help: one line for ``--help``.
        epilog: the note under its ``--help``.
        thesis: the thesis figure, table or section it reproduces ("" when none).
        smoke: options of a smoke-size run (``--out`` is added), or None when it is not a study.
        results: files of the run folder whose numbers the smoke test compares.
        slow: the smoke run is marked ``slow`` (``make test-slow``).
    """

    command: tuple[str, ...]
    config: type
    run: str
    help: str
    epilog: str = SI
    thesis: str = ""
    smoke: tuple[str, ...] | None = None
    results: tuple[str, ...] = ("summary.json",)
    slow: bool = False

    @property
    def name(self) -> str:
        return "-".join(self.command)


_CMD = "superball.experiments.commands"
_LAND = "superball.experiments.landing"
_LOCO = "superball.experiments.locomotion"
_SAFE = "superball.experiments.safety"
_EST = "superball.experiments.estimation"
_MDGPS = "superball.experiments.mdgps"
_RL = "superball.experiments.rl"

ENTRIES: tuple[Entry, ...] = (
    Entry(("robots",), configs.RobotsConfig, f"{_CMD}:robots", "table of built-in robots with key parameters"),
    Entry(("export-mjcf",), configs.ExportMjcfConfig, f"{_CMD}:export_mjcf",
          "write the MuJoCo MJCF model of a robot on a terrain",
          smoke=("--terrain", "rocky:extent=5"), results=("model.xml",)),
    Entry(("sim",), configs.SimConfig, f"{_CMD}:sim", "simulate a controller and write a run folder",
          thesis="§6.1.1", smoke=("--duration", "4", "--seed", "1", "--quiet")),
    Entry(("view",), configs.ViewConfig, f"{_CMD}:view", "open the interactive MuJoCo viewer (needs a display)"),
    Entry(("landing", "xval"), configs.LandingXvalConfig, f"{_LAND}:cmd_xval",
          "MuJoCo vs Euler-Lagrange payload trajectories at impact (Figs 3.4-3.6)", LANDING, "Figs 3.4-3.6", (),
          slow=True),
    Entry(("landing", "drop"), configs.LandingDropConfig, f"{_LAND}:cmd_drop",
          "one drop test: G load, cable forces, payload collisions (§3.4)", LANDING, "§3.4", ()),
    Entry(("landing", "rods"), configs.LandingRodsConfig, f"{_LAND}:cmd_rods",
          "peak G and cable force vs rod length (Fig. 3.7)", LANDING, "Fig. 3.7",
          ("--lengths", "1.5,2.5", "--quiet")),
    Entry(("landing", "orientations"), configs.LandingOrientationsConfig, f"{_LAND}:cmd_orientations",
          "landing-orientation map over SO(3) (Fig. 3.8); resumable", LANDING, "Fig. 3.8",
          ("--count", "4", "--rod-length", "1.5", "--workers", "2", "--quiet")),
    Entry(("faces", "train"), configs.FacesTrainConfig, f"{_LOCO}:cmd_faces_train",
          "train on simulated data for every face; report held-out accuracy", LOCOMOTION, "§6.2",
          ("--samples", "3", "--quiet")),
    Entry(("faces", "eval"), configs.FacesEvalConfig, f"{_LOCO}:cmd_faces_eval",
          "accuracy of a trained model on flat or rocky ground", LOCOMOTION, "§6.2"),
    Entry(("stepwise",), configs.StepwiseConfig, f"{_LOCO}:cmd_stepwise",
          "the stepwise detect-move/relax controller on flat ground (§6.2)", LOCOMOTION, "Fig. 6.5",
          ("--duration", "8", "--quiet"), slow=True),
    Entry(("rolling",), configs.RollingConfig, f"{_LOCO}:cmd_rolling",
          "face-triggered rolling: ring-face configurations switched on landing, no relax; CMA-ES search for "
          "speed under the robot's static safe limit (v1: 250 N)", LOCOMOTION, "", ("--duration", "6", "--detect", "state", "--quiet")),
    Entry(("steer",), configs.SteerConfig, f"{_LOCO}:cmd_steer",
          "left / straight / right rolls by squeezing a flank face (§6.1.2)", LOCOMOTION, "Fig. 6.4",
          ("--duration", "8", "--quiet"), slow=True),
    Entry(("crater",), configs.CraterStudyConfig, f"{_LOCO}:cmd_crater",
          "crater escape: two-stage Monte Carlo, half actuators, CMA-ES (§6.3.1); resumable", LOCOMOTION, "§6.3.1",
          ("--gen0", "4", "--perturbations", "1", "--compare", "2", "--cma-popsize", "0", "--duration", "4",
           "--workers", "2", "--quiet"), slow=True),
    Entry(("coevolve",), configs.CoevolveConfig, f"{_LOCO}:cmd_coevolve",
          "cooperative co-evolution of periodic step gaits (§6.3.2, Alg. 1); resumable", LOCOMOTION, "Fig. 6.10",
          ("--generations", "1", "--population", "2", "--replace", "1", "--evaluations", "2", "--duration", "4",
           "--workers", "2", "--quiet"), slow=True),
    Entry(("table61",), configs.Table61Config, f"{_LOCO}:cmd_table61",
          "Table 6.1: distance per 60 s trial across terrains, gravities, failures; resumable", LOCOMOTION,
          "Table 6.1", ("--conditions", "normal,rocky", "--controllers", "stepwise", "--trials", "1", "--duration",
                        "5", "--workers", "2", "--quiet"), ("table61.json",), slow=True),
    Entry(("safety", "build"), configs.SafetyBuildConfig, f"{_SAFE}:cmd_build",
          "build a safe-action database in parallel (resumable)", SAFETY, "§6.3.3",
          ("--rays", "200", "--chunk", "100", "--workers", "2", "--quiet"), ("database.json",)),
    Entry(("safety", "query"), configs.SafetyQueryConfig, f"{_SAFE}:cmd_query",
          "check one command and print its nearest safe action", SAFETY),
    Entry(("safety", "bench"), configs.SafetyBenchConfig, f"{_SAFE}:cmd_bench",
          "lookup time and recall against exact L1 search", SAFETY),
    Entry(("safety", "queries"), configs.SafetyQueriesConfig, f"{_SAFE}:cmd_queries",
          "record the commands of learned policies that fail the exact check (the lookups the safety layer makes "
          "in use), for safety bench --policy-queries", SAFETY),
    Entry(("record",), configs.RecordingConfig, f"{_EST}:cmd_record",
          "simulate a run and record all sensors to an MCAP sensor log (§5.1)", ESTIMATION, "§5.1",
          ("--duration", "4", "--quiet"), ("global.mcap",)),
    Entry(("calibrate",), configs.CalibrateConfig, f"{_EST}:cmd_calibrate",
          "self-calibrate anchors and offsets from a sensor log (§5.1.3)", ESTIMATION, "§5.1.3"),
    Entry(("import-ros2",), configs.ImportRos2Config, "superball.experiments.ros2_import:cmd_import_ros2",
          "convert a ROS 2 MCAP bag (Imu, JointState, UWB ranges) to a sensor log", ESTIMATION),
    Entry(("sysid",), configs.SysidConfig, "superball.experiments.sysid:cmd_sysid",
          "fit the model's parameters to a robot's logs, with identifiability and intervals", SYSID),
    Entry(("sysid-plan",), configs.SysidPlanConfig, "superball.experiments.sysid:cmd_sysid_plan",
          "plan the logs to record: which motion determines which parameters, before the robot moves", SYSID),
    Entry(("reproduce",), configs.ReproduceConfig, "superball.experiments.reproduce:cmd_reproduce",
          "run every thesis figure and table and write a report (report.html, report.md); resumable", REPRODUCE),
    Entry(("runtime", "up"), configs.RuntimeUpConfig, "superball.experiments.runtime:cmd_runtime_up",
          "start the end-cap, plant, controller and recorder nodes, run, stop them all; a run folder with the log",
          RUNTIME, "ch. 4, App. A.3"),
    Entry(("estimate",), configs.EstimateConfig, f"{_EST}:cmd_estimate",
          "UKF state estimation of a sensor log (§5.2); estimates back as MCAP", ESTIMATION, "§5.2"),
    Entry(("estimation-study",), configs.EstimationStudyConfig, f"{_EST}:cmd_study",
          "the §5.3 evaluation: calibration, local and global tracking, 4 settings", ESTIMATION, "Figs 5.4-5.7",
          ("--calibration-duration", "40", "--local-duration", "8", "--global-duration", "8", "--quiet"),
          slow=True),
    Entry(("mdgps", "train"), configs.MdgpsTrainConfig, f"{_MDGPS}:cmd_train",
          "train local policies and the global MLP policy (checkpointed)", MDGPS, "§6.3.3, Alg. 2",
          ("--conditions", "2", "--steps", "5", "--samples", "3", "--iterations", "1", "--epochs", "3", "--quiet"),
          ("state.json",), slow=True),
    Entry(("mdgps", "eval"), configs.MdgpsEvalConfig, f"{_MDGPS}:cmd_eval",
          "distance of a learned policy per trial (Table 6.1 protocol)", MDGPS, "Table 6.1, Fig. 6.11"),
    Entry(("mdgps", "reality-gap"), configs.MdgpsRealityGapConfig, f"{_MDGPS}:cmd_gap",
          "a policy and its open-loop mean on a perturbed robot (friction, mass, motor lag, packet loss, sensor "
          "noise), 100 s trials; resumable", MDGPS, "§6.3.3"),
    Entry(("rl", "train"), configs.RlTrainConfig, f"{_RL}:cmd_train",
          "train PPO or SAC on the batched environment (checkpointed, resumable; learning curve, policy)", RL,
          "Table 6.1 (RL baseline)"),
    Entry(("rl", "distill"), configs.RlDistillConfig, f"{_RL}:cmd_distill",
          "teacher-student distillation (DAgger): a policy that reads other sensors, e.g. the accelerometers alone, "
          "learns from an rl train policy (checkpointed, resumable; curve, policy)", RL, "§6.3.3 (MDGPS's structure)"),
    Entry(("rl", "eval"), configs.RlEvalConfig, f"{_RL}:cmd_eval",
          "distance of an RL policy per trial (Table 6.1 protocol)", RL, "Table 6.1"),
)  # fmt: skip

#: the studies: entries with a smoke run
STUDIES = tuple(e for e in ENTRIES if e.smoke is not None)
