"""The compiled leg kinematics, NNLS and stance-force fit against independent references: the
rotation-matrix chain of the leg, scipy's nnls, and the stance fit assembled with NumPy."""

from __future__ import annotations

import math

import numpy as np
import pytest
from numba import njit
from scipy.optimize import nnls

from wair_gym.core.params import LEG_NAMES, HuskyParams
from wair_gym.core.rotations import rot_x, rot_y
from wair_gym.gait.stance import (
    StanceForceConfig,
    friction_cone_rays,
    nnls_solve,
    stance_force_fit,
    stance_forces,
)
from wair_gym.model.kinematics import (
    IK_HF_RANGE,
    IK_HS_RANGE,
    IK_K_RANGE,
    IK_LENGTH,
    IK_NEAR_AXIS,
    LegKinematics,
    fk_leg,
    ik_leg,
)

KIN = LegKinematics(HuskyParams())
TOL = 1e-9  # the slack of the IK's limit checks


def _narrow_knee() -> LegKinematics:
    """Knee limits inside those the leg lengths follow from: the only way to reach the knee
    clamp, which consistent parameters never need."""
    kin = LegKinematics(HuskyParams())
    kin.limits_rad[2] = np.radians([80.0, 120.0])
    return kin


def _ik_args(leg: int, kin: LegKinematics = KIN) -> tuple:
    return (
        kin.hip_m[leg], kin.hs_offset_m[leg], float(kin.sign_y[leg]), kin.femur_m, kin.tibia_m,
        kin.limits_rad, kin.min_length_m, kin.max_length_m,
    )


def _fk_reference(leg: int, q: np.ndarray) -> np.ndarray:
    """The leg as a chain of rotations: HF about x (mirrored), HS and K about y."""
    hf, hs, k = q
    planar = rot_y(hs) @ (
        np.array([0.0, 0.0, -KIN.femur_m]) + rot_y(k) @ np.array([0.0, 0.0, -KIN.tibia_m])
    )
    return KIN.hip_m[leg] + rot_x(KIN.sign_y[leg] * hf) @ (KIN.hs_offset_m[leg] + planar)


_NARROW_KNEE = _narrow_knee()


# --- leg kinematics ----------------------------------------------------------------------------


def test_fk_kernel_matches_the_rotation_chain() -> None:
    rng = np.random.default_rng(0)
    for _ in range(500):
        leg = int(rng.integers(len(LEG_NAMES)))
        q = rng.uniform(-2.0, 2.0, 3)
        expected = _fk_reference(leg, q)
        np.testing.assert_allclose(fk_leg(*_ik_args(leg)[:5], q), expected, atol=1e-15)
        np.testing.assert_allclose(KIN.foot_position(leg, q), expected, atol=1e-15)
        np.testing.assert_allclose(KIN.foot_position(leg, q.tolist()), expected, atol=1e-15)
    with pytest.raises(ValueError, match="angles_rad must be a 3-vector"):
        KIN.foot_position(0, np.zeros(4))


def _random_targets(rng: np.random.Generator, n: int) -> list[tuple[int, np.ndarray]]:
    """Foot targets around the standing pose, from small steps to far outside the workspace,
    and some close to the HF axis."""
    feet = KIN.standing_feet_m()
    out = []
    for i in range(n):
        leg = int(rng.integers(len(LEG_NAMES)))
        if i % 10 == 0:
            oy = KIN.hs_offset_m[leg, 1]
            d = np.array([rng.normal() * 0.1, oy * rng.uniform(-1.2, 1.2), rng.normal() * 0.02])
            out.append((leg, KIN.hip_m[leg] + d))
        else:
            out.append((leg, feet[leg] + rng.normal(size=3) * rng.choice([0.02, 0.1, 0.3])))
    return out


