"""Behaviour cloning on SB3's own PPO policy, checked against a known deterministic expert.

The expert is the energy-pumping + PD controller of Pendulum-v1 (wair_gym.training.pendulum_expert);
its actions are an exact function of the observation, so a cloned policy can in principle match
them, and its closed-loop return (about -180 on these seeds) is far above random torques (about
-1200).
"""

from __future__ import annotations

from collections.abc import Callable, Iterator
from dataclasses import dataclass
from pathlib import Path

import numpy as np
import pytest
import torch as th
from stable_baselines3 import PPO
from stable_baselines3.common.vec_env import VecNormalize

from wair_gym.experts.dataset import ExpertDataset
from wair_gym.runs.run_folder import BC_NORMALIZER, BC_POLICY, load_policy, policy_action
from wair_gym.training.bc import BCResult, behaviour_clone, discounted_returns
from wair_gym.training.config import BCConfig, PPOConfig
from wair_gym.training.envs import frozen_normalizer, make_env, make_vec_env, observation_stats
from wair_gym.training.pendulum_expert import (
    PENDULUM_ID,
    pendulum_expert_action,
    record_pendulum_dataset,
)
from wair_gym.training.ppo import build_ppo, save_model, save_normalizer

EVAL_SEEDS = tuple(range(1000, 1010))
GAMMA = 0.99


def rollout_returns(act: Callable[[np.ndarray], np.ndarray], seeds: tuple[int, ...]) -> np.ndarray:
    """Undiscounted episode returns of ``act`` (obs -> action in [-1, 1]) on Pendulum-v1."""
    env = make_env(PENDULUM_ID)
    returns = []
    for s in seeds:
        obs, _ = env.reset(seed=s)
        total, done = 0.0, False
        while not done:
            obs, r, terminated, truncated, _ = env.step(act(obs))
            total += float(r)
            done = terminated or truncated
        returns.append(total)
    env.close()
    return np.array(returns)


@dataclass
class Cloned:
    dataset: ExpertDataset
    model: PPO
    normalizer: VecNormalize
    result: BCResult


def clone(dataset: ExpertDataset, config: BCConfig, seed: int = 0, net: tuple[int, ...] = (64, 64)) -> Cloned:
    venv = make_vec_env(PENDULUM_ID, {}, 1)
    normalizer = frozen_normalizer(venv, observation_stats(dataset.observations, 1e-3), GAMMA)
    model = build_ppo(normalizer, PPOConfig(net_arch=net, n_steps=64, batch_size=64), seed)
    result = behaviour_clone(model, normalizer, dataset, config, gamma=GAMMA, seed=seed)
    return Cloned(dataset, model, normalizer, result)


@pytest.fixture(scope="module", autouse=True)
def one_torch_thread() -> Iterator[None]:
    # As train() does: tiny MLPs, and no spinning threads when the test machine's cores are busy.
    threads = th.get_num_threads()
    th.set_num_threads(1)
    yield
    th.set_num_threads(threads)


@pytest.fixture(scope="module")
def dataset() -> ExpertDataset:
    # Executed actions carry noise (labels stay clean) so the data covers the states a cloned
    # policy drifts into after small errors.
    return record_pendulum_dataset(20, seed=0, action_noise_std=0.2)


@pytest.fixture(scope="module")
def cloned(dataset: ExpertDataset) -> Cloned:
    th.manual_seed(0)
    return clone(dataset, BCConfig(epochs=60, batch_size=128, learning_rate=3e-3, loss="nll",
                                  final_log_std=-1.0))


def test_discounted_returns_by_hand() -> None:
    rewards = np.array([1.0, 2.0, 3.0, 10.0, 20.0])
    starts = np.array([True, False, False, True, False])
    g = discounted_returns(rewards, starts, 0.5)
    # Episode 1: G2 = 3, G1 = 2 + 0.5*3, G0 = 1 + 0.5*G1; episode 2 does not leak into episode 1.
    np.testing.assert_allclose(g, [1 + 0.5 * 3.5, 3.5, 3.0, 10 + 0.5 * 20, 20.0])
    np.testing.assert_allclose(discounted_returns(rewards, starts, 1.0), [6, 5, 3, 30, 20])
    with pytest.raises(ValueError, match="gamma"):
        discounted_returns(rewards, starts, 1.5)


def test_observation_stats_match_the_data_and_floor_constants() -> None:
    rng = np.random.default_rng(0)
    obs = np.column_stack([rng.normal(3.0, 2.0, 5000), np.full(5000, 7.0)])
    rms = observation_stats(obs, std_min=0.1)
    np.testing.assert_allclose(rms.mean, [obs[:, 0].mean(), 7.0])
    np.testing.assert_allclose(rms.var, [obs[:, 0].var(), 0.01])
    assert rms.count == 5000


def test_bc_drives_held_out_action_mse_far_below_the_mean_action(cloned: Cloned) -> None:
    r = cloned.result
    print(
        f"\nBC (nll, 60 epochs): val action MSE {r.final_val_action_mse:.4f}, "
        f"train {r.final_train_action_mse:.4f}, mean-action baseline {r.mean_action_val_mse:.4f} "
        f"(ratio {r.mean_action_val_mse / r.final_val_action_mse:.1f}x), "
        f"critic explained variance {r.value_explained_variance:.3f}"
    )
    assert r.n_val > 0 and r.n_train + r.n_val == len(cloned.dataset)
    assert r.final_val_action_mse < 0.2 * r.mean_action_val_mse
    # Loss went down: the last epoch is far better than the first.
    assert r.history[-1].val_action_mse < 0.5 * r.history[0].val_action_mse
    assert len(r.history) == 60


