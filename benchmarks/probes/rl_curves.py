"""Learning curves of several ``superball rl train`` runs in one figure (the issue-18 note's figure).

    python benchmarks/probes/rl_curves.py OUT.png LABEL=RUN/curve.csv [LABEL=RUN/curve.csv ...] [--offset LABEL=STEPS]
        [--eval] [--title TEXT] [--legend LOC]

``--offset`` shifts a run that started from another's policy (``--init``) by the steps before it. ``--eval`` plots
the in-run evaluations (``rl train --eval-every``: deterministic policy, ring faces) instead of the training return.
"""

from __future__ import annotations

import argparse
import math

from superball.io.figures import pyplot
from superball.learning.rl import read_curve


def main() -> None:
    p = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("out", help="PNG to write")
    p.add_argument("runs", nargs="+", help="LABEL=PATH of a curve.csv")
    p.add_argument("--offset", action="append", default=[], help="LABEL=STEPS: environment steps before the run")
    p.add_argument("--eval", action="store_true", help="plot the in-run evaluations (column eval_m)")
    p.add_argument("--title", help="the figure's title (default: one naming PPO and what is plotted)")
    p.add_argument(
        "--legend", default="center right", help="the legend's place, as matplotlib's loc (default: center right)"
    )
    a = p.parse_args()
    offsets = {k: float(v) for k, v in (o.split("=", 1) for o in a.offset)}
    plt = pyplot()
    fig, ax = plt.subplots(figsize=(8, 4.8), dpi=120)
    for spec in a.runs:
        label, path = spec.split("=", 1)
        rows = read_curve(path)
        if a.eval:
            rows = [r for r in rows if math.isfinite(r.get("eval_m", math.nan))]  # the evaluated rows
        x0 = offsets.get(label, 0.0)
        ys = [r["eval_m"] if a.eval else r["m_per_60s"] for r in rows]
        ax.plot([(r["steps"] + x0) / 1e6 for r in rows], ys, marker="s" if a.eval else ".", label=label)
    for y, name in ((25.3, "MDGPS full (thesis)"), (24.1, "MDGPS limited (thesis)")):
        ax.axhline(y, ls="--", lw=1, color="gray")
        ax.text(0.99, y, name, va="bottom", ha="right", fontsize=8, color="gray", transform=ax.get_yaxis_transform())
    if a.eval:
        ax.set(xlabel="environment steps [millions] (0.1 s each)", ylabel="in-run evaluation [m per 60 s]",
               title=a.title or "PPO on superball/Roll-v1: in-run evaluations (deterministic policy, ring faces)")  # fmt: skip
    else:
        ax.set(xlabel="environment steps [millions] (0.1 s each)", ylabel="mean training return [m per 60 s]",
               title=a.title or "PPO on superball/Roll-v1: training return (sampled actions, penalties in)")  # fmt: skip
    ax.grid(alpha=0.3)
    ax.legend(fontsize=8, loc=a.legend)
    fig.tight_layout()
    fig.savefig(a.out)


if __name__ == "__main__":
    main()
