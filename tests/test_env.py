"""The WairHusky Gymnasium environments."""

from __future__ import annotations

import pickle
import subprocess
import sys
import warnings

import gymnasium as gym
import numpy as np
import pytest

import wair_gym
from wair_gym.envs.rewards import REWARD_TERMS
from wair_gym.envs.wair_husky_v0 import WairHuskyEnv


def _rollout(env: gym.Env, actions: np.ndarray, seed: int) -> list[tuple]:
    obs, info = env.reset(seed=seed)
    out = [(obs.copy(), 0.0, info["distance_along_slope_m"])]
    for a in actions:
        obs, r, term, trunc, info = env.step(a)
        out.append((obs.copy(), r, info["distance_along_slope_m"], info["mu_eff"].copy()))
        if term or trunc:
            break
    return out


@pytest.mark.parametrize("env_id", list(wair_gym.ENV_IDS))
def test_env_checkers_pass_without_warnings(env_id: str) -> None:
    from gymnasium.utils.env_checker import check_env as gym_check
    from stable_baselines3.common.env_checker import check_env as sb3_check

    env = gym.make(env_id)
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        gym_check(env.unwrapped, skip_render_check=True)
        sb3_check(env.unwrapped, warn=True)
    env.close()


def test_make_without_prior_import() -> None:
    code = (
        "import gymnasium as gym; e = gym.make('wair_gym:WairHusky-v0'); e.reset(seed=0); "
        "print(e.spec.max_episode_steps)"
    )
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True)
    assert int(out.stdout.strip()) > 0


def test_same_seed_same_everything() -> None:
    rng = np.random.default_rng(0)
    actions = rng.uniform(-1, 1, size=(200, 3)).astype(np.float32)
    a = _rollout(gym.make("WairHusky-v0"), actions, seed=7)
    b = _rollout(gym.make("WairHusky-v0"), actions, seed=7)
    assert len(a) == len(b)
    for x, y in zip(a, b, strict=True):
        for u, v in zip(x, y, strict=True):
            np.testing.assert_array_equal(u, v)


def test_pickled_env_continues_identically() -> None:
    env = WairHuskyEnv()
    env.reset(seed=3)
    rng = np.random.default_rng(1)
    for _ in range(30):
        env.step(rng.uniform(-0.3, 0.3, 3).astype(np.float32))
    clone = pickle.loads(pickle.dumps(env))
    for _ in range(40):
        a = rng.uniform(-0.3, 0.3, 3).astype(np.float32)
        o1, r1, t1, _, i1 = env.step(a)
        o2, r2, t2, _, i2 = clone.step(a)
        np.testing.assert_array_equal(o1, o2)
        assert r1 == r2 and t1 == t2
        assert i1["reward_terms"] == i2["reward_terms"]
        if t1:
            break


@pytest.mark.parametrize("env_id", ["WairHusky-v0", "WairHusky3D-v0", "WairHuskyResidual-v0"])
def test_reward_is_the_sum_of_its_terms(env_id: str) -> None:
    env = gym.make(env_id)
    env.reset(seed=0)
    rng = np.random.default_rng(2)
    for _ in range(150):
        _, r, term, trunc, info = env.step(env.action_space.sample() * rng.uniform())
        assert set(info["reward_terms"]) == set(REWARD_TERMS)
        assert r == pytest.approx(sum(info["reward_terms"].values()), abs=1e-12)
        if term or trunc:
            env.reset()


def _run(env: WairHuskyEnv, action: np.ndarray, steps: int) -> tuple[dict[str, float], dict]:
    env.reset(seed=0)
    totals = dict.fromkeys(REWARD_TERMS, 0.0)
    info: dict = {}
    for _ in range(steps):
        _, _, term, trunc, info = env.step(action)
        for k, v in info["reward_terms"].items():
            totals[k] += v
        if term or trunc:
            break
    return totals, info


def test_zero_action_fails_on_the_headline_slope_and_the_terms_say_so() -> None:
    env = WairHuskyEnv(slope_deg=30.0, mu=0.35)
    totals, info = _run(env, np.zeros(3, dtype=np.float32), 400)
    assert info["distance_along_slope_m"] < 1.0 or info["fell"]
    assert not info["is_success"]
    assert totals["friction_cone"] < 0.0
    assert totals["foot_slip"] < 0.0
    assert info["foot_slip_m"] > 0.05


def test_zero_action_progresses_on_a_gentle_slope() -> None:
    env = WairHuskyEnv(slope_deg=10.0, mu=0.35)
    totals, info = _run(env, np.zeros(3, dtype=np.float32), 400)
    assert not info["fell"]
    assert info["distance_along_slope_m"] > 0.5
    assert totals["progress"] > 0.0
    assert totals["thrust_effort"] == 0.0  # no thrust commanded, none applied
    assert totals["fall"] == 0.0


