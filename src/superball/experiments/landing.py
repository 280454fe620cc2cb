"""``superball landing xval | drop | rods | orientations``: run folders, figures and summaries."""

from __future__ import annotations

import sys
import time
from pathlib import Path

import numpy as np

from superball.errors import UserError
from superball.experiments.configs import (
    LandingDropConfig,
    LandingOrientationsConfig,
    LandingRodsConfig,
    LandingXvalConfig,
)
from superball.io.figures import pyplot as _plt
from superball.io.runfolder import begin, write_json
from superball.landing.drop import drop_test, orientation_matrix
from superball.landing.orientations import orientation_map, plot_map, write_csv
from superball.landing.settings import DropConfig
from superball.landing.xval import TARGETS, bottom_face_rotation, cross_validate
from superball.model import get_robot
from superball.settings import settings_of
from superball.specs import float_list
from superball.thesis import G_AT_1P5_M_RODS, HUYGENS_G, SAFE_G


def _robot(args, rod_length=None):
    params = {}
    length = rod_length if rod_length is not None else args.rod_length
    if args.robot.split("-r")[0] == "probe":
        params = {"rod_length": length, "outer_pretension": args.outer_pretension,
                  "payload_pretension": args.payload_pretension}  # fmt: skip
    elif rod_length is not None:
        raise UserError(f"--robot {args.robot}: a rod-length sweep needs the built-in 'probe'")
    return get_robot(args.robot, **params)


def _config(args: DropConfig) -> DropConfig:
    """The drop settings of a ``landing`` command's config (which extends :class:`DropConfig`)."""
    return settings_of(args, DropConfig)


def _orientation(spec: str, robot):
    """``DEGX,DEGZ`` (thesis convention), ``face`` (an equilateral face down) or ``quat:w,x,y,z``."""
    if spec == "face":
        return bottom_face_rotation(robot)[0]
    try:
        if spec.startswith("quat:"):
            return orientation_matrix([float(x) for x in spec[5:].split(",")])
        return orientation_matrix([float(x) for x in spec.split(",")])
    except ValueError:
        raise UserError(
            f"--orientation {spec!r}: allowed 'DEGX,DEGZ' (rotate about X then Z, degrees), 'face', or 'quat:w,x,y,z'"
        ) from None


def _finish(fig, axes, title: str, path: Path) -> None:
    """Grid every axis, title the figure, save it as PNG and close it."""
    for ax in axes:
        ax.grid(alpha=0.3)
    fig.suptitle(title, fontsize=10)
    fig.tight_layout()
    fig.savefig(path, dpi=120)
    _plt().close(fig)


# ---- xval ---------------------------------------------------------------------------------------
def cmd_xval(args: LandingXvalConfig) -> int:
    out = begin(args.out, args)
    robot = _robot(args)
    t0 = time.perf_counter()
    r = cross_validate(robot, speed=args.speed, physics_dt=args.physics_dt, el_dt=args.el_dt,
                       contact_timeconst=args.contact_timeconst, gravity_scale=args.gravity_scale)  # fmt: skip
    wall = time.perf_counter() - t0
    passed = r.passed()
    summary = {"robot": robot.name, **r.settings, "t_compression_s": r.t_compression, "t_window_s": r.t_window,
               "payload_contact": r.payload_contact, "payload_contact_time_s": r.payload_contact_time,
               "first_extra_ground_contact_s": r.first_extra_contact, "diameter_m": r.diameter, "errors": r.errors,
               "targets": TARGETS, "passed": passed, "peaks_g": r.peaks, "el_rk4_error_estimate_m": r.el_error_estimate,
               "el_stroke_m": r.el_stroke, "el_min_ground_gap_m": r.el_min_ground_gap, "el_stop_time_s": r.el_stop_time,
               "wall_time_s": wall}  # fmt: skip
    write_json(out / "summary.json", summary)
    with open(out / "trajectories.csv", "w") as f:
        f.write("t,z_mujoco,vz_mujoco,az_mujoco,az_fd_mujoco,z_el,vz_el,az_el\n")
        for row in zip(r.t, r.mujoco["z"], r.mujoco["vz"], r.mujoco["az"], r.mujoco["az_fd"], r.lagrange["z"],
                       r.lagrange["vz"], r.lagrange["az"]):  # fmt: skip
            f.write(",".join(f"{x:.9g}" for x in row) + "\n")
    _plot_xval(r, out / "xval.png", robot.name)
    e = r.errors
    stop = f"{r.el_stop_time * 1e3:.1f} ms" if r.el_stop_time is not None else "not reached"
    print(f"E-L vs MuJoCo, {robot.name}, {args.speed:g} m/s impact on an equilateral face "
          f"(compared 0-{r.t_window * 1e3:.1f} ms; the E-L payload stops at {stop})")  # fmt: skip
    if r.payload_contact and r.payload_contact_time is not None:
        print(f"  MuJoCo payload hits {r.payload_contact} at {r.payload_contact_time * 1e3:.1f} ms: the window stops "
              "there (the E-L model has no collisions)")  # fmt: skip
    print(f"  position error  {e['position'] * 100:6.3f} % of diameter ({r.diameter:.2f} m)   target <= "
          f"{TARGETS['position'] * 100:g} %  {'ok' if passed['position'] else 'MISSED'}")  # fmt: skip
    print(f"  velocity error  {e['velocity'] * 100:6.3f} % of impact speed            target <= "
          f"{TARGETS['velocity'] * 100:g} %  {'ok' if passed['velocity'] else 'MISSED'}")  # fmt: skip
    print(f"  peak accel      MuJoCo {r.peaks['mujoco_g']:.2f} G, E-L {r.peaks['lagrange_g']:.2f} G: "
          f"{e['peak_acceleration'] * 100:.2f} % (finite differences {e['peak_acceleration_fd'] * 100:.2f} %)  "
          f"target <= {TARGETS['peak_acceleration'] * 100:g} %  {'ok' if passed['peak_acceleration'] else 'MISSED'}")  # fmt: skip
    gap = r.el_min_ground_gap
    print(f"  E-L payload stroke {r.el_stroke:.3f} m; lowest payload surface {gap:+.3f} m above the ground"
          + (" (the cables alone cannot stop it in time)" if gap < 0 else ""))  # fmt: skip
    print(
        "  thesis (Figs 3.4-3.6): position and velocity error 'close to zero'; accelerations differ (NTRT used "
        "finite differences)"
    )
    print(f"  files in {out}/: summary.json, config.json, trajectories.csv, xval.png")
    return 0


