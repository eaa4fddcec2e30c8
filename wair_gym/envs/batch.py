"""The step of N robots at once: their kernel inputs and outputs stacked, one compiled call.

A :class:`StepBatch` holds, for N robots (:class:`~wair_gym.envs.wair_husky.WairHuskyEnv`
instances, each with its own MuJoCo model and data), every array the step kernels read or write
as one array with a leading robot axis. Each robot's own arrays (``ROW_ARRAYS``: its view tables,
step constants, reward weights and terms; ``STATE_ROWS``: its declared step state,
:data:`~wair_gym.envs.step_kernels.ROBOT_STATE`) are rows of those, so the robot and the batch
see the same memory. The single environment is a batch of one;
the vector environment (:mod:`wair_gym.envs.vector`) is a batch of N whose rows are stepped by
threads in disjoint ranges (the kernels hold no lock). There is one step, for both.
"""

from __future__ import annotations

from typing import Any, Protocol

import mujoco
import numpy as np

from wair_gym._compiled.jit import mark_compiled
from wair_gym._compiled.mjnative import LAYOUT_SIZE
from wair_gym.envs.rewards import weighted_terms_of_rows
from wair_gym.envs.step_kernels import (
    ROBOT_STATE,
    STATE,
    STEP_FELL,
    THRUST_NOT_FINITE,
    StepQuantities,
    batch_step_kernel,
    post_step_kernel,
    pre_step_kernel,
)

_first_run = True
"""No step has run in this process yet (the first one compiles the kernels, or loads them)."""



class Robot(Protocol):
    """What the batch needs of a robot (a :class:`~wair_gym.envs.wair_husky.WairHuskyEnv`): its
    spaces, its MuJoCo model and data, the arrays of ``ROW_ARRAYS`` as attributes and of
    ``STATE_ROWS`` in ``_state``, and a way to rebind its view tables after they moved into the
    batch."""

    model: mujoco.MjModel
    data: mujoco.MjData
    action_space: Any
    observation_space: Any
    _native: bool
    _state: dict[str, np.ndarray]
    _batch: StepBatch | None
    _row: int

    def _bind_views(self) -> None: ...

ROW_ARRAYS: tuple[str, ...] = (
    "_pre_table",
    "_post_table",
    "_layout",
    "_constants",
    "_weights_vec",
    "_reward_params_record",
    "_terms",
)
"""The robot attributes that are rows of the batch besides its step state: its view tables,
native layout, step constants, reward weights and constants, and weighted reward terms."""
STATE_ROWS: tuple[str, ...] = tuple(a.name for a in ROBOT_STATE)
"""The robot's ``_state`` arrays, rows of the batch too (:data:`ROBOT_STATE` declares them)."""


