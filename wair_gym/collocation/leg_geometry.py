"""The legs a plan implies at its knots. The HROM's legs are massless and follow from the body pose
and the planned foot centres: their lengths (what the reach constraints bound), the paper's leg
states (phi, gamma, l), and in 3-D the hip frontal joint angles.
"""

from __future__ import annotations

import casadi as ca
import numpy as np

from wair_gym.collocation.result import CollocationResult
from wair_gym.hrom.dynamics import N_LEGS
from wair_gym.hrom.kinematics import leg_state_from_foot, sagittal_hip_from_com_m


def leg_lengths_m(result: CollocationResult) -> np.ndarray:
    """(N + 1, 4) hip-sagittal-joint to foot-centre distances at the knots (planned feet)."""
    hips = sagittal_hip_from_com_m(result.params)
    body = result.body
    out = np.zeros((result.n_intervals + 1, N_LEGS))
    feet = result.data.foot_centre_knots_m
    for j, x in enumerate(result.states):
        hip_world = body.com(x) + hips @ body.rotation(x).T
        out[j] = np.linalg.norm(hip_world - feet[j], axis=1)
    return out


def leg_states(result: CollocationResult) -> np.ndarray:
    """(N + 1, 4, 3) the paper's leg states (phi, gamma, l) at the knots: the massless legs follow
    from the body pose and the planned foot centres (hip frontal joint to foot centre)."""
    hips = result.params.hip_positions_from_com_m()
    body = result.body
    out = np.zeros((result.n_intervals + 1, N_LEGS, 3))
    for j, x in enumerate(result.states):
        com, euler = body.com(x), body.euler(x)
        for leg in range(N_LEGS):
            s = leg_state_from_foot(com, euler, hips[leg], result.data.foot_centre_knots_m[j, leg])
            out[j, leg] = (s.phi_rad, s.gamma_rad, s.length_m)
    return out


def hip_frontal_angles_deg(result: CollocationResult) -> np.ndarray:
    """(N + 1, 4) hip frontal joint angles of the real legs at the knots (abduction positive),
    3-D results only (:func:`wair_gym.hrom.kinematics.hip_frontal_angle_sx`)."""
    body = result.body
    if body.name == "sagittal":
        raise ValueError("hip frontal angles need a 3-D result")
    x, feet = ca.SX.sym("x", body.nx), ca.SX.sym("feet", 3 * N_LEGS)
    fun = ca.Function("hf", [x, feet], [body.hip_frontal_angles(x, result.params, feet)])
    out = np.zeros((result.n_intervals + 1, N_LEGS))
    for j, xj in enumerate(result.states):
        out[j] = np.asarray(fun(xj, result.data.foot_centre_knots_m[j].ravel())).ravel()
    return np.degrees(out)
