"""``superball sysid``: fit a model's parameters to a robot's logs, and write the identified robot, the report
(JSON and an HTML page that works offline), and figures."""

from __future__ import annotations

import base64
import html
import sys
from dataclasses import replace
from pathlib import Path

import numpy as np

from superball.control.episode import run_controller
from superball.control.registry import make_controller
from superball.errors import UserError
from superball.experiments.configs import SysidConfig, SysidPlanConfig
from superball.io.figures import pyplot
from superball.io.runfolder import atomic_write, meta, write_json, write_text
from superball.model import get_robot, to_yaml
from superball.physics.mjcf import World, stable_physics_dt
from superball.physics.mujoco_sim import Simulator
from superball.physics.terrain import terrain_from_spec
from superball.sysid import (
    KINDS,
    Evaluator,
    FitResult,
    Problem,
    apply,
    assess,
    chunks,
    fit,
    parse_params,
    read_recording,
    simulate,
)
from superball.sysid.identify import errors, finite_or_none


def robot_size(robot) -> float:
    """The robot's diameter [m]: the largest distance between two nodes of its design geometry."""
    p = robot.node_positions
    return float(np.sqrt(((p[:, None] - p[None]) ** 2).sum(axis=2)).max())


def _problem(paths, robot, world, terrain, params, args: SysidConfig) -> Problem:
    recs = tuple(read_recording(p, robot, args.position_noise) for p in paths)
    parts = chunks(recs, args.chunk)
    if not parts:
        raise UserError(f"{', '.join(map(str, paths))}: no chunk of --chunk {args.chunk:g} s with finite samples "
                        "fits in these logs; give longer logs or a shorter --chunk")  # fmt: skip
    return Problem(
        robot,
        world,
        terrain,
        params,
        recs,
        parts,
        args.start_window,
        args.velocity_noise,
        args.seed,
        fit_starts=args.start_states == "fitted",
    )


def cmd_sysid(args: SysidConfig) -> int:
    robot = get_robot(args.robot)
    terrain = terrain_from_spec(args.terrain)
    world = World(physics_dt=stable_physics_dt(robot))
    params = parse_params(args.params, robot, world)
    overlap = set(map(str, args.logs)) & set(map(str, args.held_out))
    if overlap:
        raise UserError(f"--held-out {sorted(overlap)[0]}: also a log to fit; a held-out log must be another one")
    problem = _problem(args.logs, robot, world, terrain, params, args)
    held = _problem(args.held_out, robot, world, terrain, params, args) if args.held_out else None
    out = Path(args.out)
    out.mkdir(parents=True, exist_ok=True)
    say = None if args.quiet else (lambda line: print(f"  {line}", file=sys.stderr))
    result = fit(problem, workers=args.workers, max_iter=args.max_iter, replicates_n=args.bootstrap, progress=say)
    report = write_outputs(out, args, problem, held, result)
    print_summary(report, out)
    return 0