def _plot_xval(r, path: Path, name: str) -> None:
    plt = _plt()
    fig, axes = plt.subplots(3, 1, figsize=(7, 8), sharex=True)
    ms = r.t * 1e3
    for ax, key, label, scale in ((axes[0], "z", "payload z [m]", 1), (axes[1], "vz", "payload v_z [m/s]", 1),
                                  (axes[2], "az", "payload a_z [G]", 1 / 9.81)):  # fmt: skip
        ax.plot(ms, r.mujoco[key] * scale, label="MuJoCo", lw=2)
        ax.plot(ms, r.lagrange[key] * scale, "--", label="Euler-Lagrange (pinned contact nodes)", lw=1.5)
        if key == "az":
            ax.plot(ms, r.mujoco["az_fd"] * scale, ":", label="MuJoCo, finite differences", lw=1)
        ax.axvline(r.t_window * 1e3, color="0.5", lw=0.8)
        ax.set_ylabel(label)
        ax.grid(alpha=0.3)
    axes[0].legend(fontsize=8)
    axes[2].legend(fontsize=8)
    axes[2].set_xlabel("time after contact [ms] (grey line: end of compared window)")
    e = r.errors
    fig.suptitle(f"{name}: position err {e['position'] * 100:.2f} % of diameter, velocity err "
                 f"{e['velocity'] * 100:.2f} % of impact speed, peak accel {e['peak_acceleration'] * 100:.1f} %",
                 fontsize=9)  # fmt: skip
    fig.tight_layout()
    fig.savefig(path, dpi=120)
    plt.close(fig)


# ---- drop ---------------------------------------------------------------------------------------
def _drop_line(r) -> str:
    hit = f"payload hits {r.payload_contact} at {r.contact_time * 1e3:.1f} ms" if r.payload_contact else "no collision"
    return (f"peak {r.peak_g:.1f} G (unfiltered {r.peak_g_raw:.1f} G) at {r.t_peak * 1e3:.1f} ms, "
            f"peak cable {r.peak_tension / 1e3:.2f} kN, stroke {r.stroke:.2f} m, {hit}, "
            f"{'SAFE' if r.safe else 'UNSAFE'}")  # fmt: skip


