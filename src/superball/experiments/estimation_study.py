"""The state-estimation evaluation of §5.3 (``superball estimation-study``) and its figures.

1. Record a calibration run (a few minutes of stepwise rolls across the anchor field) and
   self-calibrate anchors and offsets from it.
2. Record a local-tracking run (robot on one face, two actuators on phase-shifted stepwise sines,
   Fig. 5.5) and a global-tracking run (stepwise face rolls across the field, Figs 5.6-5.7).
3. Filter both with the four settings full / no IMU / constant offsets / 4 of 8 anchors, and the
   global run once more from a poor initial state (the design shape 1.5 m from the robot).
4. Report end-cap RMSE, centre-of-mass error, time to converge and bottom-face identification.

The thesis reports these only as plots (its ground truth: a camera for the local run, marked
face positions for the global one); our truth is the simulator's.
"""

from __future__ import annotations

import json
from dataclasses import replace
from pathlib import Path

import numpy as np

from superball.estimation.logs import calibrate_log, load_calibration, save_calibration
from superball.estimation.tracker import SETTINGS, FilterSettings, Tracker, evaluate
from superball.experiments.record import RecordConfig, record
from superball.io.figures import pyplot as _plt
from superball.io.runfolder import write_json
from superball.io.sensor_log import ENCODERS, ESTIMATE, TRUTH, UWB, SensorLog, SensorLogWriter, read_sensor_log
from superball.model import get_robot
from superball.model.topology import faces


def truth_arrays(log: SensorLog):
    """(times (T,), node positions (T, n, 3), bottom faces (T,)) of a simulated log, or None."""
    if not log.topic(TRUTH):
        return None
    return log.times(TRUTH), log.array(TRUTH, "node_pos"), np.array([m["bottom_face"] for m in log.topic(TRUTH)])


def run_filter(
    log: SensorLog, robot, calib, settings: FilterSettings, progress: bool = False
) -> tuple[dict, dict | None]:
    """Filter ``log``; returns the estimate and, for simulated logs, its accuracy."""
    est = Tracker(robot, calib, settings, float(log.setup["sensor_offset"])).run(log, progress=progress)
    tr = truth_arrays(log)
    ev = evaluate(est, *tr) if tr is not None else None
    if ev is not None:
        w = est["wall_per_update_s"][5:] if len(est["wall_per_update_s"]) > 10 else est["wall_per_update_s"]
        ev["wall_per_message_ms"] = float(np.median(w) * 1e3)
    return est, ev


def write_estimate(path: Path, log: SensorLog, est: dict) -> None:
    """The estimate as MCAP (``/estimate/state``, with the log's ``/sensors/encoders`` and, of a simulated log,
    ``/truth/state``): what ``superball sysid`` fits to."""
    channels = (ESTIMATE, *(t for t in (ENCODERS, TRUTH) if log.topic(t)))
    with SensorLogWriter(path, log.setup, log.truth, channels=channels) as w:
        for k, t in enumerate(est["time"]):
            P = est["node_pos"][k]
            w.write(ESTIMATE, {"time": t, "node_pos": P, "node_vel": est["node_vel"][k], "com": P.mean(0),
                               "position_std": est["position_std"][k], "bottom_face": int(est["bottom_face"][k]),
                               "ranges_used": int(est["used"][k]), "ranges_gated": int(est["gated"][k])})  # fmt: skip
        for topic in channels[1:]:
            for m in log.topic(topic):
                w.write(topic, m)


