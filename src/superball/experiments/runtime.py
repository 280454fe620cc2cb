"""``superball runtime up``: every node of the robot runtime on this machine (or the laptop's, with ``--plant
none``), a run of ``--duration`` s with the link faults and the fault schedule asked for, and a run folder:
``summary.json`` (distance, per-topic message counts, losses and their accounting, latencies, watchdog and e-stop
events, CPU), ``runtime.mcap`` (every ROS 2 message the laptop received, with schemas: Foxglove and ROS 2 tools open
it), ``runtime.png``, ``nodes/*.json`` (each node's statistics) and ``logs/``. With the simulated plant also
``sensors.yaml`` (the ``superball import-ros2`` setup of ``runtime.mcap``: the plant's anchors, ranging and IMU rate,
the runtime's topic names) and ``calibration-truth.json`` (the plant's true UWB hardware as a calibration file).
"""

from __future__ import annotations

import json
import sys
from pathlib import Path

import numpy as np
import yaml
from mcap.reader import make_reader

from superball.control.registry import make_controller
from superball.control.safety import safe_wrapper
from superball.errors import UserError
from superball.estimation.faces import default_classifier_cached
from superball.estimation.logs import CAL_SCHEMA, save_calibration
from superball.estimation.tracker import truth_at
from superball.experiments.configs import RuntimeUpConfig
from superball.io.figures import pyplot
from superball.io.runfolder import atomic_write, begin, meta, write_json
from superball.model import get_robot
from superball.runtime import messages as m
from superball.runtime.bus import LinkModel
from superball.runtime.nodes import LINK_DROPS, end_cap_motors
from superball.runtime.plant import uwb_network
from superball.runtime.spec import Fault, RuntimeSpec
from superball.runtime.supervisor import Supervisor

FAULT_KINDS = ("kill", "restart", "estop", "release")


def parse_faults(text: str, nodes: list[str], duration: float) -> tuple[Fault, ...]:
    """``kill:NODE@S,restart:NODE@S,estop@S,release@S`` -> faults; UserError naming the bad item."""
    out = []
    for item in filter(None, (p.strip() for p in text.split(","))):
        head, at_s, at = item.partition("@")
        kind, _, node = head.partition(":")
        if not at_s or kind not in FAULT_KINDS:
            raise UserError(f"--faults {item!r}: write kill:NODE@S, restart:NODE@S, estop@S or release@S")
        try:
            t = float(at)
        except ValueError:
            raise UserError(f"--faults {item!r}: {at!r} is not a time in seconds") from None
        if not (0 <= t <= duration):
            raise UserError(f"--faults {item!r}: time {t:g} s outside the run (0 .. {duration:g} s)")
        if kind in ("kill", "restart") and node not in nodes:
            raise UserError(f"--faults {item!r}: node {node!r}; allowed {', '.join(nodes)}")
        if kind in ("estop", "release") and node:
            raise UserError(f"--faults {item!r}: {kind} takes no node (it reaches every end cap)")
        out.append(Fault(kind, t, node))
    return tuple(out)


LINK_FIELDS = {"loss": "packet loss (0 <= P < 1)", "latency": "latency [s]", "jitter": "jitter [s]"}


def parse_links(items: tuple[str, ...], caps: list[str], default: LinkModel) -> dict[str, LinkModel]:
    """``--link CAP:loss=P,latency=S,jitter=S`` (repeatable) -> end cap -> its link model; fields left out take
    ``default``'s."""
    out: dict[str, LinkModel] = {}
    for item in items:
        cap, _, body = item.partition(":")
        if cap not in caps:
            raise UserError(f"--link {item!r}: {cap!r} is not an end cap; allowed {', '.join(caps)}")
        if cap in out:
            raise UserError(f"--link {item!r}: end cap {cap} is given twice")
        values = {"loss": default.loss, "latency": default.latency, "jitter": default.jitter}
        for field in filter(None, body.split(",")):
            key, eq, text = field.partition("=")
            if key not in LINK_FIELDS or not eq:
                raise UserError(f"--link {item!r}: field {field!r}; write CAP:" + ",".join(f"{k}=..." for k in
                                LINK_FIELDS) + f" ({', '.join(f'{k}: {v}' for k, v in LINK_FIELDS.items())})")  # fmt: skip
            try:
                values[key] = float(text)
            except ValueError:
                raise UserError(f"--link {item!r}: {key} = {text!r} is not a number") from None
        if not body:
            raise UserError(f"--link {item!r}: give at least one of {', '.join(LINK_FIELDS)}, e.g. {cap}:loss=0.5")
        try:
            out[cap] = LinkModel(**values)
        except UserError as e:
            raise UserError(f"--link {item!r}: {e}") from None
    return out


