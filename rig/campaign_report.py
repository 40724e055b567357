"""A campaign's report.html: one self-contained page (figures inline, matplotlib Agg).

    yield per plan and controller, with its Wilson 95 % interval
    the distribution over units of % within tolerance and of the worst error
    sensitivity: Spearman rank correlation of the margin (tolerance - worst error) with
    each varied parameter
    the worst units, their parameters, and the command that replays each one over the bus
"""

from __future__ import annotations

import base64
import io
from pathlib import Path

import matplotlib

matplotlib.use("Agg")  # no display: files only
import matplotlib.pyplot as plt  # noqa: E402
import numpy as np  # noqa: E402
import pandas as pd  # noqa: E402

from test_plans import TOLERANCE_UM  # noqa: E402

WORST_SHOWN = 10


def _figure(fig) -> str:
    buf = io.BytesIO()
    fig.savefig(buf, format="png", dpi=100, bbox_inches="tight")
    plt.close(fig)
    return f'<img src="data:image/png;base64,{base64.b64encode(buf.getvalue()).decode()}">'


def _table(frame: pd.DataFrame) -> str:
    return frame.to_html(index=False, float_format=lambda v: f"{v:.4g}", border=0, classes="t")


def varied(spec) -> list[str]:
    """The parameters that differ from unit to unit (the rod's seed aside: it is no quantity)."""
    return [v.name for v in spec.vary if v.name != "seed" and (v.dist != "grid" or len(v.grid) > 1)]


def sensitivity(spec, summary: pd.DataFrame) -> pd.DataFrame:
    """Spearman rank correlation of each task's margin with each varied parameter."""
    rows = []
    for (plan, controller), group in summary.groupby(["plan", "controller"], sort=True):
        for name in varied(spec):
            rho = group["margin_um"].rank().corr(group[name].rank()) if len(group) > 2 else float("nan")  # Spearman
            rows.append({"plan": plan, "controller": controller, "parameter": name, "spearman_rho": rho})
    return pd.DataFrame(rows, columns=["plan", "controller", "parameter", "spearman_rho"])


def write_report(directory: Path, spec, summary: pd.DataFrame) -> Path:
    from .campaign import replay_command, yields  # the campaign module imports this one lazily

    directory = Path(directory)
    table = yields(summary)
    parts = [f"<h1>Campaign: {spec.n_units} units, seed {spec.seed}</h1>",
             f"<p>{len(summary)} of {len(spec.tasks())} tasks done; a unit passes a plan when every one of the "
             f"plan's measurements holds; required yield {spec.required_yield:.0%}.</p>", "<h2>Yield</h2>",
             _table(table)]

    fig, ax = plt.subplots(figsize=(6, 3))
    labels = [f"{r.plan}\n{r.controller}" for r in table.itertuples()]
    below = ((table["yield"] - table["yield_low"]) * 100).clip(lower=0)  # the bound rounds past the yield at n of n
    above = ((table["yield_high"] - table["yield"]) * 100).clip(lower=0)
    ax.bar(labels, table["yield"] * 100, yerr=[below, above], capsize=4)
    ax.set_ylabel("units passing, %")
    ax.set_ylim(0, 105)
    ax.set_title("yield (Wilson 95 % interval)")
    parts.append(_figure(fig))

    parts.append("<h2>Per unit: share within tolerance and worst error</h2>")
    fig, (left, right) = plt.subplots(1, 2, figsize=(10, 3.2))
    bins = {c: np.histogram_bin_edges(summary[c].dropna(), bins=20) for c in ("pct_within_tol", "worst_error_um")}
    for (plan, controller), group in summary.groupby(["plan", "controller"], sort=True):
        for ax, column in ((left, "pct_within_tol"), (right, "worst_error_um")):
            ax.hist(group[column].dropna(), bins=bins[column], alpha=0.6, label=f"{plan} {controller}")
    left.set_xlabel("targets within tolerance, %")
    right.set_xlabel("worst |error|, um")
    for ax in (left, right):
        ax.set_ylabel("units")
        ax.legend(fontsize=7)
    right.axvline(TOLERANCE_UM, color="k", linestyle=":")
    parts.append(_figure(fig))

    parts.append("<h2>Sensitivity of the margin (tolerance - worst error) to each varied parameter</h2>")
    sens = sensitivity(spec, summary)
    if sens.empty:
        parts.append("<p>No parameter varies in this campaign.</p>")
    else:
        parts.append(_table(sens))
        fig, ax = plt.subplots(figsize=(6, 0.4 + 0.3 * len(sens)))
        ax.barh([f"{r.parameter} ({r.controller})" for r in sens.itertuples()], sens["spearman_rho"].fillna(0.0))
        ax.set_xlim(-1, 1)
        ax.set_xlabel("Spearman rank correlation with the margin")
        parts.append(_figure(fig))

    parts.append("<h2>Worst units</h2>")
    worst = summary.sort_values("margin_um").head(WORST_SHOWN)
    shown = ["plan", "controller", "unit", "passed", "worst_error_um", "pct_within_tol", "seed", *varied(spec), "error"]
    worst = worst[[c for c in shown if c in worst.columns]].copy()
    worst["replay"] = [replay_command(spec, r.plan, r.controller, r.unit) for r in worst.itertuples()]
    parts.append(_table(worst))

    page = ("<!doctype html><meta charset='utf-8'><title>stagerig campaign</title>"
            "<style>body{font-family:sans-serif;margin:2em} table.t{border-collapse:collapse;font-size:13px}"
            "table.t td,table.t th{padding:2px 8px;border-bottom:1px solid #ddd}</style>" + "\n".join(parts))
    path = directory / "report.html"
    tmp = path.with_name(".report.html.tmp")
    tmp.write_text(page)
    tmp.replace(path)
    return path


__all__ = ["sensitivity", "varied", "write_report"]