# ---- figures ---------------------------------------------------------------------------------------
def plot_overview(path: Path, log: SensorLog, calib, est: dict, k: int | None = None) -> None:
    """Fig. 5.4: anchors (true and calibrated), the estimated robot and the ranges valid at one step."""
    plt = _plt()
    k = len(est["time"]) // 2 if k is None else k
    fig, ax = plt.subplots(figsize=(6.5, 6))
    A = np.asarray(calib.anchors)
    if log.truth is not None:
        At = np.asarray(log.truth["anchors"])
        ax.scatter(At[:, 0], At[:, 1], marker="s", s=60, facecolors="none", edgecolors="k", label="anchors (truth)")
    ax.scatter(A[:, 0], A[:, 1], marker="^", c="tab:red", label="anchors (calibrated)")
    P = est["node_pos"][k]
    n = len(P)
    t = est["time"][k]

    msg = min(log.topic(UWB), key=lambda m: abs(m["time"] - t))
    for _, j, i, _m in msg["ranges"]:
        if int(i) >= n and int(j) < n:
            a = A[int(i) - n]
            ax.plot([P[int(j), 0], a[0]], [P[int(j), 1], a[1]], c="tab:green", lw=0.4, alpha=0.6)
    ax.scatter(P[:, 0], P[:, 1], c="tab:orange", s=12, label="end caps (UKF)", zorder=3)
    ax.plot(est["node_pos"][:, :, 0].mean(1), est["node_pos"][:, :, 1].mean(1), c="tab:blue", lw=1, label="CoM (UKF)")
    ax.set_aspect("equal")
    ax.set_xlabel("x [m]")
    ax.set_ylabel("y [m]")
    ax.set_title(f"UKF at t = {t:.1f} s: {sum(1 for r in msg['ranges'] if int(r[2]) >= n)} anchor ranges valid")
    ax.legend(fontsize=8, loc="upper left")
    fig.tight_layout()
    fig.savefig(path, dpi=120)
    plt.close(fig)


def plot_local(path: Path, log: SensorLog, est: dict, nodes=(0, 1)) -> None:
    """Fig. 5.5: positions of two end caps through time, truth (thin) and UKF (bold)."""
    plt = _plt()
    tt, tp, _ = truth_arrays(log)
    names = log.setup["modules"]
    fig, axs = plt.subplots(3, 1, figsize=(7, 6.5), sharex=True)
    for c, ax in enumerate(axs):
        for k, nd in enumerate(nodes):
            col = f"C{k}"
            ax.plot(tt, tp[:, nd, c], c=col, lw=0.8, label=f"{names[nd]} truth")
            ax.plot(est["time"], est["node_pos"][:, nd, c], c=col, lw=2.2, alpha=0.6, label=f"{names[nd]} UKF")
        ax.set_ylabel(f"{'xyz'[c]} [m]")
    axs[0].legend(fontsize=7, ncol=2)
    axs[-1].set_xlabel("time [s]")
    fig.suptitle("Local tracking: robot still, two actuators on phase-shifted stepwise sines")
    fig.tight_layout()
    fig.savefig(path, dpi=120)
    plt.close(fig)


def plot_global(path: Path, log: SensorLog, ests: dict, node: int = 11) -> tuple[Path, Path]:
    """Figs 5.6 and 5.7: top-down CoM paths and bottom faces per setting; x, y of one end cap vs time."""
    plt = _plt()
    tt, tp, tf = truth_arrays(log)
    fig, ax = plt.subplots(figsize=(7, 6))
    ax.plot(tp[:, :, 0].mean(1), tp[:, :, 1].mean(1), c="k", lw=2.5, label="CoM truth")
    starts = np.r_[0, np.nonzero(np.diff(tf))[0] + 1]

    tris = [list(f.nodes) for f in faces(get_robot(log.setup["robot"]))]
    for s in starts:
        tri = tp[s][tris[tf[s]] + tris[tf[s]][:1]]
        ax.plot(tri[:, 0], tri[:, 1], c="0.6", lw=0.8)
    for k, (name, est) in enumerate(ests.items()):
        P = est["node_pos"]
        ax.plot(P[:, :, 0].mean(1), P[:, :, 1].mean(1), c=f"C{k}", lw=1.2, label=f"CoM UKF {name}")
    ax.set_aspect("equal")
    ax.set_xlabel("x [m]")
    ax.set_ylabel("y [m]")
    ax.set_title("Global tracking: bottom faces (grey, truth) and centre-of-mass paths")
    ax.legend(fontsize=8)
    fig.tight_layout()
    fig.savefig(path, dpi=120)
    plt.close(fig)
    p2 = path.with_name(path.stem + "_endcap.png")
    fig, axs = plt.subplots(2, 1, figsize=(7, 5), sharex=True)
    name = log.setup["modules"][node]
    for c, ax in enumerate(axs):
        ax.plot(tt, tp[:, node, c], c="k", lw=2.5, label="truth")
        for k, (nm, est) in enumerate(ests.items()):
            ax.plot(est["time"], est["node_pos"][:, node, c], c=f"C{k}", lw=1, label=nm)
        ax.set_ylabel(f"{'xy'[c]} of {name} [m]")
    axs[0].legend(fontsize=7, ncol=3)
    axs[-1].set_xlabel("time [s]")
    fig.tight_layout()
    fig.savefig(p2, dpi=120)
    plt.close(fig)
    return path, p2


