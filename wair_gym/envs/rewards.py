"""Reward terms of the WairHusky environments, for a batch of robots at once.

Each term is a small named function of one control step's
:class:`~wair_gym.envs.step_kernels.StepQuantities` (arrays with a leading robot axis, written by
the compiled step and named by its declared state), robot ``i``'s :class:`RewardParams` record
and ``i``, returning that robot's non-negative magnitude; the sign and size live in
:class:`RewardWeights` (progress is rewarded, everything else costs). The environment reports
``weight * term`` for every term in ``info["reward_terms"]`` and the reward is exactly their
sum: there is no other transform, no clipping and no hidden scaling by the step.

Adding a term is two edits here: its function, declared with :func:`reward_term` (its weight
and the reward version that introduced it), and one line in :func:`weighted_terms_kernel`, the
listing the names of ``REWARD_TERMS`` are read from (a term declared but not listed, or listed
but not declared, is an error at import). :class:`RewardWeights` is made from the declarations.
A term is part of the versions from its own on (``reward_version``); the environment computes
every term and reports, and sums, those its weights hold (a weight of None: not part of this
reward). The terms are compiled apart from the step (``KERNEL_GROUP``): editing them, a declared
weight included, recompiles only them; weights given at run time compile nothing.
"""

from __future__ import annotations

import ast
import dataclasses
import inspect
import math
import textwrap
from collections.abc import Callable, Mapping
from typing import Any, NamedTuple

import numpy as np

from wair_gym._compiled.jit import kernel
from wair_gym.core.validation import check_choice, check_finite
from wair_gym.envs.reward_config import (
    REWARD_PARAMS,
    REWARD_VERSION_CHANGES,
    REWARD_VERSION_NAMES,
    RewardParams,
)
from wair_gym.envs.step_kernels import StepQuantities

KERNEL_GROUP = "rewards"


class RewardTermCfg(NamedTuple):
    """A term's declaration (:func:`reward_term`)."""

    weight: float
    """Its weight from the version that introduced it on (a version may change it)."""
    since: str
    """The reward version that introduced it."""
    doc: str
    """What it measures (its function's docstring)."""


TERM_CFGS: dict[str, RewardTermCfg] = {}
"""Every declared term, by name."""


def reward_term(weight: float, since: str = "v0") -> Callable[[Callable[..., float]], Any]:
    """Declare a reward term: ``fn(q, p, i)`` of the step's quantities, the robot's
    :class:`RewardParams` record and its row, compiled; ``weight`` is its weight from reward
    version ``since`` on."""
    check_finite("weight", weight)
    check_choice("since", since, REWARD_VERSION_NAMES)

    def declare(fn: Callable[..., float]) -> Any:
        TERM_CFGS[fn.__name__] = RewardTermCfg(float(weight), since, inspect.getdoc(fn) or "")
        return kernel(fn)

    return declare

__all__ = [
    "REWARD_PARAMS",
    "REWARD_TERMS",
    "REWARD_VERSIONS",
    "RewardParams",
    "RewardTermCfg",
    "RewardWeights",
    "StepQuantities",
    "params_records",
    "reward_term",
    "version_weights",
    "weighted_terms",
    "weights_vector",
]


@kernel
def stance_slip_m(q: StepQuantities, i: int) -> float:
    """Metres slid by robot ``i``'s stance feet in the step: stance contact-point speeds x dt."""
    total = 0.0
    for leg in range(q.stance.shape[1]):
        if q.stance[i, leg]:
            total += q.slip_speed_mps[i, leg]
    return total * q.dt_s[i]


@reward_term(weight=10.0)
def progress(q: StepQuantities, p: np.void, i: int) -> float:
    """Distance gained along the path in the step, in metres (negative when sliding back): the
    one term that is not a non-negative magnitude."""
    return q.distance_after_m[i] - q.distance_before_m[i]


