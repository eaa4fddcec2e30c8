"""WairHusky-v0 steps per second against bare MuJoCo physics, and the 2-worker vector speed-up.

Prints, from one run: environment steps per second, the rate of a bare ``mj_step`` loop doing the
same physics per control step (the env's own episodes replayed: same model, start states,
controls and forces, hence the same contacts; no controller, no rewards), their
ratio (target >= 0.8: the environment costs at most 25 % over bare physics), and the speed-up of a
2-worker SubprocVecEnv over one environment (target >= 1.6 on 2 cores).

    python benchmarks/bench_env.py [--steps 2000] [--slope-deg 10]
"""

from __future__ import annotations

import argparse
import os
import time
from typing import Any

import gymnasium as gym
import mujoco
import numpy as np

import wair_gym  # noqa: F401  (registers the ids)
from wair_gym.cli.flags import command_summary

Episode = tuple[int, np.ndarray, np.ndarray, np.ndarray, np.ndarray]
"""(seed, physics state after reset, ctrl and applied forces of every control step, final
physics state)."""


def physics_state(model: mujoco.MjModel, data: mujoco.MjData) -> np.ndarray:
    """``data``'s integration state (what ``mj_setState`` restores), a new array."""
    spec = mujoco.mjtState.mjSTATE_INTEGRATION
    state = np.empty(mujoco.mj_stateSize(model, spec))
    mujoco.mj_getState(model, data, state, spec)
    return state


def _record(env: gym.Env, steps: int, first_seed: int) -> list[Episode]:
    """Step ``env`` ``steps`` times with zero thrust over episodes seeded from ``first_seed``,
    untimed, recording what the bare loop replays."""
    base = env.unwrapped
    zero = np.zeros(env.action_space.shape, dtype=np.float32)
    episodes: list[Episode] = []
    left = steps
    while left > 0:
        seed = first_seed + len(episodes)
        env.reset(seed=seed)
        start, ctrls, forces = physics_state(base.model, base.data), [], []
        for _ in range(left):
            _, _, term, trunc, _ = env.step(zero)
            ctrls.append(base.data.ctrl.copy())
            forces.append(base.data.xfrc_applied.copy())
            if term or trunc:
                break
        left -= len(ctrls)
        episodes.append((seed, start, np.array(ctrls), np.array(forces),
                         physics_state(base.model, base.data)))
    return episodes


def _time_env(env: gym.Env, episodes: list[Episode]) -> tuple[float, float]:
    """Steps per second of ``env`` running ``episodes`` again (same seeds and step counts;
    only ``env.step`` is timed), and the largest difference from their recorded final states
    (0: the env is deterministic and the replay below is its physics)."""
    base = env.unwrapped
    zero = np.zeros(env.action_space.shape, dtype=np.float32)
    steps, elapsed, worst = 0, 0.0, 0.0
    step = env.step
    for seed, _, ctrls, _, final in episodes:
        env.reset(seed=seed)
        n = len(ctrls)
        t0 = time.perf_counter()
        for _ in range(n):
            step(zero)
        elapsed += time.perf_counter() - t0
        steps += n
        end = physics_state(base.model, base.data)
        worst = max(worst, float(np.max(np.abs(end - final))))
    return steps / elapsed, worst


WARM_UP_STEPS = 400
"""Untimed steps first, a reset among them: the compiled kernels are loaded from numba's cache
(or compiled) at their first call, which must not be timed."""


def _warm_up(env: gym.Env, zero: np.ndarray) -> None:
    env.reset(seed=0)
    for _ in range(WARM_UP_STEPS):
        _, _, term, trunc, _ = env.step(zero)
        if term or trunc:
            env.reset()


def env_rate(steps: int) -> float:
    env = gym.make("WairHusky-v0", slope_deg=10.0)
    _warm_up(env, np.zeros(env.action_space.shape, dtype=np.float32))
    rate, _ = _time_env(env, _record(env, steps, first_seed=0))
    return rate


