"""What the plans' figures share: the controllers' colours, the tolerance band (the run's
-o tolerance_um, as its summary records it), the error histograms. matplotlib is imported only when a figure is drawn (its object API, Agg: no
pyplot, no display), so `import test_plans` stays light."""

from __future__ import annotations

import numpy as np

from .report import label
from .scoring import TOLERANCE_UM

COLOURS = {"pid": "tab:red", "smc": "tab:orange", "smc-ft": "tab:blue", "stepper": "tab:purple"}
MAX_BINS = 400


def new_figure(name: str, **kwargs):
    """A matplotlib Figure labelled `name` (the file stem it is saved under)."""
    from matplotlib.figure import Figure

    return Figure(layout="constrained", label=name, **kwargs)


def colour(controller: str, i: int) -> str:
    return COLOURS.get(controller, f"C{i}")


def tolerance_of(summary: dict) -> float:
    """The band the run scored by (its -o tolerance_um; the paper's 2 um if it gave none)."""
    return float(summary.get("options", {}).get("tolerance_um", TOLERANCE_UM))


def band(ax, tolerance_um: float = TOLERANCE_UM, horizontal: bool = True) -> None:
    """The +-tolerance band (give the run's: tolerance_of(summary))."""
    if horizontal:
        ax.axhspan(-tolerance_um, tolerance_um, color="tab:green", alpha=0.12, lw=0)
        for y in (-tolerance_um, tolerance_um):
            ax.axhline(y, color="tab:green", ls="--", lw=0.8)
    else:
        for x in (-tolerance_um, tolerance_um):
            ax.axvline(x, color="tab:green", ls="--", lw=1.0)


def controllers_drawn(rows, summary: dict) -> list[str]:
    """The summary's controllers that have rows, in its order."""
    present = set(rows["controller"]) if len(rows) else set()
    return [c for c in summary.get("controllers", {}) if c in present]


def histograms(rows, summary: dict, axes_names: tuple[str, ...], name: str, log: bool = False):
    """One panel per axis (rows) and controller (columns): before / after fine tuning side by side."""
    controllers = controllers_drawn(rows, summary)
    if not controllers:
        return None
    figure = new_figure(name, figsize=(4.5 * len(controllers), 2.9 * len(axes_names) + 0.4))
    panels = figure.subplots(len(axes_names), len(controllers), sharex=True, squeeze=False)
    errors = rows["error_um"].to_numpy(dtype=float)
    tolerance_um = tolerance_of(summary)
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
                within = 100.0 * np.mean(np.abs(e) <= tolerance_um)
                ax.hist(np.clip(e, -reach, reach), bins=bins, color=colour(controller, j), alpha=0.8)
                ax.set_title(f"{axis}, {label(controller)}: mean {e.mean():+.2f}, std {e.std():.2f} um, "
                             f"{within:.1f} % within", fontsize=8)
            band(ax, tolerance_um, horizontal=False)
            if log:
                ax.set_yscale("log")
            if i == len(axes_names) - 1:
                ax.set_xlabel("error (um)")
            if j == 0:
                ax.set_ylabel("targets")
    return figure
