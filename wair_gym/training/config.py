"""Configuration of a training run: behaviour cloning, optionally DAgger, then PPO fine-tuning.

Frozen dataclasses, one per stage plus the run. Every field has a one-line docstring (it is
also the field's ``wair-train --help`` text) and a rule that checks it at construction, so a bad
value is refused with its name and allowed range before any work starts. A run's configuration is
saved as YAML beside its results and can be loaded back with :func:`load_config`. Paths are made
absolute (against the current folder, symlinks followed) when a config is built, so a saved
config means the same wherever it is read from.
"""

from __future__ import annotations

import dataclasses
import math
import os
from collections.abc import Mapping
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, ClassVar

import yaml

from wair_gym.core.config_hash import to_jsonable
from wair_gym.core.quantities import (
    MU_RANGE,
    SLOPE_RANGE_DEG,
    env_kwargs_rule,
    seed_rule,
    workers_rule,
)
from wair_gym.core.validation import Rule, check_choice
from wair_gym.core.validation import boolean_rule as _boolean
from wair_gym.core.validation import choice_rule as _choice
from wair_gym.core.validation import integer_rule as _integer
from wair_gym.core.validation import optional_rule as _optional
from wair_gym.core.validation import real_rule as _real
from wair_gym.envs.registration import ENV_IDS, check_env_kwargs, gym_env_id_rule
from wair_gym.experts.dataset import DEFAULT_EXPERTS_PATH
from wair_gym.runs.atomic import atomic_write_text
from wair_gym.runs.run_folder import read_config_file

LOSSES: tuple[str, ...] = ("nll", "mse")
VEC_ENV_KINDS: tuple[str, ...] = ("batched", "dummy", "subproc")
ACTIVATIONS: tuple[str, ...] = ("tanh", "relu")
DEVICES: tuple[str, ...] = ("cpu", "cuda", "auto")
KEEP_BEST_ORDERS: tuple[str, ...] = ("return", "success")
"""How keep_best ranks the evaluations no worse than the start (wair_gym.training.monitoring.better)."""






DAGGER_EXPERTS: tuple[str, ...] = ("mpc", "collocation")



def _text(name: str, value: Any) -> str:
    if not isinstance(value, str) or not value.strip():
        raise ValueError(f"{name} must be a non-empty string, got {value!r}")
    return value


def _path(name: str, value: Any) -> str:
    # Absolute with symlinks followed: a saved config then names the same files wherever it is
    # read from, and two spellings of one folder (x, ./x/, y/../x, a link to x) compare equal.
    if isinstance(value, os.PathLike):
        value = os.fspath(value)
    return str(Path(_text(name, value)).expanduser().resolve())


def _layer_sizes(name: str, value: Any) -> tuple[int, ...]:
    if isinstance(value, str | bytes) or not hasattr(value, "__iter__"):
        raise ValueError(f"{name} must be a list of layer widths, got {value!r}")
    sizes = tuple(value)
    if not 1 <= len(sizes) <= 8:
        raise ValueError(f"{name} must have between 1 and 8 layers, got {len(sizes)}")
    width = _integer(1, 4096)
    return tuple(width(f"{name}[{i}]", s) for i, s in enumerate(sizes))


def _real_pair(low: float, high: float, *, low_inclusive: bool = True) -> Rule:
    """A (low, high) range with both ends in [low, high] (or (low, high]) and low <= high."""

    def rule(name: str, value: Any) -> tuple[float, float]:
        if isinstance(value, str | bytes) or not hasattr(value, "__len__") or len(value) != 2:
            raise ValueError(f"{name} must be a (low, high) pair, got {value!r}")
        end = _real(low, high, low_inclusive=low_inclusive)
        lo, hi = end(f"{name}[0]", value[0]), end(f"{name}[1]", value[1])
        if hi < lo:
            raise ValueError(f"{name} must have low <= high, got {list(value)!r}")
        return lo, hi

    return rule


def _names(allowed: tuple[str, ...]) -> Rule:
    def rule(name: str, value: Any) -> tuple[str, ...]:
        if isinstance(value, str) or not hasattr(value, "__iter__"):
            raise ValueError(f"{name} must be a list of names from {', '.join(allowed)}, got {value!r}")
        names = tuple(value)
        for v in names:
            check_choice(name, v, allowed)
        return names

    return rule