def test_ik_kernel_flags_and_diagnostics_describe_its_clamping() -> None:
    rng = np.random.default_rng(1)
    seen = 0
    for i, (leg, foot) in enumerate(_random_targets(rng, 4000)):
        kin = KIN if i % 2 else _NARROW_KNEE
        angles, flags, diag = ik_leg(*_ik_args(leg, kin), foot)
        lim = kin.limits_rad
        d = foot - KIN.hip_m[leg]
        near = math.hypot(d[1], d[2]) <= abs(KIN.hs_offset_m[leg, 1])
        assert bool(flags & IK_NEAR_AXIS) == near
        bounds = [(lim[0, 0], lim[0, 1]), (KIN.min_length_m, KIN.max_length_m), tuple(lim[1]),
                  tuple(lim[2])]
        for bit, value, (lo, hi) in zip(
            (IK_HF_RANGE, IK_LENGTH, IK_HS_RANGE, IK_K_RANGE), diag, bounds, strict=True
        ):
            assert bool(flags & bit) == (not lo - TOL <= value <= hi + TOL)
        # The angles are the diagnostics, clamped where flagged.
        for j, (value, (lo, hi), bit) in enumerate(
            zip(diag[[0, 2, 3]], lim, (IK_HF_RANGE, IK_HS_RANGE, IK_K_RANGE), strict=True)
        ):
            assert angles[j] == (min(max(value, lo), hi) if flags & bit else value)
        assert np.all(angles >= lim[:, 0] - TOL) and np.all(angles <= lim[:, 1] + TOL)
        if flags == 0:
            np.testing.assert_allclose(_fk_reference(leg, angles), foot, atol=1e-12)
        elif flags == IK_LENGTH:
            # Too near or too far only: the foot goes to the nearest reachable length, on the
            # line from the hip sagittal joint to the target (which lies in the HS plane).
            hs_joint = KIN.hip_m[leg] + rot_x(KIN.sign_y[leg] * angles[0]) @ KIN.hs_offset_m[leg]
            reached = _fk_reference(leg, angles) - hs_joint
            clamped = min(max(diag[1], KIN.min_length_m), KIN.max_length_m)
            assert np.linalg.norm(reached) == pytest.approx(clamped, abs=1e-12)
            if diag[1] > 0.0:
                target = foot - hs_joint
                np.testing.assert_allclose(reached / clamped, target / np.linalg.norm(target),
                                           atol=1e-9)
        seen |= flags
    assert seen == IK_NEAR_AXIS | IK_HF_RANGE | IK_LENGTH | IK_HS_RANGE | IK_K_RANGE


def test_inverse_reports_the_kernel_result_and_its_reasons() -> None:
    rng = np.random.default_rng(2)
    texts = {
        IK_NEAR_AXIS: "m of the HF axis",
        IK_HF_RANGE: "HF ",
        IK_LENGTH: "leg length ",
        IK_HS_RANGE: "HS ",
        IK_K_RANGE: "K ",
    }
    for i, (leg, foot) in enumerate(_random_targets(rng, 1000)):
        kin = KIN if i % 2 else _NARROW_KNEE
        angles, flags, diag = ik_leg(*_ik_args(leg, kin), foot)
        sol = kin.inverse(leg, foot)
        np.testing.assert_array_equal(sol.angles_rad, angles)
        assert sol.reachable == (flags == 0)
        parts = sol.reason.split("; ") if sol.reason else []
        expected = [text for bit, text in texts.items() if flags & bit]
        assert len(parts) == len(expected)
        for part, text in zip(parts, expected, strict=True):
            assert text in part
        if flags & IK_LENGTH:
            assert f"leg length {diag[1]:.4f} m outside" in sol.reason
        if flags & IK_K_RANGE:
            assert f"K {math.degrees(diag[3]):.1f} deg" in sol.reason
        if flags:
            with pytest.raises(ValueError, match=f"of leg {LEG_NAMES[leg]} unreachable"):
                kin.inverse(leg, foot, strict=True)
        else:
            assert kin.inverse(leg, foot, strict=True).reachable


@njit
def _compiled_round_trip(hip, offset, sign, femur, tibia, limits, lo, hi, q):
    foot = fk_leg(hip, offset, sign, femur, tibia, q)
    angles, flags, _ = ik_leg(hip, offset, sign, femur, tibia, limits, lo, hi, foot)
    return angles, flags


