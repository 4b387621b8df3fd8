"""Writing frames as a video: mp4 through imageio-ffmpeg or an ffmpeg on PATH, else an animated GIF."""

from __future__ import annotations

import shutil
import subprocess
from pathlib import Path

import numpy as np


def encoder() -> str | None:
    """The ffmpeg executable to use, or None."""
    try:
        import imageio_ffmpeg

        return imageio_ffmpeg.get_ffmpeg_exe()
    except (ImportError, RuntimeError):
        return shutil.which("ffmpeg")


def write(frames: list[np.ndarray], path: Path, fps: float) -> Path:
    """Write ``frames`` (uint8, h x w x 3) to ``path`` (.mp4); a .gif beside it without an encoder."""
    exe = encoder()
    if exe is not None:
        h, w = frames[0].shape[:2]
        cmd = [exe, "-y", "-loglevel", "error", "-f", "rawvideo", "-pix_fmt", "rgb24", "-s", f"{w}x{h}",
               "-r", f"{fps:g}", "-i", "-", "-an", "-vcodec", "libx264", "-pix_fmt", "yuv420p", str(path)]
        proc = subprocess.run(cmd, input=b"".join(np.ascontiguousarray(f).tobytes() for f in frames),
                              capture_output=True)
        if proc.returncode == 0:
            return path
    from PIL import Image

    gif = path.with_suffix(".gif")
    images = [Image.fromarray(f) for f in frames]
    images[0].save(gif, save_all=True, append_images=images[1:], duration=int(round(1000 / fps)), loop=0)
    return gif
