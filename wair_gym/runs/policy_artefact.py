"""The safe policy artefact: a trained actor that loads without unpickling anything.

An SB3 model zip and a pickled VecNormalize execute code when loaded, so a run folder from
someone else could run anything. The artefact is two files beside every policy a run saves:

    <stem>.safetensors   the actor's weights (safetensors: tensors and a header, no code)
    <stem>.json          what rebuilds and feeds it: the architecture (layer widths, activation),
                         the observation normalisation (mean, var, epsilon, clip_obs as arrays),
                         the action bounds, the env id and kwargs it was trained on, the run's
                         config hash, and the SHA-256 of the weights file

The weights are written first and the JSON last (both atomically), and the JSON holds the
weights' hash: a JSON beside other weights is refused, not run. :func:`load_artefact` checks
every field and tensor and names the file in a one-line error.

The deterministic action is SB3's ``PPO.predict(deterministic=True)`` on VecNormalize's
normalised observation, computed the same way: the raw observation as float32, normalised in
float64 as ``clip((obs - mean) / sqrt(var + epsilon), -clip_obs, clip_obs)`` then cast to
float32, the actor MLP's mean action, clipped to the policy's action Box ([-1, 1], the space the
WairHusky envs take). Envs with another Box (Pendulum's [-2, 2] N m) were trained through
Gymnasium's affine ``RescaleAction``; :meth:`PolicyArtefact.env_action` applies that map.
:meth:`PolicyArtefact.module` is all of this as one plain torch module, which is also what
``wair-export`` writes as ONNX or TorchScript.
"""

from __future__ import annotations

import hashlib
import json
import math
import os
from collections.abc import Mapping
from dataclasses import dataclass, field
from pathlib import Path
from typing import TYPE_CHECKING, Any

import numpy as np
import torch as th

from wair_gym.core.config_hash import to_jsonable
from wair_gym.runs.atomic import atomic_write_bytes, atomic_write_json
from wair_gym.runs.paths import check_inside

if TYPE_CHECKING:
    from stable_baselines3.common.policies import BasePolicy
    from stable_baselines3.common.vec_env import VecNormalize

FORMAT = "wair-gym.policy-artefact/1"
"""Written into every artefact JSON; a file of another format is refused."""

WEIGHTS_SUFFIX = ".safetensors"
ACTIVATION_MODULES: dict[str, type[th.nn.Module]] = {"tanh": th.nn.Tanh, "relu": th.nn.ReLU}
"""The hidden activations by their config name (wair_gym.training.config.ACTIVATIONS)."""
_PICKLE_PROTOCOL_MARK = 0x80
"""First byte of a pickle of protocol 2 or later (what torch, SB3 and cloudpickle write)."""


