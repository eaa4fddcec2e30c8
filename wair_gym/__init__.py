"""wair-gym: thruster-assisted incline walking for the Husky Carbon quadruped."""

from wair_gym.params import HuskyParams
from wair_gym.terrain import RampConfig

__version__ = "0.1.0"

__all__ = ["HuskyParams", "RampConfig", "__version__"]
