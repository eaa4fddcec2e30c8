"""Physics steps per second of the Husky Carbon ramp scene, against Gymnasium's Ant-v5 model.

Runs, in one process: the Husky scene standing (servos holding the home pose) and trotting (the
scripted trot's controller called every 20 ms, as in the Gymnasium environments), in both body
modes, and Ant-v5's MJCF from Gymnasium's package files with zero controls. Prints steps per
second and the ratio to Ant-v5 (best of a few repeats, to damp the noise of a shared machine).

    python benchmarks/bench_sim.py [--steps N] [--repeats R]
"""

from __future__ import annotations

import argparse
import time
from collections.abc import Callable
from importlib import resources

import mujoco

from wair_gym.cli.flags import command_summary
from wair_gym.core.params import HuskyParams
from wair_gym.core.terrain import RampConfig
from wair_gym.gait.schedule import TrotConfig, TrotGait
from wair_gym.gait.trot import TrotController
from wair_gym.model.builder import build_model
from wair_gym.model.names import BODY_MODES, ModelIndex

CONTROL_PERIOD_S = 0.02


def _best_rate(run: Callable[[], None], steps: int, repeats: int) -> float:
    best = 0.0
    for _ in range(repeats):
        start = time.perf_counter()
        run()
        best = max(best, steps / (time.perf_counter() - start))
    return best


def husky_standing(body_mode: str, steps: int, repeats: int) -> float:
    model = build_model(HuskyParams(), RampConfig(), body_mode)
    data = mujoco.MjData(model)
    idx = ModelIndex.from_model(model)

    def run() -> None:
        mujoco.mj_resetDataKeyframe(model, data, idx.home_key)
        mujoco.mj_step(model, data, nstep=steps)

    return _best_rate(run, steps, repeats)


def husky_trotting(body_mode: str, steps: int, repeats: int) -> float:
    params = HuskyParams()
    ramp = RampConfig(slope_deg=10.0)  # a slope it climbs, so the whole run is walking
    model = build_model(params, ramp, body_mode)
    data = mujoco.MjData(model)
    idx = ModelIndex.from_model(model)
    gait = TrotGait(params, ramp, TrotConfig())
    ctrl = TrotController(model, params, gait)
    skip = round(CONTROL_PERIOD_S / model.opt.timestep)

    def run() -> None:
        mujoco.mj_resetData(model, data)
        ctrl.reset(model, data)
        t = 0.0
        for _ in range(steps // skip):
            data.ctrl[idx.leg_actuators] = ctrl.joint_targets(model, data, t)
            mujoco.mj_step(model, data, nstep=skip)
            t += skip * model.opt.timestep

    return _best_rate(run, (steps // skip) * skip, repeats)


def ant_v5(steps: int, repeats: int) -> float:
    xml = resources.files("gymnasium.envs.mujoco").joinpath("assets", "ant.xml")
    with resources.as_file(xml) as path:
        model = mujoco.MjModel.from_xml_path(str(path))
    data = mujoco.MjData(model)

    def run() -> None:
        mujoco.mj_resetData(model, data)
        mujoco.mj_step(model, data, nstep=steps)

    return _best_rate(run, steps, repeats)


def main(argv: list[str] | None = None) -> None:
    parser = argparse.ArgumentParser(description=command_summary(__doc__))
    parser.add_argument("--steps", type=int, default=3000, help="physics steps per run")
    parser.add_argument("--repeats", type=int, default=3, help="runs per case (best is kept)")
    args = parser.parse_args(argv)
    if args.steps < 10 or args.repeats < 1:
        raise ValueError(
            f"steps must be in [10, inf) and repeats in [1, inf); got {args.steps}, {args.repeats}"
        )

    ant = ant_v5(args.steps, args.repeats)
    rows = [("Ant-v5 (gymnasium ant.xml)", ant)]
    for mode in BODY_MODES:
        rows.append((f"Husky {mode}, standing", husky_standing(mode, args.steps, args.repeats)))
        rows.append((f"Husky {mode}, trotting (ctrl 50 Hz)",
                     husky_trotting(mode, args.steps, args.repeats)))
    width = max(len(name) for name, _ in rows)
    print(f"{'case':<{width}}  {'steps/s':>10}  {'/ Ant-v5':>8}")
    for name, rate in rows:
        print(f"{name:<{width}}  {rate:>10.0f}  {rate / ant:>8.2f}")


if __name__ == "__main__":
    main()
