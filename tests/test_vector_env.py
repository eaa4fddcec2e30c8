"""The native vector env: robot i gives what the single env gives alone, N robots per call."""

from __future__ import annotations

from typing import Any

import gymnasium as gym
import numpy as np
import pytest
from gymnasium.vector import AutoresetMode, VectorEnv

import wair_gym  # noqa: F401
from wair_gym.envs import wair_husky
from wair_gym.envs.registration import ENV_IDS
from wair_gym.envs.vector import WairHuskyVectorEnv, info_row


def assert_same(x: Any, y: Any, path: str = "") -> None:
    """Equal values, keys, dtypes and masks, recursively (NaN equals NaN)."""
    if isinstance(x, dict):
        assert set(x) == set(y), (path, sorted(set(x) ^ set(y)))
        for k in x:
            assert_same(x[k], y[k], f"{path}/{k}")
        return
    if isinstance(x, tuple):
        assert len(x) == len(y), path
        for k, (a, b) in enumerate(zip(x, y, strict=True)):
            assert_same(a, b, f"{path}[{k}]")
        return
    x, y = np.asarray(x), np.asarray(y)
    assert x.dtype == y.dtype, (path, x.dtype, y.dtype)
    if x.dtype == object:
        assert x.shape == y.shape, path
        for a, b in zip(x, y, strict=True):
            if a is None or b is None:
                assert a is None and b is None, path
            else:
                assert_same(a, b, path)
        return
    np.testing.assert_array_equal(x, y, err_msg=path)


def both(env_id: str, n: int, mode: str, **kwargs: Any) -> tuple[VectorEnv, VectorEnv]:
    native = gym.make_vec(
        env_id, num_envs=n, vectorization_mode="vector_entry_point", autoreset_mode=mode, **kwargs
    )
    sync = gym.make_vec(
        env_id, num_envs=n, vectorization_mode="sync",
        vector_kwargs={"autoreset_mode": AutoresetMode(mode)}, **kwargs,
    )
    return native, sync


def run_side_by_side(native: VectorEnv, sync: VectorEnv, steps: int, scale: float = 0.5) -> int:
    """Step both with the same random actions; every output must be identical. Returns the
    number of episode ends seen."""
    assert_same(native.reset(seed=5), sync.reset(seed=5))
    rng = np.random.default_rng(0)
    ends = 0
    for _ in range(steps):
        a = rng.uniform(-scale, scale, native.action_space.shape).astype(np.float32)
        out_native, out_sync = native.step(a), sync.step(a)
        assert_same(out_native, out_sync)
        ends += int(np.sum(out_native[2] | out_native[3]))
    return ends


@pytest.mark.parametrize("mode", ["NextStep", "SameStep"])
@pytest.mark.parametrize("env_id", list(ENV_IDS))
def test_every_robot_equals_the_single_env(env_id: str, mode: str) -> None:
    # Short episodes (a time limit of 40 steps) so that both autoreset paths run many times.
    native, sync = both(env_id, 3, mode, slope_deg=10.0, mu=1.0, max_episode_steps=40)
    ends = run_side_by_side(native, sync, 90)
    assert ends >= 6


def test_domain_randomisation_pushes_and_falls_are_per_robot_and_equal() -> None:
    randomization = {
        "friction_mu": (0.3, 1.0), "body_mass_scale": (0.85, 1.15), "thrust_gain_scale": (0.9, 1.1),
        "edf_time_constant_s": (0.03, 0.08), "push_force_N": (10.0, 30.0), "push_probability": 0.1,
    }
    native, sync = both(
        "WairHusky-v0", 4, "NextStep", slope_deg=25.0, mu=0.5, domain_randomization=randomization
    )
    ends = run_side_by_side(native, sync, 150, scale=1.0)
    assert ends >= 1  # full random thrust on 25 degrees: robots fall and are reset
    mus = native.unwrapped.get_attr("_mu")
    assert len(set(mus)) == 4  # every robot drew its own friction


def test_one_thread_and_two_threads_step_alike() -> None:
    one = gym.make_vec("WairHusky-v0", num_envs=5, vectorization_mode="vector_entry_point",
                       slope_deg=10.0, num_threads=1)
    two = gym.make_vec("WairHusky-v0", num_envs=5, vectorization_mode="vector_entry_point",
                       slope_deg=10.0, num_threads=2)
    assert two.unwrapped.num_threads == 2
    assert_same(one.reset(seed=1), two.reset(seed=1))
    rng = np.random.default_rng(3)
    for _ in range(60):
        a = rng.uniform(-1, 1, one.action_space.shape).astype(np.float32)
        for x, y in zip(one.step(a), two.step(a), strict=True):
            assert_same(x, y)