def write_outputs(out: Path, args: SysidConfig, problem: Problem, held: Problem | None, result: FitResult) -> dict:
    """robot.yaml, world.json, report.json, report.html and the figures of a fit; returns the report."""
    robot, x0, x = problem.robot, problem.nominal, result.values
    fitted, world, _ = apply(problem.params, x, robot, problem.world, problem.terrain)
    fitted = replace(fitted, name=f"{robot.name}-identified", description=f"{robot.name} identified by superball "
                     f"sysid from {len(problem.recordings)} log(s)", ring=robot.ring, start_face=robot.start_face)  # fmt: skip
    atomic_write(out / "robot.yaml", lambda p: p.write_text(to_yaml(fitted)))
    get_robot(str(out / "robot.yaml"))  # the identified robot loads as every --robot does
    ground = {k: getattr(world, k) for k in ("cap_friction", "rolling_friction", "contact_timeconst")}
    write_json(out / "world.json", {"world": ground, "note": "ground settings (World), not part of the robot file"})
    size = robot_size(robot)
    before, after = errors(problem, x0), errors(problem, x)
    report: dict = {
        "robot": robot.name, "robot_source": robot.source, "logs": [str(p) for p in args.logs],
        "log_kinds": [r.kind for r in problem.recordings], "chunk_s": args.chunk, "position_noise_m": args.position_noise,
        "start_window": args.start_window, "velocity_noise_m_s": args.velocity_noise, "bootstrap": args.bootstrap,
        "start_states": args.start_states,
        "seed": args.seed, "robot_size_m": size, "fit": result.as_dict(),
        "chunk_rms_before_m": [float(np.sqrt(np.mean(e**2))) for e in before],
        "chunk_rms_after_m": [float(np.sqrt(np.mean(e**2))) for e in after],
        "files": ["robot.yaml", "world.json", "report.json", "report.html", "residuals.png", "params.png"],
    }  # fmt: skip
    held_errors = None
    if held is not None:
        hb, ha = errors(held, x0), errors(held, x)
        rb, ra = (float(np.sqrt(np.mean(np.concatenate(e) ** 2))) for e in (hb, ha))
        report["held_out"] = {"logs": [str(p) for p in args.held_out], "chunks": len(held.chunks),
                              "rms_before_m": rb, "rms_after_m": ra, "rms_before_share": rb / size,
                              "rms_after_share": ra / size}  # fmt: skip
        held_errors = (hb, ha)
        report["files"].append("heldout.png")
    report["meta"] = meta()
    plot_residuals(out / "residuals.png", problem, before, after)
    plot_params(out / "params.png", result)
    if held is not None and held_errors is not None:
        plot_heldout(out / "heldout.png", held, *held_errors, size)
    write_json(out / "report.json", report, indent=2)
    write_text(out / "report.html", report_html(report, out))
    return report


def plot_residuals(path: Path, problem: Problem, before, after) -> None:
    """RMS node-position error of each chunk, with the model's values and the identified ones."""
    plt = pyplot()
    fig, ax = plt.subplots(figsize=(8, 3.8))
    t = [float(problem.recordings[c.recording].time[c.start]) + 1000 * c.recording for c in problem.chunks]
    k = np.arange(len(t))
    ax.bar(k - 0.2, [np.sqrt(np.mean(e**2)) * 100 for e in before], 0.4, label="model's values", color="tab:gray")
    ax.bar(k + 0.2, [np.sqrt(np.mean(e**2)) * 100 for e in after], 0.4, label="identified", color="tab:blue")
    ax.set_xlabel("chunk (in log order)")
    ax.set_ylabel("RMS node-position error [cm]")
    ax.set_title("Prediction error per shooting chunk, before and after identification")
    ax.legend()
    ax.grid(alpha=0.3, axis="y")
    fig.tight_layout()
    fig.savefig(path, dpi=100)
    plt.close(fig)


def plot_params(path: Path, result: FitResult) -> None:
    """Each parameter within its bounds: the model's value, the identified value and its 95 % interval."""
    plt = pyplot()
    n = len(result.params)
    fig, ax = plt.subplots(figsize=(8, 0.5 * n + 1.6))
    for i, p in enumerate(result.params):

        def u(v: float, p=p) -> float:
            return (v - p.low) / (p.high - p.low)

        ax.plot([0, 1], [i, i], color="0.85", lw=6, solid_capstyle="butt")
        ax.plot(u(p.nominal), i, "k|", ms=14, mew=2, label="model's value" if i == 0 else None)
        if p.interval is not None:
            lo, hi = (float(np.clip(u(v), 0, 1)) for v in p.interval)
            ax.plot([lo, hi], [i, i], color="tab:blue", lw=3, label="95 % interval" if i == 0 else None)
        marker = "o" if p.confident else "x"
        ax.plot(u(p.value), i, marker, color="tab:blue" if p.confident else "tab:red", ms=7,
                label=None)  # fmt: skip
        ax.text(1.02, i, f"{p.value:.4g} {p.unit if p.unit != '1' else ''} ({p.status})", va="center", fontsize=8)
    ax.set_yticks(range(n), [p.name for p in result.params])
    ax.set_xlim(-0.02, 1.6)
    ax.set_xticks([0, 0.5, 1], ["lower bound", "middle", "upper bound"])
    ax.set_title("Identified parameters within their bounds (o identified, x not confident)")
    ax.legend(loc="lower right", fontsize=8)
    ax.invert_yaxis()
    fig.tight_layout()
    fig.savefig(path, dpi=100)
    plt.close(fig)


