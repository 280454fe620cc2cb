"""Figures: matplotlib with the off-screen Agg backend (runs on machines without a display) and the package's
style sheet (``superball.mplstyle``: colour-blind-safe colours, fonts readable at 100 % zoom, grids, tight bounds)."""

from importlib import resources

STYLE = resources.files("superball.io") / "superball.mplstyle"


def pyplot():
    """``matplotlib.pyplot`` on the Agg backend with the package's style, imported on first use (studies import it
    lazily)."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    plt.style.use(str(STYLE))
    return plt


def paths_figure(groups: dict, out, title: str, cols: int = 3) -> None:
    """One panel per group of ground-plane paths (``name -> [path (n, >=2) [m], ...]``), each path
    drawn from its own start; writes ``out`` (PNG). Nothing is written for no groups."""
    import math

    import numpy as np

    if not groups:
        return
    plt = pyplot()
    cols = min(cols, len(groups))
    rows = math.ceil(len(groups) / cols)
    fig, axes = plt.subplots(rows, cols, figsize=(4 * cols, 3.6 * rows), squeeze=False)
    for ax, (name, paths) in zip(axes.ravel(), groups.items()):
        for p in paths:
            p = np.asarray(p)
            ax.plot(p[:, 0] - p[0, 0], p[:, 1] - p[0, 1], lw=1)
        ax.set_title(name)
        ax.set_xlabel("x [m]")
        ax.set_aspect("equal", adjustable="datalim")
        ax.grid(alpha=0.3)
    for ax in axes.ravel()[len(groups) :]:
        ax.axis("off")
    fig.suptitle(title)
    fig.tight_layout()
    fig.savefig(out, dpi=100)
    plt.close(fig)
