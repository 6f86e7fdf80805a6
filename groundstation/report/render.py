"""Render energy reports: text table, Markdown, HTML, PNG plots (Figs. 15 and 18) and JSON."""

from __future__ import annotations

import html
import math
import shutil
import tempfile
from collections.abc import Callable, Sequence
from dataclasses import asdict
from pathlib import Path
from typing import Any

from groundstation.report.energy import EnergyReport
from groundstation.report.tracking import TrackingFigures

POWER_PNG = "power.png"
TENSIONS_PNG = "tensions.png"

# (label, figure field, format) of the scalar rows, in Table 5's order.
SCALAR_ROWS: tuple[tuple[str, str, str], ...] = (
    ("Average cable tension variance (N²)", "avg_tension_variance_n2", ".4f"),
    ("Average individual vehicle power (W)", "avg_individual_power_w", ".2f"),
    ("Average total power (W)", "avg_total_power_w", ".1f"),
    ("Average power std (W)", "avg_power_std_w", ".3f"),
    ("Energy spread, max − min (Wh)", "energy_spread_wh", ".4f"),
    ("Energy std across vehicles (Wh)", "energy_std_wh", ".4f"),
    ("Total energy (Wh)", "total_energy_wh", ".3f"),
    ("Segment duration (s)", "duration_s", ".2f"),
)


# (label, figure of a TrackingFigures, format) of the tracking rows; the swing's are the
# worst cable's.
TRACKING_ROWS: tuple[tuple[str, Callable[[TrackingFigures], float], str], ...] = (
    ("Payload error over FOLLOW_TRAJ, max (m)", lambda t: t.max_error_m, ".3f"),
    ("Payload error over FOLLOW_TRAJ, rms (m)", lambda t: t.rms_error_m, ".3f"),
    ("Sector-angle swing, worst cable (deg)", lambda t: _worst(t, t.swing_deg), ".2f"),
    ("Its largest 0.5–3 Hz peak (Hz)", lambda t: _worst(t, t.swing_peak_hz), ".2f"),
    ("That peak / the band's median", lambda t: _worst(t, t.swing_peak_ratio), ".1f"),
)


def _worst(t: TrackingFigures, values: tuple[float, ...]) -> float:
    return math.nan if t.worst_cable is None else values[t.worst_cable]


def _label(r: EnergyReport, i: int) -> str:
    if r.source:  # the same flight from two battery sources: name the source
        return f"{i}: {r.controller}, {r.source}"
    return f"{i}: {r.controller} ({Path(r.path).name})"


def table_rows(reports: Sequence[EnergyReport]) -> list[list[str]]:
    """Header and rows: one column per report, then (for two) the difference 1 − 2 and %."""
    two = len(reports) == 2
    header = ["Quantity", *(_label(r, i + 1) for i, r in enumerate(reports))]
    if two:
        header += ["Δ (1 − 2)", "Δ / 2"]
    figs = [r.figures for r in reports]
    rows = [header]
    scalars = [(label, [getattr(f, key) for f in figs], fmt) for label, key, fmt in SCALAR_ROWS]
    if all(r.tracking is not None for r in reports):
        scalars += [
            (label, [get(r.tracking) for r in reports], fmt) for label, get, fmt in TRACKING_ROWS
        ]
    for label, vals, fmt in scalars:
        row = [label, *(_cell(v, fmt) for v in vals)]
        if two:
            d = vals[0] - vals[1]
            pct = f"{100 * d / vals[1]:+.1f} %" if vals[1] and math.isfinite(d) else "—"
            row += [_cell(d, "+" + fmt), pct]
        rows.append(row)
    n = max(f.n_vehicles for f in figs)
    for slot in range(n):
        vals = [f.energy_per_vehicle_wh[slot] if slot < f.n_vehicles else None for f in figs]
        row = [f"Energy, vehicle slot {slot} (Wh)"]
        row += ["—" if v is None else _cell(v, ".4f") for v in vals]
        if two:
            a, b = vals
            row += ["—", "—"] if a is None or b is None else [_cell(a - b, "+.4f"), ""]
        rows.append(row)
    return rows


PLAN_COLUMNS: tuple[tuple[str, str, str], ...] = (
    ("Duration (s)", "duration_s", ".2f"),
    ("Tension variance (N²)", "avg_tension_variance_n2", ".4f"),
    ("Avg total power (W)", "avg_total_power_w", ".1f"),
    ("Total energy (Wh)", "total_energy_wh", ".3f"),
)


