"""Analytic leg kinematics against MuJoCo's own frames, and IK as FK's inverse."""

from __future__ import annotations

import mujoco
import numpy as np
import pytest

from wair_gym.core.params import LEG_NAMES, HuskyParams
from wair_gym.core.terrain import RampConfig
from wair_gym.model.builder import build_model
from wair_gym.model.kinematics import LegKinematics
from wair_gym.model.names import BODY_MODES, ModelIndex

PARAMS = HuskyParams()
KIN = LegKinematics(PARAMS)


def _random_angles(rng: np.random.Generator, n: int) -> np.ndarray:
    lo, hi = KIN.limits_rad[:, 0], KIN.limits_rad[:, 1]
    return rng.uniform(lo, hi, size=(n, len(LEG_NAMES), 3))


@pytest.mark.parametrize("body_mode", BODY_MODES)
def test_forward_kinematics_matches_mujoco_sites(body_mode: str) -> None:
    model = build_model(PARAMS, RampConfig(), body_mode)
    data = mujoco.MjData(model)
    idx = ModelIndex.from_model(model)
    rng = np.random.default_rng(11)
    for q in _random_angles(rng, 50):
        mujoco.mj_resetDataKeyframe(model, data, idx.home_key)
        if body_mode == "3d":
            quat = rng.normal(size=4)
            data.qpos[idx.root_qpos_adr] = [*rng.uniform(-1, 1, 3), *(quat / np.linalg.norm(quat))]
        else:
            data.qpos[idx.root_qpos_adr] = [*rng.uniform(-1, 1, 2), rng.uniform(-1.0, 1.0)]
        data.qpos[idx.leg_qpos_adr] = q
        mujoco.mj_kinematics(model, data)
        rot = data.xmat[idx.torso_body].reshape(3, 3)
        feet_body = (data.site_xpos[idx.foot_sites] - data.xpos[idx.torso_body]) @ rot
        np.testing.assert_allclose(KIN.forward(q), feet_body, atol=1e-12)


def test_inverse_kinematics_inverts_forward_kinematics() -> None:
    rng = np.random.default_rng(5)
    for q in _random_angles(rng, 200):
        for leg in range(len(LEG_NAMES)):
            foot = KIN.foot_position(leg, q[leg])
            sol = KIN.inverse(leg, foot)
            assert sol.reachable, sol.reason
            np.testing.assert_allclose(KIN.foot_position(leg, sol.angles_rad), foot, atol=1e-12)
            # Two HF angles 2 acos(c / r) apart reach a foot at distance r from the HF axis (c:
            # the lateral HS offset). Once they are further apart than the HF range (r > 0.1 m:
            # every standing or walking pose) only one is admissible and IK must return it.
            d = foot - KIN.hip_m[leg]
            if np.hypot(d[1], d[2]) > 0.1:
                np.testing.assert_allclose(sol.angles_rad, q[leg], atol=1e-9)


def test_unreachable_targets_are_flagged_or_raise() -> None:
    far = KIN.standing_feet_m()[0] + np.array([0.0, 0.0, -0.2])  # beyond the longest leg
    sol = KIN.inverse(0, far)
    assert not sol.reachable
    assert "leg length" in sol.reason
    lo, hi = KIN.limits_rad[:, 0], KIN.limits_rad[:, 1]
    assert np.all(sol.angles_rad >= lo - 1e-12) and np.all(sol.angles_rad <= hi + 1e-12)
    with pytest.raises(ValueError, match="unreachable: leg length"):
        KIN.inverse(0, far, strict=True)
    # A foot pulled far inward needs adduction beyond the HF limit.
    inward = KIN.standing_feet_m()[2] + np.array([0.0, -0.15, 0.0])
    assert "HF" in KIN.inverse(2, inward).reason
    with pytest.raises(ValueError, match="leg must be in"):
        KIN.inverse(4, far)
    with pytest.raises(ValueError, match="foot_m must be a finite 3-vector"):
        KIN.inverse(0, np.array([0.0, np.inf, 0.0]))


def test_standing_pose_has_the_nominal_leg_length_below_each_hip() -> None:
    feet = KIN.standing_feet_m()
    q = KIN.standing_angles_rad()
    np.testing.assert_allclose(KIN.forward(q), feet, atol=1e-12)
    np.testing.assert_allclose(q[:, 0], 0.0, atol=1e-12)
    hs = PARAMS.sagittal_hip_positions_m()
    np.testing.assert_allclose(np.linalg.norm(feet - hs, axis=1), PARAMS.nominal_leg_length_m)
    with pytest.raises(ValueError, match="leg_length_m must be in"):
        KIN.standing_feet_m(0.6)
