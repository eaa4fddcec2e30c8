"""The thrust-energy lower bound: by hand, against a block on a MuJoCo incline, and against the
headline episodes of the planners."""

from __future__ import annotations

import math

import gymnasium as gym
import mujoco
import numpy as np
import pytest

import wair_gym  # noqa: F401  (registers the ids)
from wair_gym.controllers import make_baseline
from wair_gym.core.params import GRAVITY_MPS2, HuskyParams
from wair_gym.core.statics import minimum_static_thrust, thrust_energy_lower_bound_N2s
from wair_gym.evaluation.metrics import EpisodeMetrics
from wair_gym.evaluation.thrust_bound import SlopeWindowRecorder


def test_bound_by_hand_on_the_headline_slope() -> None:
    # 5.52 kg: weight 54.151 N; shortfall 54.151 (0.5 - 0.35 * 0.866025) = 10.662 N;
    # the least mean thrust 10.662 / sqrt(1.1225) = 10.063 N, squared 101.27 N^2, times 3 s.
    assert thrust_energy_lower_bound_N2s(5.52, 30.0, 0.35, 3.0) == pytest.approx(303.81, abs=0.02)
    # Leaving 0.2 m/s slower than it entered, the robot lends 5.52 * 0.2 / 3 = 0.368 N of the
    # shortfall from its momentum: (10.662 - 0.368)^2 / 1.1225 * 3 = 283.2.
    assert thrust_energy_lower_bound_N2s(5.52, 30.0, 0.35, 3.0, (-0.2, 0.0)) == pytest.approx(
        283.2, abs=0.1
    )
    # Friction alone holds below arctan(mu) = 19.3 deg, and a fast enough entry coasts up.
    assert thrust_energy_lower_bound_N2s(5.52, 15.0, 0.35, 3.0) == 0.0
    assert thrust_energy_lower_bound_N2s(5.52, 30.0, 0.35, 3.0, (-6.0, 0.0)) == 0.0


def test_bound_is_the_energy_of_the_least_constant_thrust() -> None:
    # Any constant thrust meeting the cone condition costs T |f|^2 >= the bound; the one of
    # minimum_static_thrust (a separate rule) costs exactly the bound.
    m, alpha, mu, T = 5.52, 30.0, 0.35, 2.5
    bound = thrust_energy_lower_bound_N2s(m, alpha, mu, T)
    f_min = minimum_static_thrust(m, alpha, mu)
    assert T * f_min.norm_N**2 == pytest.approx(bound, rel=1e-12)
    rng = np.random.default_rng(0)
    a_rad = math.radians(alpha)
    need = m * GRAVITY_MPS2 * (math.sin(a_rad) - mu * math.cos(a_rad))
    ab = rng.uniform(-30.0, 30.0, size=(20000, 2))
    ok = ab[:, 0] + mu * ab[:, 1] >= need
    assert ok.sum() > 1000
    assert (T * (ab[ok] ** 2).sum(axis=1)).min() >= bound * (1 - 1e-12)


def test_bound_rejects_bad_input_by_name() -> None:
    with pytest.raises(ValueError, match="duration_s"):
        thrust_energy_lower_bound_N2s(5.0, 30.0, 0.35, 0.0)
    with pytest.raises(ValueError, match=r"velocity_change_mps\[0\]"):
        thrust_energy_lower_bound_N2s(5.0, 30.0, 0.35, 1.0, (math.nan, 0.0))
    with pytest.raises(ValueError, match="mass_kg"):
        thrust_energy_lower_bound_N2s(-1.0, 30.0, 0.35, 1.0)


