"""The 3-D trot's support lines follow the ground force's line of action through the COM.

Two diagonal feet cannot make a moment about the line through them, so the line must cross the
line of action of the ground force F = m g e_z - f_thrust through the COM. The checks below put
thrust on the robot and compare the foothold shift with that geometry worked out by hand, then
run the free body in MuJoCo with a thrust that the vertical-force rule could not carry.
"""

from __future__ import annotations

import math

import numpy as np
import pytest

from wair_gym.controllers.base import thrust_action
from wair_gym.core import ground as gd
from wair_gym.envs.wair_husky import WairHuskyEnv
from wair_gym.gait import trot_footholds as tf
from wair_gym.gait import trot_tables as tt


@pytest.fixture(scope="module")
def env() -> WairHuskyEnv:
    return WairHuskyEnv(slope_deg=30.0, mu=1.0, body_mode="3d")


def _mid_stance_com(env: WairHuskyEnv, t_touchdown_s: float) -> np.ndarray:
    """The reference COM (world) at the middle of the stance that starts at ``t_touchdown_s``."""
    t_mid = t_touchdown_s + 0.5 * env.gait.config.stance_duration_s
    return env.gait.body_reference(t_mid).com_m


def test_forward_thrust_on_flat_ground_moves_the_support_ahead_by_h_f_over_mg(
    env: WairHuskyEnv,
) -> None:
    # On the flat run-up F = (-f_x, 0, m g): its line through the COM meets the ground
    # h f_x / (m g) ahead of the COM's vertical projection, h the COM's height.
    g, a, _ = env.trot.kernel_arrays()
    t = 0.3
    h = float(_mid_stance_com(env, t)[2])
    weight_N = a.cp[tt.CP_MASS] * a.cp[tt.CP_GRAVITY]
    for leg in range(4):
        base = tf._foothold_shift_m(g, a, leg, t, 0.0, 0.0)
        for f_x in (-6.0, 2.0, 6.0):
            moved = tf._foothold_shift_m(g, a, leg, t, f_x, 0.0) - base
            assert moved == pytest.approx(h * f_x / weight_N, rel=1e-9)
        # Thrust that lifts part of the weight steepens the line: h f_x / (m g - f_z).
        moved = tf._foothold_shift_m(g, a, leg, t, 4.0, 10.0) - base
        assert moved == pytest.approx(h * 4.0 / (weight_N - 10.0), rel=1e-9)


def test_without_thrust_the_support_is_under_the_com_on_the_incline(env: WairHuskyEnv) -> None:
    # Mid-slope the ground is one plane: the vertical through the COM meets it at path length
    # (x_com - x0) / cos(a), so the shift of a thrust along the normal (which tilts F onto the
    # normal) moves the support by H tan(a), H the COM's height along the normal.
    g, a, _ = env.trot.kernel_arrays()
    t = 4.0
    alpha = env.ramp.slope_rad
    com = _mid_stance_com(env, t)
    x0 = env.ramp.slope_start_m
    height_along_normal = (com[2] - (com[0] - x0) * math.tan(alpha)) * math.cos(alpha)
    weight_N = a.cp[tt.CP_MASS] * a.cp[tt.CP_GRAVITY]
    # Thrust m g sin(a) up the slope leaves the ground to push along its normal.
    push = weight_N * math.sin(alpha)
    f_x, f_z = push * math.cos(alpha), push * math.sin(alpha)
    vertical = tf._foothold_shift_m(g, a, 0, t, 0.0, 0.0)
    along_normal = tf._foothold_shift_m(g, a, 0, t, f_x, f_z)
    assert along_normal - vertical == pytest.approx(height_along_normal * math.tan(alpha), rel=1e-9)


def test_ground_force_tilt_is_clamped_to_the_friction_cone(env: WairHuskyEnv) -> None:
    g, a, _ = env.trot.kernel_arrays()
    gp = g.gp
    weight_N = a.cp[tt.CP_MASS] * a.cp[tt.CP_GRAVITY]
    x_flat = env.ramp.slope_start_m - 0.5
    assert tf._ground_force_tilt_rad(a, gp, x_flat, 3.0, 0.0) == pytest.approx(
        math.atan2(-3.0, weight_N)
    )
    cone = math.atan(env.ramp.mu)
    assert tf._ground_force_tilt_rad(a, gp, x_flat, 1e4, 0.0) == pytest.approx(-cone)
    # On the incline the cone is about its normal, tilted back by the slope.
    x_slope = env.ramp.slope_start_m + 0.5
    nx, nz = gd.normal_xz(gp, x_slope, 0.0)
    assert tf._ground_force_tilt_rad(a, gp, x_slope, -1e4, 0.0) == pytest.approx(
        math.atan2(nx, nz) + cone
    )
    # A thrust that lifts the whole robot leaves no support to place: the vertical rule.
    assert tf._ground_force_tilt_rad(a, gp, x_flat, 5.0, 2.0 * weight_N) == 0.0


def test_thrust_across_the_walk_moves_the_support_line_beside_the_com(env: WairHuskyEnv) -> None:
    # On the flat run-up F = (0, -f_y, m g - f_z): its line through the COM meets the ground
    # h f_y / (m g - f_z) beside the COM's vertical projection (towards the thrust), h the COM's
    # height; both feet of a pair move by that, so the diagonal line between them does too.
    g, a, _ = env.trot.kernel_arrays()
    t = 0.3
    h = float(_mid_stance_com(env, t)[2])
    weight_N = a.cp[tt.CP_MASS] * a.cp[tt.CP_GRAVITY]
    assert tf._lateral_support_shift_m(g, a, t, 0.0, 0.0) == 0.0
    for f_y in (-4.0, 3.0):
        assert tf._lateral_support_shift_m(g, a, t, f_y, 0.0) == pytest.approx(
            h * f_y / weight_N, rel=1e-9
        )
    assert tf._lateral_support_shift_m(g, a, t, 3.0, 10.0) == pytest.approx(
        h * 3.0 / (weight_N - 10.0), rel=1e-9
    )
    # No further than the friction cone lets the ground force lean.
    assert tf._lateral_support_shift_m(g, a, t, 1e4, 0.0) == pytest.approx(h * env.ramp.mu)


def test_sagittal_body_keeps_its_footholds_unshifted() -> None:
    env = WairHuskyEnv(slope_deg=30.0, mu=1.0, body_mode="sagittal")
    g, a, _ = env.trot.kernel_arrays()
    assert tf._foothold_shift_m(g, a, 0, 2.0, 5.0, 1.0) == 0.0


def test_free_body_climbs_30_deg_with_a_steady_forward_thrust() -> None:
    # 5 N along the body's x: a support under the COM's vertical projection (the rule before
    # the ground force's line of action) tipped the robot over in every one of these seeds.
    env = WairHuskyEnv(slope_deg=30.0, mu=1.0, body_mode="3d")
    wrench = np.array([5.0, 0.0, 0.0, 0.0, 0.0, 0.0])
    for seed in range(3):
        env.reset(seed=seed)
        for _ in range(400):
            _, _, terminated, _, info = env.step(thrust_action(env, wrench))
            if terminated:
                break
        assert info["is_success"], (seed, info["distance_along_slope_m"])
