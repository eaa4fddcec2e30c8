"""WairHusky-v0 steps per second against bare MuJoCo physics, and the 2-worker vector speed-up.

Prints, from one run: environment steps per second, the rate of a bare ``mj_step`` loop doing the
same physics per control step (same model, same frame skip, no controller, no rewards), their
ratio (target >= 0.8: the environment costs at most 25 % over bare physics), and the speed-up of a
2-worker SubprocVecEnv over one environment (target >= 1.6 on 2 cores).

    python benchmarks/bench_env.py [--steps 2000]
"""

from __future__ import annotations

import argparse
import os
import time

import gymnasium as gym
import mujoco
import numpy as np

import wair_gym  # noqa: F401  (registers the ids)


def env_rate(steps: int) -> tuple[float, gym.Env]:
    env = gym.make("WairHusky-v0", slope_deg=10.0)
    env.reset(seed=0)
    zero = np.zeros(env.action_space.shape, dtype=np.float32)
    t0 = time.perf_counter()
    for _ in range(steps):
        _, _, term, trunc, _ = env.step(zero)
        if term or trunc:
            env.reset()
    return steps / (time.perf_counter() - t0), env


def bare_rate(env: gym.Env, steps: int) -> float:
    base = env.unwrapped
    model, data = base.model, mujoco.MjData(base.model)
    base.reset(seed=0)
    data.qpos[:] = base.data.qpos
    data.ctrl[:] = base.data.ctrl
    mujoco.mj_forward(model, data)
    t0 = time.perf_counter()
    for _ in range(steps):
        mujoco.mj_step(model, data, nstep=base.frame_skip)
    return steps / (time.perf_counter() - t0)


def vec_rate(n_envs: int, steps: int) -> float:
    from stable_baselines3.common.env_util import make_vec_env
    from stable_baselines3.common.vec_env import SubprocVecEnv

    venv = make_vec_env("wair_gym:WairHusky-v0", n_envs=n_envs, vec_env_cls=SubprocVecEnv, seed=0,
                        env_kwargs={"slope_deg": 10.0})
    venv.reset()
    zero = np.zeros((n_envs, *venv.action_space.shape), dtype=np.float32)
    for _ in range(20):
        venv.step(zero)
    t0 = time.perf_counter()
    for _ in range(steps):
        venv.step(zero)
    rate = n_envs * steps / (time.perf_counter() - t0)
    venv.close()
    return rate


def main() -> None:
    # One BLAS thread per worker process (they inherit this): two workers on two cores.
    for var in ("OMP_NUM_THREADS", "OPENBLAS_NUM_THREADS", "MKL_NUM_THREADS"):
        os.environ.setdefault(var, "1")
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--steps", type=int, default=2000)
    args = ap.parse_args()
    # Interleave the two measurements so machine noise hits both alike.
    env_rates, bare_rates = [], []
    env = None
    for _ in range(3):
        r, env = env_rate(args.steps // 3)
        env_rates.append(r)
        bare_rates.append(bare_rate(env, args.steps // 3))
    e, b = float(np.median(env_rates)), float(np.median(bare_rates))
    frame_skip = env.unwrapped.frame_skip
    print(f"control step = {frame_skip} physics steps of {env.unwrapped.model.opt.timestep:g} s")
    print(f"{'WairHusky-v0 env steps/s':34s} {e:10.0f}")
    print(f"{'bare mj_step loop, same physics':34s} {b:10.0f}")
    print(f"{'ratio env / bare (target >= 0.8)':34s} {e / b:10.2f}")
    two = vec_rate(2, args.steps // 4)
    single, _ = env_rate(args.steps // 3)
    print(f"{'SubprocVecEnv 2 workers steps/s':34s} {two:10.0f}")
    print(f"{'one env in process, steps/s':34s} {single:10.0f}")
    print(f"{'speed-up 2 workers vs one env':34s} {two / single:10.2f}  (target >= 1.6)")


if __name__ == "__main__":
    main()
