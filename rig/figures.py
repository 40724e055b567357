"""The figures of a run directory, as its plan draws them (matplotlib, no display needed),
saved as DIR/figures/NAME.png; the HTML report embeds the same PNGs. Also rig compare's figure."""

from __future__ import annotations

import io
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from test_plans import TOLERANCE_UM, Plan, call_hook
from test_plans.drawing import band, new_figure

from .results import read_json, read_results


@dataclass(frozen=True)
class DrawnFigure:
    caption: str
    png: bytes


def draw_figures(directory: Path, summary: dict, plan: Plan) -> dict[str, DrawnFigure]:
    """Every figure the run's plan draws, by name, also written to DIR/figures/NAME.png."""
    directory = Path(directory)
    extras_path = directory / "extras.json"
    extras = read_json(extras_path) if extras_path.exists() else {}
    rows = read_results(directory)
    out = call_hook(plan, "figures", lambda: {drawn.name: DrawnFigure(drawn.caption, png(drawn.figure))
                                              for drawn in plan.figures(rows, summary, extras)})
    if out:
        (directory / "figures").mkdir(exist_ok=True)
        for name, drawn in out.items():
            (directory / "figures" / f"{name}.png").write_bytes(drawn.png)
    return out


def png(figure) -> bytes:
    buffer = io.BytesIO()
    figure.savefig(buffer, format="png", dpi=100)
    return buffer.getvalue()


def comparison_histograms(pairs: list[dict]):
    """rig compare: per compared pair and axis, the error histograms of run A and run B."""
    if not pairs:
        return None
    columns = min(len(pairs), 3)
    lines = -(-len(pairs) // columns)
    figure = new_figure("compare", figsize=(4.6 * columns, 3.4 * lines))
    axes = figure.subplots(lines, columns, squeeze=False).ravel()
    bins = np.arange(-5.1, 5.1 + 1e-9, 0.2)  # one bin per encoder count
    for ax, pair in zip(axes, pairs):
        for name, errors, colour in (("A", pair["errors_a"], "tab:gray"), ("B", pair["errors_b"], "tab:blue")):
            ax.hist(np.clip(errors, -5, 5), bins=bins, histtype="stepfilled", alpha=0.45, color=colour, density=True,
                    label=f"{name}: {pair[f'run_{name.lower()}']} {pair[f'controller_{name.lower()}']}")
        band(ax, pair.get("tolerance_um", TOLERANCE_UM), horizontal=False)
        ax.set_title(f"{pair['plan']} {pair['controller']} {pair['axis']}: {pair['verdict']}", fontsize=9)
        ax.set_xlabel("error (um)")
        ax.set_ylabel("share of targets per um")
        ax.legend(fontsize=7)
    for ax in axes[len(pairs):]:
        ax.set_visible(False)
    return figure