def _check_fields(obj: Any) -> None:
    """Run every field's rule and store the normalised values (tuples for lists, plain ints)."""
    rules: dict[str, Rule] = type(obj)._RULES
    names = {f.name for f in dataclasses.fields(obj)}
    if set(rules) != names:
        # A field without a rule would go unchecked; a rule without a field is a typo.
        raise RuntimeError(f"{type(obj).__name__}: rules {sorted(rules)} != fields {sorted(names)}")
    for f in dataclasses.fields(obj):
        if f.name in type(obj)._NESTED:
            continue
        value = rules[f.name](f"{type(obj)._SECTION}{f.name}", getattr(obj, f.name))
        object.__setattr__(obj, f.name, value)


@dataclass(frozen=True)
class BCConfig:
    """Behaviour cloning of the expert dataset onto PPO's own actor-critic policy."""

    epochs: int = 50
    """Passes over the training split (0 skips cloning: PPO starts from its random init)."""
    batch_size: int = 256
    """Transitions per gradient step."""
    learning_rate: float = 1e-3
    """AdamW learning rate."""
    weight_decay: float = 1e-4
    """AdamW decoupled weight decay on the network weights (never on log_std)."""
    val_fraction: float = 0.2
    """Fraction of whole episodes held out for validation."""
    loss: str = "nll"
    """'nll': negative log-likelihood under SB3's Gaussian; 'mse': squared error of its mean."""
    min_log_std: float = -5.0
    """Lower bound on log_std while fitting with 'nll' (a deterministic expert would collapse it)."""
    final_log_std: float | None = None
    """log_std set after cloning so PPO keeps exploring; None: chosen by measurement, the noisiest
    candidate whose stochastic episodes succeed at least as often as the deterministic ones minus
    exploration_margin (wair_gym.training.exploration; the fitted value for envs without
    success metrics)."""
    exploration_episodes: int = 32
    """Seeded stochastic episodes per exploration-noise candidate."""
    exploration_margin: float = 0.2
    """Success the exploration noise may cost, as a fraction of episodes."""
    pretrain_value: bool = True
    """Also fit the value head to the dataset's discounted returns (with ppo.gamma)."""
    obs_std_min: float = 1e-3
    """Floor on the observation std used for normalisation (constant features stay finite)."""
    eval_episodes: int = 20
    """Deterministic episodes run with the cloned policy after BC (0 = skip): the first of the
    run's seeded evaluation episodes, the ones every later evaluation meets too."""
    seed: int | None = None
    """Seed of the split and minibatch order; None uses the run's seed."""

    _SECTION: ClassVar[str] = "bc."
    _NESTED: ClassVar[frozenset[str]] = frozenset()
    _RULES: ClassVar[dict[str, Rule]] = {
        "epochs": _integer(0, 1_000_000),
        "batch_size": _integer(1, 10_000_000),
        "learning_rate": _real(0.0, 1.0, low_inclusive=False),
        "weight_decay": _real(0.0, 1.0),
        "val_fraction": _real(0.0, 0.9, low_inclusive=False),
        "loss": _choice(LOSSES),
        "min_log_std": _real(-20.0, 0.0),
        "final_log_std": _optional(_real(-20.0, 2.0)),
        "exploration_episodes": _integer(1, 10_000),
        "exploration_margin": _real(0.0, 1.0),
        "pretrain_value": _boolean,
        "obs_std_min": _real(0.0, None, low_inclusive=False),
        "eval_episodes": _integer(0, 10_000),
        "seed": _optional(seed_rule),
    }

    def __post_init__(self) -> None:
        _check_fields(self)


