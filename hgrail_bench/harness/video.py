"""Writing rendered frames to a GIF or an MP4."""

from __future__ import annotations

import importlib.util
from pathlib import Path

import numpy as np
from numpy.typing import ArrayLike


def write_video(frames: list[np.ndarray], path: str, fps: int) -> None:
    """Write RGB frames (``(H, W, 3)`` uint8, all the same size) to ``path``.

    The format follows the suffix: ``.gif`` (always available), ``.mp4`` (needs the
    ``imageio-ffmpeg`` package), or ``.png`` (the last frame alone, for documentation).

    :param frames: the frames, in order.
    :param path: output file, ``.gif``, ``.mp4`` or ``.png``.
    :param fps: frames per second.
    :raises ValueError: no frames, mismatched frames or an unknown suffix.
    :raises RuntimeError: MP4 asked for without imageio-ffmpeg.
    """
    # imageio is only needed to write a video
    import imageio.v2 as imageio

    if not frames:
        raise ValueError("no frames to write")
    shape = np.asarray(frames[0]).shape
    if len(shape) != 3 or shape[2] != 3:
        raise ValueError(f"frames must be (H, W, 3) RGB arrays, got shape {shape}")
    if any(np.asarray(f).shape != shape for f in frames):
        raise ValueError("all frames must have the same shape")
    data: list[ArrayLike] = [np.asarray(f, dtype=np.uint8) for f in frames]
    suffix = Path(path).suffix.lower()
    Path(path).parent.mkdir(parents=True, exist_ok=True)
    if suffix == ".gif":
        # GIF stores a delay per frame (in seconds here), not a rate; loop=0 repeats forever.
        imageio.mimsave(path, data, format="GIF", duration=1.0 / fps, loop=0)
    elif suffix == ".mp4":
        if importlib.util.find_spec("imageio_ffmpeg") is None:
            raise RuntimeError(
                "writing MP4 needs the imageio-ffmpeg package (pip install imageio-ffmpeg); "
                "or write a .gif"
            )
        # macro_block_size=1 keeps odd frame sizes instead of resizing them with a warning.
        imageio.mimsave(path, data, format="FFMPEG", fps=fps, macro_block_size=1)
    elif suffix == ".png":
        imageio.imwrite(path, data[-1], format="PNG")
    else:
        raise ValueError(f"unknown video suffix {suffix!r} (use .gif, .mp4 or .png)")


def check_video_path(path: str) -> str | None:
    """Why ``path`` cannot be written (checked before any rendering), or ``None``."""
    suffix = Path(path).suffix.lower()
    if suffix not in (".gif", ".mp4", ".png"):
        return f"unknown suffix {suffix or '(none)'!r}: use .gif, .mp4 or .png"
    if suffix == ".mp4" and importlib.util.find_spec("imageio_ffmpeg") is None:
        return "MP4 needs the imageio-ffmpeg package (pip install imageio-ffmpeg); or use .gif"
    return None