def _block_on_incline(slope_deg: float, mu: float, mass_kg: float) -> tuple[mujoco.MjModel, mujoco.MjData]:
    """A box resting on a MuJoCo incline with the robot's contact settings (elliptic cone)."""
    spec = mujoco.MjSpec()
    spec.option.cone = mujoco.mjtCone.mjCONE_ELLIPTIC
    spec.option.noslip_iterations = 3
    spec.option.impratio = 3.0
    spec.option.timestep = 0.002
    a = math.radians(slope_deg)
    quat = [math.cos(-a / 2), 0.0, math.sin(-a / 2), 0.0]
    spec.worldbody.add_geom(type=mujoco.mjtGeom.mjGEOM_PLANE, size=[5, 5, 0.1], quat=quat,
                            friction=[mu, 0.005, 0.0001])
    h = 0.05
    body = spec.worldbody.add_body(name="block", pos=[-h * math.sin(a), 0, h * math.cos(a)],
                                   quat=quat)
    body.add_freejoint()
    body.add_geom(type=mujoco.mjtGeom.mjGEOM_BOX, size=[0.1, 0.1, h], mass=mass_kg,
                  friction=[mu, 0.005, 0.0001])
    model = spec.compile()
    data = mujoco.MjData(model)
    for _ in range(200):  # let the block settle, held by a large up-slope force
        data.xfrc_applied[1, :3] = mass_kg * GRAVITY_MPS2 * math.sin(a) * np.array(
            [math.cos(a), 0, math.sin(a)]
        )
        mujoco.mj_step(model, data)
    data.qvel[:] = 0.0
    return model, data


@pytest.mark.parametrize("scale", [1.1, 0.8])
def test_block_on_a_mujoco_incline_meets_the_bound(scale: float) -> None:
    # A constant force along the least-thrust direction, 10 % above the minimum: the block stays
    # and spends 1.21x the bound. 20 % below it: the block slides down with its friction at the
    # cone's edge, and the bound with the measured velocity change is the energy spent, exactly
    # (a sign error in the momentum term would put it far off).
    slope, mu, m, T = 30.0, 0.35, 2.0, 1.0
    model, data = _block_on_incline(slope, mu, m)
    f = scale * minimum_static_thrust(m, slope, mu).world_N
    a = math.radians(slope)
    tangent = np.array([math.cos(a), 0, math.sin(a)])
    normal = np.array([-math.sin(a), 0, math.cos(a)])
    v0 = data.qvel[:3].copy()
    steps = round(T / model.opt.timestep)
    for _ in range(steps):
        data.xfrc_applied[1, :3] = f
        mujoco.mj_step(model, data)
    dv = data.qvel[:3] - v0
    energy = T * float(f @ f)
    bound = thrust_energy_lower_bound_N2s(m, slope, mu, T, (float(dv @ tangent), float(dv @ normal)))
    if scale > 1:
        assert abs(dv @ tangent) < 1e-3
        assert energy / bound == pytest.approx(scale**2, rel=1e-2)
    else:
        # m a_t = -0.2 x the shortfall: -0.2 g (sin a - mu cos a) = -0.386 m/s^2 over 1 s.
        assert float(dv @ tangent) == pytest.approx(-0.386, abs=0.02)
        assert bound == pytest.approx(energy, rel=1e-2)


@pytest.mark.parametrize(
    "controller", ["collocation", pytest.param("mpc", marks=pytest.mark.slow)]
)
def test_headline_planners_spend_at_least_the_bound(controller: str) -> None:
    env = gym.make("WairHusky-v1")
    base = env.unwrapped
    ctrl = make_baseline(controller)
    obs, info = env.reset(seed=0)
    ctrl.reset(base)
    rec = SlopeWindowRecorder(env)
    rec.reset()
    metrics = EpisodeMetrics(base.dt)
    metrics.start(info)
    done = False
    while not done:
        obs, _, term, trunc, info = env.step(ctrl.act(obs, base))
        metrics.update(info)
        rec.step(info)
        done = term or trunc
    summary = metrics.summary()
    b = rec.bound()
    assert summary["success_rate"] == 1.0
    assert b.mass_kg == pytest.approx(HuskyParams().total_mass_kg)
    # The trot takes about 3 s on the incline after the hind feet leave the flat.
    assert 2.0 < b.duration_s < 4.0
    assert b.bound_N2s > 250.0
    assert b.window_energy_N2s >= b.stepwise_bound_N2s >= b.bound_N2s
    assert summary["thrust_energy"] >= b.window_energy_N2s
    # The window's mean thrust meets the cone condition the bound rests on.
    a_par, b_into = b.mean_thrust_N
    assert b.duration_s * (a_par**2 + b_into**2) >= b.bound_N2s