@dataclass(frozen=True)
class PPOConfig:
    """PPO fine-tuning of the cloned policy (stable-baselines3)."""

    total_timesteps: int = 200_000
    """Environment steps of PPO, summed over all envs (0 = behaviour cloning only). PPO runs
    whole rollouts: it stops at the first multiple of n_steps * n_envs at or past this."""
    n_envs: int = 64
    """Parallel environments (robots of the batched vector env). The batched env's throughput
    levels off from 32 robots on 2 cores, and PPO's per-step work (policy forward, buffers) is
    shared by more robots at 64 (``benchmarks/bench_vec.py``)."""
    n_steps: int = 32
    """Steps per env in every rollout (rollouts of n_steps * n_envs = 2048 steps)."""
    batch_size: int = 512
    """PPO minibatch size (at most n_steps * n_envs). Small minibatches of a small MLP cost
    their per-call overhead, not their arithmetic: 512 updates much faster per sample than
    64 (``benchmarks/bench_vec.py`` measures it)."""
    n_epochs: int = 5
    """Optimisation passes over every rollout."""
    learning_rate: float = 3e-4
    """Adam learning rate of PPO (its first, with ``learning_rate_final``)."""
    learning_rate_final: float | None = None
    """If set, the learning rate falls linearly from ``learning_rate`` at step 0 to this at
    ``total_timesteps`` (SB3's schedule of the remaining progress; a resumed run continues it
    where the checkpoint was); none: constant."""
    gamma: float = 0.99
    """Discount factor (also used for the value pretraining targets)."""
    gae_lambda: float = 0.95
    """GAE lambda."""
    clip_range: float = 0.2
    """PPO ratio clip."""
    ent_coef: float = 0.0
    """Entropy bonus coefficient."""
    vf_coef: float = 0.5
    """Value loss coefficient."""
    max_grad_norm: float = 0.5
    """Gradient norm clip."""
    net_arch: tuple[int, ...] = (64, 64)
    """Hidden layer widths of the actor and (separately) of the critic."""
    activation: str = "tanh"
    """Hidden activation: 'tanh' or 'relu'."""
    checkpoint_every_steps: int = 10_000
    """Write a checkpoint (weights, normalisation stats, config) at least this often, env steps."""
    eval_every_steps: int = 25_000
    """Deterministic evaluation this often, env steps (0 = never during training). Each one is
    ``eval_episodes`` whole episodes of their own, which PPO's loop waits for (the more often,
    the slower it trains; ``benchmarks/bench_vec.py`` measures it); a default run evaluates
    seven times, and once at its end."""
    eval_episodes: int = 20
    """Seeded episodes of every evaluation (episode i seeded seed + 1000003 + i: the same for
    the starting policy, every evaluation, the final policy and the reference controllers;
    0 = none)."""
    keep_best: bool = True
    """Fine-tuning a cloned policy: the final policy is the best evaluation (ranked by
    ``keep_best_by``) that is no worse than the cloned one (more successes, or as many with no
    more thrust energy and no smaller smallest normal force;
    wair_gym.training.monitoring.no_worse), the cloned policy itself when PPO never matched it.
    False, or PPO from scratch: the last weights."""
    keep_best_by: str = "return"
    """How keep_best ranks the evaluations no worse than the start: 'return' (the most return)
    or 'success' (the most successes, then the least thrust energy; for envs without those
    metrics, the return). The reward prices success, thrust and contact together; 'success'
    ranks by the task's own measures, success first."""
    reference_controllers: tuple[str, ...] = ("collocation", "mpc")
    """Model-based controllers evaluated on the same episodes, drawn as reference lines next to
    the policy's evaluations in TensorBoard (WairHusky ids; empty = none)."""
    progress_every_steps: int = 5_000
    """Log a progress line this often, env steps (0 = silent)."""
    vec_env: str = "batched"
    """'batched' (the env's native vector env: every robot in one compiled call, threads over
    the cores; SB3's DummyVecEnv for envs without one), 'dummy' (SB3's DummyVecEnv) or 'subproc'
    (one process per env; a lock-step exchange with a worker costs more than a whole env step
    on small machines). ``benchmarks/bench_vec.py`` measures them."""
    device: str = "cpu"
    """Torch device: 'cpu', 'cuda' or 'auto' (small MLPs are fastest on the CPU)."""

    _SECTION: ClassVar[str] = "ppo."
    _NESTED: ClassVar[frozenset[str]] = frozenset()
    _RULES: ClassVar[dict[str, Rule]] = {
        "total_timesteps": _integer(0, 10**10),
        "n_envs": _integer(1, 512),
        "n_steps": _integer(2, 10**7),
        "batch_size": _integer(2, 10**8),
        "n_epochs": _integer(1, 1000),
        "learning_rate": _real(0.0, 1.0, low_inclusive=False),
        "learning_rate_final": _optional(_real(0.0, 1.0, low_inclusive=False)),
        "gamma": _real(0.0, 1.0),
        "gae_lambda": _real(0.0, 1.0),
        "clip_range": _real(0.0, 10.0, low_inclusive=False),
        "ent_coef": _real(0.0, 10.0),
        "vf_coef": _real(0.0, 100.0, low_inclusive=False),
        "max_grad_norm": _real(0.0, None, low_inclusive=False),
        "net_arch": _layer_sizes,
        "activation": _choice(ACTIVATIONS),
        "checkpoint_every_steps": _integer(1, 10**10),
        "eval_every_steps": _integer(0, 10**10),
        "eval_episodes": _integer(0, 10_000),
        "keep_best": _boolean,
        "keep_best_by": _choice(KEEP_BEST_ORDERS),
        "reference_controllers": _names(("collocation", "mpc")),
        "progress_every_steps": _integer(0, 10**10),
        "vec_env": _choice(VEC_ENV_KINDS),
        "device": _choice(DEVICES),
    }

    def __post_init__(self) -> None:
        _check_fields(self)
        if self.device == "cuda":
            import torch

            # Torch would fail only at the first update, or a run recorded as CUDA run on the CPU.
            if not torch.cuda.is_available():
                raise ValueError("ppo.device is 'cuda' but this torch sees no CUDA device; "
                                 "allowed here: cpu, auto")
        rollout = self.n_steps * self.n_envs
        if self.batch_size > rollout:
            raise ValueError(
                f"ppo.batch_size must be in [2, ppo.n_steps * ppo.n_envs = {rollout}], "
                f"got {self.batch_size}"
            )

    @property
    def rollout_steps(self) -> int:
        """Environment steps per PPO iteration (n_steps * n_envs)."""
        return self.n_steps * self.n_envs


