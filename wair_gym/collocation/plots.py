"""Figures like the paper's (Figs. 3-7), drawn with matplotlib's object API (no pyplot state, Agg
canvas), each written atomically."""

from __future__ import annotations

import math
from pathlib import Path

import numpy as np
from matplotlib.axes import Axes
from matplotlib.figure import Figure
from matplotlib.patches import Circle, Polygon

from wair_gym.collocation.friction import friction_usage, stance_samples
from wair_gym.collocation.no_thrust import NoThrustGrfs, no_thrust_grfs
from wair_gym.collocation.result import CollocationResult
from wair_gym.core.params import LEG_NAMES
from wair_gym.hrom.dynamics import N_LEGS, wrench_world_to_body
from wair_gym.runs.atomic import atomic_savefig

_LEG_COLOURS = ("tab:blue", "tab:orange", "tab:green", "tab:purple")
_THRUST_SCALE_M_PER_N = 0.012
_GRF_SCALE_M_PER_N = 0.004
_CONE_LENGTH_M = 0.12
_MIN_ARROW_N = 0.5
"""Thrust below this is drawn without an arrow (an arrowhead alone would suggest a force)."""


def _shade_slope(ax: Axes, result: CollocationResult) -> None:
    """Shade the time the body centre spends on the incline (red, as in the paper)."""
    t0 = result.config.flat_duration_s
    t1 = float(result.times_s[-1])
    if t1 > t0:
        ax.axvspan(max(t0, float(result.times_s[0])), t1, color="red", alpha=0.08, lw=0)


def _per_leg_series(
    times: np.ndarray, interval: np.ndarray, legs: np.ndarray, values: np.ndarray, leg: int
) -> tuple[np.ndarray, np.ndarray]:
    """Time series of one leg with NaN gaps between stances (for line plots)."""
    sel = legs == leg
    t, k, v = times[sel], interval[sel], values[sel]
    order = np.lexsort((t, k))
    t, k, v = t[order], k[order], v[order]
    out_t, out_v = [], []
    for i in range(len(t)):
        if i > 0 and k[i] - k[i - 1] > 1:
            out_t.append(np.nan)
            out_v.append(np.nan)
        out_t.append(t[i])
        out_v.append(v[i])
    return np.array(out_t), np.array(out_v)


def _body_outline(result: CollocationResult, x: np.ndarray) -> np.ndarray:
    """Torso corners (x, z) in the world: a cuboid whose lower face is the hip plane."""
    p = result.params
    c, s = math.cos(x[2]), math.sin(x[2])
    off = np.asarray(p.com_offset_m)
    centre = x[:2] - np.array([c * off[0] + s * off[2], -s * off[0] + c * off[2]])
    half = p.hip_x_m + 0.03
    top = p.torso_height_m
    corners = np.array([[-half, 0.0], [half, 0.0], [half, top], [-half, top]])
    return centre + np.column_stack(
        [c * corners[:, 0] + s * corners[:, 1], -s * corners[:, 0] + c * corners[:, 1]]
    )


