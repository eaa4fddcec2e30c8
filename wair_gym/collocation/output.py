"""Result files of a collocation run: solution.npz, summary.json, config.json and figures."""

from __future__ import annotations

from pathlib import Path
from typing import Any

import numpy as np

from wair_gym.collocation.config import CollocationConfig
from wair_gym.collocation.edf_usage import body_frame_wrench
from wair_gym.collocation.leg_geometry import leg_states
from wair_gym.collocation.no_thrust import no_thrust_grfs
from wair_gym.collocation.result import CollocationResult
from wair_gym.collocation.summary import summarize
from wair_gym.core.params import EDF_NAMES, LEG_NAMES, HuskyParams
from wair_gym.gait.schedule import TrotGait
from wair_gym.hrom.dynamics import N_LEGS, wrench_world_to_body
from wair_gym.runs.atomic import atomic_savez, atomic_write_report_json


def solution_arrays(result: CollocationResult) -> dict[str, np.ndarray]:
    """Everything of the solution as named arrays (units in the names)."""
    body = result.body
    gait = TrotGait(result.params, result.ground.path_ramp(), result.config.trot_config())
    if body.name == "sagittal":
        wrench_body = wrench_world_to_body(result.thrust_wrench, result.states[:, 2])
    else:
        wrench_body = np.array(
            [body_frame_wrench(result, u, x) for u, x in zip(result.thrust_wrench, result.states,
                                                             strict=True)]
        )
    arrays: dict[str, np.ndarray] = {
        "body": np.array(body.name),
        "times_s": result.times_s,
        "state_names": np.array(body.state_names),
        "wrench_names": np.array(body.wrench_names),
        "states": result.states,
        "x_mid": result.x_mid,
        "thrust_wrench_world": result.thrust_wrench,
        "thrust_wrench_body": wrench_body,
        "grf_N": result.grf_N,
        "grf_defined": result.grf_defined,
        "interval_stance": result.interval_stance,
        "contact_m": result.data.contact_m,
        "contact_normal": result.data.normal,
        "foot_centre_knots_m": result.data.foot_centre_knots_m,
        "reference_states": result.data.ref_knots,
        "leg_states_phi_gamma_l": leg_states(result),
        "leg_names": np.array(LEG_NAMES),
    }
    if body.name == "sagittal":
        nt = no_thrust_grfs(result)
        arrays.update(
            {
                "no_thrust_times_s": nt.times_s,
                "no_thrust_leg": nt.leg,
                "no_thrust_grf_N": nt.grf_N,
                "no_thrust_normal": nt.normal,
            }
        )
    if result.edf_thrust_N is not None:
        arrays["edf_thrust_body_N"] = result.edf_thrust_N
        arrays["edf_names"] = np.array(EDF_NAMES)
    for leg in range(N_LEGS):
        arrays[f"footholds_{LEG_NAMES[leg]}_m"] = gait.footholds(leg)
    arrays.update(result.data.plan_knots.to_npz_dict(prefix="gait_"))
    return arrays


def config_document(config: CollocationConfig, params: HuskyParams) -> dict[str, Any]:
    """config.json: the run's config plus the derived robot, ramp and gait settings."""
    return {
        "collocation": config.to_dict(),
        "husky_params": params.to_dict(),
        "ramp": config.ramp_config().to_dict(),
        "ramp_yaw_deg": config.ramp_yaw_deg,
        "trot": config.trot_config().to_dict(),
    }


def save_result(
    result: CollocationResult, out_dir: str | Path, figures: bool = True
) -> dict[str, Any]:
    """Write every result file into ``out_dir`` (atomically); returns the summary."""
    out = Path(out_dir)
    out.mkdir(parents=True, exist_ok=True)
    atomic_write_report_json(out / "config.json", config_document(result.config, result.params))
    summary = summarize(result)
    atomic_savez(out / "solution.npz", solution_arrays(result))
    if figures:
        if result.body.name == "sagittal":
            from wair_gym.collocation.plots import plot_all
        else:
            from wair_gym.collocation.plots3d import plot_all

        summary["figures"] = [p.name for p in plot_all(result, out)]
    atomic_write_report_json(out / "summary.json", summary)
    return summary