@reward_term(weight=-0.5)
def posture(q: StepQuantities, p: np.void, i: int) -> float:
    """(pitch error^2 + roll^2) * dt, with pitch measured against the slope-parallel reference."""
    pe, roll = q.pitch_error_rad[i], q.roll_rad[i]
    return (pe * pe + roll * roll) * q.dt_s[i]


@reward_term(weight=-2.0)
def friction_cone(q: StepQuantities, p: np.void, i: int) -> float:
    """Sum over stance feet of max(0, mu_eff / mu - margin)^2 / (1 - margin)^2, times dt: zero
    while every stance foot uses less than ``cone_margin`` of its cone, 1 per foot-second at the
    cone's edge."""
    total = 0.0
    for leg in range(q.stance.shape[1]):
        if q.stance[i, leg]:
            excess = (q.mu_eff[i, leg] / q.mu[i] - p.cone_margin) / (1.0 - p.cone_margin)
            if excess > 0.0 or math.isnan(excess):
                total += excess * excess
    return total * q.dt_s[i]


@reward_term(weight=-5.0)
def foot_slip(q: StepQuantities, p: np.void, i: int) -> float:
    """Metres slid by stance feet in the step."""
    return stance_slip_m(q, i)


@reward_term(weight=-1.0)
def normal_force(q: StepQuantities, p: np.void, i: int) -> float:
    """Sum over planned stance feet of max(0, f_min - f_n) / f_min, times dt: fires when a foot
    that should carry load is (nearly) unloaded, the paper's loss-of-contact failure (0 when
    f_min is 0)."""
    if p.f_min_N <= 0.0:
        return 0.0
    total = 0.0
    for leg in range(q.stance_plan.shape[1]):
        if q.stance_plan[i, leg]:
            total += max(p.f_min_N - q.normal_force_N[i, leg], 0.0) / p.f_min_N
    return total * q.dt_s[i]


@reward_term(weight=-0.2)
def thrust_effort(q: StepQuantities, p: np.void, i: int) -> float:
    """The paper's J = 1/2 w1 |f_t|^2 + 1/2 w2 |m_t|^2 on the normalised applied wrench, times dt."""
    ff, mm = 0.0, 0.0
    for k in range(3):
        f = q.thrust_wrench[i, k] / p.thrust_force_scale_N
        m = q.thrust_wrench[i, 3 + k] / p.thrust_moment_scale_Nm
        ff += f * f
        mm += m * m
    return (0.5 * p.w1 * ff + 0.5 * p.w2 * mm) * q.dt_s[i]


@reward_term(weight=-10.0)
def fall(q: StepQuantities, p: np.void, i: int) -> float:
    """1 on the step the robot falls, else 0."""
    return 1.0 if q.fell[i] else 0.0


@reward_term(weight=-5.0, since="v2")
def lateral_slip(q: StepQuantities, p: np.void, i: int) -> float:
    """Metres the body's COM drifted sideways (across the walking direction +x) in the step:
    |v_y| * dt."""
    return abs(q.lateral_speed_mps[i]) * q.dt_s[i]


@reward_term(weight=-0.5, since="v2")
def yaw_rate(q: StepQuantities, p: np.void, i: int) -> float:
    """The body's yaw rate squared, times dt: turning away from the walking direction."""
    w = q.yaw_rate_radps[i]
    return w * w * q.dt_s[i]


@reward_term(weight=-1.0, since="v3")
def roll(q: StepQuantities, p: np.void, i: int) -> float:
    """Body roll squared, times dt, on top of ``posture``'s: on a ramp turned from the walk the
    cross-slope rolls the body, and a rolled body loads its downhill feet past their cones."""
    r = q.roll_rad[i]
    return r * r * q.dt_s[i]


@reward_term(weight=-2.0, since="v3")
def edf_limit(q: StepQuantities, p: np.void, i: int) -> float:
    """Sum over EDFs of max(0, command fraction - edf_margin)^2 / (1 - edf_margin)^2, times dt:
    zero while every fan is commanded under ``edf_margin`` of its limit, 1 per fan-second at the
    limit. A wrench the fans cannot give is allocated short of what was asked (the least-norm
    allocation clips each fan), so a policy is told before it asks for it."""
    total = 0.0
    for e in range(q.edf_command_fraction.shape[1]):
        excess = (q.edf_command_fraction[i, e] - p.edf_margin) / (1.0 - p.edf_margin)
        if excess > 0.0:
            total += excess * excess
    return total * q.dt_s[i]