def plan_rows(reports: Sequence[EnergyReport]) -> list[list[str]]:
    """Header and one row per FOLLOW_TRAJ stay of each report, named by the plan it flew
    (a re-plan made in the air has its own row); only the header if no log names its plans."""
    rows = [["Report", "Plan flown", *(label for label, _, _ in PLAN_COLUMNS)]]
    for i, r in enumerate(reports):
        for f in r.plans:
            rows.append(
                [str(i + 1), f.segment, *(_cell(getattr(f, k), fmt) for _, k, fmt in PLAN_COLUMNS)]
            )
    return rows


# (label, field of a PhaseFigures, format) of the per-phase table's figures; the swing's are
# the worst cable's (its slot has a column of its own, after them)
PHASE_COLUMNS: tuple[tuple[str, str, str], ...] = (
    ("Stays", "stays", "d"),
    ("Time (s)", "duration_s", ".1f"),
    ("Error max (m)", "max_error_m", ".3f"),
    ("Error rms (m)", "rms_error_m", ".3f"),
    ("Swing (deg)", "swing_deg", ".2f"),
    ("Peak (Hz)", "swing_peak_hz", ".2f"),
    ("Peak / median", "swing_peak_ratio", ".1f"),
)


def phase_rows(reports: Sequence[EnergyReport]) -> list[list[str]]:
    """Header and one row per mission state of each report: the payload's error against its
    reference and the commanded sector angles' swing, as they were in that phase."""
    rows = [["Report", "Phase", *(label for label, _, _ in PHASE_COLUMNS), "Worst cable"]]
    for i, r in enumerate(reports):
        for f in r.phases:
            cable = "—" if f.worst_cable is None else str(f.worst_cable + 1)
            cells = [_cell(getattr(f, k), fmt) for _, k, fmt in PHASE_COLUMNS]
            rows.append([str(i + 1), f.state, *cells, cable])
    return rows


# The tables after the main one: (title, rows of the reports, leading text columns).
SIDE_TABLES: tuple[tuple[str, Callable[[Sequence[EnergyReport]], list[list[str]]], int], ...] = (
    ("Plans flown (one row per FOLLOW_TRAJ)", plan_rows, 2),
    ("Per phase: payload error and sector-angle swing", phase_rows, 2),
)


def _side_tables(reports: Sequence[EnergyReport]):
    """(title, rows, leading text columns) of each side table that has a row."""
    for title, rows_of, text_cols in SIDE_TABLES:
        rows = rows_of(reports)
        if len(rows) > 1:
            yield title, rows, text_cols


def _aligned(rows: list[list[str]], text_cols: int = 1) -> list[str]:
    """Columns padded to their widths: the first `text_cols` to the left, the rest right."""
    widths = [max(len(r[c]) for r in rows) for c in range(len(rows[0]))]
    lines = []
    for k, row in enumerate(rows):
        cells = [
            c.ljust(w) if j < text_cols else c.rjust(w)
            for j, (c, w) in enumerate(zip(row, widths, strict=True))
        ]
        lines.append("  ".join(cells))
        if k == 0:
            lines.append("  ".join("-" * w for w in widths))
    return lines


def _cell(value: float, fmt: str) -> str:
    """A figure, or "not measured" where it is NaN (no power without battery current)."""
    return format(value, fmt) if math.isfinite(value) else "not measured"


def _markdown_table(rows: list[list[str]], text_cols: int = 1) -> list[str]:
    align = [":---"] * text_cols + ["---:"] * (len(rows[0]) - text_cols)
    return [
        "| " + " | ".join(rows[0]) + " |",
        "|" + "|".join(align) + "|",
        *("| " + " | ".join(r) + " |" for r in rows[1:]),
    ]


def _html_table(rows: list[list[str]]) -> str:
    esc = html.escape
    head = "".join(f"<th>{esc(c)}</th>" for c in rows[0])
    body = "".join("<tr>" + "".join(f"<td>{esc(c)}</td>" for c in r) + "</tr>\n" for r in rows[1:])
    return f"<table><thead><tr>{head}</tr></thead><tbody>\n{body}</tbody></table>\n"