def test_bc_policy_tracks_the_expert_in_the_real_env(cloned: Cloned) -> None:
    m, vn = cloned.model, cloned.normalizer
    expert = rollout_returns(pendulum_expert_action, EVAL_SEEDS)
    bc = rollout_returns(lambda o: policy_action(m, vn, o), EVAL_SEEDS)
    rng = np.random.default_rng(0)
    random = rollout_returns(lambda o: rng.uniform(-1, 1, 1).astype(np.float32), EVAL_SEEDS)
    print(
        f"\nreturn over seeds {EVAL_SEEDS[0]}..{EVAL_SEEDS[-1]}: expert {expert.mean():.1f}, "
        f"BC {bc.mean():.1f}, random {random.mean():.1f}"
    )
    assert random.mean() < -800.0
    gap = expert.mean() - random.mean()
    # The clone recovers at least 90 % of the way from random to expert.
    assert bc.mean() > random.mean() + 0.9 * gap


def test_critic_pretraining_predicts_returns_in_raw_units(cloned: Cloned) -> None:
    ds = cloned.dataset
    g = discounted_returns(ds.rewards, ds.episode_starts, GAMMA)
    obs = th.as_tensor(np.asarray(cloned.normalizer.normalize_obs(ds.observations)))
    with th.no_grad():
        v = cloned.model.policy.predict_values(obs).squeeze(-1).numpy()
    assert cloned.result.value_explained_variance is not None
    assert cloned.result.value_explained_variance > 0.5
    # The output scale was folded in: predictions live on the returns' scale (hundreds), not z.
    assert abs(v.mean() - g.mean()) < 0.2 * g.std()
    assert 0.5 < v.std() / g.std() < 1.5


def test_final_log_std_is_applied(cloned: Cloned) -> None:
    np.testing.assert_allclose(cloned.model.policy.log_std.detach().numpy(), -1.0)
    assert cloned.result.final_log_std == pytest.approx(-1.0)


def test_mse_loss_leaves_log_std_alone(dataset: ExpertDataset) -> None:
    c = clone(
        dataset,
        BCConfig(epochs=2, loss="mse", final_log_std=None, pretrain_value=False),
        net=(16,),
    )
    # SB3 initialises log_std to 0; the squared error of the mean has no gradient on it.
    np.testing.assert_array_equal(c.model.policy.log_std.detach().numpy(), 0.0)
    assert c.result.value_explained_variance is None
    assert c.result.history[-1].value_loss_normalised is None


def test_nll_respects_min_log_std(dataset: ExpertDataset) -> None:
    c = clone(
        dataset,
        BCConfig(epochs=3, learning_rate=0.05, min_log_std=-0.5, final_log_std=None,
                 pretrain_value=False),
        net=(16,),
    )
    assert float(c.model.policy.log_std.detach().min()) == pytest.approx(-0.5)


def test_saved_then_loaded_policy_gives_identical_actions(cloned: Cloned, tmp_path: Path) -> None:
    save_model(cloned.model, tmp_path / BC_POLICY)
    save_normalizer(cloned.normalizer, tmp_path / BC_NORMALIZER)
    model, normalizer = load_policy(tmp_path, which="bc")
    assert normalizer.training is False and normalizer.norm_reward is False
    np.testing.assert_array_equal(normalizer.obs_rms.mean, cloned.normalizer.obs_rms.mean)
    np.testing.assert_array_equal(normalizer.obs_rms.var, cloned.normalizer.obs_rms.var)
    obs = cloned.dataset.observations[::37]
    np.testing.assert_array_equal(
        policy_action(model, normalizer, obs), policy_action(cloned.model, cloned.normalizer, obs)
    )
    # The statistics matter: without them the same weights act differently.
    raw, _ = model.predict(obs, deterministic=True)
    assert not np.allclose(raw, policy_action(model, normalizer, obs))


def test_policy_action_maps_into_the_env_box(cloned: Cloned) -> None:
    env = make_env(PENDULUM_ID)
    raw_space = env.unwrapped.action_space
    obs = cloned.dataset.observations[:50]
    unit = policy_action(cloned.model, cloned.normalizer, obs)
    torque = policy_action(cloned.model, cloned.normalizer, obs, action_space=raw_space)
    np.testing.assert_allclose(torque, 2.0 * unit, rtol=1e-6)
    single = policy_action(cloned.model, cloned.normalizer, obs[0])
    assert single.shape == (1,)
    with pytest.raises(ValueError, match="obs must have shape"):
        policy_action(cloned.model, cloned.normalizer, np.zeros(5))
    env.close()


def test_dataset_that_does_not_fit_the_policy_is_refused(dataset: ExpertDataset) -> None:
    wrong = ExpertDataset(
        np.concatenate([dataset.observations, dataset.observations[:, :1]], axis=1),
        dataset.actions, dataset.rewards, dataset.episode_starts, dict(dataset.metadata),
    )
    venv = make_vec_env(PENDULUM_ID, {}, 1)
    normalizer = frozen_normalizer(venv, observation_stats(dataset.observations, 1e-3), GAMMA)
    model = build_ppo(normalizer, PPOConfig(net_arch=(8,), n_steps=64, batch_size=64), 0)
    with pytest.raises(ValueError, match="observations have shape"):
        behaviour_clone(model, normalizer, wrong, BCConfig(epochs=1), gamma=GAMMA, seed=0)
    learning = VecNormalize(venv, training=True, norm_reward=False)
    with pytest.raises(ValueError, match="frozen"):
        behaviour_clone(model, learning, dataset, BCConfig(epochs=1), gamma=GAMMA, seed=0)
