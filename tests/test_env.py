"""The WairHusky Gymnasium environments."""

from __future__ import annotations

import pickle
import subprocess
import sys
import warnings
from pathlib import Path
from typing import Any

import gymnasium as gym
import numpy as np
import pytest

import wair_gym
from wair_gym.envs.rewards import REWARD_TERMS
from wair_gym.envs.wair_husky import WairHuskyEnv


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


@pytest.mark.parametrize(
    ("env_id", "reward_version"),
    [("WairHusky-v0", None), ("WairHusky3D-v0", None), ("WairHuskyResidual-v0", None),
     ("WairHusky3D-v2", "v2")],
)
def test_reward_is_the_sum_of_its_terms(env_id: str, reward_version: str | None) -> None:
    env = gym.make(env_id, **({} if reward_version is None else {"reward_version": reward_version}))
    env.reset(seed=0)
    rng = np.random.default_rng(2)
    for _ in range(150):
        _, r, term, trunc, info = env.step(env.action_space.sample() * rng.uniform())
        assert set(info["reward_terms"]) == set(env.unwrapped.weights.weighted)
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


def test_body_rpy_kernel_matches_mujocos_quaternion() -> None:
    import mujoco

    from wair_gym.envs.step_kernels import body_rpy_kernel

    rng = np.random.default_rng(3)
    quats = list(rng.standard_normal((300, 4)))
    # Rotations by about pi about each axis exercise every branch of mju_mat2Quat.
    quats += [np.array([1e-3, 1.0, 0.0, 0.0]), np.array([1e-3, 0.0, 1.0, 0.0]),
              np.array([1e-3, 0.0, 0.0, 1.0]), np.array([1.0, 0.0, 0.0, 0.0])]
    for q in quats:
        q = q / np.linalg.norm(q)
        mat = np.zeros((2, 9))
        mujoco.mju_quat2Mat(mat[1], q)
        ref = np.zeros(4)
        mujoco.mju_mat2Quat(ref, mat[1])
        w, x, y, z = ref
        want = (
            np.arctan2(2 * (w * x + y * z), 1 - 2 * (x * x + y * y)),
            np.arcsin(np.clip(2 * (w * y - z * x), -1.0, 1.0)),
            np.arctan2(2 * (w * z + x * y), 1 - 2 * (y * y + z * z)),
        )
        np.testing.assert_allclose(body_rpy_kernel(mat, 1), want, rtol=0, atol=1e-12)


def _outputs_from_the_python_api(env: WairHuskyEnv, d_before: float) -> dict:
    """What a step reports, recomputed from env.data with the public functions."""
    import mujoco

    from wair_gym.envs import rewards as rw
    from wair_gym.envs.contacts import FootContactSensor
    from wair_gym.model.thrusters import applied_wrench

    d, idx, t, dt = env.data, env.index, env.time_s, env.dt
    c = FootContactSensor(env.model, idx.foot_geoms, idx.ground_geoms).read(d)
    plan = env.gait.stance(t - 0.5 * dt)
    stance = plan & c.in_contact
    wrench = applied_wrench(env.model, d, idx)
    quat = np.zeros(4)
    mujoco.mju_mat2Quat(quat, d.xmat[idx.torso_body])
    w, x, y, z = quat
    roll = np.arctan2(2 * (w * x + y * z), 1 - 2 * (x * x + y * y))
    pitch = np.arcsin(np.clip(2 * (w * y - z * x), -1.0, 1.0))
    d_after = env.ramp.distance_along_slope_m(d.xipos[idx.torso_body])
    pitch_err = pitch - env.gait.body_reference(t).pitch_rad
    com = d.xipos[idx.torso_body]
    torso = set(np.flatnonzero(env.model.geom_bodyid == idx.torso_body).tolist())
    ground = set(idx.ground_geoms.tolist())
    touch = any(
        (int(k.geom1) in torso and int(k.geom2) in ground)
        or (int(k.geom2) in torso and int(k.geom1) in ground)
        for k in (d.contact[i] for i in range(d.ncon))
    )
    fell = bool(
        com[2] - env.ramp.height_m(float(com[0])) < env.min_body_height_m
        or abs(roll) > env.max_tilt_rad or abs(pitch_err) > env.max_tilt_rad or touch
    )
    q = rw.StepQuantities(
        distance_before_m=np.array([d_before]), distance_after_m=np.array([d_after]),
        pitch_error_rad=np.array([pitch_err]), roll_rad=np.array([roll]),
        mu_eff=c.mu_eff[None], slip_speed_mps=c.slip_speed_mps[None],
        normal_force_N=c.normal_force_N[None], stance=stance[None], stance_plan=plan[None],
        fell=np.array([fell]), thrust_wrench=wrench[None], mu=np.array([env._mu]),
        dt_s=np.array([dt]),
        # MuJoCo's COM velocity of the robot, world axes: (angular, linear).
        lateral_speed_mps=d.cvel[idx.torso_body, 4:5].copy(),
        yaw_rate_radps=d.cvel[idx.torso_body, 2:3].copy(),
        # Each EDF's commanded thrust (MuJoCo's ctrl of its three thrust actuators) over its limit.
        edf_command_fraction=(np.linalg.norm(d.ctrl[idx.thrust_actuators], axis=-1)
                              / env.params.max_thrust_per_edf_N)[None],
    )
    params = env.reward_params.as_record()[()]
    raw = {name: float(fn(q, params, 0)) for name, fn in rw.REWARD_FUNCTIONS.items()}
    xmat = d.xmat[idx.torso_body].reshape(3, 3)
    phase = 2 * np.pi * env.gait.phase(t)
    obs = np.concatenate([
        xmat.T @ [0.0, 0.0, -1.0], d.sensordata[idx.gyro_adr:idx.gyro_adr + 3],
        d.sensordata[idx.linvel_adr:idx.linvel_adr + 3], d.qpos[idx.leg_qpos_adr.ravel()],
        d.qvel[idx.leg_dof_adr.ravel()], [np.sin(phase), np.cos(phase)], c.in_contact,
        env._state["prev_action"], [env.ramp.slope_rad],
    ])
    obs = np.clip(obs, env.observation_space.low, env.observation_space.high).astype(np.float32)
    return {"contacts": c, "stance": stance, "wrench": wrench, "raw": raw, "obs": obs,
            "d_after": d_after, "fell": fell}


