"""Comparison plots of evaluated controllers."""

from __future__ import annotations

from pathlib import Path

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt
import numpy as np

from wair_gym.atomic import atomic_write
from wair_gym.evaluation.runner import ControllerResult


def plot_comparison(results: list[ControllerResult], mu: float, path: Path) -> Path:
    """Distance along the slope, thrust norm and stance mu_eff over time, one colour per
    controller, every episode drawn thin."""
    fig, axes = plt.subplots(3, 1, figsize=(8, 8), sharex=True)
    colours = plt.rcParams["axes.prop_cycle"].by_key()["color"]
    for k, res in enumerate(results):
        c = colours[k % len(colours)]
        for j, tr in enumerate(res.traces):
            label = res.name if j == 0 else None
            t = np.asarray(tr.time_s)
            axes[0].plot(t, tr.distance_m, color=c, lw=0.8, label=label)
            axes[1].plot(t, np.linalg.norm(np.asarray(tr.thrust_N), axis=1), color=c, lw=0.8)
            axes[2].plot(t, tr.max_mu_eff, color=c, lw=0.6)
    axes[0].axhline(0.0, color="grey", lw=0.5)
    axes[0].set_ylabel("COM distance along slope [m]")
    axes[1].set_ylabel("|f_t| applied [N]")
    axes[2].axhline(mu, color="k", lw=1.0, label=f"mu = {mu:g}")
    axes[2].set_ylabel("max stance mu_eff")
    axes[2].set_xlabel("time [s]")
    axes[0].legend(loc="upper left")
    axes[2].legend(loc="upper left")
    fig.tight_layout()
    atomic_write(path, lambda p: fig.savefig(p, dpi=110))
    plt.close(fig)
    return path