def plot_heldout(path: Path, held: Problem, before, after, size: float) -> None:
    """The identified model on held-out logs: RMS node-position error along the prediction horizon."""
    plt = pyplot()
    fig, ax = plt.subplots(figsize=(7, 4))
    dt = held.recordings[0].dt
    for errs, label, colour in ((before, "model's values", "tab:gray"), (after, "identified", "tab:blue")):
        steps = min(len(e) for e in errs)
        e = np.sqrt(np.mean(np.stack([x[:steps] for x in errs]) ** 2, axis=0))
        ax.plot(dt * np.arange(1, steps + 1), 100 * e, "o-", color=colour, label=label)
    ax.set_xlabel("time since the chunk's recorded start [s]")
    ax.set_ylabel("RMS node-position error [cm]")
    ax.set_title(f"Held-out logs: prediction error (robot diameter {size:.2f} m)")
    ax.legend()
    ax.grid(alpha=0.3)
    fig.tight_layout()
    fig.savefig(path, dpi=100)
    plt.close(fig)


def _img(out: Path, name: str) -> str:
    data = base64.b64encode((out / name).read_bytes()).decode()
    return f'<img alt="{name}" src="data:image/png;base64,{data}" style="max-width:100%">'


def report_html(report: dict, out: Path) -> str:
    """A self-contained HTML page (figures embedded, no scripts, fonts or styles from the network)."""
    f = report["fit"]
    rows = []
    for p in f["params"]:
        ci = "-" if p["interval95"] is None else f"{p['interval95'][0]:.4g} … {p['interval95'][1]:.4g}"
        why = p["excitation"] + (
            f" (confounded with {', '.join(p['confounded_with'])})" if p["confounded_with"] else ""
        )
        rows.append(f"<tr><td>{html.escape(p['name'])}</td><td>{p['unit']}</td><td>{p['nominal']:.4g}</td>"
                    f"<td>{p['value']:.4g}</td><td>{ci}</td><td>{html.escape(p['status'])}</td>"
                    f"<td>{html.escape(why)}</td></tr>")  # fmt: skip
    held = report.get("held_out")
    held_html = ""
    if held:
        held_html = (f"<h2>Held-out logs</h2><p>{len(held['logs'])} log(s), {held['chunks']} chunks: RMS node-position "
                     f"error {held['rms_before_m'] * 100:.2f} cm ({held['rms_before_share']:.2%} of the robot's "
                     f"diameter) with the model's values, {held['rms_after_m'] * 100:.2f} cm "
                     f"({held['rms_after_share']:.2%}) identified.</p>{_img(out, 'heldout.png')}")  # fmt: skip
    verdict = ("<p><b>The residuals stay above the stated noise</b> (reduced chi-square "
               f"{f['chi2_after']:.3g}): the model lacks an effect, or the logs' positions are noisier than stated; "
               f"{f['unexplained']:.1%} of the starting residual power is left unexplained, and the values are "
               "effective, not physical.</p>") if f["lacks_effect"] else ""  # fmt: skip
    return f"""<!DOCTYPE html>
<html lang="en"><head><meta charset="utf-8"><title>superball sysid: {html.escape(report["robot"])}</title>
<style>body{{font-family:sans-serif;max-width:60em;margin:auto}}td,th{{padding:2px 8px;text-align:left}}
table{{border-collapse:collapse}}tr:nth-child(even){{background:#f3f3f3}}</style></head><body>
<h1>System identification of {html.escape(report["robot"])}</h1>
<p>{len(report["logs"])} log(s) ({html.escape(", ".join(sorted(set(report["log_kinds"]))))}), {f["chunks"]} chunks of
{report["chunk_s"]:g} s. RMS node-position error {f["residual_rms_before_m"] * 100:.2f} cm with the model's values,
{f["residual_rms_after_m"] * 100:.2f} cm identified (reduced chi-square {f["chi2_before"]:.3g} → {f["chi2_after"]:.3g}
at {report["position_noise_m"] * 1000:g} mm stated noise); {f["iterations"]} iterations, {f["evaluations"]}
evaluations, {f["wall_s"]:.1f} s.</p>{verdict}
<table><tr><th>parameter</th><th>unit</th><th>model</th><th>identified</th><th>95 % interval</th><th>status</th>
<th>what would show it</th></tr>
{"".join(rows)}</table>
{_img(out, "params.png")}{_img(out, "residuals.png")}{held_html}
</body></html>
"""


