"""Cooperative co-evolution with historical-average fitness (§6.3.2, Algorithm 1, Fig. 6.10).

One population per actuator (24 for the fully actuated robot); an agent is that actuator's
periodic step signal: ``n_sub`` rest lengths [m] over a period ``period`` [s] (Eq. 6.3), within
L0 (1 +- 0.5) and the motor's stroke. Each generation evaluates ``evaluations`` teams made of one
random agent per population; the team's score (distance of the centre of mass in ``duration`` s,
0 if the episode was infeasible: a cable reached the tension limit or the simulation diverged)
is appended to the history of every member. Then in every population: fitness = mean history,
sort, drop the last ``replace``, copy the first ``replace`` over them, mutate the copies
(Gaussian, ``mutation`` x range, clipped) and clear their history.

The state (populations, histories, the random generator, the best team and the learning curve)
is written to ``state.json`` after every generation and episodes to ``episodes.jsonl``, so
``--resume`` continues exactly where a run stopped.
"""

from __future__ import annotations

import json
import time
from dataclasses import asdict, dataclass
from pathlib import Path

import numpy as np
from tqdm.auto import tqdm

from superball.control.gaits import StepSignals, length_bounds, save_policy
from superball.errors import UserError
from superball.io.figures import pyplot
from superball.io.runfolder import GUARD, guard, write_json, write_text
from superball.learning.executor import EpisodeJob, evaluate
from superball.learning.settings import CoevoConfig
from superball.model import get_robot
from superball.physics.rollout import SimSpec
from superball.thesis import COEVOLUTION_M


@dataclass
class CoevoState:
    """Everything needed to continue a run (JSON-serialisable)."""

    generation: int
    pops: np.ndarray  # (n_motors, population, n_sub) rest lengths [m]
    history: list  # [motor][agent] -> list of scores
    rng: dict
    best: dict  # {"score", "values", "generation"}
    curve: list  # per generation: dict of best/mean score, infeasible rate, wall time

    def to_json(self) -> dict:
        return {"generation": self.generation, "pops": self.pops.tolist(), "history": self.history,
                "rng": self.rng, "best": self.best, "curve": self.curve}  # fmt: skip

    @classmethod
    def from_json(cls, d: dict) -> CoevoState:
        return cls(d["generation"], np.asarray(d["pops"], float), d["history"], d["rng"], d["best"], d["curve"])


def initial_state(cfg: CoevoConfig, lo: np.ndarray, hi: np.ndarray) -> CoevoState:
    rng = np.random.default_rng(cfg.seed)
    n = len(lo)
    pops = lo[:, None, None] + rng.random((n, cfg.population, cfg.n_sub)) * (hi - lo)[:, None, None]
    history: list = [[[] for _ in range(cfg.population)] for _ in range(n)]
    return CoevoState(
        0, pops, history, dict(rng.bit_generator.state), {"score": -1.0, "values": None, "generation": -1}, []
    )


def select_and_mutate(state: CoevoState, cfg: CoevoConfig, lo: np.ndarray, hi: np.ndarray,
                      rng: np.random.Generator) -> None:  # fmt: skip
    """The end-of-generation step of Algorithm 1, in place, for every population."""
    z = cfg.replace
    for m in range(len(state.pops)):
        hist = state.history[m]
        evaluated = [np.mean(h) for h in hist if h]
        neutral = float(np.median(evaluated)) if evaluated else 0.0
        fitness = np.array([np.mean(h) if h else neutral for h in hist])
        order = np.argsort(-fitness, kind="stable")
        pop = state.pops[m][order]
        hist = [hist[i] for i in order]
        if z:
            pop[-z:] = pop[:z]
            pop[-z:] += rng.normal(0.0, cfg.mutation * (hi[m] - lo[m]), pop[-z:].shape)
            pop[-z:] = np.clip(pop[-z:], lo[m], hi[m])
            hist = hist[:-z] + [[] for _ in range(z)]
        state.pops[m] = pop
        state.history[m] = [list(h) for h in hist]