def test_kernels_are_callable_from_compiled_code() -> None:
    q = KIN.standing_angles_rad()[1] + np.array([0.05, 0.1, -0.1])
    a = _ik_args(1)
    angles, flags = _compiled_round_trip(*a[:5], a[5], a[6], a[7], q)
    assert flags == 0
    np.testing.assert_allclose(angles, q, atol=1e-9)


# --- NNLS ---------------------------------------------------------------------------------------


def _kkt_violation(a: np.ndarray, b: np.ndarray, x: np.ndarray) -> float:
    """Largest breach of the optimality conditions of NNLS, relative to the problem's scale:
    x >= 0, gradient A^T (b - A x) <= 0, and zero where x > 0."""
    w = a.T @ (b - a @ x)
    scale = max(1.0, float(np.abs(a).max() * (np.abs(b).max() + np.abs(a @ x).max())))
    return max(float(-x.min(initial=0.0)), float(w.max(initial=0.0)) / scale,
               float(np.abs(w[x > 0]).max(initial=0.0)) / scale)


def test_nnls_matches_scipy_on_full_rank_problems() -> None:
    rng = np.random.default_rng(3)
    for trial in range(600):
        n = int(rng.integers(1, 16))
        m = n + int(rng.integers(0, 10))
        a = rng.normal(size=(m, n))
        if trial % 3 == 0:
            a *= 10.0 ** rng.uniform(-3.0, 3.0, n)  # badly scaled columns
        b = rng.normal(size=m) * 10.0
        expected, rnorm = nnls(a, b)
        a0, b0 = a.copy(), b.copy()
        x = nnls_solve(a, b)
        np.testing.assert_array_equal(a, a0)
        np.testing.assert_array_equal(b, b0)
        assert np.all(x >= 0.0)
        np.testing.assert_allclose(x, expected, rtol=1e-9, atol=1e-9 * max(1.0, expected.max()))
        assert np.linalg.norm(a @ x - b) == pytest.approx(rnorm, rel=1e-10, abs=1e-10)


def test_nnls_with_the_optimum_inside_the_orthant_is_least_squares() -> None:
    rng = np.random.default_rng(4)
    for _ in range(200):
        n = int(rng.integers(1, 12))
        a = rng.normal(size=(n + int(rng.integers(0, 8)), n))
        b = a @ rng.uniform(0.5, 2.0, n) + 0.01 * rng.normal(size=a.shape[0])
        lsq = np.linalg.lstsq(a, b, rcond=None)[0]
        assert np.all(lsq > 0.0)
        np.testing.assert_allclose(nnls_solve(a, b), lsq, rtol=1e-9, atol=1e-12)
        np.testing.assert_allclose(nnls_solve(a, b), nnls(a, b)[0], rtol=1e-9, atol=1e-12)


def test_nnls_solves_rank_deficient_problems() -> None:
    """Dependent columns (products of thin factors, repeated or zero columns, more columns than
    rows): the minimiser need not be unique, the optimality conditions and the residual are."""
    rng = np.random.default_rng(5)
    compared = 0
    for trial in range(600):
        m, n = int(rng.integers(1, 16)), int(rng.integers(2, 16))
        kind = trial % 4
        if kind == 0:
            r = int(rng.integers(1, max(2, min(m, n))))
            a = rng.normal(size=(m, r)) @ rng.normal(size=(r, n))
        else:
            a = rng.normal(size=(m, n))
            if kind == 1:
                a[:, -1] = 2.0 * a[:, 0]
            elif kind == 2:
                a[:, 1] = 0.0
            else:
                a = rng.normal(size=(min(m, n - 1), n))
        b = rng.normal(size=a.shape[0])
        x = nnls_solve(a, b)
        assert _kkt_violation(a, b, x) < 1e-10
        expected, rnorm = nnls(a, b)
        # scipy (0.01 in its dependence test) now and then keeps a round-off column with a
        # coefficient of ~1e15: no reference then.
        if expected.max(initial=0.0) < 1e6:
            compared += 1
            assert np.linalg.norm(a @ x - b) == pytest.approx(rnorm, rel=1e-9, abs=1e-9)
    assert compared > 550