def print_summary(report: dict, out: Path) -> None:
    f = report["fit"]
    print(f"{'parameter':24s} {'model':>9s} {'identified':>11s} {'95 % interval':>23s}  status")
    for p in f["params"]:
        ci = "" if p["interval95"] is None else f"{p['interval95'][0]:10.4g} … {p['interval95'][1]:<10.4g}"
        print(f"{p['name']:24s} {p['nominal']:9.4g} {p['value']:11.4g} {ci:>23s}  {p['status']}")
        if p["status"] == "conditional":
            print(f"{'':24s} right if {', '.join(p['confounded_with'])} is (held at the model's value)")
        elif not p["confident"] and p["excitation"]:
            partners = f" (confounded with {', '.join(p['confounded_with'])})" if p["confounded_with"] else ""
            print(f"{'':24s} needs {p['excitation']}{partners}")
    print(f"{f['chunks']} chunks: RMS error {f['residual_rms_before_m'] * 100:.2f} -> {f['residual_rms_after_m'] * 100:.2f} "
          f"cm, reduced chi-square {f['chi2_before']:.3g} -> {f['chi2_after']:.3g}; {f['iterations']} iterations, "
          f"{f['wall_s']:.1f} s")  # fmt: skip
    if f["lacks_effect"]:
        print(f"warning: the residuals stay above the stated noise (reduced chi-square {f['chi2_after']:.3g}): the model "
              f"lacks an effect, or the logs' positions are noisier than stated; {f['unexplained']:.1%} of the residual "
              "is unexplained, and the values are effective, not physical")  # fmt: skip
    if "held_out" in report:
        h = report["held_out"]
        print(f"held out: RMS error {h['rms_before_m'] * 100:.2f} -> {h['rms_after_m'] * 100:.2f} cm "
              f"({h['rms_before_share']:.2%} -> {h['rms_after_share']:.2%} of the robot's diameter)")  # fmt: skip
    print(f"-> {out}/robot.yaml, world.json, report.json, report.html, figures")


# ---- planning the logs ---------------------------------------------------------------------------------------------
def plan_candidate(spec: str, robot, world, terrain, params, cfg: SysidPlanConfig) -> dict:
    """One candidate motion of ``superball sysid-plan``: simulated on the nominal model for ``cfg.duration`` s, its
    peak cable tension, and what a log of it would tell about each parameter (the fit's own identifiability
    analysis, on the simulated log with the stated noise)."""
    controller = make_controller(spec, robot)
    peak = run_controller(Simulator(robot, terrain, world), controller, cfg.duration, {"seed": cfg.seed}).peak_tension
    controller = make_controller(spec, robot)
    rec = simulate(Simulator(robot, terrain, world), controller, cfg.duration, seed=cfg.seed, source=spec)
    rec = rec.with_noise(cfg.position_noise, cfg.velocity_noise, cfg.seed)
    parts = chunks((rec,), cfg.chunk)
    if not parts:
        raise UserError(f"--duration {cfg.duration:g}: no chunk of --chunk {cfg.chunk:g} s fits; give a longer log")
    problem = Problem(robot, world, terrain, params, (rec,), parts, velocity_std=cfg.velocity_noise, seed=cfg.seed)
    with Evaluator(problem, cfg.workers) as ev:
        ident = assess(problem, ev).identifiability
    rel = [float(s / p.span) for s, p in zip(ident.predicted_std, params)]
    # the score: parameters determined first, then how well (the mean log of each predicted error per span)
    score = (int(ident.identifiable.sum()), -float(np.mean(np.log10(np.clip(rel, 1e-6, 1e3)))))
    safe = not np.isfinite(robot.safe_limit) or peak <= robot.safe_limit
    return {"controller": spec, "peak_tension_N": float(peak), "safe": bool(safe), "chunks": len(parts),
            "identifiable": [p.name for p, ok in zip(params, ident.identifiable) if ok],
            "params": [{"name": p.name, "unit": p.unit, "predicted_std": finite_or_none(float(s)), "per_span": finite_or_none(r),
                        "identifiable": bool(ok), "partners": list(partners),
                        "needs": "" if ok else KINDS[p.kind].excitation}
                       for p, s, r, ok, partners in zip(params, ident.predicted_std, rel, ident.identifiable,
                                                        ident.partners)],
            "score": [score[0], score[1]]}  # fmt: skip