@dataclass(frozen=True)
class DAggerConfig:
    """DAgger after cloning: the policy drives, the model-based expert labels every state it visits."""

    rounds: int = 0
    """Rounds of roll-out, labelling and re-fitting after BC (0 = off: PPO starts from BC)."""
    episodes_per_round: int = 4
    """Episodes the current policy drives in every round."""
    beta0: float = 0.0
    """Probability that the expert's action is executed at a step of round 0."""
    beta_decay: float = 0.5
    """Round k executes the expert's action with probability beta0 * beta_decay**k."""
    expert: str = "mpc"
    """Labelling expert: 'mpc' (re-plans from the measured state) or 'collocation' (open loop)."""
    epochs: int = 10
    """Passes over the aggregated dataset in the re-fit after every round (bc settings otherwise)."""
    slope_deg_range: tuple[float, float] | None = None
    """Uniform range of incline angles of the episodes, degrees (None: the environment's own)."""
    mu_range: tuple[float, float] | None = None
    """Uniform range of ground friction of the episodes (None: the environment's own)."""
    workers: int = 2
    """Parallel roll-out processes (1 = roll out in this process, 0 = every core)."""

    _SECTION: ClassVar[str] = "dagger."
    _NESTED: ClassVar[frozenset[str]] = frozenset()
    _RULES: ClassVar[dict[str, Rule]] = {
        "rounds": _integer(0, 10_000),
        "episodes_per_round": _integer(1, 1_000_000),
        "beta0": _real(0.0, 1.0),
        "beta_decay": _real(0.0, 1.0),
        "expert": _choice(DAGGER_EXPERTS),
        "epochs": _integer(1, 1_000_000),
        # The bounds of wair-experts' scenario ranges.
        "slope_deg_range": _optional(_real_pair(*SLOPE_RANGE_DEG)),
        "mu_range": _optional(_real_pair(*MU_RANGE, low_inclusive=False)),
        "workers": workers_rule,
    }

    def __post_init__(self) -> None:
        _check_fields(self)

    def beta(self, round_index: int) -> float:
        """Probability that round ``round_index`` (from 0) executes the expert's action."""
        return self.beta0 * self.beta_decay**round_index


SECTIONS: dict[str, type] = {"bc": BCConfig, "ppo": PPOConfig, "dagger": DAggerConfig}
"""The nested sections of a TrainConfig by name (their fields are ``section.field``)."""


