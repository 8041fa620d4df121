"""Heat maps of a sweep's metrics over a 2-D grid (or a 3-D grid as panels)."""
from __future__ import annotations

from pathlib import Path
from typing import Any

HEATMAPS = {  # metric -> (colour-bar label, log scale)
    "final_tracking_error": ("final max |alpha X_l - X_r|", True),
    "peak_tracking_error": ("largest max |alpha X_l - X_r|", True),
    "min_obstacle_clearance": ("smallest obstacle distance - r_o", False),
    "min_inter_robot_distance": ("smallest inter-robot distance", False),
    "max_storage": ("largest storage functional V (14)", True),
    "max_W_rise": ("largest rise of W (19) in one step", True),
    "bounded": ("bounded (1) or diverged (0)", False),
}


def heatmap(rows: list[dict[str, Any]], grid: dict[str, list], metric: str, path: Path) -> None:
    """One metric over a 2-D grid (one panel per value of a third key); failed runs are marked x."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    import numpy as np
    from matplotlib.colors import LogNorm, Normalize

    keys = list(grid)
    xs, ys = grid[keys[0]], grid[keys[1]]
    panels = grid[keys[2]] if len(keys) == 3 else [None]
    Z = np.full((len(panels), len(ys), len(xs)), np.nan)
    for r in rows:
        value = r.get(metric)
        if value is not None and (not r["error"] or metric == "bounded"):
            k = panels.index(r[keys[2]]) if len(keys) == 3 else 0
            Z[k, ys.index(r[keys[1]]), xs.index(r[keys[0]])] = float(value)
    label, log = HEATMAPS[metric]
    finite = Z[np.isfinite(Z)]
    if log:
        finite = finite[finite > 0]
        Z = np.where(Z > 0, Z, np.nan)
    lo, hi = (finite.min(), finite.max()) if finite.size else (0.0, 1.0)
    norm = (LogNorm if log and lo < hi else Normalize)(vmin=lo, vmax=hi if hi > lo else lo + 1)
    fig, axes = plt.subplots(1, len(panels), figsize=(1.2 + 4.2 * len(panels), 4.2), squeeze=False)
    for k, ax in enumerate(axes[0]):
        im = ax.imshow(Z[k], origin="lower", cmap="viridis", norm=norm, aspect="auto")
        for i in range(len(ys)):
            for j in range(len(xs)):
                v = Z[k, i, j]
                ax.text(j, i, "x" if not np.isfinite(v) else f"{v:.2g}", ha="center", va="center", fontsize=7,
                        color="w")
        ax.set_xticks(range(len(xs)), [str(x) for x in xs])
        ax.set_yticks(range(len(ys)), [str(y) for y in ys])
        ax.set_xlabel(keys[0])
        if k == 0:
            ax.set_ylabel(keys[1])
        if panels[k] is not None:
            ax.set_title(f"{keys[2]} = {panels[k]}", fontsize=9)
    fig.colorbar(im, ax=axes[0].tolist(), label=label)
    fig.suptitle(f"{metric} (x: failed run)", fontsize=10)
    fig.savefig(path, dpi=110)
    plt.close(fig)
