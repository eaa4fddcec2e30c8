"""Every argument of a WairHusky environment, typed and checked once.

:class:`WairHuskyConfig` is what :class:`~wair_gym.envs.wair_husky.WairHuskyEnv` is built from:
``WairHuskyEnv(config)``, or keyword arguments as ``gymnasium.make`` passes them (the registered
ids keep theirs, :mod:`wair_gym.envs.registration`). A bad value is one ``ValueError`` naming it
and what is allowed, raised before anything is built; an unknown argument likewise.
"""

from __future__ import annotations

import dataclasses
from dataclasses import dataclass
from typing import Any

from wair_gym.core.params import HuskyParams
from wair_gym.core.terrain import RampConfig, check_ramp_yaw
from wair_gym.core.validation import check_choice, check_range
from wair_gym.envs.randomization import DomainRandomization
from wair_gym.envs.reward_config import RewardParams
from wair_gym.gait.schedule import TrotConfig
from wair_gym.model.names import BODY_MODES

ACTION_MODES: tuple[str, ...] = ("wrench", "edf")
LEG_MODES: tuple[str, ...] = ("trot", "trot_residual")
RENDER_MODES: tuple[str, ...] = ("rgb_array", "human")


@dataclass(frozen=True)
class WairHuskyConfig:
    """The arguments of a WairHusky environment (the environment's manual, "Arguments", says
    what each one does)."""

    slope_deg: float = 30.0
    """Incline of the ramp (the paper's headline: 30)."""
    mu: float = 0.35
    """Ground friction coefficient (the paper's headline: 0.35)."""
    slope_start_m: float = 1.0
    """World x of the foot of the incline."""
    slope_length_m: float = 3.0
    """Length of the incline along its surface."""
    ramp_yaw_deg: float = 0.0
    """The ramp turned about the vertical (3-D body only), in [-45, 45]."""
    body_mode: str = "sagittal"
    """``sagittal`` or ``3d``."""
    action_mode: str = "wrench"
    """``wrench`` (the COM thrust wrench) or ``edf`` (a thrust vector per EDF)."""
    leg_mode: str = "trot"
    """``trot`` or ``trot_residual`` (the policy also offsets the trot's joint targets)."""
    control_period_s: float = 0.02
    """Control period, in [0.001, 1]."""
    frame_skip: int | None = None
    """Physics steps per control step (None: from the control period)."""
    reward_version: str = "v0"
    """The reward's version (the -v1 ids pass ``v1``)."""
    reward_weights: Any = None
    """A mapping of term -> weight replacing the version's, or a ``RewardWeights``."""
    reward_params: RewardParams | None = None
    """Constants of the reward terms (None: the defaults)."""
    success_distance_m: float = 1.5
    """Distance along the slope that ends an episode as a success, > 0 and at most the slope."""
    domain_randomization: Any = None
    """A task name (``nominal``, ``robust``), a mapping or a ``DomainRandomization``."""
    params: HuskyParams | None = None
    """The robot's parameters (None: Husky Carbon's)."""
    trot: TrotConfig | None = None
    """The gait (None: the defaults)."""
    centre_footholds_on_com: bool | None = None
    """Footholds moved under the ground force's line of action (None: on for the 3-D body)."""
    thrust_to_weight: float | None = None
    """Overrides the parameters' thrust-to-weight ratio."""
    residual_limit_rad: float = 0.2
    """Scale of the leg residual actions, in [0, 1]."""
    reset_noise_scale: float = 0.01
    """Uniform joint noise at reset, in [0, 0.5] rad."""
    min_body_height_m: float = 0.15
    """Torso height above the ground below which the robot has fallen, in [0, 1]."""
    max_tilt_deg: float = 60.0
    """Roll or pitch error beyond which the robot has fallen, in (0, 180]."""
    render_mode: str | None = None
    """None, ``rgb_array`` or ``human``."""
    width: int = 480
    """Rendered image width, pixels."""
    height: int = 360
    """Rendered image height, pixels."""

    def __post_init__(self) -> None:
        check_choice("body_mode", self.body_mode, BODY_MODES)
        check_choice("action_mode", self.action_mode, ACTION_MODES)
        check_choice("leg_mode", self.leg_mode, LEG_MODES)
        if self.render_mode is not None:
            check_choice("render_mode", self.render_mode, RENDER_MODES)
        check_range("control_period_s", self.control_period_s, 0.001, 1.0)
        if self.frame_skip is not None and (
            not isinstance(self.frame_skip, int) or self.frame_skip < 1
        ):
            raise ValueError(
                f"frame_skip must be a positive integer or None, got {self.frame_skip!r}"
            )
        check_range("success_distance_m", self.success_distance_m, 0.0, None, low_inclusive=False)
        check_range("residual_limit_rad", self.residual_limit_rad, 0.0, 1.0)
        check_range("reset_noise_scale", self.reset_noise_scale, 0.0, 0.5)
        check_range("min_body_height_m", self.min_body_height_m, 0.0, 1.0)
        check_range("max_tilt_deg", self.max_tilt_deg, 0.0, 180.0, low_inclusive=False)
        check_ramp_yaw("ramp_yaw_deg", self.ramp_yaw_deg, self.body_mode)
        if self.centre_footholds_on_com is not None and not isinstance(
            self.centre_footholds_on_com, bool
        ):
            raise ValueError(
                "centre_footholds_on_com must be True, False or None, got "
                f"{self.centre_footholds_on_com!r}"
            )
        self.ramp()  # the ramp's own rules (slope, friction, length)
        if self.success_distance_m > self.slope_length_m:
            raise ValueError(
                f"success_distance_m must be at most slope_length_m={self.slope_length_m:g}, "
                f"got {self.success_distance_m!r}"
            )
        dr = DomainRandomization.from_mapping(self.domain_randomization)
        if dr.ramp_yaw_deg is not None and self.body_mode != "3d":
            raise ValueError(
                f"domain_randomization.ramp_yaw_deg {dr.ramp_yaw_deg!r} needs body_mode '3d', got "
                f"{self.body_mode!r} (the sagittal robot cannot move across the slope)"
            )

    def ramp(self) -> RampConfig:
        """The nominal ramp (the scene's, before any reset option or randomisation)."""
        return RampConfig(
            slope_deg=self.slope_deg, mu=self.mu, slope_start_m=self.slope_start_m,
            slope_length_m=self.slope_length_m,
        )

    def as_kwargs(self) -> dict[str, Any]:
        """Every argument by name, as given (no nested config is converted)."""
        return {f.name: getattr(self, f.name) for f in dataclasses.fields(self)}

    @classmethod
    def from_kwargs(
        cls, config: WairHuskyConfig | None = None, kwargs: dict[str, Any] | None = None
    ) -> WairHuskyConfig:
        """``config`` (None: the defaults) with ``kwargs`` replaced; an unknown name is a
        ValueError listing the allowed ones."""
        if config is not None and not isinstance(config, cls):
            raise ValueError(f"config must be a WairHuskyConfig, got {type(config).__name__}")
        given = dict(kwargs or {})
        names = [f.name for f in dataclasses.fields(cls)]
        unknown = sorted(set(given) - set(names))
        if unknown:
            raise ValueError(
                f"unknown WairHusky argument(s) {unknown}; allowed: {', '.join(names)}"
            )
        base = config if config is not None else cls()
        return dataclasses.replace(base, **given) if given else base
