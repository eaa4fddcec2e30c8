"""The feasibility map's figure: one panel for the collocation plans and one per controller run
in MuJoCo, each over the analytic minimum static thrust and its two boundaries."""

from __future__ import annotations

from pathlib import Path
from typing import Any

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt
import numpy as np
from matplotlib.axes import Axes
from matplotlib.lines import Line2D

from wair_gym.evaluation.feasibility import (
    MapResult,
    friction_angle_boundary_deg,
    minimum_thrust_fraction,
    thrust_limit_boundary_deg,
)
from wair_gym.runs.atomic import atomic_savefig

_BACKGROUND_POINTS = 160
"""Resolution of the analytic background along each axis (it is cheap: closed-form statics)."""

_LEGEND_BELOW: dict[str, Any] = {
    "loc": "upper center", "bbox_to_anchor": (0.5, -0.13), "ncol": 2, "fontsize": 7,
    "frameon": False,
}

_PLAN_MARKERS: dict[str, tuple[str, str, str]] = {
    "found": ("o", "tab:green", "plan found"),
    "failed": ("^", "tab:orange", "IPOPT found no plan"),
    "refused": ("X", "tab:red", "refused by statics"),
}


def _padded(low: float, high: float, steps: int, pad_if_single: float) -> tuple[float, float]:
    """The axis range of a grid, half a spacing beyond its ends so no cell sits on the edge."""
    half = 0.5 * (high - low) / (steps - 1) if steps > 1 else pad_if_single
    return low - half, high + half


def _background(ax: Axes, res: MapResult, levels: np.ndarray) -> Any:
    cfg = res.config
    mu_lo, mu_hi = _padded(cfg.mu_min, cfg.mu_max, cfg.mu_steps, 0.05)
    s_lo, s_hi = _padded(cfg.slope_min_deg, cfg.slope_max_deg, cfg.slope_steps, 2.5)
    mus = np.linspace(max(mu_lo, 0.005), mu_hi, _BACKGROUND_POINTS)
    slopes = np.linspace(max(s_lo, 0.0), min(s_hi, 89.0), _BACKGROUND_POINTS)
    frac = minimum_thrust_fraction(slopes, mus)
    filled = ax.contourf(mus, slopes, frac, levels=levels, cmap="Blues", extend="max")
    lines = ax.contour(mus, slopes, frac, levels=levels[1::2], colors="steelblue",
                       linewidths=0.5)
    ax.clabel(lines, fmt="%.2f", fontsize=6)
    ax.plot(mus, [friction_angle_boundary_deg(float(m)) for m in mus], color="k", lw=1.5)
    tw = cfg.husky_params().thrust_to_weight
    limit = [thrust_limit_boundary_deg(float(m), tw) for m in mus]
    if any(v is not None for v in limit):
        ax.plot(mus, [np.nan if v is None else v for v in limit], color="tab:red", lw=1.5,
                ls="--")
    # The axes span the padded grid; the statics below 0 deg (or 0 friction) are not drawn.
    ax.set_xlim(mu_lo, mu_hi)
    ax.set_ylim(s_lo, s_hi)
    ax.set_xlabel("friction coefficient mu")
    ax.set_ylabel("slope [deg]")
    return filled


def _boundary_handles(res: MapResult) -> list[Line2D]:
    tw = res.config.husky_params().thrust_to_weight
    cfg = res.config
    inside = any(
        (b := thrust_limit_boundary_deg(float(m), tw)) is not None and b <= cfg.slope_max_deg
        for m in np.linspace(cfg.mu_min, cfg.mu_max, 25)
    )
    limit_label = (f"min thrust = fans' limit (T/W {tw:g})" if inside
                   else f"fans' limit (T/W {tw:g}): above every slope shown")
    return [
        Line2D([], [], color="k", lw=1.5, label="slope = arctan(mu): no thrust needed below"),
        Line2D([], [], color="tab:red", lw=1.5, ls="--", label=limit_label),
    ]


def plot_feasibility(res: MapResult, path: Path) -> Path:
    """Write the map's figure to ``path``; returns it."""
    cells = [c for c in res.cells if c["result"] is not None]
    controllers = res.config.run_controllers
    n = 1 + len(controllers)
    cols = min(n, 2)
    rows = (n + cols - 1) // cols
    fig, axes = plt.subplots(rows, cols, figsize=(6.2 * cols, 5.4 * rows), squeeze=False)
    fig.subplots_adjust(hspace=0.55, wspace=0.25, bottom=0.12, right=0.86)
    levels = np.linspace(0.0, 0.6, 13)
    filled = None
    mu = np.array([c["mu"] for c in cells])
    slope = np.array([c["slope_deg"] for c in cells])

    ax = axes.flat[0]
    filled = _background(ax, res, levels)
    for status, (marker, colour, label) in _PLAN_MARKERS.items():
        sel = np.array([c["result"]["plan"]["status"] == status for c in cells], bool)
        ax.scatter(mu[sel], slope[sel], marker=marker, c=colour, s=55, edgecolors="k",
                   linewidths=0.6, label=f"{label} ({int(sel.sum())})", zorder=3)
    ax.set_title("collocation plan on the HROM (the paper's scenario)")
    ax.legend(handles=ax.get_legend_handles_labels()[0] + _boundary_handles(res),
              **_LEGEND_BELOW)

    for k, name in enumerate(controllers, start=1):
        ax = axes.flat[k]
        _background(ax, res, levels)
        rate = np.array([c["result"]["episodes"][name]["success_rate"] for c in cells])
        error = np.array([c["result"]["episodes"][name]["error"] is not None for c in cells])
        episodes = res.config.episodes
        ax.scatter(mu[~error], slope[~error], c=rate[~error], cmap="RdYlGn", vmin=0.0, vmax=1.0,
                   s=70, edgecolors="k", linewidths=0.6, zorder=3)
        ax.scatter(mu[error], slope[error], marker="x", c="k", s=45, zorder=3,
                   label=f"could not plan ({int(error.sum())})")
        full = int(np.sum(rate == 1.0))
        ax.set_title(f"{name} in MuJoCo: all {episodes} episode(s) climb in {full} of "
                     f"{len(cells)} cells", fontsize=9)
        handles = [
            Line2D([], [], marker="o", ls="", mfc="#1a9850", mec="k", label="every episode climbs"),
            Line2D([], [], marker="o", ls="", mfc="#d73027", mec="k", label="none climbs"),
        ]
        if error.any():
            handles.append(ax.get_legend_handles_labels()[0][0])
        ax.legend(handles=handles, **_LEGEND_BELOW)
    for ax in axes.flat[n:]:
        ax.set_visible(False)
    fig.colorbar(filled, cax=fig.add_axes((0.89, 0.2, 0.018, 0.6)),
                 label="analytic minimum static thrust / weight")
    atomic_savefig(fig, path, dpi=110)
    plt.close(fig)
    return path
