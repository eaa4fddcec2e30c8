"""Evaluation suites: named sets of scenarios, each a ramp, a task and its seeded episodes.

A :class:`Scenario` is one environment setting (slope, friction, named domain randomisation,
disturbances the controllers are not told about, extra env keyword arguments) with its episode
count and first seed; episode ``i`` of every controller resets with ``seed + i``, so all
controllers meet the same episodes. A :class:`Suite` is a tuple of scenarios. :data:`SUITES`
holds the built-in ones (``headline``, ``robust``, ``comparison``, ``comparison3d``,
``robust3d``, ``sweep``, ``turned``); :func:`load_suite` takes one of
their names or a YAML file::

    name: steep-and-slippery
    description: the headline ramp and a slipperier one
    defaults: {episodes: 10, seed: 100}     # optional, under every scenario's own keys
    scenarios:
      - {name: headline, slope_deg: 30, mu: 0.35}
      - {name: slippery, slope_deg: 30, mu: 0.35, ground_mu: 0.28}
      - {name: robust, task: robust, episodes: 50}

Every key is checked with its field's rule under its place in the file
(``scenarios[1].ground_mu``), so a typo or a bad value is one line naming it.
"""

from __future__ import annotations

import dataclasses
import inspect
import re
from collections.abc import Mapping
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, ClassVar

import gymnasium as gym
import yaml

from wair_gym.core.quantities import (
    env_kwargs_rule,
    episodes_rule,
    mu_rule,
    seed_rule,
    slope_deg_rule,
)
from wair_gym.core.validation import (
    Rule,
    choice_rule,
    optional_rule,
    real_rule,
)
from wair_gym.envs.randomization import TASKS, DomainRandomization

_NAME = re.compile(r"^[A-Za-z0-9][A-Za-z0-9._-]*$")


def _scenario_name(name: str, value: Any) -> str:
    # The name becomes a folder of the results, so it is kept to characters every file system takes.
    if not isinstance(value, str) or not _NAME.match(value):
        raise ValueError(
            f"{name} must be a name of letters, digits, '.', '_' or '-' (a folder of the "
            f"results), got {value!r}"
        )
    return value


