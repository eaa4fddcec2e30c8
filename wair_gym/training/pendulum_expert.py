"""A known deterministic expert on Gymnasium's Pendulum-v1, to check the training pipeline.

Pendulum-v1 (g = 10 m/s^2, m = 1 kg, l = 1 m, dt = 0.05 s, torque |u| <= 2 N m) integrates

    theta_dd = 3 g / (2 l) sin(theta) + 3 / (m l^2) u = 15 sin(theta) + 3 u,   theta = 0 upright.

Along it the energy E = theta_d^2 / 2 + 15 cos(theta) changes as dE/dt = 3 u theta_d, and the
upright rest state has E* = 15. The expert pumps energy with u_E = k_E (E* - E) tanh(theta_d / w_v)
(a smooth sign(theta_d)) far from the top, and holds the pole up with a PD law u_PD = -(k_p theta
+ k_d theta_d): linearised, theta_dd = (15 - 3 k_p) theta - 3 k_d theta_d, stable for k_p > 5 and
k_d > 0. The two are blended by a logistic weight in cos(theta) around ``CAPTURE_COS`` so that the
expert is a smooth (hence learnable) function of the observation. Gravity's largest torque
(m g l / 2 = 5 N m) exceeds the motor's 2 N m, so the swing-up needs several pumps; the expert's
return is far above that of uniform random torques, so a clone's return shows how much of the
way from random to expert it got.
"""

from __future__ import annotations

import gymnasium as gym
import numpy as np

from wair_gym.core.validation import check_range
from wair_gym.experts.dataset import ExpertDataset, dataset_metadata

PENDULUM_ID = "Pendulum-v1"
MAX_TORQUE_NM = 2.0
UPRIGHT_ENERGY = 15.0
"""E* of the upright rest state, in the units of E above (rad^2/s^2)."""
K_ENERGY = 1.0
K_P = 10.0
K_D = 2.0
CAPTURE_COS = 0.85
"""The blend is half PD, half energy pumping at this cos(theta) (about 32 deg from upright)."""
CAPTURE_WIDTH = 0.1
"""Width of the logistic blend in cos(theta)."""
SIGN_WIDTH_RADPS = 1.0
"""Angular speed scale of the smooth sign, rad/s."""


def pendulum_expert_torque_Nm(obs: np.ndarray) -> float:
    """Expert torque, N m, for an observation [cos(theta), sin(theta), theta_dot_radps]."""
    c, s, thd = (float(v) for v in obs)
    th = np.arctan2(s, c)
    u_pd = np.clip(-(K_P * th + K_D * thd), -MAX_TORQUE_NM, MAX_TORQUE_NM)
    energy = 0.5 * thd**2 + UPRIGHT_ENERGY * c
    # tanh(0) = 0 would never start a swing from rest at the bottom, but reset velocities are
    # never exactly zero and gravity amplifies any offset near the bottom anyway.
    u_energy = np.clip(
        K_ENERGY * (UPRIGHT_ENERGY - energy) * np.tanh(thd / SIGN_WIDTH_RADPS),
        -MAX_TORQUE_NM,
        MAX_TORQUE_NM,
    )
    w = 0.5 * (1.0 + np.tanh((c - CAPTURE_COS) / (2.0 * CAPTURE_WIDTH)))  # logistic, no overflow
    return float(np.clip(w * u_pd + (1.0 - w) * u_energy, -MAX_TORQUE_NM, MAX_TORQUE_NM))


def pendulum_expert_action(obs: np.ndarray) -> np.ndarray:
    """The expert's action in the normalised space [-1, 1] (torque / 2 N m), shape (1,)."""
    return np.array([pendulum_expert_torque_Nm(obs) / MAX_TORQUE_NM], dtype=np.float32)


def record_pendulum_dataset(
    n_episodes: int, seed: int, action_noise_std: float = 0.0
) -> ExpertDataset:
    """Roll the expert out for ``n_episodes`` (episode i reset with ``seed + i``).

    With ``action_noise_std`` > 0 the executed action is the clean one plus Gaussian noise of that
    std (normalised units), clipped to [-1, 1], while the label stays clean: the data then covers
    states slightly off the expert's path, which a cloned policy visits after small errors.
    """
    if isinstance(n_episodes, bool) or not isinstance(n_episodes, int) or n_episodes < 1:
        raise ValueError(f"n_episodes must be an integer in [1, inf), got {n_episodes!r}")
    check_range("action_noise_std", action_noise_std, 0.0, 1.0)
    env = gym.make(PENDULUM_ID)
    rng = np.random.default_rng(seed)
    obs_l, act_l, rew_l, start_l = [], [], [], []
    for ep in range(n_episodes):
        obs, _ = env.reset(seed=seed + ep)
        first, done = True, False
        while not done:
            label = pendulum_expert_action(obs)
            executed = np.clip(label + action_noise_std * rng.standard_normal(1), -1.0, 1.0)
            nxt, reward, terminated, truncated, _ = env.step(
                (executed * MAX_TORQUE_NM).astype(np.float32)
            )
            obs_l.append(obs)
            act_l.append(label)
            rew_l.append(reward)
            start_l.append(first)
            first, done, obs = False, terminated or truncated, nxt
    meta = dataset_metadata(
        env,
        experts={"pendulum_energy_pd": {"k_energy": K_ENERGY, "k_p": K_P, "k_d": K_D}},
        action_noise_std=action_noise_std,
        seed=seed,
    )
    env.close()
    return ExpertDataset(
        np.asarray(obs_l, dtype=np.float32),
        np.asarray(act_l, dtype=np.float32),
        np.asarray(rew_l, dtype=np.float32),
        np.asarray(start_l, dtype=bool),
        meta,
    )
