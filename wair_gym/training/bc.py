"""Behaviour cloning directly on the stable-baselines3 ``ActorCriticPolicy`` that PPO fine-tunes.

The policy is the one inside ``PPO("MlpPolicy", env)``; cloning changes its weights in place, so
the PPO model starts from them with no conversion step. Its inputs are observations normalised by
the environment's :class:`~stable_baselines3.common.vec_env.VecNormalize`, whose statistics are
fitted on the dataset and frozen (``training=False``) before cloning: the same normalisation then
feeds the cloned weights during PPO and evaluation.

Losses (per minibatch, actions ``a`` in [-1, 1], SB3's diagonal Gaussian pi(a | o)):

* ``nll``: -mean log pi(a | o); the state-independent ``log_std`` is learned too, bounded below by
  ``min_log_std`` so a deterministic expert does not drive it to -inf.
* ``mse``: mean |mu(o) - a|^2 on the Gaussian's mean; ``log_std`` is untouched.

Optionally the critic is fitted to the dataset's discounted returns-to-go. It is trained on
standardised targets z = (G - mean) / std and the scale is folded into the output layer at the end
(W <- std W, b <- std b + mean), because Adam moves each weight by about the learning rate per
step and raw returns of hundreds would take thousands of steps to reach.

"Action MSE" everywhere is the squared error of the deterministic action the policy would execute
(the Gaussian mean clipped to [-1, 1]) against the expert's clean label, averaged over samples and
action dimensions.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Any

import numpy as np
import torch as th
from stable_baselines3 import PPO
from stable_baselines3.common.logger import Logger
from stable_baselines3.common.policies import ActorCriticPolicy
from stable_baselines3.common.vec_env import VecNormalize

from wair_gym.core.validation import check_range
from wair_gym.experts.dataset import ExpertDataset
from wair_gym.training.config import BCConfig

_EVAL_CHUNK = 65_536


def discounted_returns(rewards: np.ndarray, episode_starts: np.ndarray, gamma: float) -> np.ndarray:
    """Discounted return-to-go G_t = sum_k gamma^k r_{t+k} within each episode.

    Episodes are delimited by ``episode_starts``; the last one ends at the array's end. A
    truncated episode is not bootstrapped, so its last returns are biased low by the missing tail
    (at most gamma^(T-t) of it).
    """
    check_range("gamma", gamma, 0.0, 1.0)
    r = np.asarray(rewards, dtype=np.float64)
    starts = np.asarray(episode_starts, dtype=bool)
    if r.shape != starts.shape or r.ndim != 1:
        raise ValueError(f"rewards {r.shape} and episode_starts {starts.shape} must be equal 1-D")
    out = np.empty_like(r)
    running = 0.0
    for t in range(len(r) - 1, -1, -1):
        running = r[t] + gamma * running
        out[t] = running
        if starts[t]:
            running = 0.0
    return out


@dataclass(frozen=True)
class BCEpoch:
    """Metrics after one epoch (losses in the configured loss' units)."""

    epoch: int
    train_loss: float
    val_loss: float
    train_action_mse: float
    val_action_mse: float
    log_std_mean: float
    value_loss_normalised: float | None = None
    """Critic MSE on standardised returns of the validation split (1 - R^2); None without it."""


@dataclass(frozen=True)
class BCResult:
    """Outcome of :func:`behaviour_clone`."""

    epochs: int
    n_train: int
    n_val: int
    final_train_loss: float
    final_val_loss: float
    final_train_action_mse: float
    final_val_action_mse: float
    mean_action_val_mse: float
    """Validation MSE of always predicting the training split's mean action (the baseline)."""
    final_log_std: float
    """Mean log_std of the policy as handed to PPO (after ``final_log_std`` was applied)."""
    value_explained_variance: float | None = None
    """1 - Var(G - V) / Var(G) of the fitted critic on the validation split; None without it."""
    history: tuple[BCEpoch, ...] = field(default_factory=tuple)

    def to_dict(self) -> dict[str, Any]:
        from wair_gym.core.config_hash import to_jsonable

        return to_jsonable(self)


def _check_compatible(policy: ActorCriticPolicy, dataset: ExpertDataset) -> None:
    obs_shape = policy.observation_space.shape
    act_shape = policy.action_space.shape
    if dataset.observations.shape[1:] != obs_shape:
        raise ValueError(
            f"dataset observations have shape {dataset.observations.shape[1:]}, the policy "
            f"observes {obs_shape}"
        )
    if dataset.actions.shape[1:] != act_shape:
        raise ValueError(
            f"dataset actions have shape {dataset.actions.shape[1:]}, the policy acts in {act_shape}"
        )
    if not hasattr(policy, "log_std"):
        raise ValueError("behaviour cloning needs a Gaussian policy with a state-independent log_std")


def _actor_critic_parameters(
    policy: ActorCriticPolicy, with_critic: bool
) -> tuple[list[th.nn.Parameter], list[th.nn.Parameter]]:
    """(decayed, not decayed) parameters: matrices decay; biases and log_std do not."""
    modules: list[th.nn.Module] = [
        policy.features_extractor,
        policy.mlp_extractor.policy_net,
        policy.action_net,
    ]
    if with_critic:
        modules += [policy.mlp_extractor.value_net, policy.value_net]
    seen: set[int] = set()
    decay: list[th.nn.Parameter] = []
    no_decay: list[th.nn.Parameter] = [policy.log_std]
    seen.add(id(policy.log_std))
    for m in modules:
        for p in m.parameters():
            if id(p) in seen:
                continue
            seen.add(id(p))
            (decay if p.ndim >= 2 else no_decay).append(p)
    return decay, no_decay


def _actor_loss(policy: ActorCriticPolicy, obs: th.Tensor, act: th.Tensor, loss: str) -> th.Tensor:
    dist = policy.get_distribution(obs)
    if loss == "nll":
        return -dist.log_prob(act).mean()
    return ((dist.distribution.mean - act) ** 2).mean()


@th.no_grad()
def _evaluate(
    policy: ActorCriticPolicy,
    obs: th.Tensor,
    act: th.Tensor,
    z_returns: th.Tensor | None,
    loss: str,
) -> tuple[float, float, float | None]:
    """(loss, action MSE, standardised value MSE) over a whole split, in chunks."""
    n = len(obs)
    total_loss = total_mse = total_v = 0.0
    for i in range(0, n, _EVAL_CHUNK):
        o, a = obs[i : i + _EVAL_CHUNK], act[i : i + _EVAL_CHUNK]
        w = len(o) / n
        total_loss += w * float(_actor_loss(policy, o, a, loss))
        mean = policy.get_distribution(o).distribution.mean
        total_mse += w * float(((mean.clamp(-1.0, 1.0) - a) ** 2).mean())
        if z_returns is not None:
            v = policy.predict_values(o).squeeze(-1)
            total_v += w * float(((v - z_returns[i : i + _EVAL_CHUNK]) ** 2).mean())
    return total_loss, total_mse, (total_v if z_returns is not None else None)


def behaviour_clone(
    model: PPO,
    normalizer: VecNormalize,
    dataset: ExpertDataset,
    config: BCConfig,
    *,
    gamma: float,
    seed: int,
    logger: Logger | None = None,
) -> BCResult:
    """Fit ``model.policy`` to the dataset's expert actions (in place) and return the metrics.

    :param model: the PPO model whose policy is cloned (and later fine-tuned).
    :param normalizer: the frozen observation normaliser the policy will see during PPO; its
        statistics must already be set (see :func:`wair_gym.training.envs.observation_stats`).
    :param dataset: expert data; split by whole episodes with ``config.val_fraction``.
    :param config: BC settings.
    :param gamma: discount of the critic's return targets (PPO's gamma).
    :param seed: seed of the split and the minibatch order.
    :param logger: SB3 logger; receives ``bc/...`` scalars once per epoch (step = epoch).
    """
    check_range("gamma", gamma, 0.0, 1.0)
    if config.epochs < 1:
        raise ValueError(f"bc.epochs must be at least 1 to clone, got {config.epochs}")
    policy = model.policy
    if not isinstance(policy, ActorCriticPolicy):
        raise ValueError(f"model.policy must be an ActorCriticPolicy, got {type(policy).__name__}")
    _check_compatible(policy, dataset)
    if normalizer.training or not normalizer.norm_obs:
        raise ValueError("normalizer must normalise observations with frozen stats (training=False)")
    train_ds, val_ds = dataset.split(config.val_fraction, seed)
    device = policy.device

    def tensors(ds: ExpertDataset) -> tuple[th.Tensor, th.Tensor]:
        obs = normalizer.normalize_obs(ds.observations.astype(np.float32))
        return (
            th.as_tensor(np.asarray(obs, dtype=np.float32), device=device),
            th.as_tensor(ds.actions.astype(np.float32), device=device),
        )

    obs_tr, act_tr = tensors(train_ds)
    obs_va, act_va = tensors(val_ds)
    mean_action = act_tr.mean(dim=0, keepdim=True)
    baseline_mse = float(((act_va - mean_action) ** 2).mean())

    z_tr = z_va = None
    ret_mean, ret_std = 0.0, 1.0
    if config.pretrain_value:
        g_tr = discounted_returns(train_ds.rewards, train_ds.episode_starts, gamma)
        g_va = discounted_returns(val_ds.rewards, val_ds.episode_starts, gamma)
        ret_mean = float(g_tr.mean())
        # A constant return (e.g. a zero reward everywhere) has nothing to standardise.
        ret_std = float(g_tr.std()) if g_tr.std() > 1e-8 else 1.0
        z_tr = th.as_tensor((g_tr - ret_mean) / ret_std, dtype=th.float32, device=device)
        z_va = th.as_tensor((g_va - ret_mean) / ret_std, dtype=th.float32, device=device)

    decay, no_decay = _actor_critic_parameters(policy, config.pretrain_value)
    optimizer = th.optim.AdamW(
        [
            {"params": decay, "weight_decay": config.weight_decay},
            {"params": no_decay, "weight_decay": 0.0},
        ],
        lr=config.learning_rate,
    )
    generator = th.Generator().manual_seed(seed)
    n = len(obs_tr)
    history: list[BCEpoch] = []
    for epoch in range(1, config.epochs + 1):
        policy.set_training_mode(True)
        order = th.randperm(n, generator=generator).to(device)
        for i in range(0, n, config.batch_size):
            idx = order[i : i + config.batch_size]
            loss = _actor_loss(policy, obs_tr[idx], act_tr[idx], config.loss)
            if z_tr is not None:
                v = policy.predict_values(obs_tr[idx]).squeeze(-1)
                loss = loss + ((v - z_tr[idx]) ** 2).mean()
            optimizer.zero_grad(set_to_none=True)
            loss.backward()
            optimizer.step()
            if config.loss == "nll":
                with th.no_grad():
                    policy.log_std.clamp_(min=config.min_log_std)
        policy.set_training_mode(False)
        tr_loss, tr_mse, _ = _evaluate(policy, obs_tr, act_tr, None, config.loss)
        va_loss, va_mse, va_v = _evaluate(policy, obs_va, act_va, z_va, config.loss)
        rec = BCEpoch(
            epoch=epoch,
            train_loss=tr_loss,
            val_loss=va_loss,
            train_action_mse=tr_mse,
            val_action_mse=va_mse,
            log_std_mean=float(policy.log_std.detach().mean()),
            value_loss_normalised=va_v,
        )
        history.append(rec)
        if logger is not None:
            logger.record("bc/train_loss", rec.train_loss)
            logger.record("bc/val_loss", rec.val_loss)
            logger.record("bc/train_action_mse", rec.train_action_mse)
            logger.record("bc/val_action_mse", rec.val_action_mse)
            logger.record("bc/mean_action_val_mse", baseline_mse)
            logger.record("bc/log_std_mean", rec.log_std_mean)
            if va_v is not None:
                logger.record("bc/val_value_loss_normalised", va_v)
            logger.dump(step=epoch)

    value_ev = None
    with th.no_grad():
        if config.pretrain_value:
            # Fold the target scale into the critic's output layer: V_raw = std * V_z + mean.
            policy.value_net.weight.mul_(ret_std)
            policy.value_net.bias.mul_(ret_std).add_(ret_mean)
            assert z_va is not None
            g_va_t = z_va * ret_std + ret_mean
            v_va = th.cat(
                [
                    policy.predict_values(obs_va[i : i + _EVAL_CHUNK]).squeeze(-1)
                    for i in range(0, len(obs_va), _EVAL_CHUNK)
                ]
            )
            var_g = float(g_va_t.var(unbiased=False))
            value_ev = (
                float(1.0 - (g_va_t - v_va).var(unbiased=False) / var_g) if var_g > 0 else 0.0
            )
        if config.final_log_std is not None:
            policy.log_std.fill_(config.final_log_std)
    policy.set_training_mode(False)

    last = history[-1]
    # Losses and action errors are those of the last epoch: the action MSE does not depend on
    # log_std or on the critic, the NLL is reported for the fitted log_std.
    return BCResult(
        epochs=config.epochs,
        n_train=len(train_ds),
        n_val=len(val_ds),
        final_train_loss=last.train_loss,
        final_val_loss=last.val_loss,
        final_train_action_mse=last.train_action_mse,
        final_val_action_mse=last.val_action_mse,
        mean_action_val_mse=baseline_mse,
        final_log_std=float(policy.log_std.detach().mean()),
        value_explained_variance=value_ev,
        history=tuple(history),
    )
