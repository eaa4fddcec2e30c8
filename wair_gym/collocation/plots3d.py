"""Figures of a 3-D collocation result (``body="3d"``): the paper's Figs. 3-7 with the frontal
plane added (lateral forces, roll and yaw), drawn like :mod:`wair_gym.collocation.plots`."""

from __future__ import annotations

import math
from pathlib import Path

import numpy as np
from matplotlib.figure import Figure

from wair_gym.collocation.edf_usage import body_frame_wrench
from wair_gym.collocation.friction import friction_usage, stance_samples
from wair_gym.collocation.plots import _LEG_COLOURS, _per_leg_series, _shade_slope
from wair_gym.collocation.result import CollocationResult
from wair_gym.core.params import LEG_NAMES
from wair_gym.hrom.dynamics import N_LEGS
from wair_gym.runs.atomic import atomic_savefig

_THRUST_SCALE_M_PER_N = 0.012
_GRF_SCALE_M_PER_N = 0.004
_MIN_ARROW_N = 0.5


def _slope_axes(result: CollocationResult) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    g = result.ground
    t, n = g.fall_tangent, g.slope_normal
    return t, n, np.cross(n, t)


def plot_snapshots(result: CollocationResult, path: str | Path, n_frames: int = 7) -> Path:
    """Side (x-z) and top (x-y) views: COM path, stance feet, thrust (red) and GRFs (green)."""
    fig = Figure(figsize=(12, 8))
    side, top = fig.add_subplot(2, 1, 1), fig.add_subplot(2, 1, 2)
    ground = result.ground
    xs = np.linspace(
        float(result.states[:, 0].min()) - 0.5, float(result.states[:, 0].max()) + 0.5, 400
    )
    h = np.asarray(ground.height_m(xs, np.zeros_like(xs)))
    side.fill_between(xs, h, -0.1, color="0.85", lw=0)
    side.plot(xs, h, color="0.3", lw=1.5, label="ground at y = 0")
    # The incline's foot line and contour lines every 0.1 m of height, seen from above.
    ys = np.linspace(-0.4, 0.4, 2)
    for level in np.arange(0.0, float(h.max()) + 1e-9, 0.1):
        yaw = ground.yaw_rad
        u = level / math.tan(ground.ramp.slope_rad) if ground.ramp.slope_deg > 0 else 0.0
        xl = ground.ramp.slope_start_m + (u - ys * math.sin(yaw)) / math.cos(yaw)
        top.plot(xl, ys, color="0.75", lw=0.8)
    for ax, j in ((side, 2), (top, 1)):
        ax.plot(result.states[:, 0], result.states[:, j], color="k", lw=1.2, label="COM path")
        ax.plot(result.data.ref_knots[:, 0], result.data.ref_knots[:, j], "k:", lw=1,
                label="reference")
    frames = np.unique(np.linspace(0, result.n_intervals, n_frames).round().astype(int))
    for fr in frames:
        x = result.states[fr]
        k = min(fr, result.n_intervals - 1)
        left, right = result.interval_grf(k)
        grf = left if fr < result.n_intervals else right
        for ax, (i, j) in ((side, (0, 2)), (top, (0, 1))):
            for leg in np.flatnonzero(result.interval_stance[k]):
                c = result.data.contact_m[k, leg]
                ax.plot([x[0], c[i]], [x[j], c[j]], color=_LEG_COLOURS[leg], lw=1.0)
                g = grf[leg] * _GRF_SCALE_M_PER_N
                ax.annotate("", xy=(c[i] + g[i], c[j] + g[j]), xytext=(c[i], c[j]),
                            arrowprops={"arrowstyle": "->", "color": "tab:green", "lw": 1.2})
            f = result.thrust_wrench[fr, :3]
            if np.linalg.norm(f) > _MIN_ARROW_N:
                d = f * _THRUST_SCALE_M_PER_N
                ax.annotate("", xy=(x[0] + d[i], x[j] + d[j]), xytext=(x[0], x[j]),
                            arrowprops={"arrowstyle": "->", "color": "red", "lw": 2})
    side.set_aspect("equal")
    top.set_aspect("equal")
    side.set_ylabel("z [m]")
    top.set_ylabel("y [m]")
    top.set_xlabel("x [m] (walking direction)")
    side.legend(loc="upper left", fontsize=8)
    fig.suptitle(
        f"3-D WAIR: {result.config.slope_deg:g} deg slope, fall line {ground.yaw_deg:g} deg from "
        f"the walk, mu = {result.config.mu:g}; thrust red ({_THRUST_SCALE_M_PER_N * 100:g} cm/N), "
        f"GRF green ({_GRF_SCALE_M_PER_N * 100:g} cm/N)"
    )
    fig.tight_layout()
    return atomic_savefig(fig, path)


