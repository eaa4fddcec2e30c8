"""``wair-train`` that SIGKILLs itself at a named point (the fault-injection test runs it).

    python tests/_kill_train.py POINT WAIR-TRAIN-ARGS...

POINT is one of :data:`POINTS`; ``none`` runs the command unchanged. The kill is the process's
own SIGKILL, so nothing (no handler, no ``finally``) runs after it: what is on disk then is what
a power cut or the OOM killer would leave.
"""

from __future__ import annotations

import os
import signal
import sys
from collections.abc import Callable
from typing import Any


def _die() -> None:
    os.kill(os.getpid(), signal.SIGKILL)


def _kill_on_call(owner: Any, name: str, call: int, inside: Callable[[], bool] = lambda: True,
                  ) -> None:
    """Replace ``owner.name`` so that its ``call``-th call (counted while ``inside()``) kills."""
    original = getattr(owner, name)
    count = 0

    def wrapper(*args: Any, **kwargs: Any) -> Any:
        nonlocal count
        if inside():
            count += 1
            if count == call:
                _die()
        return original(*args, **kwargs)

    setattr(owner, name, wrapper)


def _during_bc() -> None:
    """In the second epoch's optimiser steps of behaviour cloning."""
    import torch

    from wair_gym.training import run

    state = {"bc": False}
    clone = run.behaviour_clone

    def cloning(*args: Any, **kwargs: Any) -> Any:
        state["bc"] = True
        return clone(*args, **kwargs)

    run.behaviour_clone = cloning
    _kill_on_call(torch.optim.AdamW, "step", 3, inside=lambda: state["bc"])


def _during_exploration() -> None:
    """In the first stochastic episodes of the exploration sweep (after the cloned policy and
    its evaluation were saved)."""
    from wair_gym.training import exploration

    _kill_on_call(exploration, "run_policy_episodes", 1)


def _mid_ppo() -> None:
    """At the start of PPO's third update (the rollout of 256 steps collected, the checkpoint
    of 128 steps written, its weights half updated)."""
    from stable_baselines3 import PPO

    _kill_on_call(PPO, "train", 3)


def _writing_a_checkpoint() -> None:
    """Halfway through writing the normalisation pickle of the second checkpoint (its model zip
    written, its manifest and latest.json not)."""
    from wair_gym.runs.atomic import atomic_write
    from wair_gym.training import ppo

    calls = {"n": 0}
    save_checkpoint = ppo.save_checkpoint
    save_normalizer = ppo.save_normalizer

    def half_written(normalizer: Any, path: Any) -> Any:
        def write(tmp: Any) -> None:
            tmp.write_bytes(b"\x80\x04half a pickle")
            _die()

        return atomic_write(path, write)

    def checkpoint(*args: Any, **kwargs: Any) -> Any:
        calls["n"] += 1
        ppo.save_normalizer = half_written if calls["n"] == 2 else save_normalizer
        return save_checkpoint(*args, **kwargs)

    ppo.save_checkpoint = checkpoint


POINTS: dict[str, Callable[[], None]] = {
    "bc": _during_bc, "exploration": _during_exploration, "mid_ppo": _mid_ppo,
    "checkpoint": _writing_a_checkpoint,
}


def main(argv: list[str]) -> int:
    point, *args = argv
    if point != "none":
        POINTS[point]()
    from wair_gym.cli.train import main as train

    return train(args)


if __name__ == "__main__":
    sys.exit(main(sys.argv[1:]))