@dataclass(frozen=True, eq=False)
class PolicyArtefact:
    """A deterministic MLP policy with its observation normalisation and action bounds."""

    env_id: str
    """Gymnasium id of the environment the policy was trained on."""
    env_kwargs: dict[str, Any]
    """Keyword arguments of gymnasium.make it was trained with."""
    config_hash: str
    """wair_gym.core.config_hash.config_hash of the run's TrainConfig (its config.yaml)."""
    num_timesteps: int
    """PPO environment steps of the weights (0 for a cloned or DAgger-refined policy)."""
    net_arch: tuple[int, ...]
    """Hidden layer widths of the actor."""
    activation: str
    """Hidden activation: 'tanh' or 'relu'."""
    obs_mean: np.ndarray
    """Observation mean of the normalisation (float64, one per observation entry)."""
    obs_var: np.ndarray
    """Observation variance of the normalisation (float64)."""
    obs_epsilon: float
    """Added to the variance before its square root (VecNormalize's epsilon)."""
    obs_clip: float
    """Normalised observations are clipped to [-obs_clip, obs_clip] (VecNormalize's clip_obs)."""
    action_low: np.ndarray
    """Lower bound the mean action is clipped to (the policy's action Box, float32)."""
    action_high: np.ndarray
    """Upper bound the mean action is clipped to."""
    env_action_low: np.ndarray
    """Lower bound of the environment's own action Box (env_action maps [-1, 1] onto it)."""
    env_action_high: np.ndarray
    """Upper bound of the environment's own action Box."""
    weights: dict[str, th.Tensor] = field(repr=False)
    """The actor's float32 tensors: actor.<i>.weight/bias of the Linear layers (SB3's policy_net
    then action_net) and log_std (the Gaussian's, unused by the deterministic action)."""

    def __post_init__(self) -> None:
        expected = expected_tensor_shapes(self.net_arch, self.obs_dim, self.action_dim)
        if set(self.weights) != set(expected):
            raise ValueError(f"weights hold {sorted(self.weights)}, the architecture needs "
                             f"{sorted(expected)}")

    @property
    def obs_dim(self) -> int:
        return int(self.obs_mean.shape[0])

    @property
    def action_dim(self) -> int:
        return int(self.action_low.shape[0])

    def module(self, env_actions: bool = False) -> PolicyModule:
        """Raw float32 observations (N, obs_dim) -> actions (N, action_dim), in the policy's Box
        or, with ``env_actions``, in the environment's."""
        return PolicyModule(self, env_actions).eval()

    def deterministic_action(self, obs: np.ndarray) -> np.ndarray:
        """The action SB3's deterministic predict gives for raw observations: one (obs_dim,) or
        a batch (N, obs_dim); in the policy's Box ([-1, 1])."""
        return self._run(obs, env_actions=False)

    def env_action(self, obs: np.ndarray) -> np.ndarray:
        """:meth:`deterministic_action` mapped affinely onto the environment's action Box (the
        same action for envs that take [-1, 1])."""
        return self._run(obs, env_actions=True)

    def _run(self, obs: np.ndarray, env_actions: bool) -> np.ndarray:
        o = np.asarray(obs, dtype=np.float32)
        single = o.shape == (self.obs_dim,)
        if not single and (o.ndim != 2 or o.shape[1] != self.obs_dim):
            raise ValueError(f"obs must have shape ({self.obs_dim},) or (N, {self.obs_dim}), "
                             f"got {o.shape}")
        key = "_env_module" if env_actions else "_policy_module"
        module = self.__dict__.get(key)
        if module is None:  # built once; the dataclass is frozen, its cache is not a field
            module = self.module(env_actions)
            object.__setattr__(self, key, module)
        with th.no_grad():
            action = module(th.from_numpy(np.atleast_2d(o))).numpy()
        return action[0] if single else action

    def spec(self) -> dict[str, Any]:
        """The JSON form of everything but the weights."""
        return {
            "format": FORMAT,
            "env_id": self.env_id,
            "env_kwargs": to_jsonable(self.env_kwargs),
            "config_hash": self.config_hash,
            "num_timesteps": self.num_timesteps,
            "net_arch": list(self.net_arch),
            "activation": self.activation,
            "obs_dim": self.obs_dim,
            "action_dim": self.action_dim,
            "obs_normalization": {
                "mean": self.obs_mean.tolist(),
                "var": self.obs_var.tolist(),
                "epsilon": self.obs_epsilon,
                "clip_obs": self.obs_clip,
            },
            "action": {
                "clip_low": self.action_low.tolist(),
                "clip_high": self.action_high.tolist(),
                "env_low": self.env_action_low.tolist(),
                "env_high": self.env_action_high.tolist(),
            },
        }


class PolicyModule(th.nn.Module):
    """An artefact as one torch module: normalisation, actor MLP, clipping (and the affine map
    onto the environment's Box); nothing of this project is needed to run it."""

    def __init__(self, artefact: PolicyArtefact, env_actions: bool) -> None:
        super().__init__()
        layers: list[th.nn.Module] = []
        width = artefact.obs_dim
        for hidden in artefact.net_arch:
            layers += [th.nn.Linear(width, hidden), ACTIVATION_MODULES[artefact.activation]()]
            width = hidden
        layers.append(th.nn.Linear(width, artefact.action_dim))
        self.actor = th.nn.Sequential(*layers)
        self.actor.load_state_dict(
            {k.removeprefix("actor."): v for k, v in artefact.weights.items() if k != "log_std"}
        )
        # VecNormalize's arithmetic in float64 (then cast, as it does), so the MLP sees the very
        # inputs SB3 gives it.
        mean = th.as_tensor(artefact.obs_mean, dtype=th.float64)
        std = th.sqrt(th.as_tensor(artefact.obs_var, dtype=th.float64) + artefact.obs_epsilon)
        self.register_buffer("obs_mean", mean)
        self.register_buffer("obs_std", std)
        self.obs_clip = float(artefact.obs_clip)
        self.register_buffer("action_low", th.as_tensor(artefact.action_low, dtype=th.float32))
        self.register_buffer("action_high", th.as_tensor(artefact.action_high, dtype=th.float32))
        low = np.asarray(artefact.env_action_low, dtype=np.float64)
        high = np.asarray(artefact.env_action_high, dtype=np.float64)
        # The envs of this package take [-1, 1] as it is: their graph has no map at all.
        self.rescale = env_actions and not (np.all(low == -1.0) and np.all(high == 1.0))
        self.register_buffer("env_low", th.as_tensor(low))
        self.register_buffer("env_half_range", th.as_tensor(0.5 * (high - low)))

    def forward(self, obs: th.Tensor) -> th.Tensor:
        x = (obs.to(th.float64) - self.obs_mean) / self.obs_std
        x = th.clamp(x, -self.obs_clip, self.obs_clip).to(th.float32)
        action = th.minimum(th.maximum(self.actor(x), self.action_low), self.action_high)
        if self.rescale:
            # Gymnasium's RescaleAction, inverted: low + (a + 1) (high - low) / 2, in float64.
            env = self.env_low + (action.to(th.float64) + 1.0) * self.env_half_range
            return env.to(th.float32)
        return action


