"""The one video writer: every command that writes a video (the expert's runner, evaluation,
the tour through them) hands its frames here, so the formats of :data:`VIDEO_SUFFIXES` are
written the same way everywhere."""

from __future__ import annotations

import io
from collections.abc import Sequence
from pathlib import Path

import numpy as np

from .atomic import AtomicOutput, OutputWriteError, write_bytes_atomic
from .paths import VIDEO_SUFFIXES

__all__ = ["write_video", "frame_step"]

#: A GIF keeps every GIF_STRIDE-th frame (each shown GIF_STRIDE frame periods): GIFs get large.
GIF_STRIDE = 2


def frame_step(path: str | Path) -> int:
    """Every how many frames the video at ``path`` keeps one: :data:`GIF_STRIDE` for a ``.gif``,
    1 (all of them) for an ``.mp4``. A caller that renders its frames can render only frames 0,
    step, 2·step, ... and pass them to :func:`write_video` with ``step=frame_step(path)``."""
    return GIF_STRIDE if Path(path).suffix.lower() == ".gif" else 1


def write_video(path: str | Path, frames: Sequence[np.ndarray], *, fps: int, step: int = 1) -> Path:
    """Write ``frames`` (each ``(H, W, 3)`` uint8) to ``path`` at ``fps`` frames per second.

    ``.mp4``: H.264 through imageio-ffmpeg, sizes rounded up to a multiple of 8 (ffmpeg's macro
    block; the renders used here, 640×480 by default, already are). ``.gif``: every
    :data:`GIF_STRIDE`-th frame, looping. The caller checks ``path`` before the work
    (:func:`outputs.check_output_path` with ``suffixes=VIDEO_SUFFIXES``).

    ``step``: 1 (default): ``frames`` are every frame; :func:`frame_step` of ``path``: they are
    only the frames the video keeps (frames 0, step, 2·step, ...), as a caller that skips
    rendering the others passes them; the same file is written either way.

    Raises:
        OutputWriteError: the file could not be written; no partial video is left."""
    import imageio.v2 as imageio

    path = Path(path)
    suffix = path.suffix.lower()
    if suffix not in VIDEO_SUFFIXES:
        raise ValueError(f"{path}: a video must end in {' or '.join(VIDEO_SUFFIXES)}")
    if step not in (1, frame_step(path)):
        raise ValueError(f"{path}: step must be 1 or {frame_step(path)}, got {step}")
    if not frames:
        raise ValueError(f"{path}: no frames to write")
    frames = list(frames)
    if suffix == ".gif":
        # Encoded in memory and written by us: Pillow's own file writes swallow a full disk and
        # leave a truncated GIF. imageio's Pillow writer takes the frame duration in milliseconds.
        buf = io.BytesIO()
        kept = frames[::GIF_STRIDE // step]
        imageio.mimsave(buf, kept, format="GIF", duration=1000.0 * GIF_STRIDE / fps, loop=0)
        write_bytes_atomic(path, buf.getvalue())
        return path
    # ffmpeg writes the MP4 itself, and its write errors never reach Python: the file is read
    # back (frames counted) before it is renamed over the target, so a full disk leaves nothing.
    with AtomicOutput(path) as out:
        imageio.mimsave(out.tmp, frames, fps=fps, macro_block_size=8)
        _check_complete(out.tmp, n_frames=len(frames), target=path)
    return path


def _check_complete(tmp: Path, *, n_frames: int, target: Path) -> None:
    """Raise :class:`OutputWriteError` for ``target`` unless the MP4 ``tmp`` decodes to ``n_frames``."""
    import imageio_ffmpeg

    try:
        n, _ = imageio_ffmpeg.count_frames_and_secs(str(tmp))
    except (RuntimeError, OSError):
        n = -1
    if n != n_frames:
        raise OutputWriteError(target, "the encoder could not write the whole video (is the disk full?)")
