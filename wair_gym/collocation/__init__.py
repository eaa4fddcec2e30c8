"""Hermite-Simpson direct collocation for the smallest friction-cone-admissible thrust wrench.

``solve_collocation(CollocationConfig(...))`` solves the paper's WAIR problem on the sagittal
HROM, or with ``body="3d"`` on the 3-D one (optionally on a ramp yawed from the walk and with
frontal-plane foot placement); ``summarize`` and ``save_result`` turn a result into the numbers and
files of a run.
"""

from wair_gym.collocation.config import CollocationConfig
from wair_gym.collocation.hermite_simpson import (
    HermiteSimpsonInterval,
    collocation_defects,
    hermite_state,
    simpson_quadrature,
)
from wair_gym.collocation.no_thrust import no_thrust_grfs
from wair_gym.collocation.output import save_result
from wair_gym.collocation.problem import (
    STATE_NAMES,
    CollocationProblem,
    InfeasibleScenarioError,
    build_problem,
    check_statics,
    solve_collocation,
)
from wair_gym.collocation.result import CollocationResult
from wair_gym.collocation.summary import summarize

__all__ = [
    "STATE_NAMES",
    "CollocationConfig",
    "CollocationProblem",
    "CollocationResult",
    "HermiteSimpsonInterval",
    "InfeasibleScenarioError",
    "build_problem",
    "check_statics",
    "collocation_defects",
    "hermite_state",
    "no_thrust_grfs",
    "save_result",
    "simpson_quadrature",
    "solve_collocation",
    "summarize",
]