@pytest.mark.parametrize(
    ("env_id", "reward_version"),
    [(env_id, None) for env_id in wair_gym.ENV_IDS] + [("WairHusky3D-v2", "v2")],
)
def test_step_outputs_equal_the_python_api_on_the_same_state(
    env_id: str, reward_version: str | None
) -> None:
    extra = {} if reward_version is None else {"reward_version": reward_version}
    env = gym.make(env_id, slope_deg=15.0, **extra,
                   domain_randomization={"friction_mu": (0.3, 0.5), "push_force_N": (5, 20),
                                         "push_probability": 0.1}).unwrapped
    env.reset(seed=5)
    rng = np.random.default_rng(6)
    weights = env.weights.as_dict()
    for _ in range(60):
        d_before = env.ramp.distance_along_slope_m(env.data.xipos[env.index.torso_body])
        obs, reward, term, _, info = env.step(
            rng.uniform(-1.2, 1.2, env.action_space.shape).astype(np.float32))
        ref = _outputs_from_the_python_api(env, d_before)
        assert reward == sum(info["reward_terms"].values())
        c = ref["contacts"]
        np.testing.assert_allclose(obs, ref["obs"], rtol=1e-6, atol=1e-6)
        np.testing.assert_allclose(info["mu_eff"], c.mu_eff, rtol=1e-12, atol=1e-15)
        np.testing.assert_allclose(info["normal_force_N"], c.normal_force_N, rtol=1e-12,
                                   atol=1e-12)
        np.testing.assert_array_equal(info["stance_feet"], ref["stance"])
        np.testing.assert_allclose(info["thrust_wrench"], ref["wrench"], rtol=1e-12, atol=1e-12)
        assert info["distance_along_slope_m"] == pytest.approx(ref["d_after"], abs=1e-12)
        assert set(info["reward_terms"]) == {k for k, w in weights.items() if w is not None}
        for k in info["reward_terms"]:
            assert info["reward_terms"][k] == pytest.approx(weights[k] * ref["raw"][k], rel=1e-12,
                                                            abs=1e-15), k
        assert info["fell"] == ref["fell"]
        assert info["reward_terms"]["fall"] == (weights["fall"] if ref["fell"] else 0.0)
        if term:
            env.reset(seed=int(rng.integers(100)))


