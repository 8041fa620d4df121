"""The paper's Figs. 3-6 as PNG files, from a run's recorded signals."""
from __future__ import annotations

from pathlib import Path

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402
import numpy as np  # noqa: E402

from hsi_cosim.engine.signals import Signal  # noqa: E402
from hsi_cosim.paper.analysis import Trajectory  # noqa: E402
from hsi_cosim.paper.system import PaperSystem  # noqa: E402

TASK_LABELS = ("task 1: mean x [m]", "task 2: mean y [m]", "task 3: variance [m$^2$]")


def _save(fig: plt.Figure, path: Path, partial: str | None = None) -> Path:
    if partial:  # a failed or interrupted run: say so, and keep a blow-up at its end from setting the axes
        note = f"PARTIAL RUN: {partial}"
        title = fig._suptitle  # matplotlib keeps the suptitle there; 3.7 has no getter
        if title is not None:
            title.set_text(f"{title.get_text()}\n{note}")
        else:
            fig.axes[0].set_title(f"{fig.axes[0].get_title()}\n{note}")
        for ax in fig.axes:
            _robust_limits(ax)
    if fig.get_layout_engine() is None:
        fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)
    return path


def _robust_limits(ax: plt.Axes) -> None:
    """y limits from the data drawn before the last 2 % of the time axis (a blow-up there is clipped)."""
    data = []
    for line in ax.get_lines():
        x, y = np.asarray(line.get_xdata(), dtype=float), np.asarray(line.get_ydata(), dtype=float)
        if len(x) > 2:
            cut = x[0] + 0.98 * (x[-1] - x[0])
            data.append(y[(x <= cut) & np.isfinite(y)])
    data = np.concatenate(data) if data else np.zeros(0)
    if ax.get_aspect() == 1.0 or data.size < 10:  # the snapshots keep their own frame
        return
    lo, hi = data.min(), data.max()
    pad = 0.1 * (hi - lo) or 1.0
    ax.set_ylim(lo - pad, hi + pad)


def task_functions(system: PaperSystem, tr: Trajectory, path: Path, partial: str | None = None) -> Path:
    """Fig. 3: each task function of the master (scaled by alpha) and of the swarm."""
    fig, axes = plt.subplots(3, 1, figsize=(8, 7), sharex=True)
    for i, ax in enumerate(axes):
        ax.plot(tr.t, system.alpha * tr.X_l[:, i], label=r"master $\alpha X_l$")
        ax.plot(tr.t, tr.X_r[:, i], "--", label=r"swarm $X_r$")
        ax.set_ylabel(TASK_LABELS[i])
        ax.grid(alpha=0.3)
    axes[0].legend(loc="best")
    axes[-1].set_xlabel("time [s]")
    fig.suptitle("Teleoperation task functions (Fig. 3)")
    return _save(fig, path, partial)


def tracking_errors(system: PaperSystem, tr: Trajectory, path: Path, partial: str | None = None) -> Path:
    """Fig. 4: scaled tracking errors alpha X_l - X_r."""
    fig, ax = plt.subplots(figsize=(8, 4))
    for i in range(tr.error.shape[1]):
        ax.plot(tr.t, tr.error[:, i], label=TASK_LABELS[i])
    ax.set_xlabel("time [s]")
    ax.set_ylabel(r"$\alpha X_l - X_r$ [m; variance: m$^2$]")
    ax.grid(alpha=0.3)
    ax.legend()
    ax.set_title("Scaled tracking errors (Fig. 4)")
    return _save(fig, path, partial)


def _obstacles(ax: plt.Axes, system: PaperSystem) -> None:
    for c, R, r in zip(system.centres, system.R_o, system.r_o):
        ax.add_patch(plt.Circle(c[:2], r, fill=False, color="k", lw=1.5))
        ax.add_patch(plt.Circle(c[:2], R, fill=False, color="k", ls="--", lw=1.0))


