"""A study's results: the table (CSV, one row a flight), the summary (Markdown, one row a
cell) and its plots (tracked cost and max tension error against gust level, per controller).

Nothing in them depends on when or where the study ran, so the same study file gives the
same files. They are written only once every flight is done, each through a temporary file.
"""

from __future__ import annotations

import csv
import io
from collections.abc import Sequence
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from groundstation.atomicfile import write_atomic
from groundstation.study.spec import Cell, Study
from groundstation.study.tasks import RunRow

TABLE_NAME = "runs.csv"
SUMMARY_NAME = "summary.md"
PLOTS = {
    "tracked_cost_n2": ("tracked cost ∫var(T)dt (N²)", "tracked_cost_vs_gust.png"),
    "max_tension_error_n": ("max |T − T*| (N)", "max_tension_error_vs_gust.png"),
}


@dataclass(frozen=True)
class CellSummary:
    """Mean and population std over a cell's flights that stayed finite; counts of flights,
    of those that saturated an input and of those that diverged (left out of the figures)."""

    cell: Cell
    flights: int
    saturated: int
    diverged: int
    mean: dict[str, float]
    std: dict[str, float]


def summarise(study: Study, rows: Sequence[RunRow]) -> list[CellSummary]:
    by_cell: dict[Cell, list[RunRow]] = {c: [] for c in study.cells()}
    for row in rows:
        by_cell[row.cell].append(row)
    out = []
    for cell, runs in by_cell.items():
        finite = [r.metrics for r in runs if not r.metrics.diverged]
        mean, std = {}, {}
        for key in (*PLOTS, "max_position_error_m"):
            values = np.array([getattr(m, key) for m in finite])
            mean[key] = float(values.mean()) if finite else float("nan")
            std[key] = float(values.std()) if finite else float("nan")
        out.append(
            CellSummary(
                cell,
                len(runs),
                sum(r.metrics.saturated_steps > 0 for r in runs),
                sum(r.metrics.diverged for r in runs),
                mean,
                std,
            )
        )
    return out


def table_csv(rows: Sequence[RunRow]) -> str:
    """One line a flight; floats in their shortest exact form (repr)."""
    buf = io.StringIO()
    writer = csv.writer(buf, lineterminator="\n")
    writer.writerow(RunRow.columns())
    for row in rows:
        writer.writerow([repr(v) if isinstance(v, float) else v for v in row.values()])
    return buf.getvalue()


def summary_markdown(study: Study, cells: Sequence[CellSummary]) -> str:
    s = study.sim
    control = f"{s.control_hz:g} Hz" if s.control_hz else "every step"
    lines = [
        f"# Study {Path(study.source).stem}",
        "",
        f"{len(cells)} combinations × {study.seeds} seeds (seeds {study.seed0}–"
        f"{study.seed0 + study.seeds - 1}) = {study.runs} flights; RK4 at {s.rate_hz:g} Hz, "
        f"control {control}, {s.weights} Q/R, {s.gains} gains (κ = {s.terminal_weight:g} "
        f"for bryson). Figures are mean ± std over the flights that stayed finite.",
        "",
        "| plan | controller | reference | gust σ (m/s) | hold (s) | tracked cost (N²) "
        "| max \\|δT\\| (N) | max \\|δp\\| (m) | saturated | diverged |",
        "|---|---|---|---:|---:|---:|---:|---:|---:|---:|",
    ]
    for c in cells:
        hold = f"{c.cell.gust_hold_s:g}" if c.cell.gust_hold_s else "step"

        def pm(key: str, fmt: str, c: CellSummary = c) -> str:
            return f"{c.mean[key]:{fmt}} ± {c.std[key]:{fmt}}"

        lines.append(
            f"| {c.cell.plan} | {c.cell.controller} | {c.cell.reference} "
            f"| {c.cell.gust_sigma_mps:g} | {hold} | {pm('tracked_cost_n2', '.3e')} "
            f"| {pm('max_tension_error_n', '.4f')} | {pm('max_position_error_m', '.3f')} "
            f"| {c.saturated}/{c.flights} | {c.diverged}/{c.flights} |"
        )
    lines += ["", *(f"![{label}]({name})" for label, name in PLOTS.values()), ""]
    return "\n".join(lines)


def plot_pngs(
    study: Study, cells: Sequence[CellSummary], out_dir: Path
) -> list[tuple[Path, bytes]]:
    """One PNG per figure (path in `out_dir`, bytes): a panel per plan and gust hold, a line
    per controller and reference, mean with ±1 std bars against gust σ."""
    import matplotlib  # only when the results are written

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    panels = sorted(
        {(c.cell.plan, c.cell.gust_hold_s) for c in cells},
        key=lambda p: (study.plan_names.index(p[0]), p[1]),
    )
    lines = list(dict.fromkeys((c.cell.controller, c.cell.reference) for c in cells))
    paths = []
    for key, (label, name) in PLOTS.items():
        fig, axes = plt.subplots(
            1, len(panels), figsize=(max(6.4, 4.2 * len(panels)), 4.0), squeeze=False, sharey=True
        )
        for ax, (plan, hold) in zip(axes[0], panels, strict=True):
            for ctrl, ref in lines:
                pts = sorted(
                    (c.cell.gust_sigma_mps, c.mean[key], c.std[key])
                    for c in cells
                    if (c.cell.plan, c.cell.gust_hold_s, c.cell.controller, c.cell.reference)
                    == (plan, hold, ctrl, ref)
                )
                if pts:
                    x, y, e = (np.array(v) for v in zip(*pts, strict=True))
                    ax.errorbar(x, y, yerr=e, marker="o", capsize=3, label=f"{ctrl}, {ref}")
            held = f"held {hold:g} s" if hold else "redrawn every step"
            ax.set(title=f"{plan}, gust {held}", xlabel="gust σ per axis (m/s)")
            ax.grid(alpha=0.3)
        axes[0][0].set_ylabel(label)
        if key == "tracked_cost_n2":
            axes[0][0].set_yscale("log")
        axes[0][-1].legend(fontsize=8)
        fig.suptitle(f"Study {Path(study.source).stem}: {label}")
        fig.tight_layout()
        buf = io.BytesIO()
        fig.savefig(buf, format="png", dpi=110, metadata={"Software": None})
        plt.close(fig)
        paths.append((out_dir / name, buf.getvalue()))
    return paths


def write_results(study: Study, rows: Sequence[RunRow], out_dir: Path) -> list[Path]:
    """The table, the summary and the plots in `out_dir` (made if missing); their paths."""
    cells = summarise(study, rows)
    files: list[tuple[Path, bytes]] = [
        (out_dir / TABLE_NAME, table_csv(rows).encode()),
        (out_dir / SUMMARY_NAME, summary_markdown(study, cells).encode()),
        *plot_pngs(study, cells, out_dir),
    ]
    out_dir.mkdir(parents=True, exist_ok=True)
    for path, data in files:
        write_atomic(path, data, 0o644)
    return [p for p, _ in files]