def test_info_keys_and_types() -> None:
    env = WairHuskyEnv()
    _, info0 = env.reset(seed=0)
    _, reward, term, trunc, info = env.step(np.zeros(3, dtype=np.float32))
    types = {
        "reward_terms": dict, "distance_along_slope_m": float, "foot_slip_m": float,
        "mu_eff": np.ndarray, "normal_force_N": np.ndarray, "thrust_wrench": np.ndarray,
        "thrust_saturated": bool, "edf_command_fraction": np.ndarray, "physics_error": bool,
        "is_success": bool,
        "stance_feet": np.ndarray, "mu": float, "fell": bool, "time_s": float,
    }
    for i in (info0, info):
        assert set(i) == set(types)
        for k, t in types.items():
            assert type(i[k]) is t, k
        assert all(type(v) is float for v in i["reward_terms"].values())
        assert i["stance_feet"].dtype == bool and i["thrust_wrench"].shape == (6,)
    assert type(reward) is float and type(term) is bool and type(trunc) is bool
    # The info owns its arrays.
    info["mu_eff"][:] = 7.0
    assert not np.any(env._contacts.mu_eff == 7.0)


def test_progress_adds_up_to_the_distance_travelled() -> None:
    env = WairHuskyEnv(slope_deg=10.0)
    _, info = env.reset(seed=1)
    start, total = info["distance_along_slope_m"], 0.0
    for _ in range(80):
        _, _, _, _, info = env.step(np.zeros(3, dtype=np.float32))
        total += info["reward_terms"]["progress"] / env.weights.progress
    assert total == pytest.approx(info["distance_along_slope_m"] - start, abs=1e-12)


def test_physics_error_keeps_the_last_observation(
    tmp_path: Path, monkeypatch: pytest.MonkeyPatch
) -> None:
    monkeypatch.chdir(tmp_path)  # MuJoCo logs its warning to MUJOCO_LOG.TXT in the cwd
    env = WairHuskyEnv(slope_deg=10.0)
    env.reset(seed=0)
    for _ in range(5):
        obs, *_ = env.step(np.zeros(3, dtype=np.float32))
    env.data.qvel[:] = 1e11  # MuJoCo warns and resets the state
    bad_obs, reward, term, trunc, info = env.step(np.zeros(3, dtype=np.float32))
    np.testing.assert_array_equal(bad_obs, obs)
    assert info["physics_error"] and term and not trunc and reward == 0.0
    assert np.isnan(info["distance_along_slope_m"])
    assert set(info["reward_terms"].values()) == {0.0}


@pytest.mark.parametrize("env_id", ["WairHusky-v0", "WairHusky3D-v0", "WairHuskyEDF-v0"])
def test_thrust_commands_follow_the_action(env_id: str) -> None:
    env = gym.make(env_id).unwrapped
    env.reset(seed=0)
    rng = np.random.default_rng(7)
    ctrl = env.index.thrust_actuators
    limit = env.params.max_thrust_per_edf_N
    saturated = 0
    for _ in range(20):
        a = rng.uniform(-1.5, 1.5, env.action_space.shape).astype(np.float32)
        _, _, _, _, info = env.step(a)
        u = np.clip(a.astype(float), -1.0, 1.0)
        if env.action_mode == "edf":
            f = u.reshape(4, 3) * limit
            norms = np.linalg.norm(f, axis=1)
            want_sat = bool(np.any(norms > limit * (1 + 1e-9)))
            f = f * np.minimum(1.0, limit / np.maximum(norms, 1e-12))[:, None]
        else:
            if env.body_mode == "sagittal":
                wrench = np.array([u[0] * env.force_limit_N, 0.0, u[1] * env.force_limit_N, 0.0,
                                   u[2] * env.moment_limit_Nm, 0.0])
            else:
                wrench = u * np.array([env.force_limit_N] * 3 + [env.moment_limit_Nm] * 3)
            alloc = env.allocator.allocate(wrench)
            f, want_sat = alloc.edf_thrust_N, alloc.saturated
        np.testing.assert_allclose(env.data.ctrl[ctrl], f, rtol=1e-12, atol=1e-12)
        assert info["thrust_saturated"] == want_sat
        np.testing.assert_allclose(info["edf_command_fraction"],
                                   np.linalg.norm(f, axis=1) / limit, rtol=1e-12)
        saturated += want_sat
        if info["fell"] or info["is_success"]:
            env.reset(seed=1)
    assert saturated > 0


