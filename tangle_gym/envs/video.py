"""Write the frames of a recorded pick (``env.unwrapped.record_next_pick()``, then
``env.unwrapped.last_frames`` after the step) to an animated GIF.

    env.unwrapped.record_next_pick(every=3)
    env.step(action)
    save_video(env.unwrapped.last_frames, "pick.gif", fps=20)

GIF needs only Pillow (``pip install pillow``, part of the ``plot`` extra).
"""
from __future__ import annotations

from pathlib import Path

import numpy as np

__all__ = ["save_video"]


def save_video(frames, path, fps: float = 20.0) -> Path:
    """Save ``frames`` (a sequence of (H, W, 3) uint8 arrays) as an animated GIF at ``path``.

    Raises:
        ValueError: no frames, frames of different shapes or not (H, W, 3) uint8, a
            non-positive fps, or a path not ending in ``.gif``.
        ImportError: Pillow is missing.
    """
    path = Path(path)
    if path.suffix.lower() != ".gif":
        raise ValueError(f"only .gif videos are written (Pillow); got {path.name!r}")
    if not (np.isfinite(fps) and fps > 0):
        raise ValueError(f"fps must be positive, got {fps!r}")
    frames = list(frames or [])
    if not frames:
        raise ValueError("no frames to save: call record_next_pick() before step()")
    shape = frames[0].shape
    for f in frames:
        if f.shape != shape or f.ndim != 3 or f.shape[2] != 3 or f.dtype != np.uint8:
            raise ValueError(f"frames must all be (H, W, 3) uint8 of one shape; got {f.shape} {f.dtype}")
    try:
        from PIL import Image
    except ImportError as e:  # pragma: no cover - depends on the install
        raise ImportError("saving a video needs Pillow: pip install pillow (or the 'plot' extra)") from e
    images = [Image.fromarray(f) for f in frames]
    path.parent.mkdir(parents=True, exist_ok=True)
    images[0].save(path, save_all=True, append_images=images[1:], duration=max(int(round(1000 / fps)), 10), loop=0)
    return path
