"""The paper's figure for one run: B at iterations 1, 6, 15 and the last, and the best score per iteration.

Each `best_XXXX.png` shows the drawing the scorer saw (same contour, and the
contour or lights drawing as the formation's params say; drawn larger), titled
with its iteration and score; `similarity.png` plots `Formation.history`. Matplotlib runs headless (Agg).
"""

from __future__ import annotations

from pathlib import Path

import numpy as np

from clipswarm_gcs.formation.render import Drawer
from clipswarm_gcs.formation.search import Iteration
from clipswarm_gcs.formation.types import Formation

PAPER_ITERATIONS = (1, 6, 15)
"""Iterations the paper's Fig. 3 shows, besides the last."""
FIGURE_PX = 448


def is_snapshot(step: Iteration) -> bool:
    """Whether an iteration's best goes into a figure: the paper's iterations, and the last."""
    return step.iteration in PAPER_ITERATIONS or step.last


def write_figures(out: Path, formation: Formation, snapshots: dict[int, np.ndarray]) -> list[Path]:
    """best_XXXX.png for every snapshot (iteration -> B's positions) and similarity.png; returns the paths."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    from matplotlib.ticker import MaxNLocator

    out.mkdir(parents=True, exist_ok=True)
    drawer = Drawer(FIGURE_PX, formation.contour,  # type: ignore[arg-type]
                    drawing=formation.params.get("drawing", "contour"))
    written = []
    for it, positions in sorted(snapshots.items()):
        fig, ax = plt.subplots(figsize=(3.2, 3.5), dpi=150)
        ax.imshow(drawer.draw(positions[None]).images[0], cmap="gray", vmin=0, vmax=255)
        ax.set_title(f"it = {it}   score = {formation.history[it - 1]:.4f}", fontsize=9)
        ax.set_axis_off()
        path = out / f"best_{it:04d}.png"
        fig.savefig(path, bbox_inches="tight")
        plt.close(fig)
        written.append(path)

    fig, ax = plt.subplots(figsize=(4.5, 3.2), dpi=150)
    its = np.arange(1, len(formation.history) + 1)
    ax.plot(its, formation.history, color="black", lw=1.2)
    marked = [i for i in snapshots if i <= len(formation.history)]
    ax.plot(marked, [formation.history[i - 1] for i in marked], "o", color="tab:red", ms=4, label="figures")
    ax.xaxis.set_major_locator(MaxNLocator(integer=True))
    ax.set_xlabel("iteration")
    ax.set_ylabel(f"best score ({formation.scorer})")
    ax.set_title(f"\u201c{formation.prompt}\u201d", fontsize=9)
    ax.grid(alpha=0.3)
    ax.legend(fontsize=7, loc="lower right")
    path = out / "similarity.png"
    fig.savefig(path, bbox_inches="tight")
    plt.close(fig)
    return [*written, path]