def snapshots(system: PaperSystem, tr: Trajectory, path: Path, partial: str | None = None) -> Path:
    """Fig. 5: the robots at several times, obstacles with r_o solid and R_o dashed."""
    t, P = tr.t, tr.P
    marks = [s for s, _ in system.segments] + [t[-1]] if system.segments else list(np.linspace(t[0], t[-1], 6))
    marks = sorted({float(t[0]), *marks})
    ks = sorted({int(np.argmin(np.abs(t - m))) for m in marks})
    xy = P[..., :2].reshape(-1, 2)
    # a partial run's frame leaves out the last positions of a blow-up
    p_lo, p_hi = np.percentile(xy, [0.5, 99.5], axis=0) if partial else (xy.min(axis=0), xy.max(axis=0))
    lo = np.minimum(p_lo, (system.centres[:, :2] - system.R_o[:, None]).min(axis=0)) - 5
    hi = np.maximum(p_hi, (system.centres[:, :2] + system.R_o[:, None]).max(axis=0)) + 5
    ncol = 3
    nrow = int(np.ceil(len(ks) / ncol))
    fig, axes = plt.subplots(nrow, ncol, figsize=(4.2 * ncol, 3.4 * nrow), squeeze=False, layout="constrained")
    span = hi - lo
    outside = np.any((P[..., :2] < lo - span) | (P[..., :2] > hi + span), axis=2)
    P = np.where(outside[..., None], np.nan, P)  # far outside the frame: not drawn (it would break the layout)
    for ax, k in zip(axes.flat, ks):
        _obstacles(ax, system)
        ax.plot(P[: k + 1, :, 0], P[: k + 1, :, 1], color="0.8", lw=0.6)
        ax.plot(P[k, :, 0], P[k, :, 1], "o", ms=5)
        ax.plot(*P[k, :, :2].mean(axis=0), "k+", ms=9)
        ax.set_title(f"t = {t[k]:.1f} s")
        ax.set_xlim(lo[0], hi[0])
        ax.set_ylim(lo[1], hi[1])
        ax.set_aspect("equal")
        ax.set_xlabel("x [m]")
        ax.set_ylabel("y [m]")
        ax.grid(alpha=0.3)
    for ax in list(axes.flat)[len(ks):]:
        fig.delaxes(ax)
    fig.suptitle("Swarm snapshots (Fig. 5): r_o solid, R_o dashed, + centroid")
    return _save(fig, path, partial)


def obstacle_distances(system: PaperSystem, tr: Trajectory, path: Path, partial: str | None = None) -> Path:
    """Fig. 6: each robot's distance to the largest obstacle's centre."""
    t, P = tr.t, tr.P
    j = int(np.argmax(system.R_o))
    d = np.linalg.norm(P - system.centres[j], axis=2)
    fig, ax = plt.subplots(figsize=(8, 4))
    ax.plot(t, d, lw=1.0)
    ax.axhline(system.r_o[j], color="k", lw=1.5, label=f"r_o = {system.r_o[j]:g}")
    ax.axhline(system.R_o[j], color="k", ls="--", lw=1.0, label=f"R_o = {system.R_o[j]:g}")
    ax.set_ylim(0, 1.05 * max(float(np.max(d)), system.R_o[j]))  # every robot's whole curve
    ax.set_xlabel("time [s]")
    ax.set_ylabel("distance to the obstacle's centre [m]")
    ax.set_title(f"Robot distances to the largest obstacle at {system.centres[j].tolist()} (Fig. 6)")
    ax.legend()
    ax.grid(alpha=0.3)
    return _save(fig, path, partial)


def storage(t: np.ndarray, cols: list[Signal], v: np.ndarray, path: Path, partial: str | None = None) -> Path:
    """The storage functional V(t) of eq. (14), W(t) of eq. (19) and the energy E(t) the human supplied."""
    fig, ax = plt.subplots(figsize=(8, 4))
    ax.plot(t, v[:, cols.index(Signal("storage", "V"))], label="V (14)")
    ax.plot(t, v[:, cols.index(Signal("storage", "W"))], "--", label=r"W = V - E (19)")
    ax.plot(t, v[:, cols.index(Signal("storage", "E"))], ":", label=r"E = $\alpha \int_0^t F_l^T p_l$ (supplied)")
    ax.set_xlabel("time [s]")
    ax.set_ylabel("storage [J]")
    ax.grid(alpha=0.3)
    ax.legend()
    ax.set_title("Storage functional: non-increasing without human force (Theorem 3.1)")
    return _save(fig, path, partial)


def paper_figures(system: PaperSystem, trajectory: Trajectory, cols: list[Signal], v: np.ndarray, out: Path,
                  partial: str | None = None) -> list[Path]:
    """Write Figs. 3-6 (and fig_storage.png when V was recorded) into out, from the run's trajectory and (for the
    storage) its recorded values.

    ``partial`` describes how a run that did not complete ended; the figures say so, draw the rows
    whose values are all finite, and take their axes from the bulk of the data.
    """
    keep = np.all(np.isfinite(v), axis=1) & np.isfinite(trajectory.t)
    tr, v = trajectory.rows(keep), v[keep]
    extra = [storage(tr.t, cols, v, out / "fig_storage.png", partial)] if Signal("storage", "V") in cols else []
    return extra + [
        task_functions(system, tr, out / "fig3_task_functions.png", partial),
        tracking_errors(system, tr, out / "fig4_tracking_errors.png", partial),
        snapshots(system, tr, out / "fig5_snapshots.png", partial),
        obstacle_distances(system, tr, out / "fig6_obstacle_distances.png", partial),
    ]