def plot_snapshots(result: CollocationResult, path: str | Path, n_frames: int = 7) -> Path:
    """Paper Fig. 3: snapshots with legs, feet, COM path, thrust (red), GRFs (green) and cones."""
    p = result.params
    fig = Figure(figsize=(12, 5.5))
    ax = fig.add_subplot(1, 1, 1)
    ramp = result.ramp
    xs = np.linspace(
        float(result.states[:, 0].min()) - 0.5, float(result.states[:, 0].max()) + 0.5, 400
    )
    ax.fill_between(xs, np.asarray(ramp.height_m(xs)), -0.1, color="0.85", lw=0)
    ax.plot(xs, ramp.height_m(xs), color="0.3", lw=1.5)
    ax.plot(result.states[:, 0], result.states[:, 1], color="k", lw=1.2, label="COM path")
    ax.plot(
        result.data.ref_knots[:, 0], result.data.ref_knots[:, 1], "k:", lw=1, label="reference"
    )
    hips = p.sagittal_hip_positions_m()
    frames = np.unique(np.linspace(0, result.n_intervals, n_frames).round().astype(int))
    mu = result.config.mu
    for j in frames:
        x = result.states[j]
        c, s = math.cos(x[2]), math.sin(x[2])
        ax.add_patch(Polygon(_body_outline(result, x), closed=True, fc="0.7", ec="k", alpha=0.8))
        k = min(j, result.n_intervals - 1)
        off = np.asarray(p.com_offset_m)
        centre = x[:2] - np.array([c * off[0] + s * off[2], -s * off[0] + c * off[2]])
        left, _ = result.interval_grf(k)
        grf = left if j < result.n_intervals else result.interval_grf(k)[1]
        for leg in range(N_LEGS):
            hip = centre + np.array(
                [c * hips[leg, 0] + s * hips[leg, 2], -s * hips[leg, 0] + c * hips[leg, 2]]
            )
            foot = result.data.foot_centre_knots_m[j, leg, [0, 2]]
            in_stance = bool(result.interval_stance[k, leg])
            ax.plot(
                [hip[0], foot[0]], [hip[1], foot[1]], color="k" if in_stance else "0.55",
                ls="-" if in_stance else "--", lw=1.5 if in_stance else 1.0,
            )
            ax.add_patch(Circle(tuple(foot), p.foot_radius_m, fc="k" if in_stance else "0.6"))
            if in_stance:
                contact = result.data.contact_m[k, leg, [0, 2]]
                nrm = result.data.normal[k, leg, [0, 2]]
                tan = np.array([nrm[1], -nrm[0]])
                half = math.atan(mu)
                edge1 = math.cos(half) * nrm + math.sin(half) * tan
                edge2 = math.cos(half) * nrm - math.sin(half) * tan
                ax.add_patch(
                    Polygon(
                        [
                            contact,
                            contact + _CONE_LENGTH_M * edge1,
                            contact + _CONE_LENGTH_M * edge2,
                        ],
                        closed=True, fc="tab:green", alpha=0.15, lw=0,
                    )
                )
                g = grf[leg] * _GRF_SCALE_M_PER_N
                ax.annotate(
                    "", xy=tuple(contact + g), xytext=tuple(contact),
                    arrowprops={"arrowstyle": "->", "color": "tab:green", "lw": 1.5},
                )
        u = result.thrust_wrench[j, :2]
        if np.linalg.norm(u) > _MIN_ARROW_N:
            d = u * _THRUST_SCALE_M_PER_N
            ax.annotate(
                "", xy=(x[0] + d[0], x[1] + d[1]), xytext=(x[0], x[1]),
                arrowprops={"arrowstyle": "->", "color": "red", "lw": 2},
            )
    ax.set_aspect("equal")
    ax.set_xlabel("x [m]")
    ax.set_ylabel("z [m]")
    ax.set_title(
        f"WAIR on a {result.config.slope_deg:g} deg slope, mu = {mu:g}: thrust (red, "
        f"{_THRUST_SCALE_M_PER_N * 100:g} cm/N), GRF (green, {_GRF_SCALE_M_PER_N * 100:g} cm/N), "
        "friction cones"
    )
    ax.legend(loc="upper left")
    return atomic_savefig(fig, path)