def test_bindings_path_steps_the_batch_alike() -> None:
    native = gym.make_vec("WairHusky-v0", num_envs=3, vectorization_mode="vector_entry_point",
                          slope_deg=10.0)
    bindings = gym.make_vec("WairHusky-v0", num_envs=3, vectorization_mode="vector_entry_point",
                            slope_deg=10.0)
    assert native.unwrapped.batch.native
    bindings.unwrapped.batch.native = False
    assert_same(native.reset(seed=2), bindings.reset(seed=2))
    for _ in range(40):
        a = np.full(native.action_space.shape, 0.1, dtype=np.float32)
        for x, y in zip(native.step(a), bindings.step(a), strict=True):
            assert_same(x, y)


def test_make_vec_gives_the_native_vector_env_with_gymnasium_metadata() -> None:
    venv = gym.make_vec("WairHusky-v0", num_envs=4)  # the vector entry point is the default
    assert isinstance(venv.unwrapped, WairHuskyVectorEnv)
    assert venv.metadata["autoreset_mode"] == AutoresetMode.NEXT_STEP
    assert venv.unwrapped.max_episode_steps == gym.spec("WairHusky-v0").max_episode_steps
    assert venv.observation_space.shape == (4, 43)
    assert venv.action_space.shape == (4, 3)
    obs, info = venv.reset(seed=0)
    assert obs.dtype == np.float32 and obs.shape == (4, 43)
    assert info["_distance_along_slope_m"].all() and info["reward_terms"]["_progress"].all()


def test_seeds_and_options_are_per_robot() -> None:
    venv = gym.make_vec("WairHusky-v0", num_envs=3)
    obs, _ = venv.reset(seed=[7, 7, 8])
    np.testing.assert_array_equal(obs[0], obs[1])
    assert not np.array_equal(obs[0], obs[2])  # other reset noise
    obs, _ = venv.reset(seed=0, options={"slope_deg": [5.0, 10.0, 20.0], "mu": 0.8})
    assert [r.ramp.slope_deg for r in venv.unwrapped.robots] == [5.0, 10.0, 20.0]
    assert [r.ramp.mu for r in venv.unwrapped.robots] == [0.8] * 3
    np.testing.assert_allclose(obs[:, -1], np.radians([5.0, 10.0, 20.0]), rtol=1e-6)


def test_reset_mask_resets_only_the_masked_robots() -> None:
    venv = gym.make_vec("WairHusky-v0", num_envs=3, slope_deg=10.0)
    venv.reset(seed=0)
    for _ in range(10):
        venv.step(np.zeros((3, 3), dtype=np.float32))
    times = [r.time_s for r in venv.unwrapped.robots]
    _obs, info = venv.reset(options={"reset_mask": np.array([False, True, False])})
    assert [r.time_s for r in venv.unwrapped.robots] == [times[0], 0.0, times[2]]
    assert info["_time_s"].tolist() == [False, True, False]


def test_same_step_autoreset_keeps_the_final_observation_and_info() -> None:
    venv = gym.make_vec("WairHusky-v0", num_envs=2, slope_deg=10.0, autoreset_mode="SameStep",
                        max_episode_steps=5)
    venv.reset(seed=0)
    for _ in range(4):
        _, _, term, trunc, info = venv.step(np.zeros((2, 3), dtype=np.float32))
        assert not (term | trunc).any() and "final_obs" not in info
    _obs, _, term, trunc, info = venv.step(np.zeros((2, 3), dtype=np.float32))
    assert trunc.all() and not term.any()
    assert info["_final_obs"].all() and info["final_obs"][0].shape == (43,)
    assert info["final_info"]["time_s"][0] == pytest.approx(0.1)
    assert info["time_s"].tolist() == [0.0, 0.0]  # the new episodes' reset info
    assert info_row(info["final_info"], 1)["time_s"] == pytest.approx(0.1)


def test_disabled_autoreset_leaves_an_ended_robot_unstepped_until_a_masked_reset() -> None:
    venv = gym.make_vec("WairHusky-v0", num_envs=2, slope_deg=10.0, autoreset_mode="Disabled",
                        max_episode_steps=5)
    single = gym.make("WairHusky-v0", slope_deg=10.0, max_episode_steps=5)
    zeros = np.zeros((2, 3), dtype=np.float32)
    venv.reset(seed=0)
    for _ in range(2):
        venv.step(zeros)
    # Robot 1 starts over, so it ends two steps after robot 0.
    obs, _ = venv.reset(seed=[None, 11], options={"reset_mask": np.array([False, True])})
    expected, _ = single.reset(seed=11)
    np.testing.assert_array_equal(obs[1], expected)
    for k in range(5):
        obs, reward, term, trunc, _ = venv.step(zeros)
        expected, r1, t1, u1, _ = single.step(zeros[1])
        np.testing.assert_array_equal(obs[1], expected)  # robot 1 is the single env's episode
        assert (reward[1], term[1], trunc[1]) == (r1, t1, u1)
        if k == 2:
            assert trunc[0] and not term[0]
            ended_obs, ended_time_s = obs[0].copy(), venv.unwrapped.robots[0].time_s
        if k > 2:  # robot 0 ended: not stepped, nothing to report
            np.testing.assert_array_equal(obs[0], ended_obs)
            assert venv.unwrapped.robots[0].time_s == ended_time_s
            assert reward[0] == 0.0 and not term[0] and not trunc[0]
    assert trunc[1]
    obs, _ = venv.reset(seed=[3, None], options={"reset_mask": np.array([True, False])})
    _, _, _, trunc, _ = venv.step(zeros)
    assert venv.unwrapped.robots[0].time_s > 0.0 and not trunc.any()