def run(cfg: CoevoConfig, out: str | Path, resume: bool = False, workers: int | None = None,
        ray_address: str | None = None, progress: bool = True, stop_at: float | None = None) -> dict:  # fmt: skip
    """Run (or ``resume``) co-evolution into ``out``; returns the summary (also ``summary.json``).

    ``stop_at`` [m] ends the run early once a team scores that far (used by the benchmark).
    """
    out = Path(out)
    out.mkdir(parents=True, exist_ok=True)
    robot = get_robot(cfg.robot)
    lo, hi = length_bounds(robot)
    spec = SimSpec(robot)
    state_file = out / "state.json"
    ident = {"study": "coevolve", **{k: v for k, v in asdict(cfg).items() if k != "generations"}}
    if resume and state_file.exists():
        guard(out, ident, "a co-evolution run", "resume with the same options")
        state = CoevoState.from_json(json.loads(state_file.read_text()))
    else:
        if state_file.exists():
            raise UserError(f"{out} already holds a co-evolution run; pass --resume to continue it or use a new --out")
        state = initial_state(cfg, lo, hi)
        write_json(out / GUARD, ident)
    rng = np.random.default_rng()
    rng.bit_generator.state = state.rng
    t_start = time.perf_counter() - (state.curve[-1]["wall_s"] if state.curve else 0.0)
    bar = tqdm(total=cfg.generations, initial=state.generation, desc="co-evolution", unit="gen", disable=not progress)
    try:
        while state.generation < cfg.generations:
            g = state.generation
            teams = rng.integers(0, cfg.population, (cfg.evaluations, len(lo)))
            jobs = [EpisodeJob(f"g{g}-{e}", StepSignals(tuple(map(tuple, state.pops[np.arange(len(lo)), t])), cfg.period))
                    for e, t in enumerate(teams)]  # fmt: skip
            outs, failures = evaluate(spec, jobs, cfg.duration, exact_peak=cfg.exact_peak, workers=workers,
                                      ray_address=ray_address, checkpoint=out / "episodes.jsonl", progress=None)  # fmt: skip
            by_key = {o.key: o for o in outs}
            scores = np.array([by_key[j.key].score if j.key in by_key else 0.0 for j in jobs])
            infeasible = np.array([j.key not in by_key or not by_key[j.key].feasible for j in jobs])
            for e, t in enumerate(teams):
                for m, a in enumerate(t):
                    state.history[m][a].append(float(scores[e]))
            e_best = int(np.argmax(scores))
            if scores[e_best] > state.best["score"]:
                state.best = {"score": float(scores[e_best]), "generation": g,
                              "values": state.pops[np.arange(len(lo)), teams[e_best]].tolist()}  # fmt: skip
            select_and_mutate(state, cfg, lo, hi, rng)
            state.generation = g + 1
            state.rng = rng.bit_generator.state
            state.curve.append({"generation": g, "best_m": float(scores.max()), "mean_m": float(scores.mean()),
                                "infeasible_rate": float(infeasible.mean()), "failures": len(failures),
                                "best_so_far_m": state.best["score"], "wall_s": time.perf_counter() - t_start})  # fmt: skip
            write_text(state_file, json.dumps(state.to_json()))
            bar.update(1)
            bar.set_postfix(
                best=f"{scores.max():.1f} m", mean=f"{scores.mean():.1f} m", infeasible=f"{infeasible.mean():.0%}"
            )
            if stop_at is not None and state.best["score"] >= stop_at:
                break
    finally:
        bar.close()
    return _finish(cfg, state, robot, out, workers, ray_address)


def replay_headings(gait: StepSignals, spec: SimSpec, duration: float, n: int = 10, workers=None,
                    ray_address=None) -> list[float]:  # fmt: skip
    """Distances [m] of ``gait`` from ``n`` random start headings (seeds 0..n-1): how robust the
    learned gait is (the fitness used one fixed start, as in the thesis)."""
    jobs = [EpisodeJob(f"yaw{i}", gait, seed=i, reset={"yaw": "random"}) for i in range(n)]
    outs, _ = evaluate(spec, jobs, duration, workers=workers, ray_address=ray_address, progress=None)
    return [o.distance for o in outs]


def _finish(cfg: CoevoConfig, state: CoevoState, robot, out: Path, workers=None, ray_address=None) -> dict:
    headings = []
    if state.best["values"] is not None:
        gait = StepSignals(tuple(map(tuple, state.best["values"])), cfg.period)
        save_policy(out / "best_gait.json", gait, robot.name, distance_m=state.best["score"],
                    generation=state.best["generation"], source="co-evolution")  # fmt: skip
        headings = replay_headings(gait, SimSpec(robot), cfg.duration, workers=workers, ray_address=ray_address)
    curve = state.curve
    reach30 = next((c for c in curve if c["best_so_far_m"] >= 30.0), None)
    summary = {
        "robot": robot.name, "config": asdict(cfg), "generations_run": state.generation,
        "episodes": state.generation * cfg.evaluations,
        "best_distance_m": state.best["score"], "best_generation": state.best["generation"],
        "first_generation": curve[0] if curve else None, "last_generation": curve[-1] if curve else None,
        "reached_30m": {"generation": reach30["generation"], "wall_s": round(reach30["wall_s"], 1)} if reach30 else None,
        "wall_time_s": round(curve[-1]["wall_s"], 1) if curve else 0.0,
        "best_gait_random_headings_m": {"mean": float(np.mean(headings)), "std": float(np.std(headings)),
                                        "all": headings} if headings else None,
        "thesis": {"distance_m": COEVOLUTION_M, "infeasible_rate_end": 0.0},
    }  # fmt: skip
    write_json((out / "summary.json"), summary, indent=1)
    with (out / "curve.csv").open("w") as f:
        f.write("generation,best_m,mean_m,best_so_far_m,infeasible_rate,wall_s\n")
        for c in curve:
            f.write(f"{c['generation']},{c['best_m']:.4f},{c['mean_m']:.4f},{c['best_so_far_m']:.4f},"
                    f"{c['infeasible_rate']:.4f},{c['wall_s']:.2f}\n")  # fmt: skip
    plot_curve(curve, out / "learning_curve.png")
    return summary


def plot_curve(curve: list, path: Path) -> None:
    """Fig. 6.10: distance per generation and the rate of infeasible policies."""
    if not curve:
        return

    plt = pyplot()

    g = [c["generation"] for c in curve]
    fig, ax = plt.subplots(figsize=(8, 4.5))
    ax.plot(g, [c["best_so_far_m"] for c in curve], label="best team so far")
    ax.plot(g, [c["best_m"] for c in curve], lw=0.8, label="best of generation")
    ax.plot(g, [c["mean_m"] for c in curve], lw=0.8, label="mean of generation")
    ax.axhline(COEVOLUTION_M, color="k", ls="--", lw=0.8, label=f"thesis: {COEVOLUTION_M:g} m")
    ax.set_xlabel("generation")
    ax.set_ylabel("distance in 60 s [m]")
    ax2 = ax.twinx()
    ax2.plot(g, [100 * c["infeasible_rate"] for c in curve], color="tab:red", lw=0.8, label="infeasible")
    ax2.set_ylabel("infeasible policies [%]", color="tab:red")
    ax2.set_ylim(0, 100)
    ax.legend(loc="upper left")
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)