def plot_body_states(result: CollocationResult, path: str | Path) -> Path:
    """Paper Fig. 4: body states against the reference."""
    fig = Figure(figsize=(10, 7))
    names = ("x [m]", "z [m]", "pitch [deg]", "vx [m/s]", "vz [m/s]", "pitch rate [deg/s]")
    ref = result.data.ref_knots
    for i in range(6):
        ax = fig.add_subplot(3, 2, 1 + (i % 3) * 2 + i // 3)
        conv = math.degrees(1.0) if i in (2, 5) else 1.0
        ax.plot(result.times_s, result.states[:, i] * conv, "k", lw=1.2, label="optimal")
        ax.plot(result.data.grid.times_s, ref[:, i] * conv, "k:", lw=1, label="reference")
        _shade_slope(ax, result)
        ax.set_ylabel(names[i])
        if i % 3 == 2:
            ax.set_xlabel("t [s]")
        if i == 0:
            ax.legend()
    fig.suptitle("Body (COM) states")
    fig.tight_layout()
    return atomic_savefig(fig, path)


def plot_grfs(
    result: CollocationResult, path: str | Path, no_thrust: NoThrustGrfs | None = None
) -> Path:
    """Paper Fig. 5: stance GRFs (normal and tangential) with and without thrust."""
    nt = no_thrust if no_thrust is not None else no_thrust_grfs(result)
    st = stance_samples(result)
    use = friction_usage(st.grf_N, st.normal)
    fig = Figure(figsize=(12, 7))
    axes = [[fig.add_subplot(2, 2, 1 + r * 2 + c) for c in range(2)] for r in range(2)]
    for col, (times, interval, legs, usage, title) in enumerate(
        [
            (st.times_s, st.interval, st.leg, use, "with thrust (optimal)"),
            (nt.times_s, nt.interval, nt.leg, nt.usage, "without thrust (same motion)"),
        ]
    ):
        for row, (values, label) in enumerate(
            [(usage.normal_N, "normal force [N]"), (usage.tangential_N, "tangential force [N]")]
        ):
            ax = axes[row][col]
            for leg in range(N_LEGS):
                t, v = _per_leg_series(times, interval, legs, values, leg)
                ax.plot(t, v, color=_LEG_COLOURS[leg], lw=1.2, label=LEG_NAMES[leg])
            ax.axhline(0.0, color="k", lw=0.8)
            if row == 0:
                ax.axhline(result.config.f_min_N, color="k", ls="--", lw=0.8, label="f_min")
                ax.set_title(title)
            _shade_slope(ax, result)
            ax.set_ylabel(label)
            ax.set_xlabel("t [s]")
    axes[0][0].legend(ncol=5, fontsize=8)
    fig.tight_layout()
    return atomic_savefig(fig, path)


def plot_thrust_body(result: CollocationResult, path: str | Path) -> Path:
    """Paper Fig. 6: optimal thrust wrench in the body frame."""
    body = wrench_world_to_body(result.thrust_wrench, result.states[:, 2])
    fig = Figure(figsize=(9, 6))
    labels = ("f_x body (forward) [N]", "f_z body (up) [N]", "m_y [N m]")
    for i in range(3):
        ax = fig.add_subplot(3, 1, i + 1)
        ax.plot(result.times_s, body[:, i], "k", lw=1.2)
        ax.axhline(0.0, color="0.5", lw=0.8)
        _shade_slope(ax, result)
        ax.set_ylabel(labels[i])
    ax.set_xlabel("t [s]")
    fig.suptitle("Thrust wrench at the COM, body frame")
    fig.tight_layout()
    return atomic_savefig(fig, path)


def plot_mu_eff(
    result: CollocationResult, path: str | Path, no_thrust: NoThrustGrfs | None = None
) -> Path:
    """Paper Fig. 7: effective friction coefficient of the stance feet against mu."""
    nt = no_thrust if no_thrust is not None else no_thrust_grfs(result)
    st = stance_samples(result)
    use = friction_usage(st.grf_N, st.normal)
    fig = Figure(figsize=(10, 4.5))
    ax = fig.add_subplot(1, 1, 1)
    cap = 2.0
    for leg in range(N_LEGS):
        t, v = _per_leg_series(st.times_s, st.interval, st.leg, use.mu_eff, leg)
        ax.plot(
            t, v, color=_LEG_COLOURS[leg], lw=1.4, label=f"{LEG_NAMES[leg]} with thrust", zorder=3
        )
        t2, v2 = _per_leg_series(
            nt.times_s, nt.interval, nt.leg, np.minimum(nt.usage.mu_eff, cap), leg
        )
        ax.plot(t2, v2, color=_LEG_COLOURS[leg], lw=0.8, ls=":", alpha=0.8)
    # Beneath the curves: on the slope the optimal feet sit exactly on it.
    ax.axhline(
        result.config.mu, color="k", lw=2.5, alpha=0.4, label=f"mu = {result.config.mu:g}",
        zorder=1,
    )
    _shade_slope(ax, result)
    ax.set_ylim(0.0, cap)
    ax.set_xlabel("t [s]")
    ax.set_ylabel("|f_t| / f_n")
    ax.set_title(f"Effective friction coefficient (dotted: without thrust, capped at {cap:g})")
    ax.legend(ncol=5, fontsize=8)
    fig.tight_layout()
    return atomic_savefig(fig, path)


def plot_all(result: CollocationResult, out_dir: str | Path) -> list[Path]:
    """Every figure into ``out_dir``."""
    out = Path(out_dir)
    nt = no_thrust_grfs(result)
    return [
        plot_snapshots(result, out / "snapshots.png"),
        plot_body_states(result, out / "body_states.png"),
        plot_grfs(result, out / "grfs.png", nt),
        plot_thrust_body(result, out / "thrust_body_frame.png"),
        plot_mu_eff(result, out / "mu_eff.png", nt),
    ]