def bare_rate(env: gym.Env, episodes: list) -> tuple[float, float]:
    """Rate of bare ``mj_step`` replaying the env's episodes: the same model, start states,
    controls and forces, so the same physics (contacts included) step for step. Also returns
    the largest state difference at the episodes' ends (0: the replay is the env's physics)."""
    base = env.unwrapped
    model, data = base.model, mujoco.MjData(base.model)
    spec = mujoco.mjtState.mjSTATE_INTEGRATION
    steps, elapsed, worst = 0, 0.0, 0.0
    for _, start, ctrls, forces, final in episodes:
        mujoco.mj_setState(model, data, start, spec)
        t0 = time.perf_counter()
        for ctrl, force in zip(ctrls, forces, strict=True):
            data.ctrl[:] = ctrl
            data.xfrc_applied[:] = force
            mujoco.mj_step(model, data, nstep=base.frame_skip)
        elapsed += time.perf_counter() - t0
        steps += len(ctrls)
        end = physics_state(model, data)
        worst = max(worst, float(np.max(np.abs(end - final))))
    return steps / elapsed, worst


def vec_rate(n_envs: int, steps: int) -> tuple[float, float]:
    """Summed steps per second of an ``n_envs``-worker SubprocVecEnv, and the CPU time the
    main process spends per lock-step exchange (s): sending actions, receiving and unpickling
    results, stacking them; the serial part no number of workers shortens."""
    from stable_baselines3.common.env_util import make_vec_env
    from stable_baselines3.common.vec_env import SubprocVecEnv

    venv = make_vec_env("wair_gym:WairHusky-v0", n_envs=n_envs, vec_env_cls=SubprocVecEnv, seed=0,
                        env_kwargs={"slope_deg": 10.0})
    venv.reset()
    zero = np.zeros((n_envs, *venv.action_space.shape), dtype=np.float32)
    for _ in range(WARM_UP_STEPS):  # the workers load their kernels (see WARM_UP_STEPS)
        venv.step(zero)
    t0, cpu0 = time.perf_counter(), time.process_time()
    for _ in range(steps):
        venv.step(zero)
    rate = n_envs * steps / (time.perf_counter() - t0)
    main_cpu_s = (time.process_time() - cpu0) / steps
    venv.close()
    return rate, main_cpu_s


class StandIn(gym.Env):
    """An env that only spends ``step_s`` per step (busy, as a real step does) and returns a
    43-float observation and an empty info: what a lock-step SubprocVecEnv gives on this
    machine for a step of that length, whatever the env."""

    def __init__(self, step_s: float) -> None:
        self.observation_space = gym.spaces.Box(-1.0, 1.0, (43,), np.float32)
        self.action_space = gym.spaces.Box(-1.0, 1.0, (3,), np.float32)
        self.step_s = step_s

    def reset(self, *, seed: int | None = None, options: dict | None = None) -> tuple:
        super().reset(seed=seed)
        return np.zeros(43, dtype=np.float32), {}

    def step(self, action: np.ndarray) -> tuple:
        end = time.perf_counter() + self.step_s
        while time.perf_counter() < end:  # busy, as a real step keeps the core busy
            pass
        return np.zeros(43, dtype=np.float32), 0.0, False, False, {}


def stand_in_speed_up(step_s: float, steps: int) -> float:
    """2-worker SubprocVecEnv over one :class:`StandIn` env of the same step time."""
    from stable_baselines3.common.vec_env import SubprocVecEnv

    one_env, zero = StandIn(step_s), np.zeros(3, dtype=np.float32)
    one_env.reset()
    t0 = time.perf_counter()
    for _ in range(steps):
        one_env.step(zero)
    one = steps / (time.perf_counter() - t0)
    venv = SubprocVecEnv([lambda: StandIn(step_s)] * 2)
    venv.reset()
    zeros = np.zeros((2, 3), dtype=np.float32)
    for _ in range(WARM_UP_STEPS):
        venv.step(zeros)
    t0 = time.perf_counter()
    for _ in range(steps):
        venv.step(zeros)
    two = 2 * steps / (time.perf_counter() - t0)
    venv.close()
    return two / one


def _independent_worker(steps: int, barrier: Any, queue: Any) -> None:
    env = gym.make("WairHusky-v0", slope_deg=10.0)
    zero = np.zeros(env.action_space.shape, dtype=np.float32)
    _warm_up(env, zero)
    barrier.wait()
    t0 = time.perf_counter()
    for _ in range(steps):
        _, _, term, trunc, _ = env.step(zero)
        if term or trunc:
            env.reset()
    queue.put(steps / (time.perf_counter() - t0))