def test_thrust_effort_and_normal_force_fire_with_lifting_thrust() -> None:
    env = WairHuskyEnv(slope_deg=10.0, thrust_to_weight=1.5)
    up = np.array([0.0, 1.0, 0.0], dtype=np.float32)  # 1.5 x weight straight up in body z
    totals, info = _run(env, up, 40)
    assert totals["thrust_effort"] < 0.0
    assert totals["normal_force"] < 0.0
    assert info["thrust_wrench"][2] > 0.0


def test_fall_term_fires_on_a_fall() -> None:
    # Three times the weight pressing the body down: the torque-limited legs fold.
    env = WairHuskyEnv(slope_deg=0.0, mu=0.35, thrust_to_weight=3.0)
    push = np.array([0.0, -1.0, 0.0], dtype=np.float32)
    totals, info = _run(env, push, 200)
    assert info["fell"]
    assert totals["fall"] == pytest.approx(env.weights.fall)


def test_actions_are_clipped_and_nan_refused() -> None:
    env = WairHuskyEnv()
    env.reset(seed=0)
    _, _, _, _, info_big = env.step(np.array([5.0, 0.0, 0.0], dtype=np.float32))
    env.reset(seed=0)
    _, _, _, _, info_one = env.step(np.array([1.0, 0.0, 0.0], dtype=np.float32))
    np.testing.assert_array_equal(info_big["thrust_wrench"], info_one["thrust_wrench"])
    with pytest.raises(ValueError, match="finite"):
        env.step(np.array([np.nan, 0.0, 0.0], dtype=np.float32))
    with pytest.raises(ValueError, match="shape"):
        env.step(np.zeros(4, dtype=np.float32))


@pytest.mark.parametrize(
    ("kwargs", "name"),
    [
        ({"slope_deg": 95.0}, "slope_deg"),
        ({"mu": 0.0}, "mu"),
        ({"action_mode": "torque"}, "action_mode"),
        ({"leg_mode": "crawl"}, "leg_mode"),
        ({"body_mode": "2d"}, "body_mode"),
        ({"control_period_s": -1.0}, "control_period_s"),
        ({"frame_skip": 0}, "frame_skip"),
        ({"reward_weights": {"speed": 1.0}}, "reward_weights"),
        ({"domain_randomization": {"friction_mu": (0.5, 0.2)}}, "friction_mu"),
        ({"render_mode": "ascii"}, "render_mode"),
        ({"success_distance_m": 10.0}, "success_distance_m"),
    ],
)
def test_bad_kwargs_name_the_argument(kwargs: dict, name: str) -> None:
    with pytest.raises(ValueError, match=name):
        WairHuskyEnv(**kwargs)


def test_rgb_array_render_headless() -> None:
    env = gym.make("WairHusky-v0", render_mode="rgb_array", width=160, height=120)
    env.reset(seed=0)
    env.step(env.action_space.sample())
    frame = env.render()
    assert frame.shape == (120, 160, 3) and frame.dtype == np.uint8
    assert frame.std() > 1.0  # not a blank image
    env.close()


def test_domain_randomization_changes_the_physics_per_reset() -> None:
    env = WairHuskyEnv(domain_randomization={"friction_mu": (0.2, 0.5),
                                             "body_mass_scale": (0.9, 1.1)})
    env.reset(seed=0)
    m1 = env.model.body_mass[env.index.torso_body], env._mu
    env.reset(seed=1)
    m2 = env.model.body_mass[env.index.torso_body], env._mu
    assert m1 != m2
    assert 0.2 <= m1[1] <= 0.5


def test_vector_envs() -> None:
    from stable_baselines3.common.env_util import make_vec_env
    from stable_baselines3.common.vec_env import SubprocVecEnv

    venv = gym.make_vec("WairHusky-v0", num_envs=2, vectorization_mode="sync")
    obs, _ = venv.reset(seed=0)
    assert obs.shape[0] == 2
    venv.step(np.zeros((2, 3), dtype=np.float32))
    venv.close()
    # Subprocess workers start fresh interpreters: the "module:id" form imports wair_gym there.
    sb = make_vec_env("wair_gym:WairHusky-v0", n_envs=2, vec_env_cls=SubprocVecEnv, seed=0)
    obs = sb.reset()
    obs, _rew, _done, infos = sb.step(np.zeros((2, 3), dtype=np.float32))
    assert obs.shape[0] == 2 and len(infos) == 2
    sb.close()


def test_reset_options_rebuild_the_ramp() -> None:
    env = WairHuskyEnv(slope_deg=30.0)
    obs, _ = env.reset(seed=0, options={"slope_deg": 10.0, "mu": 0.5})
    assert env.ramp.slope_deg == 10.0 and env.ramp.mu == 0.5
    assert obs[-1] == pytest.approx(np.radians(10.0))
    incline = env.index.ground_geoms[1]
    assert env.model.geom_friction[incline, 0] == pytest.approx(0.5)
    env.reset(seed=0)
    assert env.ramp.slope_deg == 30.0 and env.ramp.mu == 0.35
    with pytest.raises(ValueError, match="slope_deg"):
        env.reset(options={"slope_deg": 95.0})
    with pytest.raises(ValueError, match="unknown"):
        env.reset(options={"gravity": 1.0})
