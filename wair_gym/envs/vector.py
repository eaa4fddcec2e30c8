"""N Husky robots per call: the native vector environment of every WairHusky id."""

from __future__ import annotations

import itertools
from concurrent.futures import ThreadPoolExecutor
from typing import Any, ClassVar

import numpy as np
from gymnasium.vector import AutoresetMode, VectorEnv
from gymnasium.vector.utils import batch_space

from wair_gym.core.quantities import available_cores
from wair_gym.envs.batch import StepBatch
from wair_gym.envs.config import RENDER_MODES
from wair_gym.envs.rewards import REWARD_TERMS
from wair_gym.envs.step_kernels import (
    STEP_FELL,
    STEP_PHYSICS_ERROR,
    STEP_SUCCESS,
    THRUST_SATURATED,
)
from wair_gym.envs.wair_husky import WairHuskyEnv

AUTORESET_MODES: tuple[str, ...] = (
    AutoresetMode.NEXT_STEP.value, AutoresetMode.SAME_STEP.value, AutoresetMode.DISABLED.value,
)


class WairHuskyVectorEnv(VectorEnv):
    r"""``num_envs`` WairHusky robots stepped together: ``gymnasium.make_vec(id, num_envs=N,
    vectorization_mode="vector_entry_point", **env_kwargs)``.

    Every robot is a :class:`~wair_gym.envs.wair_husky.WairHuskyEnv` made with the same
    keyword arguments (its class docstring is the manual of spaces, rewards, episode ends and
    arguments); robot ``i`` gives exactly what that environment gives alone with the same seed
    and actions (tested against ``gymnasium.vector.SyncVectorEnv``). What differs is the step:
    one compiled call (:mod:`wair_gym.envs.batch`) steps all robots, trot, thrusters, physics,
    contacts, rewards and observation, split over ``num_threads`` threads that each take a
    contiguous range of robots (the compiled code runs without the GIL).

    ## Arguments
    - ``num_envs``: the number of robots (1 to 4096).
    - ``max_episode_steps``: time limit per episode (the registered one through ``make_vec``);
      None: no limit.
    - ``autoreset_mode``: ``"NextStep"`` (Gymnasium's default), ``"SameStep"`` or ``"Disabled"``.
    - ``num_threads``: threads of the step (default: the cores available, at most ``num_envs``).
    - ``render_mode``: as the single env's; only robot 0 renders.
    - every other keyword: the single env's.

    ## Reset
    ``reset(seed=s)`` seeds robot i with ``s + i`` (a list gives one seed per robot; None draws
    fresh ones). ``options`` are the single env's (``slope_deg``, ``mu``), each either one value
    for every robot or a sequence with one per robot, plus Gymnasium's ``reset_mask`` ((N,) bool:
    only those robots reset; the others keep their state and observation).

    ## Autoreset
    - ``NextStep``: the step after a robot's episode ended (terminated or truncated) resets it
      instead of stepping it; its action is ignored and that step returns the new episode's
      first observation and reset info, with reward 0 and neither termination flag.
    - ``SameStep``: the step that ends an episode resets the robot at once and returns the new
      observation; the last observation and info of the ended episode are in
      ``info["final_obs"]`` and ``info["final_info"]`` (masks ``_final_obs``, ``_final_info``).
    - ``Disabled``: a robot whose episode ended stays ended until ``reset`` with a
      ``reset_mask`` that holds it: later steps ignore its action and do not simulate it (its
      observation stays the last one, reward 0, neither termination flag). Seeded evaluations
      use it: they run each robot's one episode and pay for no physics or new scene after it.

    ## Info
    Gymnasium's dict of arrays: every key of the single env's info with a leading robot axis
    (``reward_terms`` a dict of such arrays) and its mask ``_key``; every robot reports every
    key at every step, so the masks are all True except in ``final_*``.

    ## Render
    ``render()`` returns a tuple with robot 0's frame (``rgb_array``) or shows robot 0
    (``human``).
    """

    metadata: ClassVar[dict[str, Any]] = {
        "render_modes": list(RENDER_MODES),
        "autoreset_mode": AutoresetMode.NEXT_STEP,
    }

    def __init__(
        self,
        num_envs: int,
        max_episode_steps: int | None = None,
        autoreset_mode: str | AutoresetMode = AutoresetMode.NEXT_STEP,
        num_threads: int | None = None,
        render_mode: str | None = None,
        **env_kwargs: Any,
    ) -> None:
        if isinstance(num_envs, bool) or not isinstance(num_envs, int | np.integer) or not (
            1 <= num_envs <= 4096
        ):
            raise ValueError(f"num_envs must be an integer in [1, 4096], got {num_envs!r}")
        if max_episode_steps is not None and (
            not isinstance(max_episode_steps, int | np.integer) or max_episode_steps < 1
        ):
            raise ValueError(
                f"max_episode_steps must be a positive integer or None, got {max_episode_steps!r}"
            )
        mode = autoreset_mode.value if isinstance(autoreset_mode, AutoresetMode) else autoreset_mode
        if mode not in AUTORESET_MODES:
            raise ValueError(f"autoreset_mode must be one of {AUTORESET_MODES}, got {autoreset_mode!r}")
        if num_threads is not None and (
            not isinstance(num_threads, int | np.integer) or not 1 <= num_threads <= 256
        ):
            raise ValueError(f"num_threads must be an integer in [1, 256] or None, got {num_threads!r}")
        self.num_envs = int(num_envs)
        self.autoreset_mode = AutoresetMode(mode)
        self.metadata = {**self.metadata, "autoreset_mode": self.autoreset_mode}
        self.max_episode_steps = None if max_episode_steps is None else int(max_episode_steps)
        self.render_mode = render_mode
        first = WairHuskyEnv(render_mode=render_mode, **env_kwargs)
        self.robots: list[WairHuskyEnv] = [first] + [
            WairHuskyEnv(**env_kwargs) for _ in range(self.num_envs - 1)
        ]
        self.batch = StepBatch(self.num_envs)
        for i, robot in enumerate(self.robots):
            robot._batch = None
            self.batch.attach(robot, i)
        self.metadata["render_fps"] = first.metadata["render_fps"]
        self.single_observation_space = first.observation_space
        self.single_action_space = first.action_space
        self.observation_space = batch_space(first.observation_space, self.num_envs)
        self.action_space = batch_space(first.action_space, self.num_envs)
        self.dt = first.dt
        self.num_threads = min(self.num_envs, num_threads or available_cores())
        n = self.num_envs
        bounds = np.linspace(0, n, self.num_threads + 1).round().astype(int)
        self._ranges = [(int(a), int(b)) for a, b in itertools.pairwise(bounds)]
        self._pool: ThreadPoolExecutor | None = None
        self._elapsed = np.zeros(n, dtype=np.int64)
        self._autoreset = np.zeros(n, dtype=np.bool_)
        self._obs = np.zeros((n, *first.observation_space.shape), dtype=np.float32)

    # --- reset ---
    def reset(
        self, *, seed: int | list[int | None] | None = None, options: dict[str, Any] | None = None
    ) -> tuple[np.ndarray, dict[str, Any]]:
        n = self.num_envs
        if seed is None:
            seeds: list[int | None] = [None] * n
        elif isinstance(seed, int | np.integer):
            seeds = [int(seed) + i for i in range(n)]
        else:
            seeds = list(seed)
            if len(seeds) != n:
                raise ValueError(f"seed must be an int, None or {n} values, got {len(seeds)} values")
        opts = dict(options or {})
        mask = opts.pop("reset_mask", None)
        if mask is None:
            mask = np.ones(n, dtype=np.bool_)
        elif not (isinstance(mask, np.ndarray) and mask.dtype == np.bool_ and mask.shape == (n,)):
            raise ValueError(f"options['reset_mask'] must be a bool array of shape ({n},), got {mask!r}")
        per_robot = {key: self._per_robot_option(key, value) for key, value in opts.items()}
        super().reset(seed=None if seed is None or not isinstance(seed, int | np.integer) else seed)
        infos: dict[str, Any] = {}
        for i in np.flatnonzero(mask):
            robot_opts = {key: values[i] for key, values in per_robot.items()} or None
            self._obs[i], info = self.robots[i].reset(seed=seeds[i], options=robot_opts)
            self._elapsed[i] = 0
            self._autoreset[i] = False
            infos = self._add_info(infos, info, int(i))
        return self._obs.copy(), infos

    def _per_robot_option(self, key: str, value: Any) -> list[Any]:
        if np.ndim(value) == 0:
            return [value] * self.num_envs
        values = list(value)
        if len(values) != self.num_envs:
            raise ValueError(
                f"reset option {key!r} must be one value or {self.num_envs} values, got {len(values)}"
            )
        return values

    # --- step ---
    def step(
        self, actions: np.ndarray
    ) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray, dict[str, Any]]:
        n, b = self.num_envs, self.batch
        a = np.asarray(actions, dtype=np.float64)
        if a.shape != self.action_space.shape:
            raise ValueError(f"actions must have shape {self.action_space.shape}, got {np.shape(actions)}")
        mode = self.autoreset_mode
        resetting = self._autoreset.copy() if mode == AutoresetMode.NEXT_STEP else (
            np.zeros(n, dtype=np.bool_)
        )
        active = ~self._autoreset if mode == AutoresetMode.DISABLED else ~resetting
        bad = np.flatnonzero(active & ~np.isfinite(a).all(axis=1))
        if bad.size:
            raise ValueError(f"actions must be finite; robots {bad.tolist()} are not: {a[bad].tolist()}")
        robots = self.robots
        for i in np.flatnonzero(active):
            r = robots[i]
            if r.randomization.push_force_N is not None:
                r._push()
            b.time_s[i], b.distance_m[i] = r._time_s, r._distance_now_m
        b.action[:] = a
        b.active[:] = active
        self._run()
        b.finish(0, n)

        status, thrust_status = b.status, b.thrust_status
        error = active & ((status & STEP_PHYSICS_ERROR) != 0)
        ok = active & ~error
        for i in np.flatnonzero(active):
            robots[i]._advance(int(status[i]), float(b.slip_m[i]), b.obs[i], float(b.distance_after_m[i]))
            self._obs[i] = robots[i]._last_obs
        fell = ok & ((status & STEP_FELL) != 0)
        success = ok & ((status & STEP_SUCCESS) != 0)
        terms = np.where(ok[:, None], b["_terms"], 0.0)
        columns = self._reported_columns()
        reward = terms[:, columns[0]].copy()
        for k in columns[1:]:  # the single env's order of summation
            reward += terms[:, k]
        terminated = fell | success | error
        self._elapsed[active] += 1
        limit = self.max_episode_steps
        truncated = active & (self._elapsed >= limit) if limit is not None else np.zeros(n, bool)
        infos = self._step_infos(terms, thrust_status == THRUST_SATURATED, error, success, fell)

        ended = terminated | truncated
        if mode == AutoresetMode.DISABLED:
            self._autoreset = ended | ~active  # ended robots stay so until a masked reset
            return self._obs.copy(), reward, terminated, truncated, infos
        if mode == AutoresetMode.SAME_STEP:
            for i in np.flatnonzero(ended):
                final = {"final_obs": self._obs[i].copy(), "final_info": info_row(infos, int(i))}
                infos = self._add_info(infos, final, int(i))
            for i in np.flatnonzero(ended):
                self._reset_robot(int(i), infos)
        else:
            for i in np.flatnonzero(resetting):
                self._reset_robot(int(i), infos)
                reward[i] = 0.0
            terminated[resetting] = False
            truncated[resetting] = False
        self._autoreset = ended
        return self._obs.copy(), reward, terminated, truncated, infos

    def _reset_robot(self, i: int, infos: dict[str, Any]) -> None:
        self._obs[i], info = self.robots[i].reset()
        self._elapsed[i] = 0
        _write_row(infos, i, info)

    def _run(self) -> None:
        """Step the batch's active robots, each thread a range of rows."""
        if self.num_threads == 1:
            self.batch.run(0, self.num_envs)
            return
        if self._pool is None:
            self._pool = ThreadPoolExecutor(self.num_threads - 1, thread_name_prefix="wair-step")
        futures = [self._pool.submit(self.batch.run, lo, hi) for lo, hi in self._ranges[1:]]
        self.batch.run(*self._ranges[0])
        for f in futures:
            f.result()

    def _reported_columns(self) -> list[int]:
        """The reward terms' columns that any robot's reward has (REWARD_TERMS order; a robot
        whose reward lacks one has 0 there)."""
        return sorted({k for r in self.robots for k, _ in r._reported_terms})

    def _step_infos(
        self,
        terms: np.ndarray,
        saturated: np.ndarray,
        error: np.ndarray,
        success: np.ndarray,
        fell: np.ndarray,
    ) -> dict[str, Any]:
        """The single env's step info of every robot, stacked (a robot being reset this step
        gets its reset info afterwards)."""
        b, robots, n = self.batch, self.robots, self.num_envs
        ones = np.ones(n, dtype=np.bool_)
        wrench = np.where(error[:, None], 0.0, b["thrust_wrench"])
        distance = np.where(error, np.nan, b.distance_after_m)
        infos: dict[str, Any] = {
            "reward_terms": {},
            "distance_along_slope_m": distance,
            "foot_slip_m": np.array([r._foot_slip_m for r in robots]),
            "mu_eff": b["mu_eff"].copy(),
            "normal_force_N": b["normal_force_N"].copy(),
            "thrust_wrench": wrench,
            "thrust_saturated": saturated.copy(),
            "edf_command_fraction": b["edf_command_fraction"].copy(),
            "physics_error": error.copy(),
            "is_success": success.copy(),
            "stance_feet": b["stance"].copy(),
            "mu": np.array([r._mu for r in robots]),
            "fell": fell.copy(),
            "time_s": np.array([r._time_s for r in robots]),
        }
        for k in self._reported_columns():
            name = REWARD_TERMS[k]
            infos["reward_terms"][name] = terms[:, k].copy()
            infos["reward_terms"][f"_{name}"] = ones.copy()
        for key in list(infos):
            infos[f"_{key}"] = ones.copy()
        return infos

    # --- the rest of the VectorEnv API ---
    def render(self) -> tuple[np.ndarray, ...] | None:
        frame = self.robots[0].render()
        return None if frame is None else (frame,)

    def close_extras(self, **kwargs: Any) -> None:
        if self._pool is not None:
            self._pool.shutdown()
            self._pool = None
        for robot in self.robots:
            robot.close()

    def call(self, name: str, *args: Any, **kwargs: Any) -> tuple[Any, ...]:
        """Call (or read) ``name`` on every robot."""
        out = []
        for robot in self.robots:
            attr = getattr(robot, name)
            out.append(attr(*args, **kwargs) if callable(attr) else attr)
        return tuple(out)

    def get_attr(self, name: str) -> tuple[Any, ...]:
        return tuple(getattr(robot, name) for robot in self.robots)


def _write_row(infos: dict[str, Any], i: int, info: dict[str, Any]) -> None:
    """Write one robot's info into row ``i`` of stacked infos that already hold every key."""
    for key, value in info.items():
        if isinstance(value, dict):
            _write_row(infos[key], i, value)
        else:
            infos[key][i] = value


def info_row(infos: dict[str, Any], i: int) -> dict[str, Any]:
    """Env ``i``'s entries of Gymnasium's stacked infos (those its masks mark), with the single
    env's types (Python scalars, array copies)."""
    out: dict[str, Any] = {}
    for key, value in infos.items():
        if key.startswith("_") or key in ("final_obs", "final_info"):
            continue
        mask = infos.get(f"_{key}")
        if isinstance(value, dict):
            out[key] = info_row(value, i)
        elif mask is None or mask[i]:
            v = value[i]
            out[key] = v.copy() if isinstance(v, np.ndarray) else (v.item() if hasattr(v, "item") else v)
    return out