def spec_of(args: RuntimeUpConfig) -> RuntimeSpec:
    robot = get_robot(args.robot)
    if not robot.motors:
        raise UserError(f"--robot {args.robot}: {robot.name} has no motors to drive")
    nodes = ["controller", "recorder", "estimator", *robot.node_names]
    if args.state == "estimate" and args.estimator == "none":
        raise UserError("--state estimate needs the estimator node: give --estimator truth or a calibration file")
    if args.estimator not in ("truth", "none") and not Path(args.estimator).is_file():
        raise UserError(f"--estimator {args.estimator}: no such calibration file (or give truth or none)")
    radio = LinkModel(args.packet_loss, args.latency, args.jitter)
    rng = np.random.default_rng(args.seed)
    offsets = {n: float(rng.uniform(-args.clock_offset, args.clock_offset)) if args.clock_offset else 0.0
               for n in [*nodes, "plant", "supervisor"]}  # fmt: skip
    return RuntimeSpec(robot=args.robot, controller=args.controller, safety=args.safety, duration=args.duration,
                       connect=[],
                       out=str(Path(args.out).resolve()), state=args.state, terrain=args.terrain, face=args.face,
                       seed=args.seed, imu_noise=args.imu_noise,
                       radio=radio, links=parse_links(args.link, list(robot.node_names), radio), clock_offsets=offsets,
                       watchdog=args.watchdog, tension_limit=args.tension_limit,
                       faults=parse_faults(args.faults or "", nodes, args.duration), live=args.live,
                       estimator=None if args.estimator == "none" else args.estimator)  # fmt: skip


def read_log(path: Path) -> dict:
    """Per topic: messages, publishers, duplicated sequence numbers, and sequence numbers missing between a
    publisher's first and last that the recorder's link drops (the log's :data:`LINK_DROPS`) do not explain."""
    seqs: dict[tuple[str, str], list[int]] = {}
    drops: dict[tuple[str, str], set[int]] = {}
    with open(path, "rb") as fh:
        reader = make_reader(fh)
        for _, channel, message in reader.iter_messages():
            seqs.setdefault((channel.topic, channel.metadata.get("publisher_gid", "")), []).append(message.sequence)
        for record in reader.iter_metadata():
            if record.name == LINK_DROPS:
                for key, text in record.metadata.items():
                    topic, _, gid = key.rpartition(" ")
                    drops[(topic, gid)] = {int(v) for v in text.split()}
    topics: dict[str, dict] = {}
    for topic, gid in set(seqs) | set(drops):
        a, lost = np.array(seqs.get((topic, gid), []), int), drops.get((topic, gid), set())
        if not len(a) and not lost:
            continue
        seen = set(a.tolist()) | lost
        t = topics.setdefault(topic, {"messages": 0, "publishers": 0, "duplicates": 0, "dropped": 0,
                                      "unexplained_missing": 0})  # fmt: skip
        t["messages"] += len(a)
        t["publishers"] += int(len(a) > 0)
        t["duplicates"] += int(len(a) - len(np.unique(a))) + len(lost & set(a.tolist()))
        t["dropped"] += len(lost)
        t["unexplained_missing"] += max(seen) - min(seen) + 1 - len(seen)
    return topics