def expected_tensor_shapes(
    net_arch: tuple[int, ...], obs_dim: int, action_dim: int
) -> dict[str, tuple[int, ...]]:
    """The tensors (name -> shape) an actor of this architecture has."""
    shapes: dict[str, tuple[int, ...]] = {}
    width = obs_dim
    for i, out in enumerate((*net_arch, action_dim)):
        shapes[f"actor.{2 * i}.weight"] = (out, width)
        shapes[f"actor.{2 * i}.bias"] = (out,)
        width = out
    shapes["log_std"] = (action_dim,)
    return shapes


def from_sb3(
    policy: BasePolicy,
    normalizer: VecNormalize,
    *,
    env_id: str,
    env_kwargs: Mapping[str, Any],
    config_hash: str,
    num_timesteps: int,
    env_action_space: Any,
) -> PolicyArtefact:
    """The artefact of an SB3 actor-critic MLP policy (``PPO.policy``) and its normalisation.

    Only the architecture this project trains is accepted (flattened Box observations, an MLP
    actor of Linear layers and one activation, a diagonal Gaussian without squashing), so the
    rebuilt module computes exactly what SB3's deterministic predict does.
    """
    from gymnasium import spaces
    from stable_baselines3.common.distributions import DiagGaussianDistribution
    from stable_baselines3.common.policies import ActorCriticPolicy
    from stable_baselines3.common.torch_layers import FlattenExtractor

    if not isinstance(policy, ActorCriticPolicy):
        raise ValueError(f"only ActorCriticPolicy can be saved as an artefact, got {type(policy).__name__}")
    obs_space, act_space = policy.observation_space, policy.action_space
    if not (isinstance(obs_space, spaces.Box) and len(obs_space.shape) == 1):
        raise ValueError(f"the artefact needs a flat Box observation space, got {obs_space}")
    if not (isinstance(act_space, spaces.Box) and len(act_space.shape) == 1):
        raise ValueError(f"the artefact needs a flat Box action space, got {act_space}")
    if not isinstance(policy.pi_features_extractor, FlattenExtractor):
        raise ValueError("the artefact needs SB3's FlattenExtractor as the actor's features extractor")
    if not isinstance(policy.action_dist, DiagGaussianDistribution) or policy.squash_output:
        raise ValueError("the artefact needs a diagonal Gaussian action without squashing (no gSDE)")
    if not normalizer.norm_obs:
        raise ValueError("the artefact needs a VecNormalize that normalises observations")
    layers = list(policy.mlp_extractor.policy_net)
    linears = list(layers[0::2])
    acts = {type(m) for m in layers[1::2]}
    names = [n for n, cls in ACTIVATION_MODULES.items() if {cls} == acts]
    if (len(layers) % 2 or not all(isinstance(m, th.nn.Linear) for m in linears)
            or (layers and not names)):
        raise ValueError(f"the actor must alternate Linear layers and one of "
                         f"{', '.join(ACTIVATION_MODULES)}, got {layers}")
    weights: dict[str, th.Tensor] = {}
    for i, lin in enumerate([*linears, policy.action_net]):
        weights[f"actor.{2 * i}.weight"] = lin.weight.detach().to("cpu", th.float32).clone()
        weights[f"actor.{2 * i}.bias"] = lin.bias.detach().to("cpu", th.float32).clone()
    weights["log_std"] = policy.log_std.detach().to("cpu", th.float32).clone()
    rms = normalizer.obs_rms
    return PolicyArtefact(
        env_id=env_id,
        env_kwargs=dict(env_kwargs),
        config_hash=config_hash,
        num_timesteps=int(num_timesteps),
        net_arch=tuple(int(m.out_features) for m in linears),
        activation=names[0] if names else "tanh",
        obs_mean=np.array(rms.mean, dtype=np.float64),
        obs_var=np.array(rms.var, dtype=np.float64),
        obs_epsilon=float(normalizer.epsilon),
        obs_clip=float(normalizer.clip_obs),
        action_low=np.array(act_space.low, dtype=np.float32),
        action_high=np.array(act_space.high, dtype=np.float32),
        env_action_low=np.array(env_action_space.low, dtype=np.float64),
        env_action_high=np.array(env_action_space.high, dtype=np.float64),
        weights=weights,
    )