# ---- the study -------------------------------------------------------------------------------------
def run_study(out: Path, seed: int = 0, calibration_duration: float = 200.0, local_duration: float = 30.0,
              global_duration: float = 30.0, settings_kw: dict | None = None, progress: bool = True) -> dict:  # fmt: skip
    """Run the whole §5.3 evaluation into ``out`` (logs are reused when already there)."""

    out.mkdir(parents=True, exist_ok=True)
    kw = settings_kw or {}
    logs = {
        "calibration": RecordConfig(scenario="calibration", duration=calibration_duration, seed=seed + 1),
        "local": RecordConfig(scenario="local", duration=local_duration, seed=seed + 2, start=(0.0, 0.0)),
        "global": RecordConfig(scenario="global", duration=global_duration, seed=seed + 3),
    }
    paths = {}
    for name, cfg in logs.items():
        p = out / f"{name}.mcap"
        done = out / f"{name}.recorded.json"
        if not (p.exists() and done.exists() and json.loads(done.read_text()).get("config") == repr(cfg)):
            summary = record(p, cfg, progress=progress)
            write_json(done, {"config": repr(cfg), "summary": summary})
        paths[name] = p
    cal_log = read_sensor_log(paths["calibration"], topics=["/sensors/uwb"])
    robot = get_robot(cal_log.setup["robot"])
    cal = calibrate_log(cal_log, robot)
    save_calibration(cal, out / "calibration.json")
    calib = load_calibration(out / "calibration.json", robot.n_nodes, int(cal_log.setup["n_anchors"]))
    summary = {"calibration": {k: v for k, v in cal.items() if k not in ("anchors", "anchor_offsets", "robot_offsets")}}
    results: dict = {}
    for run in ("local", "global"):
        log = read_sensor_log(paths[run])
        ests, results[run] = {}, {}
        for name in SETTINGS:
            st = FilterSettings.named(name, int(log.setup["n_anchors"]), **kw)
            est, ev = run_filter(log, robot, calib, st, progress=progress)
            ests[name], results[run][name] = est, ev
            write_estimate(out / f"{run}_{name}.estimate.mcap", log, est)
        if run == "global":
            tr = truth_arrays(log)
            start = tuple(tr[1][0].mean(0) + np.array([1.5, 0.0, 0.0]))
            st = replace(FilterSettings(**kw), init="design", init_position=start, init_std=2.0)
            est, ev = run_filter(log, robot, calib, st, progress=progress)
            results[run]["full, poor start"] = ev
            ests_poor = est
            plot_global(out / "fig5_6_global.png", log, {**ests, "full, poor start": ests_poor})
            plot_overview(out / "fig5_4_overview.png", log, calib, ests["full"])
            faces = int(np.count_nonzero(np.diff(tr[2])))
            results[run]["face_changes"] = faces
        else:
            plot_local(out / "fig5_5_local.png", log, ests["full"])
    summary.update(results)
    write_json((out / "summary.json"), summary, indent=1)
    return summary