def estimate_error(path: Path, run_start: float | None, settle: float = 5.0, clock_offset: float = 0.0) -> dict | None:
    """The estimator's node-position error against the plant's truth in the log: each estimate at the time it is of
    (its stamp, less the estimator's ``clock_offset`` [s]) against the truth interpolated to that time (the truth
    at its source timestamps), RMS over the nodes [m]; median and 95th percentile after ``settle`` s of the run."""
    truth_t, truth_p, est_t, est_p = [], [], [], []
    with open(path, "rb") as fh:
        for _, channel, message in make_reader(fh).iter_messages(topics=[m.TRUTH.name, m.ESTIMATE.name]):
            msg = m.decode(message.data, m.NET_STATE_TYPE)
            if channel.topic == m.TRUTH.name:
                truth_t.append(message.publish_time * 1e-9)
                truth_p.append(np.asarray(msg.position).reshape(-1, 3))
            else:
                est_t.append(m.stamp_of(msg) - clock_offset)
                est_p.append(np.asarray(msg.position).reshape(-1, 3))
    if not truth_t or not est_t:
        return None
    order = np.argsort(truth_t)
    tt, tp, et = np.asarray(truth_t)[order], np.asarray(truth_p)[order], np.asarray(est_t)
    inside = (et >= tt[0]) & (et <= tt[-1])
    true = truth_at(tt, tp, et[inside])
    errs = np.sqrt(np.mean(np.sum((np.asarray(est_p)[inside] - true) ** 2, axis=-1), axis=-1))
    e = errs[et[inside] - (run_start or 0.0) >= settle]
    return {"estimates": len(est_t), "settle_s": settle,
            "rmse_median_m": float(np.median(e)) if len(e) else None,
            "rmse_p95_m": float(np.percentile(e, 95)) if len(e) else None}  # fmt: skip


def _flows(stats: dict, part: str) -> list[dict]:
    return [f for name, f in stats.get("flows", {}).items() if part in name]


def link_losses(spec: RuntimeSpec, nodes: dict[str, dict], caps: list[str]) -> dict[str, dict]:
    """Per end cap: its link's set loss and the share of messages its link dropped each way, counted where they
    were received (down: at the end cap; up: at the laptop's nodes, from the topics that name the end cap)."""
    laptop = [s for name, s in nodes.items() if name not in caps and name != "plant"]
    out = {}
    for cap in caps:
        link = spec.links.get(cap, spec.radio)
        down = [f for f in nodes[cap].get("flows", {}).values()]
        up = [f for s in laptop for key, f in s.get("flows", {}).items()
              if f"/superball/{cap}/" in key and "/motor/command" not in key]  # fmt: skip

        def share(fl: list[dict]) -> float | None:
            n = sum(f["received"] + f["dropped"] for f in fl)
            return sum(f["dropped"] for f in fl) / n if n else None

        out[cap] = {"loss": link.loss, "latency_s": link.latency, "jitter_s": link.jitter,
                    "dropped_down": share(down), "dropped_up": share(up)}  # fmt: skip
    return out


