"""MP4 videos of episodes from the environment's ``rgb_array`` frames (imageio with its ffmpeg).

Rendering is headless with ``MUJOCO_GL=egl`` (``wair-eval`` sets it unless the user chose
another backend). A video holds one frame per control step plus the frame after the reset, and
plays at the env's ``render_fps`` (1 / control period: 50 frames per second at 50 Hz), so it runs
in real time.
"""

from __future__ import annotations

import os
from pathlib import Path
from types import TracebackType

import numpy as np


class VideoWriter:
    """Frames appended one by one into an H.264 MP4. The file appears under its name only when
    the writer closes without an error (until then it is a hidden temporary beside it)."""

    def __init__(self, path: str | os.PathLike[str], fps: float) -> None:
        import imageio.v2 as imageio

        self.path = Path(path)
        self.path.parent.mkdir(parents=True, exist_ok=True)
        self._tmp = self.path.with_name(f".{self.path.stem}.partial{self.path.suffix}")
        # macro_block_size 8: the default 16 would rescale the env's 480 x 360 frames.
        self._writer = imageio.get_writer(
            self._tmp, format="FFMPEG", fps=fps, codec="libx264", pixelformat="yuv420p",
            macro_block_size=8, ffmpeg_log_level="error",
        )
        self.frames = 0

    def append(self, frame: np.ndarray) -> None:
        self._writer.append_data(np.asarray(frame, dtype=np.uint8))
        self.frames += 1

    def __enter__(self) -> VideoWriter:
        return self

    def __exit__(
        self,
        exc_type: type[BaseException] | None,
        exc: BaseException | None,
        tb: TracebackType | None,
    ) -> None:
        self._writer.close()
        if exc_type is None:
            os.replace(self._tmp, self.path)
        else:
            self._tmp.unlink(missing_ok=True)


def read_video(path: str | os.PathLike[str]) -> tuple[list[np.ndarray], float]:
    """Every frame of a video and its frame rate."""
    import imageio.v2 as imageio

    reader = imageio.get_reader(path, format="FFMPEG")
    try:
        fps = float(reader.get_meta_data()["fps"])
        frames = [np.asarray(f) for f in reader]
    finally:
        reader.close()
    return frames, fps
