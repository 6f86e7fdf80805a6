"""PNG plots of a simulated flight, like the paper's Figs. 6, 9 and 10 (matplotlib, Agg)."""

from __future__ import annotations

from pathlib import Path

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt
import numpy as np

from groundstation.sim.closed_loop import SimRun


def plot_run(run: SimRun, title: str, out_dir: Path, stem: str) -> list[Path]:
    """Tensions against the reference, and tension / sector / position tracking errors."""
    out_dir.mkdir(parents=True, exist_ok=True)
    n = run.u.shape[1] // 2
    colors = plt.rcParams["axes.prop_cycle"].by_key()["color"]
    paths = []

    fig, ax = plt.subplots(figsize=(8, 4.5))
    for i in range(n):
        c = colors[i % len(colors)]
        ax.plot(run.t_s, run.u[:, 2 * i], color=c, lw=1.0, label=f"T{i + 1}")
        ax.plot(run.t_s, run.u_ref[:, 2 * i], color=c, lw=1.0, ls="--")
    ax.set(xlabel="time (s)", ylabel="cable tension (N)", title=f"{title}: tensions (dashed: plan)")
    ax.legend(ncol=n, fontsize=8)
    ax.grid(alpha=0.3)
    paths.append(_save(fig, out_dir / f"{stem}_tensions.png"))

    fig, axes = plt.subplots(3, 1, figsize=(8, 8), sharex=True)
    du = run.u - run.u_ref
    for i in range(n):
        axes[0].plot(run.t_s, du[:, 2 * i], lw=0.9, label=f"cable {i + 1}")
        axes[1].plot(run.t_s, np.degrees(du[:, 2 * i + 1]), lw=0.9)
    err = run.x[:, 0:3] - run.x_ref[:, 0:3]
    for j, axis in enumerate("NED"):
        axes[2].plot(run.t_s, err[:, j], lw=0.9, label=axis)
    axes[0].set(ylabel="δT (N)", title=f"{title}: tracking errors")
    axes[1].set(ylabel="δβ (deg)")
    axes[2].set(ylabel="δp (m)", xlabel="time (s)")
    axes[0].legend(ncol=n, fontsize=8)
    axes[2].legend(ncol=3, fontsize=8)
    for ax in axes:
        ax.grid(alpha=0.3)
    paths.append(_save(fig, out_dir / f"{stem}_tracking_error.png"))
    return paths


def _save(fig, path: Path) -> Path:
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)
    return path