@dataclass(frozen=True)
class Scenario:
    """One environment setting and its seeded episodes."""

    name: str = "custom"
    """Scenario name: its folder and its rows in the tables of a multi-scenario suite."""
    task: str = "nominal"
    """Named domain randomisation (wair_gym.envs.randomization.TASKS): nominal, robust (friction, slope, mass, thrust gain, EDF lag, pushes and sensor noise drawn per episode from its seed, the same for every controller) or robust3d (robust on a ramp turned 0-30 deg; 3-D ids)."""
    slope_deg: float = 30.0
    """Incline angle, degrees (the task may draw it per episode instead)."""
    mu: float = 0.35
    """Ground friction coefficient the controllers plan with (and the ground's, unless ground_mu or the task say otherwise)."""
    ground_mu: float | None = None
    """Actual ground friction, unknown to the controllers (robustness test); none: mu."""
    body_mass_scale: float = 1.0
    """Torso mass multiplier the controllers do not know about (robustness test)."""
    push_force_N: float = 0.0
    """Magnitude of random horizontal pushes, N (0: none); a push starts with probability 0.02 per control step and lasts 0.1 s."""
    episodes: int = 5
    """Episodes per controller; episode i resets with seed + i."""
    seed: int = 0
    """First seed (a non-negative integer)."""
    env_kwargs: dict[str, Any] = field(default_factory=dict)
    """Extra environment keyword arguments (a domain_randomization mapping replaces the task's)."""

    RULES: ClassVar[dict[str, Rule]] = {
        "name": _scenario_name,
        "task": choice_rule(tuple(TASKS)),
        "slope_deg": slope_deg_rule,
        "mu": mu_rule,
        "ground_mu": optional_rule(mu_rule),
        "body_mass_scale": real_rule(0.1, 10.0),
        "push_force_N": real_rule(0.0, 1000.0),
        "episodes": episodes_rule,
        "seed": seed_rule,
        "env_kwargs": env_kwargs_rule,
    }
    """The rule of every field; callers that know a better name for a value (a flag, a key of
    a file) check it under that name first."""

    def __post_init__(self) -> None:
        for f in dataclasses.fields(self):
            object.__setattr__(self, f.name, self.RULES[f.name](f.name, getattr(self, f.name)))
        for key in ("slope_deg", "mu"):
            if key in self.env_kwargs:
                raise ValueError(f"env_kwargs may not set {key!r}: it is a field of the scenario")

    @classmethod
    def from_mapping(cls, data: Any, where: str) -> Scenario:
        """A scenario from a mapping of its fields; errors name ``where.key``."""
        if not isinstance(data, Mapping):
            raise ValueError(f"{where} must be a mapping of scenario keys, got {data!r}")
        names = [f.name for f in dataclasses.fields(cls)]
        unknown = sorted(set(map(str, data)) - set(names))
        if unknown:
            raise ValueError(f"{where} has unknown key {unknown[0]!r}; allowed: {', '.join(names)}")
        values = {k: cls.RULES[k](f"{where}.{k}", v) for k, v in data.items()}
        return cls(**values)

    def env_kwargs_resolved(self) -> dict[str, Any]:
        """Keyword arguments of ``gym.make``: the ramp, then the task's randomisation with the
        named disturbances in place of its ranges for them."""
        kw: dict[str, Any] = {"slope_deg": self.slope_deg, "mu": self.mu, **self.env_kwargs}
        given = kw.pop("domain_randomization", None)
        dr: dict[str, Any] = (
            TASKS[self.task].as_dict() if given is None
            else DomainRandomization.from_mapping(given).as_dict()
        )
        if self.ground_mu is not None:
            dr["friction_mu"] = (self.ground_mu, self.ground_mu)
        if self.body_mass_scale != 1.0:
            dr["body_mass_scale"] = (self.body_mass_scale, self.body_mass_scale)
        if self.push_force_N > 0.0:
            dr.update(push_force_N=(self.push_force_N, self.push_force_N), push_probability=0.02)
        if dr != DomainRandomization().as_dict():
            kw["domain_randomization"] = dr
        return kw

    def check_env(self, env_id: str, where: str) -> None:
        """Refuse env keyword arguments the environment does not take, and a bad
        domain_randomization, before any episode runs."""
        entry = gym.spec(env_id).entry_point
        cls = gym.envs.registration.load_env_creator(entry) if isinstance(entry, str) else entry
        config = getattr(cls, "CONFIG", None)  # an env built from a typed config names its fields
        if config is not None and dataclasses.is_dataclass(config):
            names = [f.name for f in dataclasses.fields(config)]
            takes_any = False
        else:
            params = inspect.signature(cls).parameters
            names = [p for p in params if p != "self"]
            takes_any = any(p.kind is inspect.Parameter.VAR_KEYWORD for p in params.values())
        for key in self.env_kwargs:
            if not takes_any and key not in names:
                raise ValueError(
                    f"{where}.env_kwargs has unknown key {key!r}; {env_id} takes "
                    f"{', '.join(names)}"
                )
        try:
            self.env_kwargs_resolved()
        except ValueError as exc:
            raise ValueError(f"{where}.env_kwargs: {exc}") from exc

    def describe(self) -> str:
        """What a caption says of the scenario: the ramp, the task and every disturbance."""
        dr = self.env_kwargs_resolved().get("domain_randomization") or {}
        slope = dr.get("slope_deg")
        parts = [f"{slope[0]:g}-{slope[1]:g} deg drawn per episode" if slope
                 else f"{self.slope_deg:g} deg", f"mu {self.mu:g}", f"{self.task} task"]
        friction = dr.get("friction_mu")
        if friction:
            parts[1] += " planned"
        if self.ground_mu is not None:
            parts.append(f"ground mu {self.ground_mu:g}")
        elif friction:
            parts.append(f"ground mu {friction[0]:g}-{friction[1]:g} drawn per episode")
        yaw = dr.get("ramp_yaw_deg")
        if yaw:
            parts.append(f"ramp turned {yaw[0]:g}-{yaw[1]:g} deg drawn per episode")
        if self.body_mass_scale != 1.0:
            parts.append(f"torso mass x{self.body_mass_scale:g}")
        if self.push_force_N > 0.0:
            parts.append(f"pushes {self.push_force_N:g} N")
        parts += [f"{k}={v}" for k, v in sorted(self.env_kwargs.items())]
        return ", ".join(parts)

    def seeds(self) -> str:
        return f"seeds {self.seed}-{self.seed + self.episodes - 1}"


