"""The one video writer: every command that writes a video (the expert's runner, evaluation,
the tour through them) hands its frames here, so the formats of :data:`VIDEO_SUFFIXES` are
written the same way everywhere."""

from __future__ import annotations

from collections.abc import Sequence
from pathlib import Path

import numpy as np

from .paths import VIDEO_SUFFIXES

__all__ = ["write_video"]

#: A GIF keeps every GIF_STRIDE-th frame (each shown GIF_STRIDE frame periods): GIFs get large.
GIF_STRIDE = 2


def write_video(path: str | Path, frames: Sequence[np.ndarray], *, fps: int) -> Path:
    """Write ``frames`` (each ``(H, W, 3)`` uint8) to ``path`` at ``fps`` frames per second.

    ``.mp4``: H.264 through imageio-ffmpeg, sizes rounded up to a multiple of 8 (ffmpeg's macro
    block; the renders used here, 640×480 by default, already are). ``.gif``: every
    :data:`GIF_STRIDE`-th frame, looping. The caller checks ``path`` before the work
    (:func:`outputs.check_output_path` with ``suffixes=VIDEO_SUFFIXES``)."""
    import imageio.v2 as imageio

    path = Path(path)
    suffix = path.suffix.lower()
    if suffix not in VIDEO_SUFFIXES:
        raise ValueError(f"{path}: a video must end in {' or '.join(VIDEO_SUFFIXES)}")
    if not frames:
        raise ValueError(f"{path}: no frames to write")
    if suffix == ".gif":
        # imageio's Pillow writer takes the frame duration in milliseconds.
        imageio.mimsave(path, list(frames)[::GIF_STRIDE], duration=1000.0 * GIF_STRIDE / fps, loop=0)
    else:
        imageio.mimsave(path, list(frames), fps=fps, macro_block_size=8)
    return path
