"""Each reward term fires when it should and stays at zero otherwise (pure functions over robots)."""

from __future__ import annotations

from typing import Any

import numpy as np
import pytest

from wair_gym.envs import rewards as rw
from wair_gym.envs.rewards import (
    REWARD_FUNCTIONS,
    REWARD_TERMS,
    RewardParams,
    RewardWeights,
    StepQuantities,
    params_records,
    weighted_terms,
    weights_vector,
)

DT = 0.02
BOTH = np.array([True, False, False, True])


def quantities(n: int = 1, **values: Any) -> StepQuantities:
    """Quantities of ``n`` robots: zeros (no contact, no thrust, mu 0.35, dt 0.02), with
    ``values`` broadcast to every robot."""
    base: dict[str, Any] = {
        "distance_before_m": 0.0, "distance_after_m": 0.0, "pitch_error_rad": 0.0, "roll_rad": 0.0,
        "mu_eff": np.zeros(4), "slip_speed_mps": np.zeros(4), "normal_force_N": np.zeros(4),
        "stance": np.zeros(4, dtype=bool), "stance_plan": np.zeros(4, dtype=bool), "fell": False,
        "thrust_wrench": np.zeros(6), "mu": 0.35, "dt_s": DT, "lateral_speed_mps": 0.0,
        "yaw_rate_radps": 0.0, "edf_command_fraction": np.zeros(4),
    }
    base.update(values)
    return StepQuantities(**{
        k: np.broadcast_to(np.asarray(v), (n, *np.shape(v))).copy() for k, v in base.items()
    })


def params(**values: float) -> np.void:
    return RewardParams(**values).as_record()[()]


def term(name: str, p: np.void | None = None, **values: Any) -> float:
    return float(REWARD_FUNCTIONS[name](quantities(**values), params() if p is None else p, 0))


def raw_terms(q: StepQuantities, records: np.ndarray) -> np.ndarray:
    """Unweighted terms: the listing with every weight 1."""
    return weighted_terms(q, records, np.ones((records.shape[0], len(REWARD_TERMS))))[0]


def test_progress_sign_follows_the_motion() -> None:
    assert term("progress", distance_before_m=0.10, distance_after_m=0.13) == pytest.approx(0.03)
    assert term("progress", distance_before_m=0.10, distance_after_m=0.10) == 0.0
    assert term("progress", distance_before_m=0.10, distance_after_m=0.05) == pytest.approx(-0.05)


def test_posture_fires_only_off_reference() -> None:
    assert term("posture") == 0.0
    assert term("posture", pitch_error_rad=0.1) == pytest.approx(0.01 * DT)
    assert term("posture", roll_rad=-0.2) == pytest.approx(0.04 * DT)


def test_friction_cone_fires_above_the_margin_for_stance_feet_only() -> None:
    mu, p = 0.35, params(cone_margin=0.8)
    inside = np.array([0.2, 0.34, 0.34, 0.2])  # utilisation 0.57 on stance feet
    assert term("friction_cone", p, mu_eff=inside, stance=BOTH, mu=mu) == 0.0
    at_edge = np.array([mu, 0.0, 0.0, mu])
    assert term("friction_cone", p, mu_eff=at_edge, stance=BOTH, mu=mu) == pytest.approx(2.0 * DT)
    # Swing feet never count, however large their (meaningless) ratio.
    swing_only = np.array([0.0, 1.0, 1.0, 0.0])
    assert term("friction_cone", p, mu_eff=swing_only, stance=BOTH, mu=mu) == 0.0


def test_foot_slip_counts_stance_distance() -> None:
    assert term("foot_slip", stance=BOTH) == 0.0
    slip = np.array([0.5, 9.0, 9.0, 0.25])
    assert term("foot_slip", slip_speed_mps=slip, stance=BOTH) == pytest.approx(0.75 * DT)
    assert rw.stance_slip_m(quantities(slip_speed_mps=slip, stance=BOTH), 0) == pytest.approx(
        0.75 * DT)


def test_normal_force_fires_below_f_min_on_planned_stance_feet() -> None:
    p = params(f_min_N=2.0)
    loaded = np.array([10.0, 0.0, 0.0, 5.0])
    assert term("normal_force", p, normal_force_N=loaded, stance_plan=BOTH) == 0.0
    unloaded = np.array([1.0, 0.0, 0.0, 0.0])
    assert term("normal_force", p, normal_force_N=unloaded, stance_plan=BOTH) == pytest.approx(
        1.5 * DT)
    # The planned stance, not the touching one: a planned foot in the air is the failure.
    assert term("normal_force", p, normal_force_N=unloaded, stance=BOTH) == 0.0
    assert term("normal_force", params(f_min_N=0.0), stance_plan=BOTH) == 0.0