def _check_dagger_env(env_id: str, env_kwargs: Mapping[str, Any]) -> None:
    """DAgger's experts plan thrust wrenches for a WairHusky robot: refuse other environments
    before any work."""
    if env_id not in ENV_IDS:
        raise ValueError(
            f"dagger.rounds > 0 needs a WairHusky environment (the expert is model-based): "
            f"env_id must be one of {', '.join(ENV_IDS)}; got {env_id!r}"
        )
    mode = env_kwargs.get("action_mode", ENV_IDS[env_id]["action_mode"])
    if mode != "wrench":
        raise ValueError(
            f"dagger.rounds > 0 needs action_mode 'wrench' (the experts command a thrust "
            f"wrench); {env_id} with these env_kwargs has {mode!r}"
        )



@dataclass(frozen=True)
class TrainConfig:
    """One training run: behaviour cloning on the expert dataset, optionally DAgger, then PPO
    fine-tuning (or, with bc.epochs 0, PPO from its random init or from another run's policy)."""

    env_id: str = "WairHusky-v1"
    """Gymnasium id of the environment (any continuous Box-action env works)."""
    env_kwargs: dict[str, Any] = field(default_factory=dict)
    """Keyword arguments of gymnasium.make (must match the dataset's environment)."""
    experts_path: str | None = DEFAULT_EXPERTS_PATH
    """Expert dataset (.npz written by ExpertDataset.save), made absolute when the config is
    built; None (only with bc.epochs 0) trains PPO from scratch with running observation
    statistics."""
    init_policy: str | None = None
    """A run folder whose final policy PPO starts from instead of its random init (a curriculum:
    the same task with another reward, a harder scenario): its actor and critic weights, read
    from its final_policy.zip without unpickling, and its observation statistics, read from its
    safe artefact and kept frozen. The network must have this run's shape. Needs bc.epochs 0,
    no DAgger and no expert dataset; made absolute when the config is built."""
    out_dir: str = "results/train"
    """Run folder for config, policies, checkpoints, TensorBoard logs and summary; made absolute
    when the config is built. The default is where wair-pipeline trains and where wair-eval
    --controller policy and wair-export look by default."""
    seed: int = 0
    """Seed of the networks, environments and (unless bc.seed is set) the BC split."""
    bc: BCConfig = field(default_factory=BCConfig)
    """Behaviour cloning settings."""
    ppo: PPOConfig = field(default_factory=PPOConfig)
    """PPO fine-tuning settings."""
    dagger: DAggerConfig = field(default_factory=DAggerConfig)
    """DAgger settings (between BC and PPO)."""
    resume: bool = False
    """Continue the run in out_dir from its last checkpoint instead of starting a new one."""
    torch_threads: int = 1
    """Torch intra-op threads during the run (small MLPs gain little from more, and spinning
    threads slow down badly when the cores are shared; see benchmarks/bench_bc.py)."""

    _SECTION: ClassVar[str] = ""
    _NESTED: ClassVar[frozenset[str]] = frozenset({"bc", "ppo", "dagger"})
    _RULES: ClassVar[dict[str, Rule]] = {
        "env_id": gym_env_id_rule,
        "env_kwargs": env_kwargs_rule,
        "experts_path": _optional(_path),
        "init_policy": _optional(_path),
        "out_dir": _path,
        "seed": seed_rule,
        "bc": lambda name, value: value,
        "ppo": lambda name, value: value,
        "dagger": lambda name, value: value,
        "resume": _boolean,
        "torch_threads": _integer(1, 256),
    }

    def __post_init__(self) -> None:
        _check_fields(self)
        # The environment's own rules (slope, friction, ...), before any folder is made.
        check_env_kwargs("env_kwargs", self.env_id, self.env_kwargs)
        if not isinstance(self.bc, BCConfig):
            raise ValueError(f"bc must be a BCConfig, got {type(self.bc).__name__}")
        if not isinstance(self.ppo, PPOConfig):
            raise ValueError(f"ppo must be a PPOConfig, got {type(self.ppo).__name__}")
        if self.experts_path is None and self.bc.epochs > 0:
            raise ValueError(
                f"experts_path must name an expert dataset when bc.epochs > 0 (got None with "
                f"bc.epochs = {self.bc.epochs}); set bc.epochs to 0 to train PPO from scratch"
            )
        if not isinstance(self.dagger, DAggerConfig):
            raise ValueError(f"dagger must be a DAggerConfig, got {type(self.dagger).__name__}")
        if self.init_policy is not None and (
            self.bc.epochs > 0 or self.dagger.rounds > 0 or self.experts_path is not None
        ):
            raise ValueError(
                f"init_policy {self.init_policy!r} needs bc.epochs 0, dagger.rounds 0 and no "
                f"experts_path (got {self.bc.epochs}, {self.dagger.rounds} and "
                f"{self.experts_path!r}): PPO starts from that policy, not from a cloned one"
            )
        if self.dagger.rounds > 0:
            _check_dagger_env(self.env_id, self.env_kwargs)

    @property
    def bc_seed(self) -> int:
        """The seed the BC stage uses."""
        return self.seed if self.bc.seed is None else self.bc.seed

    def to_dict(self) -> dict[str, Any]:
        """Plain nested dict (lists for tuples), the YAML form."""
        return to_jsonable(self)

    @classmethod
    def from_dict(cls, data: Mapping[str, Any]) -> TrainConfig:
        """Build from a nested mapping; unknown keys are refused with their dotted name."""
        if not isinstance(data, Mapping):
            raise ValueError(f"a training config must be a mapping, got {type(data).__name__}")
        top = dict(data)
        sections: dict[str, Any] = {}
        for key, sub_cls in SECTIONS.items():
            sub = top.pop(key, {}) or {}
            if not isinstance(sub, Mapping):
                raise ValueError(f"{key} must be a mapping, got {sub!r}")
            _refuse_unknown(sub_cls, sub, f"{key}.")
            sections[key] = sub_cls(**sub)
        _refuse_unknown(cls, top, "")
        return cls(**top, **sections)

    def replace(self, **changes: Any) -> TrainConfig:
        """A copy with some top-level fields changed (validated again)."""
        return dataclasses.replace(self, **changes)