def summarise(spec: RuntimeSpec, info: dict) -> dict:
    out = Path(spec.out)
    nodes = {p.stem: json.loads(p.read_text()) for p in sorted((out / "nodes").glob("*.json"))}
    robot = get_robot(spec.robot)
    caps = [n for n in robot.node_names if n in nodes]
    plant = nodes.get("plant", {})
    lat = np.concatenate([np.array(f["latency_sample_ms"]) for c in caps for f in _flows(nodes[c], "motor/command")]
                         or [np.zeros(0)])  # fmt: skip
    log = read_log(out / "runtime.mcap") if (out / "runtime.mcap").exists() else {}
    rec = nodes.get("recorder", {})
    everything = f"{m.DOMAIN}/** :: "  # the recorder's subscription to every topic (the log's)
    dropped_rec = sum(f["dropped"] for k, f in rec.get("flows", {}).items() if k.startswith(everything))
    flows = [f for s in nodes.values() for f in s.get("flows", {}).values()]
    holds = {c: [e for e in nodes[c]["events"] if e["event"] in ("hold", "resume", "estop", "estop released")]
             for c in caps}  # fmt: skip
    cpu = {name: s.get("cpu_run_s") for name, s in nodes.items()}
    run_wall = max((s.get("run_wall_s") or 0.0) for s in nodes.values()) if nodes else 0.0
    serving = [cpu[n] for n in ["plant", *caps] if cpu.get(n) is not None]
    summary = {
        "controller": spec.controller, "safety": spec.safety, "robot": robot.name, "duration_s": spec.duration,
        "radio": {"packet_loss": spec.radio.loss, "latency_s": spec.radio.latency, "jitter_s": spec.radio.jitter,
                  "links": link_losses(spec, nodes, caps)},
        "faults": [f.__dict__ for f in spec.faults], "interrupted": bool(info.get("interrupted")),
        "distance_m": plant.get("distance_m"), "sim_time_s": plant.get("sim_time_s"),
        "peak_tension_N": plant.get("peak_tension_N"),
        "plant_late_ticks": plant.get("late_ticks"), "plant_ticks": plant.get("ticks"),
        "start_s": info.get("start_s"), "endpoint": info.get("endpoint"),
        "run_start_unix_s": info.get("run_start_unix_s"),
        "topics": log,
        "losses": {"dropped_by_links": sum(f["dropped"] for f in flows),
                   "received": sum(f["received"] for f in flows),
                   "duplicates": sum(f["duplicates"] for f in flows),
                   "unexplained_missing": sum(f["unexplained_missing"] for f in flows),
                   "log_dropped": sum(t["dropped"] for t in log.values()),
                   "log_unexplained_missing": sum(t["unexplained_missing"] for t in log.values()),
                   "log_duplicates": sum(t["duplicates"] for t in log.values()),
                   "recorder_dropped": dropped_rec},
        "estimate": estimate_error(out / "runtime.mcap", info.get("run_start_unix_s"),
                                   clock_offset=spec.clock_offsets.get("estimator", 0.0))
        if (out / "runtime.mcap").exists() else None,
        "command_latency_ms": {"median": float(np.median(lat)) if len(lat) else None,
                               "p99": float(np.percentile(lat, 99)) if len(lat) else None, "samples": len(lat)},
        "watchdog": {c: h for c, h in holds.items() if h},
        "cpu_cores": {"plant_and_end_caps": (sum(serving) / run_wall) if run_wall and serving else None,
                      **{n: (c / run_wall if c is not None and run_wall else None) for n, c in cpu.items()}},
        "events": info.get("events", []), "exits": info.get("exits", {}),
        "left_running": info.get("left_running", []), "crashed": info.get("crashed", {}),
        "controller_error": nodes.get("controller", {}).get("error"),
    }  # fmt: skip
    loss = summary["losses"]
    loss["accounted"] = (
        bool(log)
        and loss["log_dropped"] == dropped_rec
        and not any(loss[k] for k in ("unexplained_missing", "duplicates", "log_unexplained_missing", "log_duplicates"))
    )
    summary["meta"] = meta()
    return summary