@kernel
def weighted_terms_kernel(
    q: StepQuantities,
    params: np.ndarray,
    weights: np.ndarray,
    terms: np.ndarray,
    slip_m: np.ndarray,
) -> None:
    """For every robot i: ``terms[i, k]`` = weight k x term k (the listing of the terms, one
    line each, in the order they are reported), and the stance slip of its step."""
    for i in range(terms.shape[0]):
        p, w = params[i], weights[i]
        terms[i, 0] = w[0] * progress(q, p, i)
        terms[i, 1] = w[1] * posture(q, p, i)
        terms[i, 2] = w[2] * friction_cone(q, p, i)
        terms[i, 3] = w[3] * foot_slip(q, p, i)
        terms[i, 4] = w[4] * normal_force(q, p, i)
        terms[i, 5] = w[5] * thrust_effort(q, p, i)
        terms[i, 6] = w[6] * fall(q, p, i)
        terms[i, 7] = w[7] * lateral_slip(q, p, i)
        terms[i, 8] = w[8] * yaw_rate(q, p, i)
        terms[i, 9] = w[9] * roll(q, p, i)
        terms[i, 10] = w[10] * edf_limit(q, p, i)
        slip_m[i] = stance_slip_m(q, i)


@kernel
def weighted_terms_of_rows(
    quantities: tuple,
    status: np.ndarray,
    fell_bit: int,
    params: np.ndarray,
    weights: np.ndarray,
    terms: np.ndarray,
    slip_m: np.ndarray,
) -> None:
    """:func:`weighted_terms_kernel` for the step's rows: ``quantities`` is the plain tuple of a
    :class:`StepQuantities` (``tuple(q)``, in its field order) whose ``fell`` is filled here
    from the step's status codes (``status & fell_bit``). numba checks a plain tuple's
    arguments in compiled code and a named tuple's in Python, which costs more per call, and
    the single env pays it every step."""
    q = StepQuantities(*quantities)
    for i in range(status.shape[0]):
        q.fell[i] = (status[i] & fell_bit) != 0
    weighted_terms_kernel(q, params, weights, terms, slip_m)


def _listed_terms(listing: object) -> tuple[str, ...]:
    """The term names of ``listing``'s lines ``terms[i, k] = w[k] * name(...)``, in order (k
    must count up from 0 and be the same on both sides)."""
    tree = ast.parse(textwrap.dedent(inspect.getsource(listing.py_func)))  # type: ignore[attr-defined]
    names: list[str] = []
    for node in ast.walk(tree):
        if not (isinstance(node, ast.Assign) and isinstance(node.value, ast.BinOp)):
            continue
        target, value = node.targets[0], node.value
        if not (isinstance(target, ast.Subscript) and isinstance(value.right, ast.Call)):
            continue
        column = target.slice.elts[1].value  # type: ignore[attr-defined]
        weight = value.left.slice.value  # type: ignore[attr-defined]
        if column != len(names) or weight != column:
            raise RuntimeError(f"weighted_terms_kernel line {node.lineno}: term {column} out of order")
        names.append(value.right.func.id)  # type: ignore[attr-defined]
    return tuple(names)


REWARD_TERMS: tuple[str, ...] = _listed_terms(weighted_terms_kernel)
"""Every term name, in the order they are reported (read from :func:`weighted_terms_kernel`)."""

REWARD_FUNCTIONS = {name: globals()[name] for name in REWARD_TERMS}
"""Every term's function, by name."""

if set(REWARD_TERMS) != set(TERM_CFGS):
    raise RuntimeError(
        f"every term listed in weighted_terms_kernel ({', '.join(REWARD_TERMS)}) must be declared "
        f"with reward_term, and only those ({', '.join(TERM_CFGS)})"
    )


