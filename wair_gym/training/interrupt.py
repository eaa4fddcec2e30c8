"""SIGINT and SIGTERM during a training run: stop at a consistent point, keep a checkpoint, exit
non-zero.

Both signals are handled alike. While PPO runs (inside :meth:`StopSignals.deferred`) the first
signal only requests a stop: :class:`StopOnRequest` ends ``learn()`` at the next environment step
(an update in progress completes first), so the checkpoint written then holds the weights of a
finished update. A second signal, or one outside PPO (cloning, evaluation, saving), raises
:class:`Interrupted` at once; the atomic writes leave every result file whole.
"""

from __future__ import annotations

import logging
import signal
import threading
from collections.abc import Iterator
from contextlib import contextmanager
from types import FrameType

from stable_baselines3.common.callbacks import BaseCallback

log = logging.getLogger("wair_gym.training")

STOP_SIGNALS: tuple[signal.Signals, ...] = (signal.SIGINT, signal.SIGTERM)


class Interrupted(KeyboardInterrupt):
    """Training stopped by a signal (a KeyboardInterrupt, so code that handles Ctrl-C handles a
    SIGTERM too)."""

    def __init__(self, signum: int) -> None:
        self.signum = signal.Signals(signum)
        super().__init__(f"interrupted by {self.signum.name}")

    @property
    def exit_code(self) -> int:
        """The shell's convention for a process ended by a signal: 128 + its number."""
        return 128 + int(self.signum)


class StopSignals:
    """Receives SIGINT and SIGTERM while :meth:`installed`; see the module docstring."""

    def __init__(self) -> None:
        self.signum: signal.Signals | None = None
        """The first stop signal received, or None."""
        self._deferring = False

    @property
    def requested(self) -> bool:
        return self.signum is not None

    def _handle(self, signum: int, frame: FrameType | None) -> None:
        first = self.signum is None
        if first:
            self.signum = signal.Signals(signum)
        if first and self._deferring:
            log.warning(
                "%s: stopping PPO after the current step and saving a checkpoint (send it again "
                "to stop at once)", self.signum.name,
            )
            return
        raise Interrupted(signum)

    @contextmanager
    def installed(self) -> Iterator[StopSignals]:
        """Handle the stop signals inside the block, and restore the previous handlers after."""
        # Python only lets the main thread set handlers; elsewhere the defaults stay.
        if threading.current_thread() is not threading.main_thread():
            yield self
            return
        previous = {s: signal.signal(s, self._handle) for s in STOP_SIGNALS}
        try:
            yield self
        finally:
            for s, handler in previous.items():
                signal.signal(s, handler)

    @contextmanager
    def deferred(self) -> Iterator[None]:
        """Inside the block the first signal is only recorded (PPO's learn() checks it)."""
        self._deferring = True
        try:
            yield
        finally:
            self._deferring = False


class StopOnRequest(BaseCallback):
    """Ends ``learn()`` at the first environment step after a stop signal."""

    def __init__(self, signals: StopSignals) -> None:
        super().__init__()
        self.signals = signals

    def _on_step(self) -> bool:
        return not self.signals.requested
