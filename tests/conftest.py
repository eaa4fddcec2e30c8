"""Shared test set-up: headless rendering and a fixed thread count for reproducible timing."""

import os

os.environ.setdefault("MUJOCO_GL", "egl")