def plot(path: Path, spec: RuntimeSpec, summary: dict) -> None:
    out = Path(spec.out)
    plant = json.loads((out / "nodes" / "plant.json").read_text()) if (out / "nodes" / "plant.json").exists() else {}
    p = np.array(plant.get("path", [])).reshape(-1, 4)
    plt = pyplot()
    fig, ax = plt.subplots(1, 3, figsize=(15, 4.6))
    if len(p):
        ax[0].plot(p[:, 1], p[:, 2], color="#0072B2", label="centre of mass")
        ax[0].plot(*p[0, 1:3], "o", color="#009E73", label="start")
        ax[0].plot(*p[-1, 1:3], "s", color="#D55E00", label="end")
        ax[0].set_aspect("equal", adjustable="datalim")
        d = np.linalg.norm(p[:, 1:3] - p[0, 1:3], axis=1)
        ax[1].plot(p[:, 0], d, color="#0072B2", label="distance from start")
    for e in summary["events"]:
        ax[1].axvline(e["run_time"], color="#CC79A7", ls="--", lw=1)
        ax[1].text(e["run_time"], 0, f" {e['event']} {e['node']}".rstrip(), rotation=90, va="bottom", fontsize=8)
    ax[0].set(title="Path on the ground (plant truth)", xlabel="x [m]", ylabel="y [m]")
    ax[0].legend(fontsize=8)
    ax[1].set(title=f"Distance, {summary['radio']['packet_loss']:.0%} packet loss", xlabel="run time [s]",
              ylabel="distance [m]")  # fmt: skip
    ax[1].legend(fontsize=8, loc="upper left")
    robot = get_robot(spec.robot)
    caps = [c for c in robot.node_names if end_cap_motors(robot)[c]]
    colours = {"e-stop": "#D55E00", "controller silent": "#E69F00", "supervisor silent": "#56B4E9"}
    for i, c in enumerate(caps):
        start = None
        reason = ""
        for e in summary["watchdog"].get(c, []):
            if e["event"] == "hold":
                start, reason = e["run_time"], e.get("reason", "")
            elif e["event"] == "resume" and start is not None:
                ax[2].broken_barh([(start, e["run_time"] - start)], (i - 0.4, 0.8), color=colours.get(reason, "grey"))
                start = None
        if start is not None:
            ax[2].broken_barh([(start, spec.duration - start)], (i - 0.4, 0.8), color=colours.get(reason, "grey"))
    for reason, col in colours.items():
        ax[2].bar(0, 0, color=col, label=reason)
    ax[2].set(title="End caps holding their motors", xlabel="run time [s]", xlim=(0, spec.duration),
              ylim=(-0.6, len(caps) + 1.4), yticks=range(len(caps)), yticklabels=caps)  # fmt: skip
    ax[2].legend(
        fontsize=8,
        loc="upper center",
        ncol=3,
        handlelength=1.2,
        columnspacing=0.8,
        title="holding: why",
        title_fontsize=8,
    )  # above the bars
    fig.suptitle(f"superball runtime: {spec.controller} on {robot.name}")
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)


def print_summary(s: dict, out: Path) -> None:
    lat = s["command_latency_ms"]
    loss = s["losses"]
    dist = "n/a" if s["distance_m"] is None else f"{s['distance_m']:.2f} m"
    behind = f" behind {s['safety']}" if s.get("safety") else ""
    print(f"runtime: {s['controller']}{behind} on {s['robot']}, {s['duration_s']:g} s, {s['radio']['packet_loss']:.0%} "
          f"loss: distance {dist}")  # fmt: skip
    if lat["median"] is not None:
        print(f"  command latency controller -> end cap: median {lat['median']:.2f} ms, p99 {lat['p99']:.2f} ms")
    print(f"  messages: {sum(t['messages'] for t in s['topics'].values())} logged on {len(s['topics'])} topics; "
          f"{loss['dropped_by_links']} dropped by the links, all accounted: {loss['accounted']}")  # fmt: skip
    pct = lambda v: "n/a" if v is None else f"{v:.1%}"  # noqa: E731
    for cap, link in s["radio"]["links"].items():
        if link["loss"] != s["radio"]["packet_loss"] or link["latency_s"] != s["radio"]["latency_s"] or \
                link["jitter_s"] != s["radio"]["jitter_s"]:  # fmt: skip
            print(f"  link {cap}: loss {link['loss']:.0%}, latency {link['latency_s'] * 1e3:g} ms, jitter "
                  f"{link['jitter_s'] * 1e3:g} ms; dropped {pct(link['dropped_down'])} down, "
                  f"{pct(link['dropped_up'])} up")  # fmt: skip
    holds = sum(1 for h in s["watchdog"].values() for e in h if e["event"] == "hold")
    print(f"  watchdog / e-stop holds: {holds} over {len(s['watchdog'])} end caps")
    if s.get("estimate") and s["estimate"]["rmse_median_m"] is not None:
        e = s["estimate"]
        print(f"  estimate: {e['estimates']} at 10 Hz, node RMSE after {e['settle_s']:g} s: median "
              f"{e['rmse_median_m'] * 100:.1f} cm, 95 % {e['rmse_p95_m'] * 100:.1f} cm")  # fmt: skip
    if s["cpu_cores"]["plant_and_end_caps"] is not None:
        print(f"  plant + end caps: {s['cpu_cores']['plant_and_end_caps']:.2f} cores")
    if s["controller_error"]:
        print(f"  controller stopped: {s['controller_error']}")
    for name, code in s["crashed"].items():
        print(f"  node {name} exited with code {code} during the run: see {out}/logs/{name}.log", file=sys.stderr)
    print(f"  -> {out}/summary.json, runtime.mcap, runtime.png")
    if (out / "sensors.yaml").exists():
        print(f"  sensor log of the run: superball import-ros2 {out}/runtime.mcap --setup {out}/sensors.yaml "
              f"(then estimate --calibration {out}/calibration-truth.json)")  # fmt: skip