def weights_path(json_path: str | os.PathLike[str]) -> Path:
    """The weights file beside an artefact JSON."""
    return Path(json_path).with_suffix(WEIGHTS_SUFFIX)


def save_artefact(artefact: PolicyArtefact, json_path: str | os.PathLike[str],
                  extra: Mapping[str, Any] | None = None) -> Path:
    """Write the weights, then the JSON naming them and their SHA-256 (each atomically);
    ``extra``: further keys of the JSON (the loader ignores them; wair-export records its
    settings there)."""
    from safetensors.torch import save

    wpath = weights_path(json_path)
    data = save({k: v.contiguous() for k, v in artefact.weights.items()},
                metadata={"format": FORMAT})
    atomic_write_bytes(wpath, data)
    spec = {**(extra or {}), **artefact.spec(),
            "weights": {"file": wpath.name, "sha256": hashlib.sha256(data).hexdigest()}}
    return atomic_write_json(json_path, spec, allow_nan=False)


class _Reader:
    """Field checks of one artefact file; every error is one line naming the file."""

    def __init__(self, path: Path) -> None:
        self.path = path

    def fail(self, what: str) -> ValueError:
        flat = " ".join(what.splitlines())
        return ValueError(f"policy artefact {str(self.path)!r}: {flat}")

    def get(self, data: Mapping[str, Any], key: str, where: str = "") -> Any:
        if key not in data:
            raise self.fail(f"missing field {where}{key}")
        return data[key]

    def text(self, data: Mapping[str, Any], key: str) -> str:
        value = self.get(data, key)
        if not isinstance(value, str) or not value:
            raise self.fail(f"{key} must be a non-empty string, got {_short(value)}")
        return value

    def integer(self, data: Mapping[str, Any], key: str, low: int, where: str = "") -> int:
        value = self.get(data, key, where)
        if isinstance(value, bool) or not isinstance(value, int) or value < low:
            raise self.fail(f"{where}{key} must be an integer >= {low}, got {_short(value)}")
        return value

    def real(self, data: Mapping[str, Any], key: str, where: str) -> float:
        value = self.get(data, key, where)
        if isinstance(value, bool) or not isinstance(value, int | float) or not math.isfinite(value) \
                or value <= 0:
            raise self.fail(f"{where}{key} must be a positive finite number, got {_short(value)}")
        return float(value)

    def array(self, data: Mapping[str, Any], key: str, size: int, where: str) -> np.ndarray:
        value = self.get(data, key, where)
        ok = isinstance(value, list) and len(value) == size and all(
            isinstance(v, int | float) and not isinstance(v, bool) and math.isfinite(v)
            for v in value
        )
        if not ok:
            raise self.fail(f"{where}{key} must be a list of {size} finite numbers, got "
                            f"{_short(value)}")
        return np.array(value, dtype=np.float64)


def _short(value: Any) -> str:
    text = repr(value)
    return text if len(text) <= 60 else f"{type(value).__name__} {text[:40]}..."


def _unreadable(reader: _Reader, blob: bytes, what: str, exc: Exception) -> ValueError:
    """The error for a file that did not parse; a pickle is named as such (it is never loaded)."""
    if blob[:1] == bytes([_PICKLE_PROTOCOL_MARK]) or blob[:2] == b"PK":
        return reader.fail(f"holds a pickle (or a zip of pickles) where {what} belongs; refused, "
                           "a pickle can run code when loaded")
    return reader.fail(f"is not {what} ({exc})")


