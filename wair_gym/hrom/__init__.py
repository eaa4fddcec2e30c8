"""The Husky reduced-order model (HROM): one rigid body, massless legs, thrust wrench at the COM."""

from wair_gym.hrom.dynamics import (
    Hrom3D,
    HromFunctions,
    HromSagittal,
    euler_lagrange,
    wrench_world_to_body,
)
from wair_gym.hrom.kinematics import (
    LegState,
    euler_rate_matrix,
    foot_position_m,
    leg_state_from_foot,
    leg_vector_body,
    rotation_matrix,
    sagittal_hip_from_com_m,
)

__all__ = [
    "Hrom3D",
    "HromFunctions",
    "HromSagittal",
    "LegState",
    "euler_lagrange",
    "euler_rate_matrix",
    "foot_position_m",
    "leg_state_from_foot",
    "leg_vector_body",
    "rotation_matrix",
    "sagittal_hip_from_com_m",
    "wrench_world_to_body",
]