def test_human_render_mode_drives_a_passive_viewer(monkeypatch) -> None:
    """No display here: a stand-in for mujoco.viewer.launch_passive records what the env does
    with it (opened once on the env's own model and data, synced every step, closed)."""
    from mujoco import viewer

    class FakeViewer:
        def __init__(self, model, data) -> None:
            self.model, self.data, self.syncs, self.closed = model, data, 0, False

        def sync(self) -> None:
            self.syncs += 1

        def close(self) -> None:
            self.closed = True

    opened: list[FakeViewer] = []

    def launch_passive(model, data):
        opened.append(FakeViewer(model, data))
        return opened[-1]

    monkeypatch.setattr(viewer, "launch_passive", launch_passive)
    monkeypatch.setenv("DISPLAY", ":0")  # the stand-in needs none, but the env checks for one
    env = WairHuskyEnv(slope_deg=10.0, render_mode="human")
    env.reset(seed=0)
    for _ in range(3):
        env.step(np.zeros(env.action_space.shape, dtype=np.float32))
    assert len(opened) == 1
    assert opened[0].model is env.model and opened[0].data is env.data
    assert opened[0].syncs == 3
    env.close()
    assert opened[0].closed


def test_an_env_is_built_from_a_typed_config_or_its_fields_as_keywords() -> None:
    from wair_gym.envs.config import WairHuskyConfig

    config = WairHuskyConfig(slope_deg=20.0, mu=0.6, body_mode="3d")
    a = WairHuskyEnv(config)
    b = WairHuskyEnv(slope_deg=20.0, mu=0.6, body_mode="3d")
    c = WairHuskyEnv(WairHuskyConfig(body_mode="3d"), slope_deg=20.0, mu=0.6)
    assert a.config == b.config == c.config and a.config_dict() == b.config_dict()
    np.testing.assert_array_equal(a.reset(seed=3)[0], b.reset(seed=3)[0])
    with pytest.raises(ValueError, match=r"unknown WairHusky argument\(s\) \['slope'\]; allowed: "):
        WairHuskyEnv(slope=20.0)
    with pytest.raises(ValueError, match="body_mode must be one of"):
        WairHuskyConfig(body_mode="2d")
    with pytest.raises(ValueError, match="success_distance_m must be at most slope_length_m=1"):
        WairHuskyConfig(slope_length_m=1.0)


def _model_bytes(model) -> np.ndarray:
    import mujoco

    buf = np.zeros(mujoco.mj_sizeModel(model), dtype=np.uint8)
    mujoco.mj_saveModel(model, None, buf)
    return buf


@pytest.mark.parametrize(("env_id", "task"), [
    ("WairHusky-v1", "robust"), ("WairHusky3D-v3", "robust3d"),
    ("WairHuskyEDF-v1", {"slope_deg": (0.0, 35.0)}),
], ids=["robust", "robust3d", "slope-only"])
def test_a_new_ramp_moved_in_place_is_the_compiled_scene(env_id: str, task: Any, monkeypatch) -> None:
    # Every episode here has a new ramp (drawn, and every other one with friction set by the
    # reset's options). Moving the ground of the env's own model in place gives, reset by reset,
    # the model (domain randomisation included) and the episode that compiling the scene gives;
    # the model stays the same object.
    from wair_gym.envs import wair_husky

    def run(in_place: bool) -> tuple[list[Any], set[float]]:
        monkeypatch.setattr(wair_husky, "MOVE_GROUND_IN_PLACE", in_place)
        env = gym.make(env_id, domain_randomization=task)
        base = env.unwrapped
        actions = 0.3 * np.random.default_rng(1).uniform(-1.0, 1.0, (15, *env.action_space.shape))
        first = None
        out: list[Any] = []
        slopes = set()
        for episode in range(4):
            options = {"mu": 0.3 + 0.1 * episode} if episode % 2 else None
            out.append(env.reset(seed=3 + episode, options=options)[0])
            out.append((base.ramp.mu, base.ground.yaw_deg, _model_bytes(base.model)))
            slopes.add(base.ramp.slope_deg)
            for a in actions.astype(np.float32):
                obs, r, term, trunc, info = env.step(a)
                out.append((obs, r, info["distance_along_slope_m"], info["mu_eff"]))
                if term or trunc:
                    break
            if first is None:
                first = base.model
            else:
                assert (base.model is first) == in_place
        return out, slopes

    (moved, slopes), (compiled, _) = run(True), run(False)
    assert len(slopes) == 4
    assert len(moved) == len(compiled)
    for a, b in zip(moved, compiled, strict=True):
        for x, y in zip(a if isinstance(a, tuple) else (a,), b if isinstance(b, tuple) else (b,), strict=True):
            np.testing.assert_array_equal(x, y)
