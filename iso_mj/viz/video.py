"""Videos of episodes: `env.render()` frames written to an .mp4 (H.264 through imageio-ffmpeg,
whose wheel ships the ffmpeg binary).

    env = make_env("navigation", render_mode="rgb_array")
    writer = VideoWriter("episodes.mp4", fps=env.metadata["render_fps"])
    stats = record_video(writer, env, policy, episodes=2, seed=0)

`VideoWriter` checks the path before anything is written (ValueError / PermissionError
naming it), streams to `<name>.partial.mp4` beside it and moves that over the path only when
it closes cleanly; a recording ended by an error removes the partial file (half an .mp4 has
no index and plays nowhere), so the path holds the old video or the whole new one.
`VideoFrames` is the rollout subscriber that feeds it: one frame after each reset and one
after each env step, so a video plays at the env's `metadata["render_fps"]` in real time.
"""

from __future__ import annotations

import os
from pathlib import Path
from typing import Any, Generator

import numpy as np

from iso_mj.atomic import check_output_file, finish_partial, partial_path
from iso_mj.rollout import Subscriber

VIDEO_SUFFIXES = (".mp4",)


class VideoWriter:
    """An .mp4 written frame by frame; see the module docstring. Use it as a context manager."""

    def __init__(self, path: str | os.PathLike, fps: float, *, quality: int = 6):
        self.path = check_output_file(path, VIDEO_SUFFIXES, "video")
        if not (isinstance(fps, (int, float)) and np.isfinite(fps) and fps > 0):
            raise ValueError(f"video fps must be a positive number, got {fps!r}")
        if not 1 <= quality <= 10:
            raise ValueError(f"video quality must be in [1, 10] (imageio-ffmpeg's scale), got {quality}")
        self.fps, self.quality = float(fps), quality
        self.partial = partial_path(self.path)
        self.frames = 0
        self.size: tuple[int, int] | None = None  # (height, width), from the first frame
        self._encoder: Generator | None = None  # opened on the first frame, which fixes the size
        self._closed = False

    def __enter__(self) -> "VideoWriter":
        return self

    def __exit__(self, exc_type: type | None, *exc: object) -> None:
        self.close(complete=exc_type is None)

    def append(self, frame: np.ndarray) -> None:
        """Add one (H, W, 3) uint8 frame; every frame must have the first one's size."""
        if self._closed:
            raise RuntimeError(f"video {str(self.path)!r} is closed")
        frame = np.asarray(frame)
        if frame.dtype != np.uint8 or frame.ndim != 3 or frame.shape[2] != 3:
            raise ValueError(f"a video frame must be (H, W, 3) uint8, got {frame.shape} {frame.dtype}")
        if self._encoder is None:
            import imageio_ffmpeg

            self.size = frame.shape[:2]
            self._encoder = imageio_ffmpeg.write_frames(
                str(self.partial), (frame.shape[1], frame.shape[0]), fps=self.fps, quality=self.quality,
                codec="libx264", macro_block_size=2,  # yuv420p needs even sides; 480 x 480 stays as it is
            )
            self._encoder.send(None)  # start ffmpeg
        elif frame.shape[:2] != self.size:
            raise ValueError(f"video frame {self.frames} is {frame.shape[:2]}, the first was {self.size}")
        self._encoder.send(np.ascontiguousarray(frame))
        self.frames += 1

    def close(self, complete: bool = True) -> None:
        """Finish the file and, when `complete`, move it over `path`; otherwise remove it.
        Idempotent. A video with no frame writes nothing."""
        if self._closed:
            return
        self._closed = True
        if self._encoder is not None:
            try:
                self._encoder.close()  # ffmpeg writes the index and exits
            except Exception:
                complete = False
                raise
            finally:
                if complete:
                    finish_partial(self.partial, self.path)
                else:
                    Path(self.partial).unlink(missing_ok=True)


class VideoFrames(Subscriber):
    """Rollout subscriber: `env.render()` into `writer` after each reset and each step."""

    def __init__(self, writer: VideoWriter, env: Any):
        if getattr(env, "render_mode", None) != "rgb_array":
            raise ValueError("a video needs an env that renders: make it with render_mode='rgb_array' "
                             f"(this one has render_mode={getattr(env, 'render_mode', None)!r})")
        self.writer, self.env = writer, env

    def on_reset(self, rollout: Any, world: int, infos: dict | None) -> None:
        self.writer.append(self.env.render())

    def on_step(self, rollout: Any, batch: Any) -> None:
        self.writer.append(self.env.render())


def record_video(writer: VideoWriter, env: Any, policy: Any, episodes: int, seed: int) -> list[dict]:
    """Run `episodes` episodes (seeds seed, seed + 1, ..., the rollout's seeding rule) of `policy`
    into `writer`, and close it (the video is complete only then); each episode's `episode_stats`.
    Make the writer first, so that a bad path fails before anything runs."""
    from iso_mj.rollout import run_episodes

    with writer:
        records, _ = run_episodes(env, policy, episodes, seed, subscribers=[VideoFrames(writer, env)])
    return [dict(r["stats"]) for r in records]
