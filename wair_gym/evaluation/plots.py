"""Comparison plots of evaluated controllers."""

from __future__ import annotations

from pathlib import Path

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt
import numpy as np

from wair_gym.evaluation.runner import ControllerResult
from wair_gym.runs.atomic import atomic_write

_STYLES = ("-", "--", ":", "-.")
"""Line styles cycled with the colours: two controllers with the same trajectory (collocation and
MPC often are) would otherwise hide one another."""


def plot_comparison(results: list[ControllerResult], title: str, path: Path) -> Path:
    """Distance along the slope, thrust norm, friction-cone utilisation (largest stance mu_eff
    over the ground's mu: 1 is the cone's edge) and smallest stance normal force over time, one
    colour and line style per controller, every episode drawn thin. ``title`` should say the
    scenario and episode count.

    Every axis is scaled to all of its traces (NaN steps, without a stance foot, are gaps)."""
    fig, axes = plt.subplots(4, 1, figsize=(8, 10), sharex=True)
    colours = plt.rcParams["axes.prop_cycle"].by_key()["color"]
    for k, res in enumerate(results):
        style = {"color": colours[k % len(colours)], "ls": _STYLES[k % len(_STYLES)]}
        for j, tr in enumerate(res.traces):
            label = res.name if j == 0 else None
            t = np.asarray(tr.time_s)
            axes[0].plot(t, tr.distance_m, lw=0.8, label=label, **style)
            axes[1].plot(t, np.linalg.norm(np.asarray(tr.thrust_N).reshape(-1, 3), axis=1),
                         lw=0.8, **style)
            axes[2].plot(t, np.asarray(tr.max_mu_eff) / np.asarray(tr.mu), lw=0.6, **style)
            axes[3].plot(t, tr.min_normal_force_N, lw=0.6, **style)
    axes[0].axhline(0.0, color="grey", lw=0.5)
    axes[0].set_ylabel("COM distance along slope [m]")
    axes[1].set_ylabel("|f_t| applied [N]")
    axes[2].axhline(1.0, color="k", lw=1.0, label="cone edge (mu_eff = mu)")
    axes[2].set_ylabel("max stance mu_eff / mu")
    axes[3].set_ylabel("min stance normal force [N]")
    axes[3].set_xlabel("time [s]")
    for ax in axes:
        ax.relim()
        ax.autoscale_view()
        ax.margins(y=0.05)
    axes[0].legend(loc="best", fontsize="small")
    axes[2].legend(loc="best", fontsize="small")
    fig.suptitle(title, fontsize="medium")
    fig.tight_layout()
    atomic_write(path, lambda p: fig.savefig(p, dpi=110))
    plt.close(fig)
    return path