def fleet_note(reports: Sequence[EnergyReport]) -> list[str]:
    """For flights of different fleet sizes, one line saying how they are compared."""
    sizes = [r.figures.n_vehicles for r in reports]
    if len(set(sizes)) < 2:
        return []
    each = ", ".join(f"[{i + 1}] {n} vehicles" for i, n in enumerate(sizes))
    return [
        f"Fleets differ ({each}): fleet-level figures side by side; the per-vehicle rows and "
        "tension plots show each flight's own vehicles, '—' or 'no cable' where it has none"
    ]


def text_table(reports: Sequence[EnergyReport]) -> str:
    """Aligned plain-text table with a title line per report."""
    lines = [_title(r, i + 1) for i, r in enumerate(reports)] + fleet_note(reports) + [""]
    lines += _aligned(table_rows(reports))
    for title, rows, text_cols in _side_tables(reports):
        lines += ["", title, *_aligned(rows, text_cols)]
    return "\n".join(lines) + "\n"


def _title(r: EnergyReport, i: int) -> str:
    f = r.figures
    note = "" if r.complete else ", log not closed (writer killed?)"
    notes = "".join(f"; NOTE: {n}" for n in r.notes)
    source = f", battery from {r.source}" if r.source else ""
    return (
        f"[{i}] {r.path}{source}: mission {r.mission}, controller {r.controller}, "
        f"{f.segment} {f.duration_s:.2f} s, {f.n_vehicles} vehicles{note}{notes}"
    )


def markdown(reports: Sequence[EnergyReport]) -> str:
    """The report as Markdown, with the PNG plots linked from the same directory."""
    rows = table_rows(reports)
    out = ["# Energy report", ""]
    out += [f"- {_title(r, i + 1)}" for i, r in enumerate(reports)] + [""]
    out += [*fleet_note(reports), ""] if fleet_note(reports) else []
    out += _markdown_table(rows)
    for title, side, text_cols in _side_tables(reports):
        out += ["", f"## {title}", "", *_markdown_table(side, text_cols)]
    out += [
        "",
        "## Total power and power spread (Fig. 18)",
        "",
        f"![power]({POWER_PNG})",
        "",
        "## Commanded cable tensions (Fig. 15)",
        "",
        f"![tensions]({TENSIONS_PNG})",
        "",
    ]
    return "\n".join(out)


def html_page(reports: Sequence[EnergyReport]) -> str:
    """The report as a standalone HTML page."""
    esc = html.escape
    titles = "".join(f"<li>{esc(_title(r, i + 1))}</li>" for i, r in enumerate(reports))
    titles += "".join(f"</ul><p>{esc(line)}</p><ul>" for line in fleet_note(reports))
    side = "".join(
        f"<h2>{esc(title)}</h2>{_html_table(rows)}" for title, rows, _ in _side_tables(reports)
    )
    return f"""<!doctype html>
<html><head><meta charset="utf-8"><title>Energy report</title>
<style>body{{font-family:sans-serif;max-width:70em;margin:auto}}
table{{border-collapse:collapse}}td,th{{border:1px solid #bbb;padding:.2em .6em}}
td:not(:first-child){{text-align:right}}</style></head>
<body><h1>Energy report</h1><ul>{titles}</ul>
{_html_table(table_rows(reports))}{side}
<h2>Total power and power spread (Fig. 18)</h2><img src="{POWER_PNG}" alt="power">
<h2>Commanded cable tensions (Fig. 15)</h2><img src="{TENSIONS_PNG}" alt="tensions">
</body></html>
"""


def _json_number(value):
    """NaN (not measured) as null: JSON has no NaN."""
    if isinstance(value, float) and not math.isfinite(value):
        return None
    if isinstance(value, tuple):
        return [_json_number(v) for v in value]
    return value


def _figures_dict(r: EnergyReport) -> dict[str, Any]:
    return {
        "path": r.path,
        "mission": r.mission,
        "controller": r.controller,
        "complete": r.complete,
        "battery_source": r.source or "MCAP telemetry",
        "notes": list(r.notes),
        **{k: _json_number(v) for k, v in asdict(r.figures).items()},
        "plans": [{k: _json_number(v) for k, v in asdict(f).items()} for f in r.plans],
        "tracking": None
        if r.tracking is None
        else {k: _json_number(v) for k, v in asdict(r.tracking).items()},
        "phases": [{k: _json_number(v) for k, v in asdict(f).items()} for f in r.phases],
    }