def load_artefact(
    json_path: str | os.PathLike[str],
    *,
    env_id: str | None = None,
    obs_dim: int | None = None,
) -> PolicyArtefact:
    """Read and check an artefact; nothing in it is executed.

    :param env_id: refuse an artefact trained on another environment.
    :param obs_dim: refuse an artefact whose observations have another size.
    :raises ValueError: one line naming the file and what is wrong.
    """
    from safetensors import SafetensorError
    from safetensors.torch import load

    path = Path(json_path)
    r = _Reader(path)
    if not path.is_file():
        raise r.fail("does not exist")
    blob = path.read_bytes()
    try:
        data = json.loads(blob.decode("utf-8"))
    except (UnicodeDecodeError, json.JSONDecodeError) as exc:
        raise _unreadable(r, blob, "JSON", exc) from exc
    if not isinstance(data, dict):
        raise r.fail(f"must hold a JSON object, got {type(data).__name__}")
    if data.get("format") != FORMAT:
        raise r.fail(f"format must be {FORMAT!r}, got {_short(data.get('format'))}")
    trained_on = r.text(data, "env_id")
    if env_id is not None and trained_on != env_id:
        raise r.fail(f"the policy was trained on {trained_on}, not {env_id}")
    env_kwargs = r.get(data, "env_kwargs")
    if not isinstance(env_kwargs, dict):
        raise r.fail(f"env_kwargs must be a JSON object, got {_short(env_kwargs)}")
    n_obs = r.integer(data, "obs_dim", 1)
    n_act = r.integer(data, "action_dim", 1)
    if obs_dim is not None and n_obs != obs_dim:
        raise r.fail(f"the policy observes {n_obs} values, the environment gives {obs_dim}")
    arch = r.get(data, "net_arch")
    if not isinstance(arch, list) or not all(
        isinstance(w, int) and not isinstance(w, bool) and w >= 1 for w in arch
    ):
        raise r.fail(f"net_arch must be a list of positive layer widths, got {_short(arch)}")
    activation = r.get(data, "activation")
    if activation not in ACTIVATION_MODULES:
        raise r.fail(f"activation must be one of {', '.join(ACTIVATION_MODULES)}, got {_short(activation)}")
    norm = r.get(data, "obs_normalization")
    act = r.get(data, "action")
    wspec = r.get(data, "weights")
    for key, value in (("obs_normalization", norm), ("action", act), ("weights", wspec)):
        if not isinstance(value, dict):
            raise r.fail(f"{key} must be a JSON object, got {_short(value)}")
    mean = r.array(norm, "mean", n_obs, "obs_normalization.")
    var = r.array(norm, "var", n_obs, "obs_normalization.")
    if np.any(var < 0):
        raise r.fail("obs_normalization.var must not be negative")
    bounds = {k: r.array(act, k, n_act, "action.")
              for k in ("clip_low", "clip_high", "env_low", "env_high")}
    if np.any(bounds["clip_high"] < bounds["clip_low"]) or np.any(bounds["env_high"] < bounds["env_low"]):
        raise r.fail("action bounds must have low <= high")

    wfile = r.get(wspec, "file", "weights.")
    if not isinstance(wfile, str) or Path(wfile).name != wfile or not wfile.endswith(WEIGHTS_SUFFIX):
        # A bare name only: the JSON cannot point at files outside its folder.
        raise r.fail(f"weights.file must be a bare *{WEIGHTS_SUFFIX} file name, got {_short(wfile)}")
    wpath = path.parent / wfile
    w = _Reader(wpath)
    try:  # nor through a symbolic link
        check_inside(path.parent, wpath, "weights file")
    except ValueError as exc:
        raise r.fail(str(exc)) from None
    if not wpath.is_file():
        raise w.fail(f"weights file does not exist (named by {path.name})")
    wblob = wpath.read_bytes()
    try:
        tensors = load(wblob)
    except (SafetensorError, ValueError, RuntimeError) as exc:
        raise _unreadable(w, wblob, "a safetensors file", exc) from exc
    if hashlib.sha256(wblob).hexdigest() != r.get(wspec, "sha256", "weights."):
        raise w.fail(f"SHA-256 differs from the one {path.name} records: corrupt or replaced")
    expected = expected_tensor_shapes(tuple(arch), n_obs, n_act)
    if set(tensors) != set(expected):
        raise w.fail(f"holds tensors {sorted(tensors)}, the architecture in {path.name} needs "
                     f"{sorted(expected)}")
    for name, shape in expected.items():
        t = tensors[name]
        if t.dtype != th.float32 or tuple(t.shape) != shape or not bool(th.isfinite(t).all()):
            raise w.fail(f"tensor {name} must be finite float32 of shape {shape}, got "
                         f"{t.dtype} {tuple(t.shape)}")
    return PolicyArtefact(
        env_id=trained_on,
        env_kwargs=env_kwargs,
        config_hash=r.text(data, "config_hash"),
        num_timesteps=r.integer(data, "num_timesteps", 0),
        net_arch=tuple(arch),
        activation=activation,
        obs_mean=mean,
        obs_var=var,
        obs_epsilon=r.real(norm, "epsilon", "obs_normalization."),
        obs_clip=r.real(norm, "clip_obs", "obs_normalization."),
        action_low=bounds["clip_low"].astype(np.float32),
        action_high=bounds["clip_high"].astype(np.float32),
        env_action_low=bounds["env_low"],
        env_action_high=bounds["env_high"],
        weights=tensors,
    )
