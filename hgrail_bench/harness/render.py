"""Record one training epoch of a system as a GIF or MP4."""

from __future__ import annotations

from pathlib import Path

import numpy as np

from ..envs.backends import backend
from .config import RunConfig
from .protocol import UnitRun


def render_epoch(
    config: RunConfig,
    system: str,
    out: Path,
    train_epochs: int = 0,
    fps: int = 20,
    size: int = 320,
) -> Path:
    """Train ``train_epochs`` epochs unseen, then record every step of the next epoch.

    The kinematic backend draws a top-down schematic; the robot renders offscreen.
    """
    from .video import write_video  # late: imageio, slow to import

    world_kwargs = dict(backend(config.backend).render_kwargs)
    unit = UnitRun(config, system, 0, world_kwargs=world_kwargs)
    for epoch in range(train_epochs):
        unit.train_epoch(epoch)
    frames: list[np.ndarray] = []
    unit.on_step = lambda world: frames.append(world.render(size=size))
    unit.train_epoch(train_epochs)
    unit.close()
    write_video(frames, str(out), fps)
    return out