class StepBatch:
    """Kernel inputs and outputs of ``n`` robots (see the module).

    Rows are filled by :meth:`attach`, each robot once; the first robot attached fixes the shapes.
    Per step the caller writes ``action``, ``time_s``, ``distance_m`` and ``active`` for the
    rows it steps and calls :meth:`run`, then :meth:`finish`; the outputs are then in
    ``thrust_status``, ``status``, ``obs`` (for steps without a physics error),
    ``distance_after_m``, ``slip_m`` and the robots' ``_terms`` (weighted reward terms; not
    meaningful after a physics error).
    """

    def __init__(self, n: int) -> None:
        if not isinstance(n, int | np.integer) or n < 1:
            raise ValueError(f"a step batch needs at least one robot, got n={n!r}")
        self.n = int(n)
        self.robots: list[Robot | None] = [None] * self.n
        self.arrays: dict[str, np.ndarray] = {}
        self._terms_args: dict[tuple[int, int], tuple[Any, ...]] = {}
        self.native = True

    def attach(self, robot: Robot, row: int) -> None:
        """Make ``robot``'s ``ROW_ARRAYS`` row ``row`` of this batch (their values copied) and
        rebind its view tables to the new memory."""
        if self.robots[row] is not None:
            raise ValueError(f"row {row} of the step batch is taken")
        if not self.arrays:
            self._allocate(robot)
        for name in (*ROW_ARRAYS, *STATE_ROWS):
            own, stacked = self._own(robot, name), self.arrays[name]
            if own.shape != stacked.shape[1:] or own.dtype != stacked.dtype:
                raise ValueError(
                    f"{name} of robot {row} has shape {own.shape} and dtype {own.dtype}; the "
                    f"batch holds {stacked.shape[1:]} {stacked.dtype} (every robot must be the "
                    "same kind of environment)"
                )
            stacked[row] = own
            if name in STATE:
                robot._state[name] = stacked[row, ...]
            else:
                setattr(robot, name, stacked[row, ...])
        self.robots[row] = robot
        robot._batch, robot._row = self, row
        robot._bind_views()
        self.native = all(r is None or r._native for r in self.robots)

    @staticmethod
    def _own(robot: Robot, name: str) -> np.ndarray:
        return robot._state[name] if name in STATE else getattr(robot, name)

    def _allocate(self, robot: Robot) -> None:
        n = self.n
        for name in (*ROW_ARRAYS, *STATE_ROWS):
            own = self._own(robot, name)
            self.arrays[name] = np.zeros((n, *own.shape), dtype=own.dtype)
        n_act = robot.action_space.shape[0]
        self.action = np.zeros((n, n_act))
        self.time_s = np.zeros(n)
        self.distance_m = np.zeros(n)
        self.active = np.zeros(n, dtype=np.bool_)
        self.thrust_status = np.zeros(n, dtype=np.int64)
        self.status = np.zeros(n, dtype=np.int64)
        self.slip_m = np.zeros(n)
        self.obs = np.zeros((n, robot.observation_space.shape[0]), dtype=np.float32)
        self.distance_after_m = np.zeros(n)

    def __getitem__(self, name: str) -> np.ndarray:
        """The stacked array of one of ``ROW_ARRAYS`` or ``STATE_ROWS``."""
        return self.arrays[name]

    def run(self, lo: int, hi: int) -> None:
        """Step the active robots among rows ``lo`` to ``hi - 1``."""
        a = self.arrays
        if self.native:
            batch_step_kernel(
                a["_pre_table"], a["_post_table"], a["_layout"], self.action, self.time_s,
                self.distance_m, a["_constants"], self.active, lo, hi, self.thrust_status,
                self.status, self.obs, self.distance_after_m,
            )
        else:
            for i in range(lo, hi):
                if self.active[i]:
                    self._run_bindings(i)

    def finish(self, lo: int, hi: int) -> None:
        """The reward terms and the stance slip of rows ``lo`` to ``hi - 1`` (one compiled call
        for all of them) from what the step wrote."""
        global _first_run
        args = self._terms_args.get((lo, hi))
        if args is None:
            args = self._terms_args[(lo, hi)] = self._terms_arguments(lo, hi)
        weighted_terms_of_rows(*args)
        if _first_run:  # the step's and the terms' kernels are compiled (or loaded) now
            _first_run = False
            mark_compiled()

    def _terms_arguments(self, lo: int, hi: int) -> tuple[Any, ...]:
        """The reward terms' kernel arguments for rows ``lo`` to ``hi - 1``: views that never
        move, made once per row range."""
        a = self.arrays
        return (
            tuple(self._step_quantities(lo, hi)), self.status[lo:hi], STEP_FELL,
            a["_reward_params_record"][lo:hi], a["_weights_vec"][lo:hi], a["_terms"][lo:hi],
            self.slip_m[lo:hi],
        )

    def _step_quantities(self, lo: int, hi: int) -> StepQuantities:
        """Views of rows ``lo`` to ``hi - 1`` of what the reward terms read (the batch's arrays
        never move, so they are made once per row range; ``fell`` is filled by the terms'
        kernel from the step's status)."""
        rows, a = slice(lo, hi), self.arrays
        c = a["_constants"][rows]
        batch = {
            "distance_before_m": self.distance_m[rows],
            "distance_after_m": self.distance_after_m[rows],
            "fell": np.zeros(hi - lo, dtype=np.bool_),
            "mu": c["mu"],
            "dt_s": c["dt_s"],
        }
        state = {
            s.name: a[s.name][rows, 0] if s.shape == () else a[s.name][rows]
            for s in ROBOT_STATE if "rewards" in s.kernels
        }
        return StepQuantities(**batch, **state)

    def _run_bindings(self, i: int) -> None:
        """Row ``i`` through the bindings: the pre-step kernel, ``mujoco.mj_step``, the
        post-step kernel (where the native step is unavailable; the same results)."""
        robot = self.robots[i]
        assert robot is not None
        a, d = self.arrays, robot.data
        c = a["_constants"][i]
        self.thrust_status[i] = status = pre_step_kernel(
            a["_pre_table"][i], self.action[i], self.time_s[i], d.contact.geom, c
        )
        if status == THRUST_NOT_FINITE:  # nothing was written, nothing is stepped
            return
        mujoco.mj_step(robot.model, d, nstep=int(c["frame_skip"]))
        con = d.contact
        step_status, obs, self.distance_after_m[i] = post_step_kernel(
            a["_post_table"][i], d.warning.number, con.geom1, con.geom2, con.efc_address,
            con.dim, con.frame, con.pos, d.efc_force, self.time_s[i] + c["dt_s"],
            self.distance_m[i], c,
        )
        self.status[i] = step_status
        if obs.shape[0] == self.obs.shape[1]:
            self.obs[i] = obs


def layout_placeholder() -> np.ndarray:
    """The layout vector of a robot that steps through the bindings (never read)."""
    return np.zeros(LAYOUT_SIZE, dtype=np.int64)