def test_thrust_effort_is_the_papers_quadratic_cost() -> None:
    p = params(thrust_force_scale_N=10.0, thrust_moment_scale_Nm=2.0, w1=1.0, w2=3.0)
    assert term("thrust_effort", p) == 0.0
    wrench = np.array([10.0, 0.0, 0.0, 0.0, 2.0, 0.0])
    assert term("thrust_effort", p, thrust_wrench=wrench) == pytest.approx((0.5 + 1.5) * DT)


def test_fall_is_one_on_fall() -> None:
    assert term("fall") == 0.0 and term("fall", fell=True) == 1.0


def test_weights_cover_every_term_and_refuse_typos() -> None:
    assert list(RewardWeights().as_dict()) == list(REWARD_TERMS)
    with pytest.raises(ValueError, match="progres"):
        RewardWeights.from_mapping({"progres": 1.0})
    assert RewardWeights.from_mapping({"fall": -3.0}).fall == -3.0
    # A fresh config every time: no shared mutable default.
    assert RewardWeights.from_mapping(None) is not RewardWeights.from_mapping(None)


def test_terms_of_a_batch_equal_their_formulas_robot_by_robot() -> None:
    rng = np.random.default_rng(1)
    n = 50
    q = StepQuantities(
        distance_before_m=rng.normal(0, 1, n), distance_after_m=rng.normal(0, 1, n),
        pitch_error_rad=rng.normal(0, 0.3, n), roll_rad=rng.normal(0, 0.3, n),
        mu_eff=rng.uniform(0.0, 0.5, (n, 4)), slip_speed_mps=rng.uniform(0.0, 0.3, (n, 4)),
        normal_force_N=rng.uniform(-1.0, 12.0, (n, 4)), stance=rng.uniform(size=(n, 4)) < 0.5,
        stance_plan=rng.uniform(size=(n, 4)) < 0.5, fell=rng.uniform(size=n) < 0.2,
        thrust_wrench=rng.normal(0, 10, (n, 6)), mu=rng.uniform(0.2, 0.6, n),
        dt_s=np.full(n, DT), lateral_speed_mps=rng.normal(0, 0.5, n),
        yaw_rate_radps=rng.normal(0, 1.0, n), edf_command_fraction=rng.uniform(0.0, 1.0, (n, 4)),
    )
    all_params = [
        RewardParams(
            cone_margin=rng.uniform(0.5, 0.95), f_min_N=rng.uniform(0.0, 8.0),
            thrust_force_scale_N=rng.uniform(10, 50), thrust_moment_scale_Nm=rng.uniform(1, 5),
            w1=rng.uniform(0, 2), w2=rng.uniform(0, 2), edf_margin=rng.uniform(0.5, 0.95),
        ) for _ in range(n)
    ]
    raw = raw_terms(q, params_records(all_params))
    assert raw.shape == (n, len(REWARD_TERMS))
    for i in range(n):
        p = all_params[i]
        excess = np.maximum(0.0, q.mu_eff[i] / q.mu[i] - p.cone_margin) / (1.0 - p.cone_margin)
        short = np.maximum(0.0, p.f_min_N - q.normal_force_N[i]) / p.f_min_N
        f = q.thrust_wrench[i, :3] / p.thrust_force_scale_N
        m = q.thrust_wrench[i, 3:] / p.thrust_moment_scale_Nm
        want = {
            "progress": q.distance_after_m[i] - q.distance_before_m[i],
            "posture": (q.pitch_error_rad[i] ** 2 + q.roll_rad[i] ** 2) * DT,
            "friction_cone": np.sum(np.where(q.stance[i], excess**2, 0.0)) * DT,
            "foot_slip": np.sum(np.where(q.stance[i], q.slip_speed_mps[i], 0.0)) * DT,
            "normal_force": np.sum(np.where(q.stance_plan[i], short, 0.0)) * DT,
            "thrust_effort": (0.5 * p.w1 * (f @ f) + 0.5 * p.w2 * (m @ m)) * DT,
            "fall": 1.0 if q.fell[i] else 0.0,
            "lateral_slip": abs(q.lateral_speed_mps[i]) * DT,
            "yaw_rate": q.yaw_rate_radps[i] ** 2 * DT,
            "roll": q.roll_rad[i] ** 2 * DT,
            "edf_limit": np.sum(np.maximum(0.0, q.edf_command_fraction[i] - p.edf_margin) ** 2)
            / (1.0 - p.edf_margin) ** 2 * DT,
        }
        for k, name in enumerate(REWARD_TERMS):
            assert raw[i, k] == pytest.approx(want[name], rel=1e-12, abs=1e-15), (i, name)


