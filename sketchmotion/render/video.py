"""Write rendered frames as PNG, MP4 (imageio-ffmpeg's bundled ffmpeg) or GIF."""
from __future__ import annotations

import os
from pathlib import Path

import imageio.v3 as iio
import numpy as np


def save_frames(frames: np.ndarray, path: str | os.PathLike, fps: float = 30.0) -> Path:
    """frames: (N, H, W, 3) uint8 (or one (H, W, 3) frame for .png). Format from the suffix.

    Written to a temporary name and renamed, so a failed write leaves no half file behind."""
    path = check_output(path)
    suffix = path.suffix.lower()
    tmp = path.with_name(path.stem + ".partial" + path.suffix)
    frames = np.asarray(frames)
    try:
        if suffix == ".png":
            iio.imwrite(tmp, frames if frames.ndim == 3 else frames[0])
        elif suffix == ".gif":
            iio.imwrite(tmp, frames, duration=1000.0 / fps, loop=0)
        else:
            _write_mp4(tmp, frames, fps)
    except BaseException:
        tmp.unlink(missing_ok=True)
        raise
    os.replace(tmp, path)
    return path


def check_output(path: str | os.PathLike) -> Path:
    """``path`` as a Path if :func:`save_frames` can write it (a .png, .gif or .mp4 file in an
    existing folder), else ValueError: checked before the frames are rendered, not after."""
    path = Path(path)
    if path.suffix.lower() not in (".png", ".gif", ".mp4"):
        raise ValueError(f"{path}: unknown image/video format {path.suffix.lower()!r}: use .png, .gif or .mp4")
    if not path.parent.is_dir():
        raise ValueError(f"{path}: its folder {path.parent} does not exist")
    return path


def _write_mp4(path: Path, frames: np.ndarray, fps: float) -> None:
    import imageio_ffmpeg

    h, w = frames.shape[1:3]
    writer = imageio_ffmpeg.write_frames(str(path), (w, h), fps=fps, codec="libx264",
                                         pix_fmt_out="yuv420p", macro_block_size=2,
                                         output_params=["-f", "mp4"])
    writer.send(None)
    for f in frames:
        writer.send(np.ascontiguousarray(f))
    writer.close()
