"""Cost of one TrotController call against the physics it steers.

Runs the sagittal WairHusky-v0 trot (the 30 deg, mu 1.0 climb, zero thrust) and times, per
control step, the controller's ``joint_targets`` and the ``mj_step`` calls of that step, in the
same loop, so both see the same machine load. Prints both times and their ratio (the environment
step is dominated by the controller: the lower the ratio, the closer the environment gets to bare
physics).

    python benchmarks/bench_trot.py [--steps 2000]
"""

from __future__ import annotations

import argparse
import time

import mujoco
import numpy as np

from wair_gym.cli.flags import command_summary
from wair_gym.envs.wair_husky import WairHuskyEnv


def main() -> None:
    parser = argparse.ArgumentParser(description=command_summary(__doc__))
    parser.add_argument("--steps", type=int, default=2000)
    args = parser.parse_args()
    env = WairHuskyEnv(slope_deg=30.0, mu=1.0)
    env.reset(seed=0)
    model, data, idx = env.model, env.data, env.index
    # Untimed first: the compiled controller is loaded (or compiled) at its first call.
    t_s = 0.0
    for _ in range(100):
        data.ctrl[idx.leg_actuators.ravel()] = env.trot.joint_targets(model, data, t_s).ravel()
        mujoco.mj_step(model, data, nstep=env.frame_skip)
        t_s += env.dt
    t_ctrl = t_phys = 0.0
    t_s = 0.0
    env.reset(seed=0)
    for k in range(args.steps):
        if k % 250 == 0:  # restart before the reference runs off the end of the ramp
            env.reset(seed=k)
            t_s = 0.0
        t0 = time.perf_counter()
        targets = env.trot.joint_targets(model, data, t_s)
        t1 = time.perf_counter()
        data.ctrl[idx.leg_actuators.ravel()] = targets.ravel()
        mujoco.mj_step(model, data, nstep=env.frame_skip)
        t2 = time.perf_counter()
        t_ctrl += t1 - t0
        t_phys += t2 - t1
        t_s += env.dt
    n = float(args.steps)
    print(f"control step = {env.frame_skip} physics steps of {model.opt.timestep:g} s")
    print(f"TrotController.joint_targets       {1e3 * t_ctrl / n:8.3f} ms/call")
    print(f"mj_step for the same control step  {1e3 * t_phys / n:8.3f} ms")
    print(f"ratio controller / physics         {t_ctrl / t_phys:8.2f}")
    assert np.all(np.isfinite(data.qpos))


if __name__ == "__main__":
    main()