@dataclass(frozen=True)
class Suite:
    """Scenarios evaluated together, each with its own seeded episodes."""

    name: str
    """Suite name (a built-in one or the YAML file's name key)."""
    scenarios: tuple[Scenario, ...]
    """The scenarios, in the order of the tables."""
    description: str = ""
    """One line on what the suite measures."""

    def __post_init__(self) -> None:
        _scenario_name("suite name", self.name)
        if not self.scenarios:
            raise ValueError(f"suite {self.name!r} has no scenarios")
        seen: set[str] = set()
        for s in self.scenarios:
            if s.name in seen:
                raise ValueError(f"suite {self.name!r} names scenario {s.name!r} twice")
            seen.add(s.name)

    def with_overrides(self, **values: Any) -> Suite:
        """The suite with ``values`` (e.g. episodes, seed) set in every scenario."""
        if not values:
            return self
        return dataclasses.replace(
            self, scenarios=tuple(dataclasses.replace(s, **values) for s in self.scenarios)
        )


def _sweep() -> Suite:
    slopes_deg = (0.0, 10.0, 20.0, 30.0, 35.0)
    mus = (0.25, 0.35, 0.5)
    return Suite(
        name="sweep",
        description="a grid of slopes 0-35 deg and ground friction 0.25-0.5, no randomisation",
        scenarios=tuple(
            Scenario(name=f"slope{s:g}_mu{m:g}", slope_deg=s, mu=m, episodes=5)
            for s in slopes_deg for m in mus
        ),
    )


SUITES: dict[str, Suite] = {
    "headline": Suite(
        name="headline",
        description="the paper's scenario: 30 deg, mu 0.35, no randomisation",
        scenarios=(Scenario(name="headline", slope_deg=30.0, mu=0.35, episodes=10),),
    ),
    "robust": Suite(
        name="robust",
        description="the robust task: friction, slope, mass, thrust gain, EDF lag, pushes and "
        "sensor noise drawn per seeded episode",
        scenarios=(Scenario(name="robust", task="robust", slope_deg=30.0, mu=0.35, episodes=50),),
    ),
    "comparison": Suite(
        name="comparison",
        description="what learning adds: the robust task's episodes, the paper's headline, and "
        "a mix of disturbances inside the robust task's ranges that no training draws as such "
        "(25 deg, ground mu 0.30 unknown to the controllers, torso 10 % heavier, 20 N pushes)",
        scenarios=(
            Scenario(name="robust", task="robust", slope_deg=30.0, mu=0.35, episodes=50),
            Scenario(name="headline", slope_deg=30.0, mu=0.35, episodes=10),
            Scenario(name="unseen", slope_deg=25.0, mu=0.35, ground_mu=0.30,
                     body_mass_scale=1.10, push_force_N=20.0, episodes=10),
        ),
    ),
    "comparison3d": Suite(
        name="comparison3d",
        description="what learning adds in 3-D (--env WairHusky3D-v3): the 3-D robust task's "
        "episodes (the robust task on ramps turned 0-30 deg), the paper's headline, and the "
        "headline ramp turned 0-30 deg per episode with nothing else drawn",
        scenarios=(
            Scenario(name="robust", task="robust3d", slope_deg=30.0, mu=0.35, episodes=50),
            Scenario(name="headline", slope_deg=30.0, mu=0.35, episodes=20),
            Scenario(name="turned", slope_deg=30.0, mu=0.35, episodes=20,
                     env_kwargs={"domain_randomization": {"ramp_yaw_deg": (0.0, 30.0)}}),
        ),
    ),
    "robust3d": Suite(
        name="robust3d",
        description="the 3-D robust task (--env WairHusky3D-v3): the robust task's draws on a "
        "ramp turned 0-30 deg from the walk",
        scenarios=(Scenario(name="robust", task="robust3d", slope_deg=30.0, mu=0.35,
                            episodes=50),),
    ),
    "sweep": _sweep(),
    "turned": Suite(
        name="turned",
        description="the headline ramp turned 15, 20 and 30 deg from the walk (3-D ids only: "
        "--env WairHusky3D-v0)",
        scenarios=tuple(
            Scenario(name=f"turned{y:g}", slope_deg=30.0, mu=0.35, episodes=5,
                     env_kwargs={"ramp_yaw_deg": y})
            for y in (15.0, 20.0, 30.0)
        ),
    ),
}
"""The built-in suites (``wair-eval --suite NAME``)."""