def test_nnls_edge_cases() -> None:
    a = np.array([[1.0, 0.0], [1.0, 0.0], [0.0, 1.0]])
    np.testing.assert_allclose(nnls_solve(a, np.array([2.0, 1.0, 1.0])), [1.5, 1.0])
    np.testing.assert_array_equal(nnls_solve(a, np.array([-1.0, -1.0, -1.0])), [0.0, 0.0])
    np.testing.assert_array_equal(nnls_solve(np.zeros((3, 2)), np.ones(3)), [0.0, 0.0])
    np.testing.assert_allclose(nnls_solve(np.array([[2.0]]), np.array([3.0])), [1.5])
    np.testing.assert_allclose(nnls_solve(np.array([[1.0, 1.0]]), np.array([2.0])).sum(), 2.0)


# --- the stance-force fit -----------------------------------------------------------------------


def _rays_reference(n: np.ndarray, mu: float, sagittal: bool) -> np.ndarray:
    t1 = np.cross([0.0, 1.0, 0.0], n)
    t1 /= np.linalg.norm(t1)
    tangents = [t1] if sagittal else [t1, np.cross(n, t1)]
    return np.array([n + s * mu * t for t in tangents for s in (1.0, -1.0)])


def _fit_reference(points, normals, com, wrench, mu_ctrl, cfg, sagittal):
    """The fit assembled column by column with np.cross and solved by scipy: forces (k, 3)."""
    rows = [0, 2, 4] if sagittal else list(range(6))
    weight = np.array([1.0, 1.0, 1.0] + [cfg.moment_weight_per_m] * 3)
    columns, base = [], np.zeros(6)
    rays = [_rays_reference(n, mu_ctrl, sagittal) for n in normals]
    for p, n, r in zip(points, normals, rays, strict=True):
        d = p - com
        columns += [np.concatenate([e, np.cross(d, e)]) for e in r]
        f0 = cfg.f_min_N * n
        base += np.concatenate([f0, np.cross(d, f0)])
    a = (np.array(columns).T * weight[:, None])[rows]
    b = ((wrench - base) * weight)[rows]
    if cfg.regularization > 0.0:
        k, nr = len(points), len(rays[0])
        reg = np.zeros((3 * k, k * nr))
        for i, r in enumerate(rays):
            reg[3 * i : 3 * i + 3, i * nr : (i + 1) * nr] = r.T
        a = np.vstack([a, math.sqrt(cfg.regularization) * reg])
        b = np.concatenate([b, np.zeros(3 * k)])
    beta = nnls(a, b)[0].reshape(len(points), -1)
    return np.array([cfg.f_min_N * n + r.T @ bi for n, r, bi in zip(normals, rays, beta, strict=True)])


def _random_stance(rng: np.random.Generator, sagittal: bool):
    k = int(rng.integers(1, 5))
    points = rng.normal(size=(k, 3)) * 0.3
    slope = rng.uniform(-0.7, 0.7, size=k)
    normals = np.column_stack([-np.sin(slope), np.zeros(k), np.cos(slope)])
    if not sagittal:
        normals[:, 1] = rng.normal(size=k) * 0.2
        normals /= np.linalg.norm(normals, axis=1, keepdims=True)
    com = rng.normal(size=3) * 0.2 + [0.0, 0.0, 0.35]
    wrench = np.concatenate([rng.normal(size=3) * 40.0 + [0.0, 0.0, 150.0], rng.normal(size=3) * 10.0])
    cfg = StanceForceConfig(cone_margin=rng.uniform(0.0, 0.3), f_min_N=rng.uniform(0.0, 10.0),
                            moment_weight_per_m=rng.uniform(0.5, 10.0),
                            regularization=float(rng.choice([0.0, 1e-4, 1e-2])))
    return points, normals, com, wrench, float(rng.uniform(0.1, 1.2)), cfg


def _wrench_of(points: np.ndarray, com: np.ndarray, forces: np.ndarray) -> np.ndarray:
    return np.concatenate([forces.sum(axis=0), np.cross(points - com, forces).sum(axis=0)])