def test_weighted_terms_are_weight_times_term_in_order() -> None:
    q = quantities(2, distance_after_m=0.03, roll_rad=0.1, fell=True)
    w = np.array([weights_vector(RewardWeights(progress=3.0, fall=-7.0)),
                  weights_vector(RewardWeights())])
    p = params_records([RewardParams(), RewardParams()])
    terms, _ = weighted_terms(q, p, w)
    np.testing.assert_array_equal(terms, raw_terms(q, p) * w)
    k = REWARD_TERMS.index
    assert terms[0, k("progress")] == pytest.approx(0.09)
    assert terms[0, k("fall")] == -7.0
    for name in REWARD_TERMS:  # every column is the term of its name
        assert raw_terms(q, p)[1, k(name)] == REWARD_FUNCTIONS[name](q, p[1], 1), name


def test_the_term_names_are_read_from_the_listing() -> None:
    assert REWARD_TERMS == (
        "progress", "posture", "friction_cone", "foot_slip", "normal_force", "thrust_effort",
        "fall", "lateral_slip", "yaw_rate", "roll", "edf_limit",
    )
    assert list(RewardWeights().as_dict()) == list(REWARD_TERMS)


def test_lateral_slip_fires_on_sideways_drift_only() -> None:
    assert term("lateral_slip") == 0.0
    assert term("lateral_slip", lateral_speed_mps=-0.2) == pytest.approx(0.2 * DT)
    # Forward motion and turning are not drift.
    assert term("lateral_slip", distance_after_m=0.05, yaw_rate_radps=1.0) == 0.0


def test_yaw_rate_fires_on_turning_only() -> None:
    assert term("yaw_rate") == 0.0
    assert term("yaw_rate", yaw_rate_radps=-0.5) == pytest.approx(0.25 * DT)
    assert term("yaw_rate", lateral_speed_mps=0.3, roll_rad=0.2) == 0.0


def test_roll_fires_on_roll_only() -> None:
    assert term("roll") == 0.0
    assert term("roll", roll_rad=-0.3) == pytest.approx(0.09 * DT)
    assert term("roll", pitch_error_rad=0.4, yaw_rate_radps=1.0) == 0.0


def test_edf_limit_fires_above_the_margin_and_is_one_per_fan_second_at_the_limit() -> None:
    p = params(edf_margin=0.9)
    assert term("edf_limit", p, edf_command_fraction=np.array([0.9, 0.5, 0.0, 0.89])) == 0.0
    at_limit = np.array([1.0, 0.0, 0.0, 1.0])  # two fans at their limit
    assert term("edf_limit", p, edf_command_fraction=at_limit) == pytest.approx(2.0 * DT)
    half_way = np.array([0.95, 0.0, 0.0, 0.0])  # (0.05 / 0.1)^2
    assert term("edf_limit", p, edf_command_fraction=half_way) == pytest.approx(0.25 * DT)


def test_v3_has_roll_and_edf_limit_and_the_older_versions_do_not() -> None:
    from wair_gym.envs.rewards import REWARD_VERSIONS

    for name in ("roll", "edf_limit"):
        assert getattr(REWARD_VERSIONS["v3"], name) is not None
        for older in ("v0", "v1", "v2"):
            assert getattr(REWARD_VERSIONS[older], name) is None
    # A constant of a term a reward does not have is not part of that reward's settings.
    assert "edf_margin" not in RewardParams().as_dict(REWARD_VERSIONS["v2"].weighted)
    assert RewardParams().as_dict(REWARD_VERSIONS["v3"].weighted)["edf_margin"] == 0.9


def test_a_term_belongs_to_the_versions_from_its_own_on() -> None:
    from wair_gym.envs.rewards import REWARD_VERSIONS, TERM_CFGS

    for name in ("lateral_slip", "yaw_rate"):
        assert TERM_CFGS[name].since == "v2"
        assert getattr(REWARD_VERSIONS["v0"], name) is None
        assert getattr(REWARD_VERSIONS["v1"], name) is None
        assert getattr(REWARD_VERSIONS["v2"], name) == TERM_CFGS[name].weight
    assert REWARD_VERSIONS["v2"].thrust_effort == REWARD_VERSIONS["v1"].thrust_effort == -20.0
    assert REWARD_VERSIONS["v1"].weighted == REWARD_TERMS[:7]
    assert REWARD_VERSIONS["v2"].weighted == REWARD_TERMS[:9]
    assert REWARD_VERSIONS["v3"].weighted == REWARD_TERMS
    # A weight given for a newer term makes it part of an older version's reward.
    assert "yaw_rate" in RewardWeights.from_mapping({"yaw_rate": -1.0}, "v1").weighted