def version_weights(version: str) -> dict[str, float | None]:
    """Every term's weight in reward ``version`` (None: a term introduced after it)."""
    check_choice("reward_version", version, REWARD_VERSION_NAMES)
    upto = REWARD_VERSION_NAMES[: REWARD_VERSION_NAMES.index(version) + 1]
    weights: dict[str, float | None] = {
        name: cfg.weight if cfg.since in upto else None for name, cfg in TERM_CFGS.items()
    }
    for v in upto:
        weights.update(REWARD_VERSION_CHANGES[v])
    return {name: weights[name] for name in REWARD_TERMS}


def _check_weights(self: Any) -> None:
    for f in dataclasses.fields(self):
        value = getattr(self, f.name)
        if value is not None:
            check_finite(f"reward weight {f.name}", value)


def _as_dict(self: Any) -> dict[str, float | None]:
    return dataclasses.asdict(self)


def _weighted(self: Any) -> tuple[str, ...]:
    """The terms of this reward (those with a weight), in REWARD_TERMS order."""
    return tuple(name for name in REWARD_TERMS if getattr(self, name) is not None)


def _from_mapping(
    cls: type, weights: Mapping[str, float | None] | Any | None, version: str = "v0"
) -> Any:
    """The weights of reward ``version`` with the entries of a partial mapping replaced (an
    instance is taken as it is); an unknown term name is a ValueError (no silent typo)."""
    base = version_weights(version)
    if isinstance(weights, cls):
        return weights
    given = dict(weights or {})
    unknown = sorted(set(given) - set(REWARD_TERMS))
    if unknown:
        raise ValueError(
            f"reward_weights has unknown terms {unknown}; allowed: {', '.join(REWARD_TERMS)}"
        )
    return cls(**{**base, **given})


RewardWeights = dataclasses.make_dataclass(
    "RewardWeights",
    [(name, float | None, dataclasses.field(default=version_weights("v0")[name]))
     for name in REWARD_TERMS],
    frozen=True,
    namespace={
        "__post_init__": _check_weights,
        "as_dict": _as_dict,
        "weighted": property(_weighted),
        "from_mapping": classmethod(_from_mapping),
        "__doc__": "Weight of every reward term (reward = sum of weight * term over the terms "
                   "with a weight; None: the term is not part of this reward). Made from the "
                   "terms' declarations; the defaults are reward version v0's.",
    },
)
RewardWeights.__module__ = __name__  # so that its instances pickle (worker processes)


REWARD_VERSIONS: dict[str, Any] = {v: RewardWeights.from_mapping(None, v) for v in REWARD_VERSION_NAMES}
"""The weights of every reward version (``WairHusky-v0`` / ``-v1`` and their variants; see
:data:`~wair_gym.envs.reward_config.REWARD_VERSION_CHANGES`)."""


def weights_vector(weights: Any) -> np.ndarray:
    """The weights in REWARD_TERMS order (a robot's row of the batch's weights; a term that is
    not part of the reward weighs 0 there)."""
    return np.array(
        [0.0 if (w := getattr(weights, name)) is None else w for name in REWARD_TERMS], dtype=float
    )


def params_records(params: list[RewardParams]) -> np.ndarray:
    """(n,) :data:`REWARD_PARAMS` records of ``params``."""
    return np.array([p.as_record() for p in params], dtype=REWARD_PARAMS)


def weighted_terms(
    q: StepQuantities, params: np.ndarray, weights: np.ndarray
) -> tuple[np.ndarray, np.ndarray]:
    """((n, n_terms) weight x term, (n,) stance slip) of every robot; ``params`` (n,)
    :data:`REWARD_PARAMS` records, ``weights`` (n, n_terms) rows of :func:`weights_vector`."""
    n = params.shape[0]
    terms, slip = np.empty((n, len(REWARD_TERMS))), np.empty(n)
    weighted_terms_kernel(q, params, weights, terms, slip)
    return terms, slip