def cmd_drop(args: LandingDropConfig) -> int:
    out = begin(args.out, args)
    robot = _robot(args)
    rot = _orientation(args.orientation, robot)
    r = drop_test(robot, rot, _config(args), record=True)
    summary = {"robot": robot.name, "orientation": args.orientation, **r.to_dict(),
               "thesis_peak_g_at_1p5m": G_AT_1P5_M_RODS}  # fmt: skip
    write_json(out / "summary.json", summary)
    s = r.series
    with open(out / "timeseries.csv", "w") as f:
        f.write("t,payload_z,payload_vz,g_load,g_load_raw,max_tension\n")
        for row in zip(s["t"], s["pos"][:, 2], s["vel"][:, 2], s["g_load"], s["g_load_raw"], s["tension_max"]):
            f.write(",".join(f"{x:.9g}" for x in row) + "\n")
    plt = _plt()
    fig, axes = plt.subplots(3, 1, figsize=(7, 7.5), sharex=True)
    ms = s["t"] * 1e3
    axes[0].plot(ms, s["g_load_raw"], color="0.7", lw=0.8, label="unfiltered")
    axes[0].plot(ms, s["g_load"], lw=1.8, label=f"CFC {args.cfc:g}")
    axes[0].axhline(args.g_limit, color="r", lw=0.8, label=f"{args.g_limit:g} G limit")
    axes[0].set_ylabel("payload G load")
    axes[0].legend(fontsize=8)
    axes[1].plot(ms, s["pos"][:, 2], label="payload centre")
    axes[1].plot(ms, s["nodes"][:, :, 2].min(axis=1), label="lowest node")
    axes[1].set_ylabel("height [m]")
    axes[1].legend(fontsize=8)
    axes[2].plot(ms, s["tension_max"] / 1e3)
    axes[2].set_ylabel("max cable tension [kN]")
    axes[2].set_xlabel("time after contact [ms]")
    if r.contact_time is not None:
        for ax in axes:
            ax.axvline(r.contact_time * 1e3, color="m", ls="--", lw=0.8)
    _finish(fig, axes, f"{robot.name}, {args.speed:g} m/s, orientation {args.orientation}: {r.peak_g:.1f} G",
            out / "drop.png")  # fmt: skip
    print(f"drop {robot.name} at {args.speed:g} m/s, orientation {args.orientation}:")
    print(f"  {_drop_line(r)}")
    print(f"  thesis: {G_AT_1P5_M_RODS} G at 1.5 m rods, no collision (their orientation frame is not published)")
    if r.payload_contact is not None and r.contact_time is not None:
        print(f"  here the payload hits {r.payload_contact} at {r.contact_time * 1e3:.0f} ms after contact, having seen "
              f"{r.peak_g_before_contact:.1f} G until then: the cables of this probe do not stop the payload before it "
              "reaches the structure or the ground (the Euler-Lagrange model says the same: superball landing xval "
              "--speed 15 --rod-length 1.5); longer rods do (superball landing rods)")  # fmt: skip
    print(f"  files in {out}/: summary.json, config.json, timeseries.csv, drop.png")
    return 0


# ---- rods ---------------------------------------------------------------------------------------
def cmd_rods(args: LandingRodsConfig) -> int:
    from tqdm.auto import tqdm

    out = begin(args.out, args)
    if args.lengths is not None:
        lengths = float_list(args.lengths, "--lengths", "1.5,2,4 (rod lengths in m)")
    else:
        if args.step <= 0 or args.max < args.min:
            raise UserError(f"--min {args.min} --max {args.max} --step {args.step}: need step > 0 and max >= min")
        lengths = list(np.round(np.arange(args.min, args.max + 1e-9, args.step), 6))
    if any(v <= 0 for v in lengths):
        raise UserError(f"--lengths/--min: rod lengths must be > 0 m, got {lengths}")
    cfg = _config(args)
    rows = []
    for length in tqdm(lengths, desc="rod lengths", disable=args.quiet):
        robot = _robot(args, rod_length=length)
        r = drop_test(robot, _orientation(args.orientation, robot), cfg)
        rows.append({"rod_length": length, **r.to_dict()})
    write_json(out / "results.json", rows)
    with open(out / "results.csv", "w") as f:
        keys = list(rows[0])
        f.write(",".join(keys) + "\n")
        for row in rows:
            f.write(",".join(str(row[k]) for k in keys) + "\n")
    at = min(rows, key=lambda r: abs(r["rod_length"] - 1.5))
    safe = [r["rod_length"] for r in rows if r["safe"]]
    summary = {"orientation": args.orientation, "speed_m_s": args.speed, "results": rows,
               "shortest_safe_rod_m": min(safe) if safe else None,
               "at_1p5m": {"peak_g": at["peak_g"], "payload_contact": at["payload_contact"]},
               "thesis_peak_g_at_1p5m": G_AT_1P5_M_RODS}  # fmt: skip
    write_json(out / "summary.json", summary)
    plt = _plt()
    fig, (a1, a2) = plt.subplots(1, 2, figsize=(10, 4))
    L = np.array([r["rod_length"] for r in rows])
    g = np.array([r["peak_g"] for r in rows])
    hit = np.array([r["payload_contact"] is not None for r in rows])
    a1.plot(L, g, "-o", ms=4, label="superball (MuJoCo)")
    a1.plot(L[hit], g[hit], "rx", ms=9, label="payload collides")
    a1.plot(
        L, [r["peak_g_before_contact"] for r in rows], "--", color="0.4", label="before the collision (cables only)"
    )
    a1.plot([1.5], [G_AT_1P5_M_RODS], "k*", ms=12, label=f"thesis: {G_AT_1P5_M_RODS} G at 1.5 m")
    a1.axhline(args.g_limit, color="r", lw=0.8, ls="--")
    a1.set_yscale("log")
    a1.set_xlabel("rod length [m]")
    a1.set_ylabel("peak payload G load")
    a1.legend(fontsize=8)
    a2.plot(L, [r["peak_tension"] / 1e3 for r in rows], "-o", ms=4)
    a2.set_xlabel("rod length [m]")
    a2.set_ylabel("peak cable tension [kN]")
    _finish(fig, (a1, a2), f"drop tests at {args.speed:g} m/s, orientation {args.orientation} (cf. thesis Fig. 3.7)",
            out / "rods.png")  # fmt: skip
    print(f"rod-length sweep at {args.speed:g} m/s, orientation {args.orientation}:")
    print("  rod [m]   peak G   G before collision   peak cable [kN]   payload collision")
    for row in rows:
        print(f"  {row['rod_length']:7.2f}  {row['peak_g']:7.1f}  {row['peak_g_before_contact']:14.1f}  "
              f"{row['peak_tension'] / 1e3:16.2f}      {row['payload_contact'] or '-'}")  # fmt: skip
    print(f"  at 1.5 m: {at['peak_g']:.1f} G ({at['payload_contact'] or 'no collision'}); thesis {G_AT_1P5_M_RODS} G")
    print(f"  files in {out}/: summary.json, results.csv, results.json, rods.png")
    return 0