def plot_body_states(result: CollocationResult, path: str | Path) -> Path:
    """All twelve body states against the reference."""
    fig = Figure(figsize=(12, 11))
    ref = result.data.ref_knots
    names = result.body.state_names
    for i, name in enumerate(names):
        ax = fig.add_subplot(6, 2, 1 + (i % 6) * 2 + i // 6)
        angular = "rad" in name
        conv = math.degrees(1.0) if angular else 1.0
        label = name.replace("_radps", " [deg/s]").replace("_rad", " [deg]")
        label = label.replace("_mps", " [m/s]").replace("_m", " [m]")
        ax.plot(result.times_s, result.states[:, i] * conv, "k", lw=1.2, label="optimal")
        ax.plot(result.data.grid.times_s, ref[:, i] * conv, "k:", lw=1, label="reference")
        _shade_slope(ax, result)
        ax.set_ylabel(label, fontsize=8)
        if i % 6 == 5:
            ax.set_xlabel("t [s]")
        if i == 0:
            ax.legend(fontsize=8)
    fig.suptitle("Body (COM) states, 3-D HROM")
    fig.tight_layout()
    return atomic_savefig(fig, path)


def plot_grfs(result: CollocationResult, path: str | Path) -> Path:
    """Stance GRFs in slope axes: normal, along the fall line and across it (lateral)."""
    st = stance_samples(result)
    t_ax, _, l_ax = _slope_axes(result)
    normal_world = np.array([result.data.normal[k, leg] for k, leg in zip(st.interval, st.leg,
                                                                           strict=True)])
    parts = [
        (np.sum(st.grf_N * normal_world, axis=1), "normal [N]"),
        (st.grf_N @ t_ax, "along the fall line [N]"),
        (st.grf_N @ l_ax, "across the slope (lateral) [N]"),
    ]
    fig = Figure(figsize=(11, 8))
    for row, (values, label) in enumerate(parts):
        ax = fig.add_subplot(3, 1, row + 1)
        for leg in range(N_LEGS):
            t, v = _per_leg_series(st.times_s, st.interval, st.leg, values, leg)
            ax.plot(t, v, color=_LEG_COLOURS[leg], lw=1.2, label=LEG_NAMES[leg])
        ax.axhline(0.0, color="k", lw=0.8)
        if row == 0:
            ax.axhline(result.config.f_min_N, color="k", ls="--", lw=0.8, label="f_min")
            ax.legend(ncol=5, fontsize=8)
        _shade_slope(ax, result)
        ax.set_ylabel(label)
    ax.set_xlabel("t [s]")
    fig.suptitle("Ground reaction forces of the stance feet (incline axes)")
    fig.tight_layout()
    return atomic_savefig(fig, path)


def plot_thrust_body(result: CollocationResult, path: str | Path) -> Path:
    """The 6-D thrust wrench in the body frame (roll and yaw moments included)."""
    w = np.array(
        [body_frame_wrench(result, u, x) for u, x in zip(result.thrust_wrench, result.states,
                                                         strict=True)]
    )
    labels = ("f_x forward [N]", "f_y left [N]", "f_z up [N]", "m_x roll [N m]",
              "m_y pitch [N m]", "m_z yaw [N m]")
    fig = Figure(figsize=(11, 8))
    for i, label in enumerate(labels):
        ax = fig.add_subplot(3, 2, 1 + (i % 3) * 2 + i // 3)
        ax.plot(result.times_s, w[:, i], "k", lw=1.2)
        ax.axhline(0.0, color="0.5", lw=0.8)
        _shade_slope(ax, result)
        ax.set_ylabel(label, fontsize=8)
        if i % 3 == 2:
            ax.set_xlabel("t [s]")
    fig.suptitle("Thrust wrench at the COM, body frame")
    fig.tight_layout()
    return atomic_savefig(fig, path)


def plot_mu_eff(result: CollocationResult, path: str | Path) -> Path:
    """|f_tan| / f_n of every stance foot against mu (tangential: the whole in-plane force)."""
    st = stance_samples(result)
    use = friction_usage(st.grf_N, st.normal)
    fig = Figure(figsize=(10, 4.5))
    ax = fig.add_subplot(1, 1, 1)
    for leg in range(N_LEGS):
        t, v = _per_leg_series(st.times_s, st.interval, st.leg, use.mu_eff, leg)
        ax.plot(t, v, color=_LEG_COLOURS[leg], lw=1.4, label=LEG_NAMES[leg], zorder=3)
    ax.axhline(result.config.mu, color="k", lw=2.5, alpha=0.4, label=f"mu = {result.config.mu:g}",
               zorder=1)
    _shade_slope(ax, result)
    ax.set_ylim(0.0, max(1.0, 1.5 * result.config.mu))
    ax.set_xlabel("t [s]")
    ax.set_ylabel("|f_tan| / f_n")
    ax.set_title("Effective friction coefficient of the stance feet (3-D cones)")
    ax.legend(ncol=5, fontsize=8)
    fig.tight_layout()
    return atomic_savefig(fig, path)


def plot_all(result: CollocationResult, out_dir: str | Path) -> list[Path]:
    """Every figure into ``out_dir``."""
    out = Path(out_dir)
    return [
        plot_snapshots(result, out / "snapshots.png"),
        plot_body_states(result, out / "body_states.png"),
        plot_grfs(result, out / "grfs.png"),
        plot_thrust_body(result, out / "thrust_body_frame.png"),
        plot_mu_eff(result, out / "mu_eff.png"),
    ]