_SUITE_KEYS = ("name", "description", "defaults", "scenarios")


def suite_from_mapping(data: Any, where: str) -> Suite:
    """A suite from the mapping of a YAML file (keys :data:`_SUITE_KEYS`); errors name ``where``
    and the key."""
    if not isinstance(data, Mapping):
        raise ValueError(f"{where} must hold a mapping with keys {', '.join(_SUITE_KEYS)}")
    unknown = sorted(set(map(str, data)) - set(_SUITE_KEYS))
    if unknown:
        raise ValueError(f"{where} has unknown key {unknown[0]!r}; allowed: {', '.join(_SUITE_KEYS)}")
    name = data.get("name", "suite")
    description = data.get("description", "")
    if not isinstance(description, str):
        raise ValueError(f"{where}: description must be a string, got {description!r}")
    defaults = data.get("defaults", {}) or {}
    if not isinstance(defaults, Mapping):
        raise ValueError(f"{where}: defaults must be a mapping of scenario keys, got {defaults!r}")
    if "name" in defaults:
        raise ValueError(f"{where}: defaults may not set name (each scenario has its own)")
    Scenario.from_mapping(defaults, f"{where}: defaults")
    scenarios = data.get("scenarios")
    if not isinstance(scenarios, list) or not scenarios:
        raise ValueError(f"{where}: scenarios must be a non-empty list, got {scenarios!r}")
    built = []
    for i, s in enumerate(scenarios):
        at = f"{where}: scenarios[{i}]"
        if not isinstance(s, Mapping):
            raise ValueError(f"{at} must be a mapping of scenario keys, got {s!r}")
        merged = {**defaults, "name": f"scenario{i}", **s}
        built.append(Scenario.from_mapping(merged, at))
    try:
        return Suite(name=_scenario_name(f"{where}: name", name), description=description,
                     scenarios=tuple(built))
    except ValueError as exc:
        raise ValueError(f"{where}: {exc}") from exc


def load_suite(name_or_path: str) -> Suite:
    """A built-in suite by name, or the suite of a YAML file."""
    if name_or_path in SUITES:
        return SUITES[name_or_path]
    path = Path(name_or_path)
    if path.suffix.lower() not in (".yaml", ".yml"):
        raise ValueError(
            f"--suite must be one of {', '.join(SUITES)} or a .yaml file; got {name_or_path!r}"
        )
    if not path.is_file():
        raise ValueError(f"--suite file {name_or_path!r} does not exist")
    try:
        data = yaml.safe_load(path.read_text())
    except (OSError, UnicodeDecodeError, yaml.YAMLError) as exc:
        first = str(exc).splitlines()[0] if str(exc) else type(exc).__name__
        raise ValueError(f"--suite file {name_or_path!r} is not readable YAML: {first}") from exc
    return suite_from_mapping(data, f"--suite file {name_or_path!r}")