# ---- orientations -------------------------------------------------------------------------------
def cmd_orientations(args: LandingOrientationsConfig) -> int:
    out = begin(args.out, args)
    robot = _robot(args)
    t0 = time.perf_counter()
    try:
        res = orientation_map(robot, args.count, args.seed, _config(args), workers=args.workers,
                              ray_address=args.ray, out=out, progress=not args.quiet)  # fmt: skip
    except KeyboardInterrupt:
        print(f"\ninterrupted: finished orientations are in {out}/results.jsonl; run the same command again to "
              "resume", file=sys.stderr)  # fmt: skip
        return 130
    wall = time.perf_counter() - t0
    summary = {**res.summary(), "wall_time_s": wall, "workers": args.workers, "ray": args.ray,
               "thesis_claim": f"< {SAFE_G:g} G at 15 m/s vs Huygens {HUYGENS_G:g} G"}  # fmt: skip
    write_json(out / "summary.json", summary)
    write_csv(res, out / "results.csv")
    plot_map(res, out / "orientation_map.png")
    s = summary
    print(f"landing-orientation map: {robot.name}, {s['orientations']} orientations at {args.speed:g} m/s "
          f"({wall:.1f} s)")  # fmt: skip
    print(f"  safe (< {args.g_limit:g} G, no payload collision): {s['safe_fraction'] * 100:.1f} %; payload collides "
          f"in {s['collision_fraction'] * 100:.1f} %; over {args.g_limit:g} G in {s['over_g_limit_fraction'] * 100:.1f} %")  # fmt: skip
    p = s["peak_g_percentiles"]
    print(f"  peak G: min {p[0]:.1f}, median {p[50]:.1f}, 95th pct {p[95]:.1f}, max {p[100]:.1f}")
    kinds = ", ".join(f"{k} {v['safe_fraction'] * 100:.1f} % of {v['count']}" for k, v in s["by_first_contact"].items())
    print(f"  safe by the feature the landing direction is nearest: {kinds}")
    for key in ("best", "worst"):
        w = s[key]
        print(f"  {key}: {w['peak_g']:.1f} G, nearest feature {w['first_contact']}, body-frame down "
              f"({', '.join(f'{x:+.2f}' for x in w['down'])}), quat (w,x,y,z) "
              f"({', '.join(f'{x:+.3f}' for x in w['quat'])}), collision {w['payload_contact'] or 'none'}")  # fmt: skip
    print(
        f"  thesis: 4 m rods, < {SAFE_G:g} G claimed (vs Huygens {HUYGENS_G:g} G at a third of the speed); "
        "Fig. 3.8 shows the safe set, no fraction is given"
    )
    if res.failures:
        print(f"  {len(res.failures)} orientations failed (see results.jsonl), e.g. {res.failures[0].error}",
              file=sys.stderr)  # fmt: skip
    print(f"  files in {out}/: summary.json, results.csv, results.jsonl (resume), orientation_map.png")
    return 0


# ---- parser -------------------------------------------------------------------------------------