def _refuse_unknown(cls: type, data: Mapping[str, Any], prefix: str) -> None:
    known = {f.name for f in dataclasses.fields(cls)}
    unknown = sorted(set(data) - known)
    if unknown:
        raise ValueError(
            f"unknown config field(s) {', '.join(prefix + str(u) for u in unknown)}; "
            f"allowed in {prefix or 'the top level'}: {', '.join(sorted(known))}"
        )


def check_field(cls: type, field_name: str, value: Any, name: str) -> Any:
    """Check one value with the rule of ``cls.field_name``, naming it ``name`` in errors (the CLI
    passes its flag)."""
    return cls._RULES[field_name](name, value)  # type: ignore[attr-defined]


def save_config(config: TrainConfig, path: str | os.PathLike[str]) -> Path:
    """Write ``config`` as YAML, atomically."""
    text = yaml.safe_dump(config.to_dict(), sort_keys=False, default_flow_style=None)
    return atomic_write_text(path, text)




def load_config(path: str | os.PathLike[str]) -> TrainConfig:
    """Read a YAML config written by :func:`save_config` (or by hand; missing fields default)."""
    return TrainConfig.from_dict(read_config_file(path))


def config_differences(
    a: TrainConfig, b: TrainConfig, ignore: tuple[str, ...] = ()
) -> list[tuple[str, Any, Any]]:
    """The fields where two configs differ, as ``(dotted name, value in a, value in b)`` sorted by
    name (e.g. ``("ppo.n_steps", 32, 64)``); values are in their YAML form (lists for tuples)."""

    def flat(d: Mapping[str, Any], prefix: str = "") -> dict[str, Any]:
        out: dict[str, Any] = {}
        for k, v in d.items():
            if isinstance(v, Mapping) and k in SECTIONS:
                out.update(flat(v, f"{k}."))
            else:
                out[prefix + k] = v
        return out

    fa, fb = flat(a.to_dict()), flat(b.to_dict())

    def same(x: Any, y: Any) -> bool:
        if isinstance(x, float) and isinstance(y, float):
            return x == y or (math.isnan(x) and math.isnan(y))
        return bool(x == y)

    return [
        (k, fa.get(k), fb.get(k))
        for k in sorted(fa.keys() | fb.keys())
        if k not in ignore and not same(fa.get(k), fb.get(k))
    ]