def json_object(reports: Sequence[EnergyReport]) -> dict[str, Any]:
    """One report's figures; for two, {"log", "compare", "difference" (log − compare)}."""
    if len(reports) == 1:
        return _figures_dict(reports[0])
    a, b = reports
    diff = {
        key: _json_number(getattr(a.figures, key) - getattr(b.figures, key))
        for key, value in asdict(a.figures).items()
        if isinstance(value, float)
    }
    return {"log": _figures_dict(a), "compare": _figures_dict(b), "difference": diff}


def plot(reports: Sequence[EnergyReport], out_dir: Path) -> None:
    """Write power.png (total power and power std over time) and tensions.png (T_i over time)."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    def lines(ax: Any, series: Callable[[EnergyReport], tuple[Any, Any]]) -> None:
        for i, r in enumerate(reports):
            t, y = series(r)
            ax.plot(t, y, lw=1.2, label=_label(r, i + 1))
        ax.grid(alpha=0.3)

    fig, (ax1, ax2) = plt.subplots(2, 1, figsize=(8, 6), sharex=True)
    if not all(r.power_measured for r in reports):
        ax1.set_title(
            "power not measured in "
            + ", ".join(_label(r, i + 1) for i, r in enumerate(reports) if not r.power_measured),
            fontsize=8,
        )
    lines(ax1, lambda r: (r.grid_t_s, r.total_power_w))
    ax1.set_ylabel("total power (W)")
    ax1.legend(fontsize=8)
    lines(ax2, lambda r: (r.grid_t_s, r.power_std_w))
    ax2.set_ylabel("power std (W)")
    ax2.set_xlabel(f"time from {reports[0].figures.segment} start (s)")
    fig.tight_layout()
    fig.savefig(out_dir / POWER_PNG, dpi=110)
    plt.close(fig)

    n = max(r.figures.n_vehicles for r in reports)
    fig, axes = plt.subplots(n, 1, figsize=(8, 1.8 * n + 1), sharex=True, squeeze=False)
    for slot, ax in enumerate(axes[:, 0]):
        # A smaller fleet has no such cable, a flight that never reached HOVER no commanded
        # tensions: said in the legend.
        notes = [
            f": no cable {slot + 1}"
            if slot >= r.tensions_n.shape[1]
            else ": no commanded tensions"
            if not len(r.tensions_n)
            else ""
            for r in reports
        ]
        missing = [i for i, note in enumerate(notes) if note]
        for i, r in enumerate(reports):
            t, y = ([], []) if i in missing else (r.tension_t_s, r.tensions_n[:, slot])
            ax.plot(t, y, lw=1.2, label=_label(r, i + 1) + notes[i])
        ax.grid(alpha=0.3)
        ax.set_ylabel(f"T{slot + 1} (N)")
        if slot == 0 or missing:
            ax.legend(fontsize=8)
    axes[-1, 0].set_xlabel(f"time from {reports[0].figures.segment} start (s)")
    fig.tight_layout()
    fig.savefig(out_dir / TENSIONS_PNG, dpi=110)
    plt.close(fig)


REPORT_FILES = ("report.md", "report.html", POWER_PNG, TENSIONS_PNG)


def write_report(reports: Sequence[EnergyReport], out_dir: Path) -> list[Path]:
    """Write report.md, report.html and the two PNGs into `out_dir`; returns their paths.

    They are written into a temporary folder beside `out_dir` and moved into place only
    once all are written, so a failure leaves no half-written report (nor a new folder)."""
    created = [d for d in (out_dir.parent, *out_dir.parent.parents) if not d.exists()]
    out_dir.parent.mkdir(parents=True, exist_ok=True)
    tmp = Path(tempfile.mkdtemp(prefix=f".{out_dir.name}.", dir=out_dir.parent))
    done = False
    try:
        plot(reports, tmp)
        (tmp / "report.md").write_text(markdown(reports))
        (tmp / "report.html").write_text(html_page(reports))
        if not out_dir.exists():
            tmp.rename(out_dir)
        else:
            for name in REPORT_FILES:
                (tmp / name).replace(out_dir / name)
        done = True
    finally:
        shutil.rmtree(tmp, ignore_errors=True)
        for d in created if not done else ():  # the folders made for it, deepest first
            d.rmdir()
    return [out_dir / name for name in REPORT_FILES]