def test_bad_input_is_refused_before_anything_is_stepped() -> None:
    for kwargs, message in [
        ({"num_envs": 0}, "num_envs must be an integer in"),
        ({"num_envs": 2, "autoreset_mode": "Sometimes"}, "autoreset_mode must be one of"),
        ({"num_envs": 2, "num_threads": 0}, "num_threads must be an integer"),
        ({"num_envs": 2, "max_episode_steps": -1}, "max_episode_steps must be a positive"),
        ({"num_envs": 2, "slope_deg": 95.0}, "slope_deg"),
    ]:
        with pytest.raises(ValueError, match=message):
            WairHuskyVectorEnv(**kwargs)
    venv = WairHuskyVectorEnv(num_envs=3, slope_deg=10.0)
    venv.reset(seed=0)
    with pytest.raises(ValueError, match=r"actions must have shape \(3, 3\)"):
        venv.step(np.zeros((2, 3)))
    before = [r.data.qpos.copy() for r in venv.robots]
    bad = np.zeros((3, 3))
    bad[1, 2] = np.nan
    with pytest.raises(ValueError, match=r"robots \[1\] are not"):
        venv.step(bad)
    for r, q in zip(venv.robots, before, strict=True):
        np.testing.assert_array_equal(r.data.qpos, q)
    with pytest.raises(ValueError, match="seed must be"):
        venv.reset(seed=[1, 2])
    with pytest.raises(ValueError, match="reset option 'mu' must be one value or 3"):
        venv.reset(options={"mu": [0.5, 0.6]})


def test_render_shows_robot_zero() -> None:
    venv = WairHuskyVectorEnv(num_envs=2, render_mode="rgb_array", width=64, height=48)
    venv.reset(seed=0)
    frames = venv.render()
    assert frames is not None and len(frames) == 1 and frames[0].shape == (48, 64, 3)
    assert venv.robots[1].render_mode is None


def test_stable_baselines3_trains_on_it() -> None:
    from stable_baselines3 import PPO
    from stable_baselines3.common.vec_env import VecNormalize

    from wair_gym.runs.run_folder import silent_logger
    from wair_gym.training.envs import make_vec_env

    venv = make_vec_env("WairHusky-v0", {"slope_deg": 10.0}, 4, "batched")
    venv = VecNormalize(venv)
    model = PPO("MlpPolicy", venv, n_steps=16, batch_size=32, n_epochs=1, seed=0)
    model.set_logger(silent_logger())  # SB3's default logger leaves a folder in the temp dir
    model.learn(64)
    assert model.num_timesteps == 64
    inner = venv.venv.venv  # VecNormalize -> VecMonitor -> GymVectorAdapter
    inner.venv.unwrapped.max_episode_steps = 3
    venv.reset()
    for _ in range(3):
        _, _, dones, infos = venv.step(np.zeros((4, 3), dtype=np.float32))
    assert dones.all()
    for info in infos:
        assert info["TimeLimit.truncated"] and "episode" in info
        assert info["terminal_observation"].shape == (43,) and info["is_success"] is False


def test_robots_moving_their_ground_in_place_step_as_with_the_scene_compiled(monkeypatch) -> None:
    # Under the 3-D robust task every episode of every robot is on a new ramp (slope and yaw):
    # each robot's reset moves the ground of its own model in place, and the vector env gives
    # what it gives with every new ramp compiled, robot by robot and step by step.
    def run(in_place: bool) -> tuple[list[Any], int]:
        monkeypatch.setattr(wair_husky, "MOVE_GROUND_IN_PLACE", in_place)
        venv = gym.make_vec("WairHusky3D-v3", num_envs=3, vectorization_mode="vector_entry_point",
                            domain_randomization="robust3d", max_episode_steps=25)
        outs: list[Any] = [venv.reset(seed=5)]
        models = [robot.model for robot in venv.unwrapped.robots]
        rng = np.random.default_rng(0)
        ends = 0
        for _ in range(60):
            outs.append(venv.step(rng.uniform(-0.5, 0.5, venv.action_space.shape).astype(np.float32)))
            ends += int(np.sum(outs[-1][2] | outs[-1][3]))
        kept = all(r.model is m for r, m in zip(venv.unwrapped.robots, models, strict=True))
        assert kept == in_place  # in place: the same model objects throughout
        return outs, ends

    moved, ends = run(True)
    compiled, _ = run(False)
    assert ends >= 6
    for a, b in zip(moved, compiled, strict=True):
        assert_same(a, b)