def write_sensor_setup(out: Path, spec: RuntimeSpec) -> None:
    """``out/sensors.yaml`` and ``out/calibration-truth.json`` for the simulated plant of ``spec``: ``superball
    import-ros2 out/runtime.mcap --setup out/sensors.yaml`` makes a sensor log of the run, and ``superball estimate
    LOG --calibration out/calibration-truth.json`` filters it with the plant's true anchors and antenna offsets."""
    robot = get_robot(spec.robot)
    net = uwb_network(robot, spec.seed)
    n = robot.n_nodes
    setup = {"robot": spec.robot, "modules": list(robot.node_names), "anchors_nominal": net.anchors.tolist(),
             "sensor_offset": float(robot.rods[0].sensor_offset), "ranging": {"mode": net.mode, "rate": net.rate},
             "imu_rate": float(spec.imu_rate), "scenario": "runtime",
             "topics": {"imu": m.imu_topic("{module}").name, "mag": None,
                        "encoders": m.motor_state_topic("{module}").name, "uwb": m.uwb_topic("{module}").name,
                        "truth": m.TRUTH.name}}  # fmt: skip
    text = "# superball import-ros2 runtime.mcap --setup sensors.yaml (the simulated plant's sensors)\n"
    atomic_write(
        out / "sensors.yaml",
        lambda p: p.write_text(text + yaml.safe_dump(setup, sort_keys=False, default_flow_style=None)),
    )
    cal = {"schema": CAL_SCHEMA, "log": None, "source": "the simulated plant's true UWB hardware",
           "anchors": net.anchors.tolist(), "anchor_offsets": net.offsets[:n, n:].tolist(),
           "robot_offsets": net.offsets[:n, :n].tolist(), "trustworthy": True, "warnings": []}  # fmt: skip
    save_calibration(cal, out / "calibration-truth.json")


def cmd_runtime_up(args: RuntimeUpConfig) -> int:
    spec = spec_of(args)
    # the controller spec and the safety database are checked here, before the run folder is touched or any node
    # starts (a bad one is a UserError naming it)
    robot = get_robot(args.robot)
    controller = make_controller(args.controller, robot)
    if args.safety:
        safe_wrapper(controller, robot, args.safety)
    out = begin(args.out, args)
    if args.controller.split(":")[0] in ("stepwise", "rolling"):  # the classifier the controller node then reads
        default_classifier_cached(robot, spec.classifier_cache())
    info = Supervisor(spec, listen=args.listen, connect=args.connect, plant=args.plant,
                      progress=not args.quiet).run()  # fmt: skip
    summary = summarise(spec, info)
    if args.plant == "sim":
        write_sensor_setup(out, spec)
    write_json(out / "summary.json", summary, indent=1)
    plot(out / "runtime.png", spec, summary)
    print_summary(summary, out)
    if info.get("interrupted"):
        print("interrupted: every node was stopped; the run folder holds what was done", file=sys.stderr)
        return 130
    return 1 if summary["controller_error"] or summary["crashed"] else 0
