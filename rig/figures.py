"""The paper's figures drawn from a run directory (matplotlib, no display needed):
Fig. 11/12 errors and histograms, Table III histograms, Fig. 13 tracking, Table IV bars.
Each is saved as DIR/figures/NAME.png; the HTML report embeds the same PNGs."""

from __future__ import annotations

import io
from pathlib import Path

import numpy as np
from matplotlib.figure import (
    Figure,  # the object API draws with Agg: no pyplot, no display
)

from .paper import PAPER_TABLE4
from .results import read_json, read_results

TOLERANCE_UM = 2.0
COLOURS = {"pid": "tab:red", "smc": "tab:orange", "smc-ft": "tab:blue"}
LABELS = {"pid": "PID (original)", "smc": "SMC", "smc-ft": "SMC + fine tuning", "stepper": "stepper (open loop)"}


def draw_figures(directory: Path, summary: dict) -> dict[str, bytes]:
    """Every figure this run's plan has, as PNG bytes by name, also written to DIR/figures/."""
    directory = Path(directory)
    drawers = {"fig11": (fig11_errors, fig11_histograms), "random": (random_histograms,),
               "profile": (fig13_tracking,), "tile-scan": (table4_bars,)}.get(summary["plan"], ())
    rows = read_results(directory)
    extras_path = directory / "extras.json"
    extras = read_json(extras_path) if extras_path.exists() else {}
    out = {}
    for draw in drawers:
        figure = draw(rows, summary, extras)
        if figure is None:
            continue
        out[figure.get_label()] = png(figure)
    if out:
        (directory / "figures").mkdir(exist_ok=True)
        for name, data in out.items():
            (directory / "figures" / f"{name}.png").write_bytes(data)
    return out


def png(figure: Figure) -> bytes:
    buffer = io.BytesIO()
    figure.savefig(buffer, format="png", dpi=100)
    return buffer.getvalue()


def _colour(controller: str, i: int) -> str:
    return COLOURS.get(controller, f"C{i}")


def _band(ax, horizontal: bool = True) -> None:
    """The +-2 um tolerance."""
    if horizontal:
        ax.axhspan(-TOLERANCE_UM, TOLERANCE_UM, color="tab:green", alpha=0.12, lw=0)
        for y in (-TOLERANCE_UM, TOLERANCE_UM):
            ax.axhline(y, color="tab:green", ls="--", lw=0.8)
    else:
        for x in (-TOLERANCE_UM, TOLERANCE_UM):
            ax.axvline(x, color="tab:green", ls="--", lw=1.0)


def _controllers(rows, summary: dict) -> list[str]:
    present = set(rows["controller"]) if len(rows) else set()
    return [c for c in summary.get("controllers", {}) if c in present]


def fig11_errors(rows, summary: dict, extras: dict) -> Figure | None:
    controllers = _controllers(rows, summary)
    if not controllers:
        return None
    figure = Figure(figsize=(4.5 * len(controllers), 5.5), layout="constrained", label="fig11-errors")
    axes = figure.subplots(2, len(controllers), sharex=True, sharey=True, squeeze=False)
    limit = max(4.0, float(np.nanpercentile(np.abs(rows["error_um"]), 99.9)) * 1.1)
    for j, controller in enumerate(controllers):
        for i, axis in enumerate(("X", "Y")):
            ax = axes[i][j]
            mine = rows[(rows["controller"] == controller) & (rows["axis"] == axis)]
            _band(ax)
            outside = mine["error_um"].abs() > TOLERANCE_UM
            ax.plot(mine["index"], mine["error_um"], ".", ms=1.5, color=_colour(controller, j), rasterized=True)
            ax.plot(mine["index"][outside], mine["error_um"][outside], ".", ms=2, color="black", rasterized=True)
            ax.set_ylim(-limit, limit)
            ax.set_title(f"{axis}, {LABELS.get(controller, controller)}: {100 * (1 - outside.mean()):.1f} % within", fontsize=9)
            if j == 0:
                ax.set_ylabel("error (um)")
            if i == 1:
                ax.set_xlabel("target number")
    return figure


MAX_BINS = 400


def _histograms(rows, summary: dict, axes_names: tuple[str, ...], label: str, log: bool = False) -> Figure | None:
    """One panel per axis (rows) and controller (columns): before / after fine tuning side by side."""
    controllers = _controllers(rows, summary)
    if not controllers:
        return None
    figure = Figure(figsize=(4.5 * len(controllers), 2.9 * len(axes_names) + 0.4), layout="constrained", label=label)
    panels = figure.subplots(len(axes_names), len(controllers), sharex=True, squeeze=False)
    errors = rows["error_um"].to_numpy(dtype=float)
    reach = max(5.0, float(np.ceil(np.nanmax(np.abs(errors))))) if log else 5.0
    # one bin per encoder count (0.2 um), but never more than MAX_BINS (a miss by millimetres would
    # otherwise ask matplotlib for a hundred thousand bins)
    width = max(0.2, 0.2 * np.ceil(2 * reach / 0.2 / MAX_BINS))
    bins = np.arange(-reach - width / 2, reach + width / 2 + 1e-9, width)
    for i, axis in enumerate(axes_names):
        for j, controller in enumerate(controllers):
            ax = panels[i][j]
            e = rows[(rows["controller"] == controller) & (rows["axis"] == axis)]["error_um"].to_numpy(dtype=float)
            if e.size:
                within = 100.0 * np.mean(np.abs(e) <= TOLERANCE_UM)
                ax.hist(np.clip(e, -reach, reach), bins=bins, color=_colour(controller, j), alpha=0.8)
                ax.set_title(f"{axis}, {LABELS.get(controller, controller)}: mean {e.mean():+.2f}, std {e.std():.2f} um, "
                             f"{within:.1f} % within", fontsize=8)
            _band(ax, horizontal=False)
            if log:
                ax.set_yscale("log")
            if i == len(axes_names) - 1:
                ax.set_xlabel("error (um)")
            if j == 0:
                ax.set_ylabel("targets")
    return figure