def cmd_sysid_plan(args: SysidPlanConfig) -> int:
    robot = get_robot(args.robot)
    terrain = terrain_from_spec(args.terrain)
    world = World(physics_dt=stable_physics_dt(robot))
    params = parse_params(args.params, robot, world)
    specs = [c.strip() for c in args.candidates.split(";") if c.strip()]
    if not specs:
        raise UserError(f"--candidates {args.candidates!r}: give controller specs separated by ';'")
    for spec in specs:  # every spec checked before the first simulation
        try:
            make_controller(spec, robot)
        except UserError as e:
            raise UserError(f"--candidates: {e}") from None
    rows = []
    for k, spec in enumerate(specs):
        if not args.quiet:
            print(f"  [{k + 1}/{len(specs)}] {spec}", file=sys.stderr)
        rows.append(plan_candidate(spec, robot, world, terrain, params, args))
    ranked = sorted(rows, key=lambda r: (not r["safe"], [-r["score"][0], -r["score"][1]]))
    best = ranked[0]
    record = (f"superball sim --robot {args.robot} --terrain {args.terrain} --controller '{best['controller']}' "
              f"--duration {args.duration:g} --out runs/excite")  # fmt: skip
    out = Path(args.out)
    out.mkdir(parents=True, exist_ok=True)
    report = {"robot": robot.name, "params": [p.name for p in params], "duration_s": args.duration,
              "position_noise_m": args.position_noise, "velocity_noise_m_s": args.velocity_noise, "seed": args.seed,
              "safe_tension_N": robot.safe_limit if np.isfinite(robot.safe_limit) else None,
              "candidates": ranked, "best": best["controller"], "record": record, "meta": meta()}  # fmt: skip
    write_json(out / "plan.json", report, indent=1)
    names = [p.name for p in params]
    width = max(len(r["controller"]) for r in ranked)
    print(f"{'motion':{width}s}  peak [N]  " + "  ".join(f"{n[:14]:>14s}" for n in names))
    for r in ranked:
        cells = []
        for q in r["params"]:
            cells.append(f"{'—' if q['per_span'] is None else format(q['per_span'], '.2%'):>13s}"
                         f"{'*' if q['identifiable'] else ' '}")  # fmt: skip
        flag = "" if r["safe"] else "  over the safe tension"
        print(f"{r['controller']:{width}s}  {r['peak_tension_N']:8.0f}  " + "  ".join(cells) + flag)
    print(f"(each cell: the predicted 1-sigma error of that parameter per its span from a {args.duration:g} s log; "
          "* = determined)")  # fmt: skip
    print(f"best: {best['controller']} determines {len(best['identifiable'])} of {len(params)}"
          + ("" if best["safe"] else " (no candidate stays under the safe tension)"))  # fmt: skip
    for q in best["params"]:
        if q["identifiable"]:
            continue
        others = [r["controller"] for r in ranked if r["safe"] and q["name"] in r["identifiable"]]
        if others:
            print(f"  {q['name']}: determined by {others[0]} instead (record both: superball sysid fits several logs)")
        else:
            print(f"  {q['name']}: no candidate determines it; it needs {q['needs']}")
    print(f"record it: {record}  (on a robot: drive it with that controller and log it) -> {out}/plan.json")
    return 0