@pytest.mark.parametrize("sagittal", [True, False])
def test_stance_fit_matches_the_numpy_scipy_reference(sagittal: bool) -> None:
    rng = np.random.default_rng(6 + sagittal)
    for _ in range(300):
        points, normals, com, wrench, mu, cfg = _random_stance(rng, sagittal)
        mu_ctrl = (1.0 - cfg.cone_margin) * mu
        expected = _fit_reference(points, normals, com, wrench, mu_ctrl, cfg, sagittal)
        forces = stance_force_fit(points, normals, com, wrench, mu_ctrl, cfg.f_min_N,
                                  cfg.moment_weight_per_m, cfg.regularization, sagittal)
        fit = stance_forces(points, normals, com, wrench, mu, cfg, sagittal)
        np.testing.assert_array_equal(fit.forces_N, forces)
        produced = _wrench_of(points, com, forces)
        np.testing.assert_allclose(fit.wrench, produced, rtol=1e-12, atol=1e-9)
        residual = wrench - produced
        if sagittal:
            residual[[1, 3, 5]] = 0.0
        np.testing.assert_allclose(fit.residual, residual, rtol=1e-12, atol=1e-9)
        scale = max(1.0, float(np.abs(expected).max()))
        if cfg.regularization > 0.0:  # a unique minimiser
            np.testing.assert_allclose(forces, expected, atol=1e-8 * scale)
        else:  # many minimisers with the same wrench error
            res_ref = wrench - _wrench_of(points, com, expected)
            rows = [0, 2, 4] if sagittal else list(range(6))
            w = np.array([1.0, 1.0, 1.0] + [cfg.moment_weight_per_m] * 3)[rows]
            assert np.linalg.norm(w * residual[rows]) == pytest.approx(
                np.linalg.norm(w * res_ref[rows]), rel=1e-8, abs=1e-8 * scale)
        # Inside the narrowed cones, pressing with at least f_min.
        for f, n in zip(forces, normals, strict=True):
            fn = f @ n
            assert fn >= cfg.f_min_N - 1e-9 * scale
            assert np.linalg.norm(f - fn * n) <= mu_ctrl * (fn - cfg.f_min_N) + 1e-9 * scale


@pytest.mark.parametrize("sagittal", [True, False])
def test_cone_rays_match_the_cross_product_construction(sagittal: bool) -> None:
    rng = np.random.default_rng(8)
    for _ in range(50):
        n = rng.normal(size=3)
        n /= np.linalg.norm(n)
        np.testing.assert_allclose(friction_cone_rays(n, 0.4, sagittal),
                                   _rays_reference(n, 0.4, sagittal), atol=1e-15)


def test_stance_forces_rejects_inputs_the_fit_cannot_use() -> None:
    cfg = StanceForceConfig()
    points = np.array([[0.2, 0.0, 0.0], [-0.2, 0.0, 0.0]])
    up = np.array([[0.0, 0.0, 1.0], [0.0, 0.0, 1.0]])
    com, wrench = np.array([0.0, 0.0, 0.35]), np.array([0.0, 0.0, 200.0, 0.0, 0.0, 0.0])
    with pytest.raises(ValueError, match="finite"):
        stance_forces(points, up, com + np.nan, wrench, 0.35, cfg, sagittal=True)
    with pytest.raises(ValueError, match="finite"):
        stance_forces(points, up, com, np.where(wrench > 0.0, np.inf, 0.0), 0.35, cfg, True)
    with pytest.raises(ValueError, match="x-z plane"):
        stance_forces(points, [[0.0, 1.0, 0.0], [0.0, 0.0, 1.0]], com, wrench, 0.35, cfg, True)
    with pytest.raises(ValueError, match="like the contact points"):
        stance_forces(points, up[:1], com, wrench, 0.35, cfg, sagittal=True)
    with pytest.raises(ValueError, match="x-z plane"):
        friction_cone_rays(np.array([0.0, 1.0, 0.0]), 0.35, sagittal=True)