def fig11_histograms(rows, summary: dict, extras: dict) -> Figure | None:
    return _histograms(rows, summary, ("X", "Y"), "fig11-histograms")


def random_histograms(rows, summary: dict, extras: dict) -> Figure | None:
    return _histograms(rows, summary, ("X",), "random-histograms", log=True)


def fig13_tracking(rows, summary: dict, extras: dict) -> Figure | None:
    traces = {c: extras[c]["trace"] for c in summary.get("controllers", {}) if isinstance(extras.get(c), dict)
              and extras[c].get("trace")}
    if not traces:
        return None
    figure = Figure(figsize=(9, 6), layout="constrained", label="fig13-tracking")
    top, bottom = figure.subplots(2, 1, sharex=True)
    for j, (controller, trace) in enumerate(traces.items()):
        t = np.asarray(trace["t_s"])
        profile, reference = np.asarray(trace["profile_mm"]), np.asarray(trace["reference_mm"])
        colour = _colour(controller, j)
        if j == 0:
            top.plot(t, profile, color="black", ls="--", lw=1, label="profile")
        top.plot(t, reference, color=colour, lw=1, label=LABELS.get(controller, controller))
        bottom.plot(t, (reference - profile) * 1e3, color=colour, lw=1, label=LABELS.get(controller, controller))
    top.set_ylabel("position (mm)")
    top.legend(fontsize=8)
    top.set_title("Fig. 13: following the trapezoid profile", fontsize=10)
    bottom.set_ylabel("reference - profile (um)")
    bottom.set_xlabel("stage time from the move's start (s)")
    bottom.legend(fontsize=8)
    return figure


def table4_bars(rows, summary: dict, extras: dict) -> Figure | None:
    cases = summary.get("cases", [])
    if not cases:
        return None
    controllers = list(summary.get("controllers", {}))
    series = [(LABELS.get(c, c), [case["time_s"].get(c, np.nan) for case in cases], _colour(c, i), None)
              for i, c in enumerate(controllers)]
    series += [("paper counterpart (PID; IV: stepper)", [PAPER_TABLE4.get(case["case"], (0,) * 5)[3] for case in cases], "tab:red", "//"),
               ("paper SMC", [PAPER_TABLE4.get(case["case"], (0,) * 5)[4] for case in cases], "tab:blue", "//")]
    figure = Figure(figsize=(8, 4), layout="constrained", label="table4-bars")
    ax = figure.subplots()
    width = 0.8 / len(series)
    x = np.arange(len(cases))
    for k, (name, values, colour, hatch) in enumerate(series):
        bars = ax.bar(x + (k - (len(series) - 1) / 2) * width, values, width, label=name, color=colour,
                      alpha=0.35 if hatch else 0.85, hatch=hatch, edgecolor=colour)
        ax.bar_label(bars, fmt="%.0f", fontsize=7)
    ax.set_xticks(x, [f"case {case['case']}" for case in cases])
    ax.set_ylabel("scan time (s, stage time)")
    ax.set_title("Table IV: tile scan time", fontsize=10)
    ax.legend(fontsize=8)
    return figure


def comparison_histograms(pairs: list[dict]) -> Figure | None:
    """rig compare: per compared pair and axis, the error histograms of run A and run B."""
    if not pairs:
        return None
    columns = min(len(pairs), 3)
    lines = -(-len(pairs) // columns)
    figure = Figure(figsize=(4.6 * columns, 3.4 * lines), layout="constrained", label="compare")
    axes = figure.subplots(lines, columns, squeeze=False).ravel()
    bins = np.arange(-5.1, 5.1 + 1e-9, 0.2)  # one bin per encoder count
    for ax, pair in zip(axes, pairs):
        for name, errors, colour in (("A", pair["errors_a"], "tab:gray"), ("B", pair["errors_b"], "tab:blue")):
            ax.hist(np.clip(errors, -5, 5), bins=bins, histtype="stepfilled", alpha=0.45, color=colour, density=True,
                    label=f"{name}: {pair[f'run_{name.lower()}']} {pair[f'controller_{name.lower()}']}")
        _band(ax, horizontal=False)
        ax.set_title(f"{pair['plan']} {pair['controller']} {pair['axis']}: {pair['verdict']}", fontsize=9)
        ax.set_xlabel("error (um)")
        ax.set_ylabel("share of targets per um")
        ax.legend(fontsize=7)
    for ax in axes[len(pairs):]:
        ax.set_visible(False)
    return figure
