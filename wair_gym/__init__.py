"""wair-gym: thruster-assisted incline walking for the Husky Carbon quadruped.

Importing the package registers the Gymnasium ids ``WairHusky-v0``, ``WairHusky3D-v0``,
``WairHuskyResidual-v0`` and ``WairHuskyEDF-v0``.
"""

from wair_gym.core.params import HuskyParams
from wair_gym.core.terrain import RampConfig
from wair_gym.envs.registration import ENV_IDS, register_envs

__version__ = "0.2.0"

register_envs()

__all__ = ["ENV_IDS", "HuskyParams", "RampConfig", "__version__"]