def independent_rate(n_procs: int, steps: int) -> float:
    """Summed rate of ``n_procs`` processes each stepping its own env at the same time, with no
    communication: what the machine's cores give in parallel, the ceiling of any vector env."""
    import multiprocessing as mp

    ctx = mp.get_context("forkserver")
    barrier, queue = ctx.Barrier(n_procs), ctx.Queue()
    procs = [ctx.Process(target=_independent_worker, args=(steps, barrier, queue))
             for _ in range(n_procs)]
    for p in procs:
        p.start()
    rates = [queue.get() for _ in procs]
    for p in procs:
        p.join()
    return float(sum(rates))


def main() -> None:
    # One BLAS thread per worker process (they inherit this): two workers on two cores.
    for var in ("OMP_NUM_THREADS", "OPENBLAS_NUM_THREADS", "MKL_NUM_THREADS"):
        os.environ.setdefault(var, "1")
    ap = argparse.ArgumentParser(description=command_summary(__doc__))
    ap.add_argument("--steps", type=int, default=2000)
    ap.add_argument("--slope-deg", type=float, default=10.0,
                    help="slope of the env-vs-bare comparison (10: the trot walks the episodes "
                         "out; on 30 with zero thrust it falls within a second)")
    args = ap.parse_args()
    # Interleave the two measurements episode by episode, so that machine noise hits both
    # alike; three passes over the same episodes, and the median of the passes' ratios.
    env = gym.make("WairHusky-v0", slope_deg=args.slope_deg)
    _warm_up(env, np.zeros(env.action_space.shape, dtype=np.float32))
    episodes = _record(env, args.steps, first_seed=100)
    env_rates, bare_rates, ratios, worst = [], [], [], 0.0
    for _ in range(3):
        env_s = bare_s = 0.0
        for episode in episodes:
            n = len(episode[2])
            r, w_env = _time_env(env, [episode])
            b, w_bare = bare_rate(env, [episode])
            env_s, bare_s = env_s + n / r, bare_s + n / b
            worst = max(worst, w_env, w_bare)
        steps = sum(len(ep[2]) for ep in episodes)
        env_rates.append(steps / env_s)
        bare_rates.append(steps / bare_s)
        ratios.append(bare_s / env_s)
    e, b = float(np.median(env_rates)), float(np.median(bare_rates))
    frame_skip = env.unwrapped.frame_skip
    print(f"control step = {frame_skip} physics steps of {env.unwrapped.model.opt.timestep:g} s; "
          f"{len(episodes)} episodes, {steps} steps, 3 passes")
    print(f"{'WairHusky-v0 env steps/s':34s} {e:10.0f}")
    print(f"{'bare mj_step replay, same physics':34s} {b:10.0f}   (end-state difference {worst:.1e})")
    print(f"{'ratio env / bare (target >= 0.8)':34s} {float(np.median(ratios)):10.2f}  (passes "
          f"{', '.join(f'{x:.2f}' for x in ratios)})")
    # The vector measurements swing the most on a shared machine: three rounds, each measuring
    # the three side by side, and the medians of the per-round ratios.
    vec, free, single, main_cpu = [], [], [], []
    for _ in range(3):
        two, cpu = vec_rate(2, args.steps // 2)
        main_cpu.append(cpu)
        one = env_rate(args.steps // 2)
        both = independent_rate(2, args.steps // 2)
        vec.append(two / one)
        free.append(both / one)
        single.append(one)
    print(f"{'one env in process, steps/s':34s} {float(np.median(single)):10.0f}")
    print(f"{'speed-up 2-worker SubprocVecEnv':34s} {float(np.median(vec)):10.2f}  (target >= 1.6; "
          f"rounds {', '.join(f'{v:.2f}' for v in vec)})")
    print(f"{'  main-process CPU per exchange, us':34s} {1e6 * float(np.median(main_cpu)):10.0f}  "
          f"(one env step: {1e6 / float(np.median(single)):.0f} us)")
    step_s = 1.0 / float(np.median(single))
    stand_in = stand_in_speed_up(step_s, args.steps // 2)
    print(f"{'  same for a stand-in env':34s} {stand_in:10.2f}  (a busy loop of the env's "
          f"{1e6 * step_s:.0f} us per step, empty info: the machine's lock-step ceiling)")
    print(f"{'speed-up 2 independent processes':34s} {float(np.median(free)):10.2f}  (no "
          f"communication: the machine's parallel ceiling; rounds "
          f"{', '.join(f'{v:.2f}' for v in free)})")

if __name__ == "__main__":
    main()
